"""The onboard cycle's view of a finite engine: the weak-engine WARN and the finite-burn
prediction of the plan it publishes.

Pure numpy, no rclpy. What the planner does with a finite thrust F (``burn_model:
finite``, the default when ``thrust_n`` is finite):

* **Levels are capped** to what one slot's burn delivers (``orbit_planner.flight.thrust``).
* **Populations are evaluated impulsively** (the GA's compiled kernel); the chosen plan is
  then **predicted with finite burns** by the truth's own core (``orbit_sim.burns``,
  ``orbit_planner.flight.reference.predict_plan``) with the planner's steering
  (``GAConfig.steering``, checked against the simulator's ``/mission``) from the mass its
  measured tank gives: with two-body truth and no execution errors that prediction is the
  truth's to the integrator's tolerance (tested). The onboard model does not know J2. The
  closed loop replans from the true state at every slot, so what the impulsive search
  misses of the finite arcs and of J2 is corrected as the mission flies.
* **A weak engine is said up front** (``engine_shortfall``): when the goal's textbook Δv
  exceeds the *useful* Δv the planner can command over the remaining slots
  (``flight.thrust.useful_dv_kms``), one WARN with both numbers and the slots that would
  be needed (and the propellant, when the tank holds less); the planner then flies its
  best partial plan.

Units: km, km/s, s, kg, N.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from orbit_planner.flight.reference import predict_plan
from orbit_planner.flight.thrust import (ARC_EFFICIENCY, slot_cap_kms, useful_dv_kms,
                                         useful_slots_needed)
from orbit_planner.types import Level, Report
from orbit_sim.dynamics import elements_from_state
from orbit_sim.goals import fitness

__all__ = ['engine_shortfall', 'engine_outputs']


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
    level = slot_cap_kms((thrust_n, isp_s, mass_kg), slot_s)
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


def engine_outputs(cycle, k: int, ev, plan_dv_kms: NDArray[np.float64], need_kms: float,
                   r_pred: NDArray[np.float64]) -> tuple[NDArray[np.float64], list]:
    """The finite-burn view of a chosen plan, for ``OnboardCycle`` (impulses: unchanged).

    Returns the positions to publish (the plan flown with finite burns, ``predict_plan``,
    from the mass the commands so far leave) and the reports to send: the weak-engine
    WARN, once. The plan's finite-burn fitness goes into ``cycle.history[-1]``.
    """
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
