"""``orbit_autonomy nav-peer FILE``: the project's filter and filterpy's on the same data.

The recording's GNSS fixes and commanded burns of one spacecraft (``/<sc>/gnss/*``,
``/<sc>/dv_command``, its engine and epoch from ``/mission``) are filtered twice:

* by ``orbit_nav`` (the ``Navigator`` the node runs: a UKF whose sigma points fly
  together through the batched propagators, the execution errors as augmented points);
* by **filterpy 2.0**'s ``UnscentedKalmanFilter`` with the same state (r, v, thrust
  scale), the same scaled sigma points (α 1, β 2, κ 0), the same dynamics (two-body or J2,
  a burn flown by ``orbit_sim.burns.fly_centred`` at each point's thrust scale), the same
  white-acceleration noise and, for a burn, the execution errors as an additive velocity
  noise (filterpy has no augmented noise); its ``fx`` takes one sigma point at a time, as
  filterpy calls it.

Both are scored against the recorded truth (``/<sc>/state``) at the stamps both have,
after 30 min and outside 10 min after each burn (``orbit_nav.metrics``), and timed per fix
(predict + update, the median wall clock of a fix, one process). filterpy is in the ``peers`` extra.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from orbit_nav.filter import FilterConfig
from orbit_nav.metrics import summarise
from orbit_nav.navigator import Engine, Navigator
from orbit_sim.burns import fly_centred
from orbit_sim.earth import gmst_rad, parse_epoch
from orbit_sim.gnss import fix_to_eci
from orbit_sim.mission import slot_index_at
from orbit_sim.propagators import propagate
from orbit_sim.spacecraft import burn_duration_s

__all__ = ['recorded_inputs', 'run_orbit_nav', 'run_filterpy', 'compare', 'format_compare',
           'main_nav_peer']


def recorded_inputs(path, name: str) -> dict:
    """One spacecraft's fixes, commands (slot → ECI km/s), truth and mission from a
    recording; ValueError, one sentence, when it has none of its fixes."""
    from rclpy.serialization import deserialize_message

    from orbit_autonomy.recording import msgdefs
    from orbit_autonomy.recording.mcap_io import ScanResult, iter_messages
    from orbit_sim.ros import conversions as conv
    from orbit_sim.ros.interface import msg_to_mission
    wanted = {f'/{name}/gnss/fix', f'/{name}/gnss/velocity', f'/{name}/dv_command',
              f'/{name}/state', '/mission'}
    fixes, vels, commands, truth, mission = {}, {}, {}, {}, None
    classes = {}
    for ch, msg in iter_messages(path, ScanResult(Path(path), Path(path).stat().st_size)):
        if ch.topic not in wanted:
            continue
        cls = classes.get(ch.type_name) or classes.setdefault(
            ch.type_name, msgdefs.message_class(ch.type_name))
        m = deserialize_message(msg.data, cls)
        kind = ch.topic.rsplit('/', 1)[-1]
        if ch.topic == '/mission':
            mission = msg_to_mission(m)
        elif kind == 'fix' and m.status.status >= 0:
            fixes[conv.time_s(m.header.stamp)] = m
        elif kind == 'velocity':
            vels[conv.time_s(m.header.stamp)] = m
        elif kind == 'dv_command':
            dv, t, _ = conv.command_to_dv(m)
            commands[t] = dv                      # the last one for a slot is flown
        elif kind == 'state':
            r, v, t = conv.odometry_to_state(m)
            truth[t] = (r, v)
    pairs = sorted(t for t in fixes if t in vels)
    if not pairs or mission is None:
        raise ValueError(f'{path} holds no GNSS fixes of {name} (or no /mission): record a '
                         'mission flown with --navigation gnss')
    engine = {e[0]: e[1:] for e in mission.engines}[name]
    return {'fixes': [conv.msgs_to_fix(fixes[t], vels[t]) for t in pairs],
            'commands': {slot_index_at(t, mission.start_time_s, mission.slot_s): dv
                         for t, dv in commands.items()},
            'truth': truth, 'mission': mission, 'engine': engine,
            'steering': dict(mission.steerings).get(name, 'inertial'),
            'theta0_rad': gmst_rad(parse_epoch(mission.epoch_utc))}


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

    def burn(x, dt, dv, mass, t_b):
        size = float(np.linalg.norm(dv))
        if math.isinf(thrust_n):
            return np.concatenate([x[:3], x[3:6] + dv * max(x[6], 1e-3), x[6:]])
        r, v, _, _ = fly_centred(x[None, :3], x[None, 3:6], mass, (dv / size)[None] * size,
                                 thrust_n=thrust_n * max(x[6], 1e-3), isp_s=isp_s,
                                 steering=inputs['steering'], model=model, duration_s=t_b)
        return np.concatenate([r[0], v[0], x[6:]])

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
        ukf.Q = _burn_q(cfg, dv, magnitude_sigma, pointing_sigma_deg)
        ukf.predict(dt=0.0, fx=burn, dv=dv, mass=mass, t_b=t_b)
        from orbit_sim.spacecraft import propellant_for_dv_kg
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
    from orbit_sim.earth import OMEGA_EARTH_RADPS
    return inputs['theta0_rad'] + OMEGA_EARTH_RADPS * (t_s - inputs['mission'].start_time_s)


def _coast_q(cfg: FilterConfig, dt: float) -> np.ndarray:
    """The white-acceleration noise of ``dt`` seconds and the scale's walk (as orbit_nav)."""
    q, eye = cfg.accel_sigma_kms2 ** 2, np.eye(3)
    out = np.zeros((7, 7))
    out[:3, :3], out[:3, 3:6] = q * dt ** 3 / 3 * eye, q * dt ** 2 / 2 * eye
    out[3:6, :3], out[3:6, 3:6] = q * dt ** 2 / 2 * eye, q * dt * eye
    out[6, 6] = cfg.scale_walk ** 2 * dt
    return out


