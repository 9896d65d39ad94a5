"""Whether the onboard cycle keeps its plan at a slot (``keep_plan``), free of ROS.

With ``replan_when='needed'`` the rest of the plan is flown once from the predicted state
at the slot: if it stays feasible and within the goal tolerance (a refined plan: within
``orbit_planner.refine.uncorrected_burns.keep_tolerance``, halfway into the margin it was
aimed with), the cycle keeps it and no GA runs.

**Navigation uncertainty.** When the state is a navigation estimate with its covariance
(``OnboardCycle.nav_cov``), the plan must meet the goal within that uncertainty: its
predicted fitness plus ``NAV_SIGMAS`` times the fitness's 1σ spread (``nav_margin``: the
plan flown from the state moved by one standard deviation along each of the covariance's
principal axes, the spreads added in quadrature) must be within the tolerance; else it is
replanned from the estimate. Numpy only.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from orbit_planner.refine.search import check_refined_tail
from orbit_planner.refine.uncorrected_burns import keep_tolerance
from orbit_planner.types import GAConfig, Level, PlanOut, Report

__all__ = ['keep_plan', 'nav_margin', 'NAV_SIGMAS']

#: How many standard deviations of the navigation error a kept plan must absorb.
NAV_SIGMAS = 2.0


def nav_margin(fitness_from, r_km, v_kms, cov) -> float:
    """``NAV_SIGMAS`` × the 1σ spread of ``fitness_from(r, v)`` (the plan's fitness flown
    from a state) under the state covariance ``cov`` ``(6, 6)``: the state moved by one
    standard deviation along each principal axis, the changes added in quadrature (a
    first-order spread, six flights); 0 without a covariance."""
    if cov is None:
        return 0.0
    w, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
    base = fitness_from(r_km, v_kms)
    spread = 0.0
    for lam, vec in zip(w, vecs.T):
        if lam <= 0:
            continue
        step = math.sqrt(lam) * vec
        spread += (fitness_from(r_km + step[:3], v_kms + step[3:]) - base) ** 2
    return NAV_SIGMAS * math.sqrt(spread)


def keep_plan(cycle, k: int, r_km, v_kms) -> tuple[PlanOut, Report] | None:
    """Keep the current plan from slot k if it still meets the goal from this state.

    With ``replan_when='needed'`` the rest of the plan is flown once with the
    onboard model from the predicted state at slot k: if it stays feasible
    and within the goal tolerance (a refined plan: within
    ``orbit_planner.refine.uncorrected_burns.keep_tolerance``, halfway into the margin it
    was aimed with, so the rest is left for the errors to come), it is kept (its VNB
    impulses resolved at the new state) and no GA runs. Returns the kept plan
    from slot k (its Δv and the positions predicted from this state: what is
    flown now, for the latched plan topic) and its report, or None to replan.

    ``auto`` keeps plans for the fuel objective only. Its contract is "within
    the tolerance at the least Δv": a plan that still meets the tolerance is
    the cheapest one known, and a replan would spend ~0.3 s of CPU to find
    the same. The paper's objective is "as low as possible", so every new
    state is used to lower it (kept paper plans drift up to the tolerance).
    """
    tail = cycle.tail(k)
    when = cycle.config.replan_when
    if when == 'auto':
        when = 'needed' if cycle.ga_config.objective == 'fuel' else 'every_slot'
    if when != 'needed' or not tail:
        return None
    cfg = replace(cycle.ga_config, n_slots=cycle.grid.n_slots - k,
                  dv_budget_kms=cycle.dv_budget_kms(k), mass_kg=cycle.mass_at_kg(k))
    if cycle.plan_refined:
        return _keep_refined(cycle, k, r_km, v_kms, cfg)
    ev = cycle._evaluator(k, r_km, v_kms, cfg)
    out = ev.evaluate(tail[0][None])
    fit = float(out.fitness[0])
    margin = nav_margin(lambda r, v: float(cycle._evaluator(k, r, v, cfg).evaluate(
        tail[0][None]).fitness[0]), r_km, v_kms, cycle.nav_cov)
    if not (out.feasible[0] and fit + margin <= cfg.goal_tolerance):
        return None
    cycle.plan, cycle.plan_start = tail[0].copy(), k
    # One flight resolves the VNB impulses (the command needs them) and gives the
    # positions: the published plan costs nothing more than the command.
    positions, _, cycle.plan_dv_kms = ev.fly(tail[0])
    cycle.kept_slots += 1
    return (PlanOut(k, cycle.grid.time_s(k), cycle.grid.slot_s, cycle.plan_dv_kms.copy(),
                    positions[:-1]),
            Report(k, Level.OK, f'kept the plan for slot {k}: predicted fitness {fit:.4g}',
                   {'best_fitness': fit, 'feasible': True, 'kept': True,
                    'dv_kms': float(out.dv_kms[0]), 'kept_slots': cycle.kept_slots}))


def _keep_refined(cycle, k: int, r_km, v_kms, cfg: GAConfig):
    """``keep_plan`` for a refined plan: its ECI burns from slot k flown from this state."""
    dv = cycle.plan_dv_kms[k - cycle.plan_start:]
    tol = keep_tolerance(cfg.goal_tolerance, cycle.config.refine_margin)
    ok, fit, total, positions = check_refined_tail(cycle._evaluator(k, r_km, v_kms, cfg), dv,
                                                   tol)
    if ok and cycle.nav_cov is not None:
        ok = fit + nav_margin(lambda r, v: check_refined_tail(
            cycle._evaluator(k, r, v, cfg), dv, tol)[1], r_km, v_kms, cycle.nav_cov) <= tol
    if not ok:
        return None
    cycle.plan, cycle.plan_dv_kms = cycle.plan[k - cycle.plan_start:].copy(), dv.copy()
    cycle.plan_start, cycle.kept_slots = k, cycle.kept_slots + 1
    return (PlanOut(k, cycle.grid.time_s(k), cycle.grid.slot_s, dv.copy(), positions),
            Report(k, Level.OK, f'kept the refined plan for slot {k}: predicted fitness '
                   f'{fit:.4g}', {'best_fitness': fit, 'feasible': True, 'kept': True,
                                  'dv_kms': total, 'kept_slots': cycle.kept_slots}))
