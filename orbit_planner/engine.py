"""The planner's engine: level caps, the weak-engine warning and finite-burn predictions.

Pure numpy, no rclpy. What the planner does with a finite thrust F
(``burn_model: finite``, the default when ``thrust_n`` is finite):

* **Levels are capped** (``capped_levels_kms``): no level exceeds
  ``CAP_MARGIN`` × the Δv one burn filling a whole window (one slot) delivers
  at the mass at the start, ve ln(m / (m − F slot_s / ve)). The mass only drops,
  so a level that fits at the start fits at every later slot, and burns that
  fit their windows never overlap: the GA never proposes a burn the truth
  refuses for its length. The margin leaves room for execution errors.
* **Populations are evaluated impulsively** (the GA's compiled kernel); the
  chosen plan is then **predicted with finite burns** by the truth's own core
  (``orbit_sim.burns.fly_centred``, ``predict_plan``): without execution errors
  that prediction is the truth's to the integrator's tolerance (tested). The
  closed loop replans from the true state at every slot, so what the impulsive
  search misses of the finite arcs is corrected as the mission flies.
* **A weak engine is said up front** (``engine_shortfall``): when the goal's
  textbook Δv exceeds the *useful* Δv the engine can deliver over the remaining
  slots, one WARN with both numbers and the slots that would be needed; the
  planner then flies its best partial plan. Useful: ``ARC_EFFICIENCY`` (2/π) of
  F·slot_s/m per slot, summed. A weak engine must spread its burns over the
  orbit, and a plane change (or a circularisation) spread over the orbit only
  works at |cos| of the angle from the node (the apse): held through whole
  revolutions, thrust turns the plane at 2/π of its Δv, the classic low-thrust
  result that a plane change Δi costs (π/2)·v·Δi instead of the impulse's v·Δi
  (Edelbaum, "Propulsion requirements for controllable satellites", ARS
  Journal 31, 1961; Wertz, *Orbit & Constellation Design*, §10.2). The rule is
  an optimistic bound: a mission it passes may still fall short.

Units: km, km/s, s, kg, N.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from orbit_sim.burns import coast, fly_centred
from orbit_sim.dynamics import MU_EARTH_KM3_S2
from orbit_sim.spacecraft import G0_MPS2

__all__ = ['BURN_MODELS', 'CAP_MARGIN', 'ARC_EFFICIENCY', 'engine_of', 'one_slot_dv_kms',
           'capped_levels_kms', 'deliverable_dv_kms', 'useful_slots_needed', 'engine_shortfall',
           'predict_plan', 'engine_outputs', 'engine_mismatch']

BURN_MODELS = ('finite', 'impulsive')
#: Levels stay this far below one full window's Δv (execution errors lengthen burns).
CAP_MARGIN = 0.98
#: The fraction of a burn spread over whole revolutions that turns the plane or
#: circularises: the mean of |cos| over a revolution (Edelbaum 1961; the module's docstring).
ARC_EFFICIENCY = 2.0 / math.pi
#: The most slots ``useful_slots_needed`` counts (orbit_sim's n_slots range).
_MAX_SLOTS = 100000


def engine_of(propulsion, burn_model: str = 'finite') -> tuple[float, float, float] | None:
    """``GAConfig.engine`` of a ``Propulsion``: (thrust N, Isp s, wet mass kg) for a finite
    thrust and ``burn_model`` finite; None (impulses) otherwise."""
    if burn_model != 'finite' or propulsion.impulsive:
        return None
    return (float(propulsion.thrust_n), float(propulsion.isp_s),
            float(propulsion.wet_mass_kg))


def one_slot_dv_kms(mass_kg: float, thrust_n: float, isp_s: float, slot_s: float) -> float:
    """Δv (km/s) of a burn lasting one whole slot from ``mass_kg``; inf for impulses."""
    if math.isinf(thrust_n):
        return math.inf
    ve_mps = isp_s * G0_MPS2
    burnt = thrust_n * slot_s / ve_mps
    if burnt >= mass_kg:
        return math.inf
    return ve_mps / 1000.0 * math.log(mass_kg / (mass_kg - burnt))


def capped_levels_kms(levels_kms: Sequence[float], engine: tuple[float, float, float],
                      slot_s: float) -> tuple[float, ...]:
    """``levels_kms`` clipped to ``CAP_MARGIN`` × one slot's Δv for ``engine`` = (thrust N,
    Isp s, mass kg); order kept, levels that clip to the same value merged."""
    thrust_n, isp_s, mass_kg = engine
    cap = CAP_MARGIN * one_slot_dv_kms(mass_kg, thrust_n, isp_s, slot_s)
    return tuple(dict.fromkeys(min(float(x), cap) for x in levels_kms))


def _full_slot_dvs_kms(mass_kg: float, thrust_n: float, isp_s: float, slot_s: float,
                       n_slots: int) -> NDArray[np.float64]:
    """F·slot_s/m of each of ``n_slots`` full-window burns, the mass falling by
    F·slot_s/(Isp g0) each slot, while any mass is left (km/s)."""
    flow = thrust_n / (isp_s * G0_MPS2)
    m = mass_kg - flow * slot_s * np.arange(n_slots)
    return thrust_n * slot_s / m[m > 0] / 1000.0


def deliverable_dv_kms(mass_kg: float, thrust_n: float, isp_s: float, slot_s: float,
                       n_slots: int) -> float:
    """What the engine delivers over ``n_slots`` slots: F·slot_s/m per slot, summed, the
    mass falling by F·slot_s/(Isp g0) each slot (km/s; inf for impulses). Of it,
    ``ARC_EFFICIENCY`` is useful to a plane change or a circularisation."""
    if math.isinf(thrust_n):
        return math.inf
    return float(np.sum(_full_slot_dvs_kms(mass_kg, thrust_n, isp_s, slot_s, n_slots)))


def useful_slots_needed(dv_needed_kms: float, mass_kg: float, thrust_n: float, isp_s: float,
                        slot_s: float) -> int | None:
    """The fewest full-window slots whose ``ARC_EFFICIENCY`` × F·slot_s/m, summed, reach
    ``dv_needed_kms``; 0 for impulses or nothing needed, None when the mass runs out first."""
    if math.isinf(thrust_n) or dv_needed_kms <= 0:
        return 0
    useful = ARC_EFFICIENCY * np.cumsum(_full_slot_dvs_kms(mass_kg, thrust_n, isp_s, slot_s,
                                                           _MAX_SLOTS))
    n = int(np.searchsorted(useful, dv_needed_kms)) + 1
    return n if n <= useful.size else None


def engine_shortfall(dv_needed_kms: float, mass_kg: float, thrust_n: float, isp_s: float,
                     slot_s: float, n_slots: int) -> tuple[str, dict] | None:
    """One sentence and its numbers when the goal's textbook Δv exceeds the useful Δv the
    engine delivers over the remaining ``n_slots`` slots (``ARC_EFFICIENCY`` × F·slot_s/m,
    summed); None when it fits (or the Δv is unknown)."""
    if not math.isfinite(dv_needed_kms) or dv_needed_kms <= 0:
        return None
    thrust_kms = deliverable_dv_kms(mass_kg, thrust_n, isp_s, slot_s, n_slots)
    can = ARC_EFFICIENCY * thrust_kms
    if dv_needed_kms <= can:
        return None
    need_slots = useful_slots_needed(dv_needed_kms, mass_kg, thrust_n, isp_s, slot_s)
    burns = f'full {slot_s:g} s burns at {thrust_n:g} N from {mass_kg:.0f} kg'
    need_text = (f'need {need_slots} slots of {burns}' if need_slots is not None
                 else f'are more than {burns} give in any number of slots')
    text = (f'the engine is too weak for the goal: its textbook {dv_needed_kms * 1000:.0f} m/s '
            f'{need_text} (burns spread over the orbit turn the plane and circularise at 2/π of their '
            f'Δv), but the {n_slots} remaining slots deliver at most {can * 1000:.0f} m/s of '
            f'it ({thrust_kms * 1000:.0f} m/s of thrust); flying the best partial plan')
    return text, {'dv_needed_mps': dv_needed_kms * 1000, 'dv_deliverable_mps': can * 1000,
                  'dv_thrust_mps': thrust_kms * 1000, 'arc_efficiency': ARC_EFFICIENCY,
                  'slots_needed': need_slots if need_slots is not None else -1,
                  'slots_left': n_slots}


def predict_plan(r0_km, v0_kms, dv_kms: NDArray[np.float64], *, mass_kg: float,
                 thrust_n: float, isp_s: float, slot_s: float, steering: str = 'inertial',
                 model: str = 'two_body', mu: float = MU_EARTH_KM3_S2
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """A plan's inertial Δv per slot ``(n, 3)`` flown as the truth flies it (finite burns
    centred on each slot, ``orbit_sim.burns``): the states at every slot boundary
    ``(n + 1, 3)`` (row k before slot k's burn, as coast states) and the mass (kg) there."""
    dv = np.asarray(dv_kms, dtype=np.float64)
    n = dv.shape[0]
    r = np.empty((n + 1, 3))
    v = np.empty((n + 1, 3))
    m = np.empty(n + 1)
    r[0], v[0], m[0] = r0_km, v0_kms, mass_kg
    for k in range(n):
        rk, vk, mk, _ = fly_centred(r[k], v[k], m[k], dv[k], thrust_n=thrust_n, isp_s=isp_s,
                                    steering=steering, model=model, mu=mu)
        r1, v1 = coast(rk, vk, slot_s, model, mu)
        r[k + 1], v[k + 1], m[k + 1] = r1[0], v1[0], mk[0]
    return r, v, m


def engine_outputs(cycle, k: int, ev, plan_dv_kms: NDArray[np.float64], need_kms: float,
                   r_pred: NDArray[np.float64]) -> tuple[NDArray[np.float64], list]:
    """The finite-burn view of a chosen plan, for ``OnboardCycle`` (impulses: unchanged).

    Returns the positions to publish (the plan flown with finite burns, ``predict_plan``,
    from the mass the commands so far leave) and the reports to send: the weak-engine
    WARN, once. The plan's finite-burn fitness goes into ``cycle.history[-1]``.
    """
    from orbit_planner.autonomy import Level, Report       # autonomy imports the GA config
    from orbit_sim.dynamics import elements_from_state
    from orbit_sim.goals import fitness
    cfg = ev.config
    if cfg.engine is None:
        return r_pred, []
    thrust_n, isp_s, m0 = cfg.engine
    spent = sum(float(np.linalg.norm(dv)) for j, dv in cycle.commanded.items() if j < k)
    mass = m0 * math.exp(-spent * 1000.0 / (isp_s * G0_MPS2))
    reports = []
    short = None if getattr(cycle, '_warned_engine', False) else engine_shortfall(
        need_kms, mass, thrust_n, isp_s, cfg.slot_s, cfg.n_slots)
    if short is not None:
        cycle._warned_engine = True
        reports.append(Report(k, Level.WARN, short[0], short[1]))
    r, v, _ = predict_plan(ev.r0, ev.v0, plan_dv_kms, mass_kg=mass, thrust_n=thrust_n,
                           isp_s=isp_s, slot_s=cfg.slot_s, mu=cfg.mu)
    cycle.history[-1]['finite_fitness'] = float(fitness(cycle.goal,
                                                        elements_from_state(r[-1], v[-1])))
    return r[:-1], reports


def engine_mismatch(engines, craft: str, propulsion) -> str | None:
    """One sentence when the simulator's engine for ``craft`` (``/mission`` ``engines``:
    (name, thrust N, Isp s, mass kg)) differs from the planner's ``propulsion``; None when
    they agree or the simulator does not say."""
    theirs = next((e for e in engines if e[0] == craft), None)
    if theirs is None:
        return None
    ours = (propulsion.thrust_n, propulsion.isp_s, propulsion.wet_mass_kg)
    same = all(a == b or (math.isfinite(a) and math.isfinite(b)
                          and abs(a - b) <= 1e-9 * max(abs(a), abs(b)))
               for a, b in zip(ours, theirs[1:]))
    if same:
        return None
    return (f'{craft}: the simulator flies thrust {theirs[1]:g} N, Isp {theirs[2]:g} s, '
            f'{theirs[3]:g} kg, but the planner assumes {ours[0]:g} N, {ours[1]:g} s, '
            f'{ours[2]:g} kg: set thrust_n, isp_s, dry_mass_kg and propellant_kg to match')
