"""The planner's engine: level caps, the weak-engine warning and finite-burn predictions.

Pure numpy, no rclpy. What the planner does with a finite thrust F
(``burn_model: finite``, the default when ``thrust_n`` is finite):

* **Levels are capped** (``capped_levels_kms``): no level exceeds
  ``CAP_MARGIN`` × the Δv one burn filling a whole window (one slot) delivers
  at the mass at the start, ve ln(m / (m − F slot_s / ve)). The mass only drops,
  so a level that fits at the start fits at every later slot, and burns that
  fit their windows never overlap: the GA never proposes a burn the truth
  refuses for its length. Execution errors never lengthen a burn (the truth
  flies a magnitude error as a thrust-level error over the commanded time,
  ``orbit_sim.burns``); the margin keeps a capped burn clear of the window's
  edge when the planner's mass and the truth's differ in their last digits.
* **Populations are evaluated impulsively** (the GA's compiled kernel); the
  chosen plan is then **predicted with finite burns** by the truth's own core
  (``orbit_sim.burns.fly_centred``, ``predict_plan``) with the planner's steering
  (``GAConfig.steering``, checked against the simulator's ``/mission``) from the
  mass its measured tank gives: with two-body truth and no execution errors
  that prediction is the truth's to the integrator's tolerance (tested). The
  onboard model does not know J2. The closed loop replans from the true state
  at every slot, so what the impulsive search misses of the finite arcs and
  of J2 is corrected as the mission flies.
* **A weak engine is said up front** (``engine_shortfall``): when the goal's
  textbook Δv exceeds the *useful* Δv the planner can command over the
  remaining slots, one WARN with both numbers and the slots that would be
  needed (and the propellant, when the tank holds less); the planner then flies
  its best partial plan. Useful: ``ARC_EFFICIENCY`` (1/2) of the largest level,
  per slot. A weak engine must spread each maneuver over the orbit, and a plane
  change (or a circularisation) spread over the orbit only works at |cos| of
  the angle from the node (the apse): thrust held through whole revolutions
  with ideal steering turns the plane at 2/π of its Δv (Edelbaum, "Propulsion
  requirements for controllable satellites", ARS Journal 31, 1961: a low-thrust
  plane change Δi costs (π/2)·v·Δi against the impulse's v·Δi). Burns of one
  direction per slot, on eccentric orbits, turning the plane and circularising
  together, do a little worse: a greedy slot-by-slot plan (``primer_plan``)
  reaches the goal from the four bundled orbits at 22 N with 0.48 to 0.55 of
  its Δv useful, so the rule takes 1/2.
* **A weak engine's plan is primed** (``primer_plan``): a greedy plan joins the
  GA's seeds when the engine must burn in most slots.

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

__all__ = ['BURN_MODELS', 'CAP_MARGIN', 'ARC_EFFICIENCY', 'PRIMER_MARGIN', 'engine_of',
           'one_slot_dv_kms', 'capped_levels_kms', 'useful_dv_kms', 'useful_slots_needed',
           'engine_shortfall', 'primer_plan', 'predict_plan', 'engine_outputs',
           'engine_mismatch']

BURN_MODELS = ('finite', 'impulsive')
#: Levels stay this far below one full window's Δv: clear of the window's edge when the
#: planner's mass differs from the truth's in the last digits (errors never lengthen burns).
CAP_MARGIN = 0.98
#: The fraction of a weak engine's Δv that turns the plane or circularises (2/π with ideal
#: continuous steering, Edelbaum 1961; 0.48-0.55 measured slot by slot: the module's docstring).
#: Calibrated on the bundled plane changes (polar_circular); a pure change of a by tangential
#: thrust works at nearly 1, so for such goals the WARN is conservative (up to ~2x the slots).
ARC_EFFICIENCY = 0.5
#: A plan is primed (``primer_plan``) when the useful Δv of the slots left is below this
#: many times the goal's textbook Δv: the engine must then burn in most slots.
PRIMER_MARGIN = 1.5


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


def _level_kms(mass_kg: float, thrust_n: float, isp_s: float, slot_s: float) -> float:
    """The largest level the planner commands: ``CAP_MARGIN`` × one slot's Δv (km/s)."""
    return CAP_MARGIN * one_slot_dv_kms(mass_kg, thrust_n, isp_s, slot_s)


