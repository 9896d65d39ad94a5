"""What the onboard cycle reports of a plan: its diagnostics, its predicted positions, the
budget and weak-engine warnings, in the order the node publishes them. Numpy only."""
from __future__ import annotations

from typing import Iterator

import numpy as np
from numpy.typing import NDArray

from orbit_planner.onboard.weak_engine import engine_outputs
from orbit_planner.refine.search import check_refined_tail, refine_values
from orbit_planner.search.ga import GAResult, plan_report
from orbit_planner.onboard.timeline import phase_result
from orbit_planner.types import Level, Output, PlanOut, Report

__all__ = ['slot_report', 'plan_outputs', 'predicted_positions', 'phase_reports']


def slot_report(cycle, k: int, res: GAResult, *, missed: bool = False) -> Report:
    """The plan's diagnostics: ERROR infeasible, WARN stopped early or slot missed, else OK."""
    if not res.feasible:
        level, msg = Level.ERROR, (f'no feasible plan for slot {k}: flying idle and '
                                   'planning again at the next slot')
    elif res.stopped_early or missed:
        level = Level.WARN
        msg = (f'planned slot {k}: ' + ('stopped early after '
               f'{res.generations} generations, using the best so far' if res.stopped_early
               else 'a slot was missed before it'))
    else:
        level, msg = Level.OK, f'planned slot {k}'
    if res.feasible and res.refined is not None and res.refined.limited:
        level = max(level, Level.WARN)
        msg += f'; {res.refined.message}'
    curve = ','.join(f'{g.best_fitness:.6g}' for g in res.logbook)
    return Report(k, level, msg, {
        'generation': res.generations, 'best_fitness': res.fitness,
        'feasible': bool(res.feasible), 'evaluations': res.evaluations,
        'wall_s': res.wall_s, 'stopped_early': res.stopped_early,
        'missed_slots': cycle.missed_slots, 'fitness_by_generation': curve,
        **refine_values(res.refined)})


def plan_outputs(cycle, k: int, planned: tuple, *, missed: bool = False) -> Iterator[Output]:
    res, ev = planned
    r_pred = predicted_positions(cycle, planned)
    need, have = cycle.history[-1]['dv_ref_kms'], ev.config.dv_budget_kms
    if need > have and not cycle._warned_budget:
        cycle._warned_budget = True
        yield Report(k, Level.WARN, f'the propellant left gives {have * 1000:.0f} m/s, less '
                     f'than the textbook {need * 1000:.0f} m/s of goal {cycle.goal.name}',
                     {'dv_budget_mps': have * 1000, 'dv_ref_mps': need * 1000})
    r_pred, engine_reports = engine_outputs(cycle, k, ev, cycle.plan_dv_kms, need, r_pred)
    yield from engine_reports                  # finite burns (onboard.weak_engine)
    if res.feasible:
        yield PlanOut(k, cycle.grid.time_s(k), cycle.grid.slot_s, cycle.plan_dv_kms.copy(),
                      r_pred)
    yield slot_report(cycle, k, res, missed=missed)


def predicted_positions(cycle, planned: tuple) -> NDArray[np.float64]:
    """After the command is out: the plan's predicted positions and its Δv reference."""
    res, ev = planned
    cycle.history[-1]['dv_ref_kms'] = plan_report(ev, res.plan)['dv_ref_kms']
    if res.dv_eci_kms is not None:
        return check_refined_tail(ev, res.dv_eci_kms)[3]
    return ev.trajectory(res.plan)[0][:-1]


def phase_reports(cycle, k: int, r_km, v_kms) -> Iterator[Report]:
    """The results of the phases due at slot k (``k = n_slots``: the mission's end) from
    the measured state there: OK when met, ERROR with the numbers when missed (the
    mission goes on to the next phase)."""
    if not cycle.report_phases:
        return
    tol = cycle.ga_config.goal_tolerance
    for phase in cycle.timeline.due_at(k):
        res = phase_result(phase, r_km, v_kms, tol, cycle.ga_config.mu)
        cycle.phase_results.append(res)
        i = cycle.timeline.phases.index(phase) + 1
        text = (f'phase {i} ({phase.goal.name}@{k}) ' + (
            f'met: fitness {res["fitness"]:.4g} <= {tol:g}' if res['met'] else
            f'missed: fitness {res["fitness"]:.4g} > tolerance {tol:g} at slot {k}'
            + ('; going on to the next phase' if i < len(cycle.timeline.phases) else '')))
        yield Report(k, Level.OK if res['met'] else Level.ERROR, text, {
            'phase_index': i, 'phase_goal': phase.goal.name, 'phase_deadline_slot': k,
            'phase_fitness': res['fitness'], 'phase_met': res['met']})
