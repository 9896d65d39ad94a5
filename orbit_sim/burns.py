"""Finite burns: constant thrust centred on the slot time, flown under the truth model.

Pure numpy, no rclpy. A command of |Δv| for slot k at mass m is a burn of
constant thrust F (``Propulsion.thrust_n``) lasting

    t_b = m · Isp g0 · (1 − exp(−Δv / (Isp g0))) / F       (``spacecraft.burn_duration_s``)

from t_k − t_b/2 to t_k + t_b/2, with mass flow F / (Isp g0), so the Δv it
delivers, Isp g0 ln(m0 / m1), is the commanded one (the rocket equation). Its
direction is fixed in the inertial frame along the command (``steering``
``inertial``), or fixed in the local VNB frame (``vnb``: the VNB components
of the command at the slot time, turning with the frame during the burn).
The arc is integrated with the project's Dormand–Prince loop
(``propagators.integrate_burn``) under two-body or J2 gravity.

The simulator steps its truth from slot to slot, so ``fly_centred`` takes the
coast state at t_k (as if there were no burn), coasts it back to the burn's
start, flies the burn, and coasts the result back from the burn's end to t_k:
the *equivalent* state at t_k whose coast is the true trajectory after the
burn (exact for two-body, to the integrator's tolerance for J2). States the
simulator publishes inside a burn are those of the coast arcs (before the slot
time: the arc before the burn; after it: the arc after it).

Refusals (``execute_command``, one sentence each, counted in
``refused_burns``, the slot flown idle): not enough propellant (as for
impulses), a commanded burn longer than its window (half a slot on each side
of t_k, i.e. t_b > slot_s), and a command that arrived after its burn would
have started (t_k − t_b/2; also counted in ``late_commands``): the engine
cannot ignite in the past. Two burns never overlap: each fits in its own
window, and no burn outlasts its command, so the previous one ended by
t_k − slot_s/2 (tested with back-to-back full-window burns). The engine burns
for the commanded t_b: an execution error of the magnitude is one of the
thrust level (thrust and mass flow scaled together), so a burn whose command
fits its window always does, errors or not. A tank that runs dry ends the
burn early: it ignites at the commanded time, t_k − t_b/2, and stops when the
tank is empty.
With ``thrust_n`` inf the burn is today's impulse, bit for bit.
Units: km, km/s, s, kg, N.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from orbit_sim.dynamics import MU_EARTH_KM3_S2, propagate_kepler
from orbit_sim.frames import eci_to_vnb
from orbit_sim.propagators import integrate_burn
from orbit_sim.spacecraft import burn_duration_s, dv_capacity_kms, propellant_for_dv_kg

__all__ = ['BurnRecord', 'fly_centred', 'coast', 'execute_command', 'slots_needed',
           'burn_values', 'engines', 'steerings']

FloatArray = NDArray[np.float64]


class BurnRecord(NamedTuple):
    """One flown burn: slot, start and end (sim s), duration (s), delivered |Δv| (km/s)."""

    slot: int
    start_s: float
    end_s: float
    duration_s: float
    dv_kms: float


def coast(r_km: FloatArray, v_kms: FloatArray, dt_s: ArrayLike, model: str,
          mu: float = MU_EARTH_KM3_S2) -> tuple[FloatArray, FloatArray]:
    """Coast ``(N, 3)`` states by per-row ``dt_s`` (s) under ``model`` (two_body: Kepler).

    One elliptic two-body row takes the compiled scalar Kepler step (``orbit_sim._jit``,
    ~100x less overhead than the batched numpy solver); anything else the numpy one.
    """
    if model == 'two_body':
        r = np.atleast_2d(np.asarray(r_km, dtype=np.float64))
        v = np.atleast_2d(np.asarray(v_kms, dtype=np.float64))
        if r.shape[0] == 1 and np.size(dt_s) == 1:
            from orbit_sim import _jit
            if _jit.AVAILABLE:
                out = _jit._kepler(*r[0], *v[0], float(np.ravel(dt_s)[0]), mu)
                if all(math.isfinite(x) for x in out[:6]):
                    return np.array([out[:3]]), np.array([out[3:6]])
        return propagate_kepler(r, v, dt_s, mu)
    r, v, _ = integrate_burn(r_km, v_kms, 1.0, dt_s, np.zeros(3), thrust_n=0.0, isp_s=1.0,
                             j2=True, mu=mu)
    return r, v


def fly_centred(r_km: ArrayLike, v_kms: ArrayLike, m_kg: ArrayLike, dv_kms: ArrayLike, *,
                thrust_n: ArrayLike, isp_s: ArrayLike, steering: str = 'inertial',
                model: str = 'two_body', mu: float = MU_EARTH_KM3_S2,
                duration_s: ArrayLike | None = None, lead_s: ArrayLike | None = None
                ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Burns of Δv centred on the slot time, from the coast states there; batch-first.

    ``r_km``, ``v_kms``, ``dv_kms`` ``(N, 3)`` (inertial Δv, the direction and size of
    each burn), ``m_kg`` ``(N,)``; thrust (N) and Isp (s) per row or scalar.
    ``duration_s`` overrides t_b and ``lead_s`` the time from ignition to the slot time
    (default t_b/2): a tank that runs dry ignites at the commanded time and stops early.
    Returns the equivalent states at the slot time (see the module), the masses after
    the burns (kg) and t_b (s). An infinite thrust is an impulse v + Δv; a zero Δv leaves
    the row as it is.
    """
    r = np.atleast_2d(np.asarray(r_km, dtype=np.float64))
    v = np.atleast_2d(np.asarray(v_kms, dtype=np.float64))
    dv = np.atleast_2d(np.asarray(dv_kms, dtype=np.float64))
    n = r.shape[0]
    m = np.broadcast_to(np.asarray(m_kg, dtype=np.float64), (n,)).copy()
    thrust = np.broadcast_to(np.asarray(thrust_n, dtype=np.float64), (n,))
    isp = np.broadcast_to(np.asarray(isp_s, dtype=np.float64), (n,))
    norm = np.linalg.norm(dv, axis=1)
    tb = burn_duration_s(m, norm, isp, thrust) if duration_s is None else \
        np.broadcast_to(np.asarray(duration_s, dtype=np.float64), (n,)).copy()
    m_end = m - np.minimum(tb * thrust / (isp * 9.80665), m)
    impulse = np.isinf(thrust) & (norm > 0)
    m_end[impulse] = m[impulse] - propellant_for_dv_kg(m[impulse], norm[impulse],
                                                       isp[impulse])
    r_out, v_out = r.copy(), v.copy()
    v_out[impulse] = v[impulse] + dv[impulse]
    fly = ~np.isinf(thrust) & (norm > 0) & (tb > 0)
    if np.any(fly):
        u = dv[fly] / norm[fly, None]
        if steering == 'vnb':
            u = eci_to_vnb(r[fly], v[fly], u)
        lead = 0.5 * tb[fly] if lead_s is None else \
            np.broadcast_to(np.asarray(lead_s, dtype=np.float64), (n,))[fly]
        r0, v0 = coast(r[fly], v[fly], -lead, model, mu)
        r1, v1, m1 = integrate_burn(r0, v0, m[fly], tb[fly], u, thrust_n=thrust[fly],
                                    isp_s=isp[fly], steering=steering, j2=model == 'j2', mu=mu)
        r_out[fly], v_out[fly] = coast(r1, v1, lead - tb[fly], model, mu)
        m_end[fly] = m1
    return r_out, v_out, m_end, tb