def useful_dv_kms(mass_kg: float, thrust_n: float, isp_s: float, slot_s: float,
                  n_slots: int) -> float:
    """The Δv useful to the goal the planner can command over ``n_slots`` slots (km/s; inf
    for impulses): ``ARC_EFFICIENCY`` × the largest level (capped at ``mass_kg``) per slot."""
    return ARC_EFFICIENCY * _level_kms(mass_kg, thrust_n, isp_s, slot_s) * n_slots


def useful_slots_needed(dv_needed_kms: float, mass_kg: float, thrust_n: float, isp_s: float,
                        slot_s: float) -> int:
    """The fewest slots whose ``useful_dv_kms`` reaches ``dv_needed_kms`` (0 for impulses or
    nothing needed)."""
    if math.isinf(thrust_n) or dv_needed_kms <= 0:
        return 0
    per_slot = useful_dv_kms(mass_kg, thrust_n, isp_s, slot_s, 1)
    return math.ceil(dv_needed_kms / per_slot - 1e-9)


def engine_shortfall(dv_needed_kms: float, mass_kg: float, thrust_n: float, isp_s: float,
                     slot_s: float, n_slots: int, dv_budget_kms: float = math.inf
                     ) -> tuple[str, dict] | None:
    """One sentence and its numbers when the goal's textbook Δv exceeds the useful Δv the
    planner commands over the remaining ``n_slots`` slots (``useful_dv_kms``), with the Δv
    those burns take when it is beyond ``dv_budget_kms`` (the tank); None when it fits (or
    the Δv is unknown)."""
    if not math.isfinite(dv_needed_kms) or dv_needed_kms <= 0:
        return None
    can = useful_dv_kms(mass_kg, thrust_n, isp_s, slot_s, n_slots)
    if dv_needed_kms <= can:
        return None
    level = _level_kms(mass_kg, thrust_n, isp_s, slot_s)
    need_slots = useful_slots_needed(dv_needed_kms, mass_kg, thrust_n, isp_s, slot_s)
    burnt = need_slots * level
    tank = (f', and those burns take {burnt * 1000:.0f} m/s, more than the '
            f'{dv_budget_kms * 1000:.0f} m/s the tank holds' if burnt > dv_budget_kms else '')
    text = (f'the engine is too weak for the goal: its textbook {dv_needed_kms * 1000:.0f} m/s '
            f'need {need_slots} slots of {level * 1000:.0f} m/s burns ({thrust_n:g} N from '
            f'{mass_kg:.0f} kg, of which 1/2 turns the plane and circularises when spread over '
            f'the orbit){tank}, but the {n_slots} remaining slots deliver at most '
            f'{can * 1000:.0f} m/s of it; flying the best partial plan')
    return text, {'dv_needed_mps': dv_needed_kms * 1000, 'dv_deliverable_mps': can * 1000,
                  'level_mps': level * 1000, 'arc_efficiency': ARC_EFFICIENCY,
                  'slots_needed': need_slots, 'slots_left': n_slots,
                  'dv_burnt_mps': burnt * 1000}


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
    thrust_n, isp_s, m0 = cfg.engine                   # the levels are capped at m0
    mass = cycle.mass_at_kg(k)                         # from the measured tank
    reports = []
    short = None if cycle._warned_engine else engine_shortfall(
        need_kms, m0, thrust_n, isp_s, cfg.slot_s, cfg.n_slots, cfg.dv_budget_kms)
    if short is not None:
        cycle._warned_engine = True
        reports.append(Report(k, Level.WARN, short[0], short[1]))
    r, v, _ = predict_plan(ev.r0, ev.v0, plan_dv_kms, mass_kg=mass, thrust_n=thrust_n,
                           isp_s=isp_s, slot_s=cfg.slot_s, steering=cfg.steering, mu=cfg.mu)
    cycle.history[-1]['finite_fitness'] = float(fitness(cycle.goal,
                                                        elements_from_state(r[-1], v[-1])))
    return r[:-1], reports


