"""Two orbit filters on the same fixes and burns (pure numpy, no rclpy): ``orbit_nav``'s
``Navigator`` and **filterpy 2.0**'s ``UnscentedKalmanFilter`` set up alike (the same state
r, v and thrust scale, the same scaled sigma points α 1, β 2, κ 0, the same dynamics, a burn
flown by ``orbit_sim.burns.fly_centred`` at each point's thrust scale, the same white
acceleration; the burn's execution errors an additive velocity noise, filterpy having no
augmented noise, linearised at the mean by ±1σ flights of the burn; its ``fx`` takes one sigma point at a time, as filterpy calls it), each
scored against the truth after 30 min and outside 10 min after each burn
(``orbit_nav.metrics``) and timed per fix (the median wall clock of predict + update).

``inputs``: ``fixes`` (``GnssFix`` in time order), ``commands`` (slot → ECI km/s),
``truth`` (t → (r, v)), ``mission`` (``start_time_s``, ``slot_s``, ``n_slots``),
``engine`` (thrust N, Isp s, start mass kg), ``steering`` and ``theta0_rad`` — from a
recording (``orbit_autonomy.ros.nav_peer``) or a ROS-free run (``make bench``).
"""
from __future__ import annotations

import math
import time

import numpy as np

from orbit_nav.filter import FilterConfig
from orbit_nav.metrics import summarise
from orbit_nav.navigator import Engine, Navigator
from orbit_sim.burns import fly_centred
from orbit_sim.earth import OMEGA_EARTH_RADPS
from orbit_sim.gnss import fix_to_eci
from orbit_sim.propagators import propagate
from orbit_sim.spacecraft import burn_duration_s, propellant_for_dv_kg

__all__ = ['run_orbit_nav', 'run_filterpy', 'format_compare']


def _scored(inputs: dict, estimates) -> tuple:
    """(NavSummary, burn times) of ``estimates`` (t, x6, P6) against the truth."""
    t, err, cov = [], [], []
    for ts, x, p in estimates:
        if ts in inputs['truth']:
            r, v = inputs['truth'][ts]
            t.append(ts)
            err.append(x - np.concatenate([r, v]))
            cov.append(p)
    m = inputs['mission']
    burns = [m.start_time_s + k * m.slot_s for k, dv in inputs['commands'].items()
             if np.any(dv)]
    return summarise(t, err, cov, burn_times_s=burns, start_time_s=m.start_time_s)


def run_orbit_nav(inputs: dict, *, model: str, magnitude_sigma: float = 0.0,
                  pointing_sigma_deg: float = 0.0):
    """The project's filter on the inputs: (NavSummary, median wall seconds per fix)."""
    m, (thrust_n, isp_s, mass_kg) = inputs['mission'], inputs['engine']
    nav = Navigator(Engine(thrust_n, isp_s, mass_kg, inputs['steering'], magnitude_sigma,
                           pointing_sigma_deg), theta0_rad=inputs['theta0_rad'],
                    start_time_s=m.start_time_s, slot_s=m.slot_s, n_slots=m.n_slots,
                    config=FilterConfig(truth_model=model))
    for k, dv in inputs['commands'].items():
        nav.command(k, dv)
    out, walls = [], []
    for fix in inputs['fixes']:
        t0 = time.perf_counter()
        nav.fix(fix)
        walls.append(time.perf_counter() - t0)
        out.append((fix.t_s, nav.filter.x[:6].copy(), nav.filter.P[:6, :6].copy()))
    return _scored(inputs, out), float(np.median(walls))