def _burn_q(cfg: FilterConfig, dv, magnitude_sigma: float, pointing_sigma_deg: float):
    """A burn's execution errors as a velocity noise: along it the magnitude's 1σ (with
    orbit_nav's floor), across it the pointing's."""
    size = float(np.linalg.norm(dv))
    u = dv / size
    along = (max(magnitude_sigma, cfg.burn_sigma_floor) * size) ** 2
    across = (math.radians(pointing_sigma_deg) * size) ** 2 + 1e-18
    out = np.zeros((7, 7))
    out[3:6, 3:6] = across * (np.eye(3) - np.outer(u, u)) + along * np.outer(u, u)
    return out


def compare(path, name: str, *, model: str, magnitude_sigma: float = 0.0,
            pointing_sigma_deg: float = 0.0) -> dict:
    """Both filters on spacecraft ``name`` of the recording: their summaries and times."""
    inputs = recorded_inputs(path, name)
    kw = dict(model=model, magnitude_sigma=magnitude_sigma,
              pointing_sigma_deg=pointing_sigma_deg)
    ours, ours_s = run_orbit_nav(inputs, **kw)
    peer, peer_s = run_filterpy(inputs, **kw)
    return {'spacecraft': name, 'fixes': len(inputs['fixes']),
            'orbit_nav': {**ours._asdict(), 'wall_s_per_fix': ours_s},
            'filterpy': {**peer._asdict(), 'wall_s_per_fix': peer_s}}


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


def main_nav_peer(args) -> int:
    """``orbit_autonomy nav-peer``: the table (or ``--json``); one sentence and exit 2 for a
    file that is not a recording of GNSS navigation, or without filterpy."""
    import json
    import sys
    import importlib.util
    if importlib.util.find_spec('filterpy') is None:
        raise ValueError('filterpy is not installed: pip install filterpy==2.0.0 (the '
                         "project's peers extra)")
    from orbit_autonomy.recording.mcap_io import NotMcapError
    try:
        names = args.spacecraft or list(recorded_inputs_names(args.mcap))
        rows = [compare(args.mcap, n, model=args.dynamics,
                        magnitude_sigma=args.exec_error_magnitude,
                        pointing_sigma_deg=args.exec_error_pointing_deg) for n in names]
    except (NotMcapError, FileNotFoundError) as exc:
        raise ValueError(str(exc)) from None
    if args.json:
        json.dump(rows, sys.stdout)
        print()
    else:
        print(format_compare(rows))
    return 0


def recorded_inputs_names(path) -> tuple[str, ...]:
    """The spacecraft a recording's /mission names."""
    from rclpy.serialization import deserialize_message

    from orbit_autonomy.recording import msgdefs
    from orbit_autonomy.recording.mcap_io import ScanResult, iter_messages
    from orbit_sim.ros.interface import msg_to_mission
    for ch, msg in iter_messages(path, ScanResult(Path(path), Path(path).stat().st_size)):
        if ch.topic == '/mission':
            return msg_to_mission(deserialize_message(
                msg.data, msgdefs.message_class(ch.type_name))).spacecraft
    raise ValueError(f'{path} holds no /mission')