def _refuse(sim, sc, text: str) -> np.ndarray:
    sc.refused_burns += 1
    sim._event('warn', sc.spec.name, f'{sc.spec.name}: {text}; flying idle.')
    return np.zeros(3)


def execute_command(sim, sc, k: int, cmd_kms: np.ndarray,
                    arrival_s: float | None = None) -> np.ndarray:
    """Fly spacecraft ``sc``'s command for slot ``k`` of ``sim`` (a ``MissionSim``).

    Refusals, execution errors and the propellant it burns; updates the state and the
    burn record of ``sc`` in place and returns the delivered Δv (km/s, inertial; zero
    when refused). ``arrival_s``: the sim time the command arrived (None: in time). A
    tank that the execution error empties burns to depletion from the commanded ignition.
    """
    norm = float(np.linalg.norm(cmd_kms))
    if norm == 0.0:
        return np.zeros(3)
    prop = sc.spec.propulsion
    need = float(propellant_for_dv_kg(sc.mass_kg, norm, prop.isp_s))
    if need > sc.propellant_left_kg * (1 + 1e-12):
        return _refuse(sim, sc, f'burn of {norm * 1000:.1f} m/s at slot {k} refused: it needs '
                       f'{need:.2f} kg of propellant and {sc.propellant_left_kg:.2f} kg are '
                       f'left (Δv {sc.dv_left_kms * 1000:.1f} m/s)')
    t_k = sim.slot_time(k)
    t_b = 0.0 if prop.impulsive else need / prop.mass_flow_kgps   # the commanded burn
    if t_b > sim.slot_s * (1 + 1e-12):
        return _refuse(sim, sc, f'burn of {norm * 1000:.1f} m/s at slot {k} refused: at '
                       f'{prop.thrust_n:g} N from {sc.mass_kg:.1f} kg it lasts '
                       f'{t_b:.0f} s, longer than its window of '
                       f'{sim.slot_s:g} s (half a slot on each side)')
    ignition_s = t_k - 0.5 * t_b
    if arrival_s is not None and arrival_s > ignition_s + 1e-9:
        sc.late_commands += 1
        return _refuse(sim, sc, f'burn of {norm * 1000:.1f} m/s at slot {k} refused: its '
                       f'command arrived at t = {arrival_s:.1f} s, after the burn would have '
                       f'started at t = {ignition_s:.1f} s ({t_b:.0f} s centred on the slot '
                       f'time {t_k:g} s)')
    rng = sim.rng[sc.spec.name] if isinstance(sim.rng, dict) else sim.rng  # its own stream
    dv = sim.execution_error.apply(cmd_kms, rng)
    # The engine burns for the commanded time; a magnitude error is a thrust-level error
    # (thrust and mass flow scale together at the same Isp), so a burn never outgrows the
    # window its command fits in. The engine's true thrust over its datasheet's
    # (``thrust_scale``) is one more such factor: the propellant, and so the Δv, follow from
    # the thrust it really has over the commanded burn time. A tank the errors empty ends
    # the burn early.
    need_cmd = need
    need = float(propellant_for_dv_kg(sc.mass_kg, float(np.linalg.norm(dv)), prop.isp_s))
    if sc.thrust_scale != 1.0:             # the thrust it really has (an impulse: its size)
        need = need * sc.thrust_scale if not prop.impulsive else float(
            propellant_for_dv_kg(sc.mass_kg, float(np.linalg.norm(dv)) * sc.thrust_scale,
                                 prop.isp_s))
        dv = dv * (float(dv_capacity_kms(sc.mass_kg, sc.mass_kg - min(need, sc.propellant_left_kg),
                                          prop.isp_s))
                   / float(np.linalg.norm(dv)))
    thrust_scale = 1.0 if prop.impulsive else need / need_cmd
    dv_norm = float(np.linalg.norm(dv))
    depleted = need > sc.propellant_left_kg
    if depleted:
        need = sc.propellant_left_kg
    duration = 0.0 if prop.impulsive else need / (prop.mass_flow_kgps * thrust_scale)
    if depleted:
        left = sc.dv_left_kms
        sim._event('warn', sc.spec.name,
                   f'{sc.spec.name}: the tank ran dry during the burn at slot {k}, '
                   f'{left * 1000:.1f} of {dv_norm * 1000:.1f} m/s delivered.')
        dv = dv * (left / dv_norm)
        sc.propellant_left_kg = 0.0
    else:
        sc.propellant_left_kg -= need
    if prop.impulsive:
        sc.v_kms = sc.v_kms + dv
    else:
        r, v, _, _ = fly_centred(sc.r_km, sc.v_kms, sc.mass_kg + need, dv,
                                 thrust_n=prop.thrust_n * thrust_scale, isp_s=prop.isp_s,
                                 steering=prop.steering, model=sim.truth_model, mu=sim.mu,
                                 duration_s=duration, lead_s=t_k - ignition_s)
        # The finite-burn loss: delivered |Δv| less the equivalent impulse at the slot time.
        sc.burn_loss_kms += float(np.linalg.norm(dv)) - float(np.linalg.norm(v[0] - sc.v_kms))
        sc.r_km, sc.v_kms = r[0], v[0]
    _record(sc, BurnRecord(k, ignition_s, ignition_s + duration, duration,
                           float(np.linalg.norm(dv))))
    return dv