def engine_mismatch(engines, craft: str, propulsion, steerings=()) -> str | None:
    """One sentence when the simulator's engine for ``craft`` (``/mission`` ``engines``:
    (name, thrust N, Isp s, mass kg); ``steerings``: (name, steering)) differs from the
    planner's ``propulsion``; None when they agree or the simulator does not say."""
    theirs = next((e for e in engines if e[0] == craft), None)
    steer = next((st for n, st in steerings if n == craft), None)
    if theirs is None and steer is None:
        return None
    ours = (propulsion.thrust_n, propulsion.isp_s, propulsion.wet_mass_kg)
    same = theirs is None or all(
        a == b or (math.isfinite(a) and math.isfinite(b)
                   and abs(a - b) <= 1e-9 * max(abs(a), abs(b)))
        for a, b in zip(ours, theirs[1:]))
    steer_same = steer is None or steer == propulsion.steering or propulsion.impulsive
    if same and steer_same:
        return None
    parts_sim, parts_ours, keys = [], [], []
    if not same:
        parts_sim.append(f'thrust {theirs[1]:g} N, Isp {theirs[2]:g} s, {theirs[3]:g} kg')
        parts_ours.append(f'{ours[0]:g} N, {ours[1]:g} s, {ours[2]:g} kg')
        keys += ['thrust_n', 'isp_s', 'dry_mass_kg', 'propellant_kg']
    if not steer_same:
        parts_sim.append(f'steering {steer}')
        parts_ours.append(f'steering {propulsion.steering}')
        keys.append('steering')
    return (f'{craft}: the simulator flies {", ".join(parts_sim)}, but the planner assumes '
            f'{", ".join(parts_ours)}: set {", ".join(keys[:-1])}{" and " if len(keys) > 1 else ""}'
            f'{keys[-1]} to match')


def primer_plan(ev) -> NDArray[np.int8] | None:
    """A greedy plan for a weak engine, as one more seed of the GA; None for another engine.

    With little thrust the goal needs burns in most slots, and a random population
    of such plans is far from any that reaches the goal (the 22 N demo's GA found
    0.17 with 42 slots). This plan takes, slot by slot, the gene whose impulse
    leaves the lowest goal fitness one slot later (two-body; the perigee bound and
    the Δv budget kept), and idles once the fitness is below half the tolerance.
    Primed only when the useful Δv of the slots left is below ``PRIMER_MARGIN`` ×
    the textbook Δv (``ev.dv_scale_kms``): strong engines plan as before.
    """
    from orbit_sim.dynamics import elements_from_state, propagate_kepler
    from orbit_sim.frames import vnb_basis
    from orbit_sim.goals import fitness
    cfg = ev.config
    if cfg.engine is None:
        return None
    thrust_n, isp_s, mass_kg = cfg.engine
    useful = useful_dv_kms(mass_kg, thrust_n, isp_s, cfg.slot_s, cfg.n_slots)
    if useful >= PRIMER_MARGIN * ev.dv_scale_kms:
        return None
    table = np.asarray(ev.encoding.table)                   # (n_values, 3), plan frame
    mags = np.linalg.norm(table, axis=1)
    genes = np.zeros(cfg.n_slots, dtype=np.int8)
    r, v, used, stop_at = ev.r0, ev.v0, 0.0, 0.5 * cfg.goal_tolerance
    for k in range(cfg.n_slots):
        dv = table @ vnb_basis(r, v) if ev.vnb else table
        r1, v1 = propagate_kepler(np.broadcast_to(r, dv.shape), v + dv, cfg.slot_s, cfg.mu)
        el = elements_from_state(r1, v1, cfg.mu)
        f = np.asarray(fitness(ev.goal, el), dtype=np.float64)
        ok = (el.a_km * (1 - el.e) >= ev.rp_min_km) & (used + mags <= cfg.dv_budget_kms) & \
            np.isfinite(f)
        ok[0] = True                                          # idling is always allowed
        f = np.where(ok, f, np.inf)
        g = 0 if f[0] <= stop_at else int(np.argmin(f))
        genes[k], used, r, v = g, used + mags[g], r1[g], v1[g]
    return genes