def run_filterpy(inputs: dict, *, model: str, magnitude_sigma: float = 0.0,
                 pointing_sigma_deg: float = 0.0):
    """filterpy's UKF on the inputs (see the module docstring): (NavSummary, median wall
    seconds per fix)."""
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter
    cfg = FilterConfig(truth_model=model)
    m, (thrust_n, isp_s, m0) = inputs['mission'], inputs['engine']

    def coast(x, dt):
        if dt <= 0:
            return x
        r, v = propagate(x[None, :3], x[None, 3:6], dt, model=model)
        return np.concatenate([r[0], v[0], x[6:]])

    def burn(x, dt, dv, mass=None, t_b=None, level=1.0):
        mass, t_b = (state['mass'], state['t_b']) if mass is None else (mass, t_b)
        size = float(np.linalg.norm(dv))
        if math.isinf(thrust_n):
            return np.concatenate([x[:3], x[3:6] + dv * max(x[6], 1e-3) * level, x[6:]])
        r, v, _, _ = fly_centred(x[None, :3], x[None, 3:6], mass, (dv / size)[None] * size,
                                 thrust_n=thrust_n * max(x[6], 1e-3) * level, isp_s=isp_s,
                                 steering=inputs['steering'], model=model, duration_s=t_b)
        return np.concatenate([r[0], v[0], x[6:]])
    state = {}

    points = MerweScaledSigmaPoints(7, alpha=cfg.alpha, beta=cfg.beta, kappa=cfg.kappa)
    ukf = UnscentedKalmanFilter(7, 6, 1.0, hx=lambda x: x[:6], fx=coast, points=points)
    first = inputs['fixes'][0]
    r, v, cov = fix_to_eci(first, _theta(inputs, first.t_s))
    ukf.x = np.concatenate([r, v, [1.0]])
    ukf.P = np.zeros((7, 7))
    ukf.P[:6, :6], ukf.P[6, 6] = cov, cfg.scale_sigma0 ** 2
    t_now, next_slot, burnt = first.t_s, 0, 0.0
    out, walls = [], []

    def to(t):
        nonlocal t_now
        dt = t - t_now
        if dt > 0:
            ukf.Q = _coast_q(cfg, dt)
            ukf.predict(dt=dt, fx=coast)
            t_now = t

    def fly_slot(k):
        nonlocal burnt
        dv = inputs['commands'].get(k)
        if dv is None or not np.any(dv):
            return
        mass = m0 - burnt * max(ukf.x[6], 0.0)
        size = float(np.linalg.norm(dv))
        t_b = float(burn_duration_s(mass, size, isp_s, thrust_n))
        state.update(mass=mass, t_b=t_b)
        ukf.Q = _burn_q(cfg, burn, ukf.x, dv, magnitude_sigma, pointing_sigma_deg,
                        size / (isp_s * 9.80665e-3))
        ukf.predict(dt=0.0, fx=burn, dv=dv, mass=mass, t_b=t_b)
        burnt += float(propellant_for_dv_kg(mass, size, isp_s))

    for fix in inputs['fixes']:
        t0 = time.perf_counter()
        t_k = m.start_time_s + next_slot * m.slot_s
        while next_slot < m.n_slots and t_k < fix.t_s - 1e-9:
            to(t_k)
            fly_slot(next_slot)
            next_slot += 1
            t_k = m.start_time_s + next_slot * m.slot_s
        to(fix.t_s)
        if fix is not first:
            r, v, cov = fix_to_eci(fix, _theta(inputs, fix.t_s))
            ukf.update(np.concatenate([r, v]), R=cov)
        if next_slot < m.n_slots and abs(t_k - fix.t_s) < 1e-9:
            fly_slot(next_slot)
            next_slot += 1
        walls.append(time.perf_counter() - t0)
        out.append((fix.t_s, ukf.x[:6].copy(), ukf.P[:6, :6].copy()))
    return _scored(inputs, out), float(np.median(walls))


def _theta(inputs: dict, t_s: float) -> float:
    return inputs['theta0_rad'] + OMEGA_EARTH_RADPS * (t_s - inputs['mission'].start_time_s)


def _coast_q(cfg: FilterConfig, dt: float) -> np.ndarray:
    """The white-acceleration noise of ``dt`` seconds and the scale's walk (as orbit_nav)."""
    q, eye = cfg.accel_sigma_kms2 ** 2, np.eye(3)
    out = np.zeros((7, 7))
    out[:3, :3], out[:3, 3:6] = q * dt ** 3 / 3 * eye, q * dt ** 2 / 2 * eye
    out[3:6, :3], out[3:6, 3:6] = q * dt ** 2 / 2 * eye, q * dt * eye
    out[6, 6] = cfg.scale_walk ** 2 * dt
    return out


def _burn_q(cfg: FilterConfig, burn, x, dv, magnitude_sigma: float,
            pointing_sigma_deg: float, x_ve: float) -> np.ndarray:
    """A burn's execution errors as the additive noise filterpy takes: the state change of
    the burn flown from the mean with each error at ±1σ (the magnitude's, with orbit_nav's
    floor, as a thrust level; two pointing tilts), their central differences' outer
    products: the same errors as orbit_nav's augmented points, linearised at the mean."""
    size = float(np.linalg.norm(dv))
    u = dv / size
    p1 = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
    p1 /= np.linalg.norm(p1)
    p2 = np.cross(u, p1)
    sig_m = max(magnitude_sigma, cfg.burn_sigma_floor)
    sig_p = math.radians(pointing_sigma_deg)
    out = np.zeros((7, 7))
    for level, direction in (((1 + sig_m, 1 - sig_m), (u, u)),
                             ((1.0, 1.0), (u + sig_p * p1, u - sig_p * p1)),
                             ((1.0, 1.0), (u + sig_p * p2, u - sig_p * p2))):
        ends = [burn(x, 0.0, d * size, level=math.expm1(-m * x_ve) / math.expm1(-x_ve))
                for m, d in zip(level, direction)]
        half = 0.5 * (ends[0] - ends[1])
        out += np.outer(half, half)
    return out + np.diag([0.0] * 6 + [0.0]) + 1e-24 * np.eye(7)


def format_compare(rows: list[dict]) -> str:
    lines = [f'{"":5s} {"filter":9s} {"pos RMS m":>9s} {"vel mm/s":>8s} {"NEES":>5s} '
             f'{"in band":>7s} {"ms/fix":>7s}']
    for row in rows:
        for key in ('orbit_nav', 'filterpy'):
            s = row[key]
            lines.append(f'{row["spacecraft"]:5s} {key:9s} {s["position_rms_m"]:9.2f} '
                         f'{s["velocity_rms_mmps"]:8.2f} {s["nees_mean"]:5.1f} '
                         f'{s["nees_in_band"]:7.0%} {s["wall_s_per_fix"] * 1000:7.2f}')
        ratio = row['filterpy']['wall_s_per_fix'] / row['orbit_nav']['wall_s_per_fix']
        lines.append(f'{row["spacecraft"]:5s} orbit_nav is {ratio:.1f}x faster per fix (median '
                     f'of {row["fixes"]} fixes)')
    return '\n'.join(lines)
