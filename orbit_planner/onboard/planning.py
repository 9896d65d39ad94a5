"""One plan of the onboard cycle: the GA (and its refinement) for slots k.., free of ROS.

``plan_slots`` is ``OnboardCycle.plan_from``: the settings from the cycle's (the slots
left, the tank's budget and mass, a warm start's shorter search), a weak engine's greedy
seed (``orbit_planner.search.primer``), the run's stops (the wall deadline, and on a
free-running simulator the slot's earliest ignition less the command margin), a cache of
finished runs shared by cycles that fly the same spacecraft, and the result kept as the
cycle's plan and history. Numpy only.
"""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from orbit_planner.refine.search import refine_values
from orbit_planner.search.ga import Generation, run_ga
from orbit_planner.search.primer import primer_plan
from orbit_planner.types import Level, Report

__all__ = ['plan_slots']


def plan_slots(cycle, k: int, r_km, v_kms, generations: int, seeds) -> tuple:
    """``OnboardCycle.plan_from``: the GA for slots k.. from the predicted state at slot k
    (the cycle's settings, tank and seeds; a weak engine's primer), its result kept as the
    cycle's plan and history. Returns (the GA's result, its evaluator)."""
    # A warm-started replan evolves once and stops its search at the first empty sample
    # of transfer moves: the plan it starts from was searched already.
    cfg = replace(cycle.ga_config, n_slots=cycle.grid.n_slots - k, generations=generations,
                  dv_budget_kms=cycle.dv_budget_kms(k), mass_kg=cycle.mass_at_kg(k),
                  refine_margin=cycle.config.refine_margin)
    if seeds:
        cfg = replace(cfg, restarts=1, transfer_tries=1)
    ev = cycle._evaluator(k, r_km, v_kms, cfg)
    primer = primer_plan(ev)                   # a weak engine's seed (search.primer)
    if primer is not None:
        seeds = [*seeds, primer]
    res = _run_cached(cycle, k, ev, cfg, r_km, v_kms, seeds)
    _keep(cycle, k, ev, cfg, res)
    return res, ev


def _stops(cycle, k: int):
    """The GA run's stop test and progress callback for slot k: shutdown, the wall
    deadline and, when the simulator does not hold its clock, the slot's earliest ignition
    less ``command_margin_s`` (a command must arrive before its burn ignites)."""
    t_slot = cycle.grid.time_s(k) - cycle.burn_lead_s(k)
    wall_start = time.monotonic()
    wall_deadline = wall_start + cycle.config.plan_deadline_s
    margin = cycle.config.command_margin_s

    def should_stop() -> bool:
        if cycle.should_stop() or time.monotonic() > wall_deadline:
            return True
        if cycle.sim_now is None or cycle.clock_holds():
            return False
        now = cycle.sim_now()
        return now > t_slot - margin + 1e-6 and now > 0

    def progress(g: Generation) -> None:
        if cycle.on_progress is not None:
            cycle.on_progress(Report(k, Level.OK, f'planning slot {k}', {
                'generation': g.generation, 'best_fitness': g.best_fitness,
                'evaluations': g.evaluations, 'wall_s': time.monotonic() - wall_start}))

    return should_stop, progress


def _run_cached(cycle, k: int, ev, cfg, r_km, v_kms, seeds):
    """The GA's result for these inputs: from ``cycle.plan_cache`` when a run with the same
    inputs finished there (the GA is deterministic unless a stop cuts it short)."""
    should_stop, progress = _stops(cycle, k)
    key = None
    if cycle.plan_cache is not None:
        key = (repr(cycle.timeline.plan_phases(k, cycle.grid.n_slots)), repr(cfg),
               cycle.config.seed, cycle.config.backend, k,
               np.asarray(r_km, float).tobytes(), np.asarray(v_kms, float).tobytes(),
               tuple(np.asarray(x, np.int8).tobytes() for x in seeds))
    if key is not None and key in cycle.plan_cache:
        res = cycle.plan_cache[key]
    else:
        rng = np.random.default_rng([cycle.config.seed, k])
        res = run_ga(ev, rng, seeds=seeds, callback=progress, should_stop=should_stop)
        if key is not None and not res.stopped_early:
            cycle.plan_cache[key] = res
    return res


def _keep(cycle, k: int, ev, cfg, res) -> None:
    """The GA's result as the cycle's plan from slot k, and its line in the history."""
    cycle.plan, cycle.plan_start = res.plan.copy(), k
    cycle.plan_refined = res.dv_eci_kms is not None
    cycle.plan_dv_kms = res.dv_eci_kms.copy() if cycle.plan_refined else \
        ev.impulses_kms(res.plan[None])[0]
    cycle.plan_feasible = bool(res.feasible)
    cycle.history.append({'slot': k, 'fitness': res.fitness, 'feasible': res.feasible,
                         'dv_kms': res.dv_kms, 'dv_budget_kms': cfg.dv_budget_kms,
                         'generations': res.generations, 'evaluations': res.evaluations,
                         'wall_s': res.wall_s, 'stopped_early': res.stopped_early,
                         'logbook': [(g.generation, g.best_fitness) for g in res.logbook],
                         **refine_values(res.refined)})