def _record(sc, burn: BurnRecord) -> None:
    sc.last_burn = burn
    sc.burn_s_total += burn.duration_s
    sc.burn_s_max = max(sc.burn_s_max, burn.duration_s)


def slots_needed(m_kg: float, dv_kms: float, *, thrust_n: float, isp_s: float,
                 slot_s: float) -> int:
    """Slots of full-window burns that deliver ``dv_kms`` from ``m_kg``: ceil(t_b / slot_s)."""
    if math.isinf(thrust_n) or dv_kms <= 0:
        return 0
    return math.ceil(float(burn_duration_s(m_kg, dv_kms, isp_s, thrust_n)) / slot_s - 1e-9)


def burn_values(sc) -> dict[str, str]:
    """The /diagnostics fields of a spacecraft's engine and its last burn (SI, strings).

    ``thrust_n`` (``inf``: impulses), ``burn_s_total``, ``burn_s_max`` and
    ``finite_burn_loss_mps`` (Σ delivered |Δv| − |equivalent impulse|) over the mission;
    the last burn flown: ``burn_slot``, ``burn_start_s``, ``burn_end_s`` (sim s),
    ``burn_duration_s`` and ``burn_dv_mps`` (delivered |Δv|); absent before the first.
    """
    out = {'thrust_n': f'{sc.spec.propulsion.thrust_n:g}',
           'burn_s_total': f'{sc.burn_s_total:.3f}', 'burn_s_max': f'{sc.burn_s_max:.3f}',
           'finite_burn_loss_mps': f'{sc.burn_loss_kms * 1000:.3f}'}
    b = sc.last_burn
    if b is not None:
        out.update(burn_slot=str(b.slot), burn_start_s=f'{b.start_s:.3f}',
                   burn_end_s=f'{b.end_s:.3f}', burn_duration_s=f'{b.duration_s:.3f}',
                   burn_dv_mps=f'{b.dv_kms * 1000:.3f}')
    return out


def engines(sim) -> tuple[tuple[str, float, float, float], ...]:
    """(name, thrust N, Isp s, mass kg now) of every spacecraft of ``sim``, for /mission."""
    return tuple((n, sc.spec.propulsion.thrust_n, sc.spec.propulsion.isp_s, sc.mass_kg)
                 for n, sc in sim.craft.items())


def steerings(sim) -> tuple[tuple[str, str], ...]:
    """(name, steering) of every spacecraft of ``sim``: how its finite burns point."""
    return tuple((n, sc.spec.propulsion.steering) for n, sc in sim.craft.items())
