"""A timeline's scores: a batch of plans scored on every phase it spans, Δv counted once.

``PlanEvaluator`` scores the goal at the end of the horizon as it always has
(``_finish``); with phases before it (``PlanEvaluator(..., phases=...)``, each a
goal and a deadline slot relative to the plan's first slot) ``timeline_scores``
adds them. Phase p's state is the plan's genes before its deadline flown from
the start (``PlanEvaluator.fly_states``): the state after the burns of slots
< d (two-body: its elements are those at t0 + d·slot_s, before slot d's burn).
With P phases (the end goal included), per plan:

* fitness: the worst phase's, max_p f_p (so "fitness ≤ tolerance" still means
  every phase is met);
* fuel evolution score: Σ_p max(f_p, tol) + fuel_weight · (Δv + Σ_p Δv_to_go,p)
  / Δv_ref, where Δv_to_go,p is the textbook Δv from phase p's state to its goal
  and Δv_ref the timeline's textbook reference (the changes in sequence);
* lexicographic score: the Δv when every phase is within the tolerance, else
  ``_LEX_OFFSET`` + Σ_p max(f_p, tol) − (P − 1)·tol (one phase: offset + f);
* paper objective: score = lexicographic score = Σ_p f_p.

A plan that makes phase 1 cheap and phase 2 dear loses: Δv is the whole plan's.
Pure numpy.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from orbit_sim.goals import dv_reference_from_elements, fitness

__all__ = ['timeline_scores', 'phase_fitness']


def timeline_scores(ev, genes: NDArray[np.int8], final, infeasible: float, cap: float,
                    lex_offset: float):
    """``final`` (the end goal's ``Evaluation`` of ``genes``) with ``ev.phases`` scored too."""
    from orbit_planner.types import Evaluation
    cfg = ev.config
    tol = cfg.goal_tolerance
    ok = final.feasible.copy()
    fits, to_go = [final.fitness], []
    with np.errstate(all='ignore'):
        if cfg.objective == 'fuel':
            to_go.append(np.nan_to_num(dv_reference_from_elements(ev.goal, final.elements,
                                                                  cfg.mu, time_s=0.0),
                                       nan=0.0, posinf=0.0))
        for goal, deadline in ev.phases:
            # At the deadline (a time-dependent goal) or right after the last burn before it.
            r, v, ok_p = ev.fly_states(genes[:, :deadline], _coast_s(goal, cfg))
            el = ev.elements(r, v)
            fit = np.minimum(fitness(goal, el), cap)
            ok &= ok_p & (el.e < 1.0) & (el.a_km * (1.0 - el.e) >= ev.rp_min_km) & np.isfinite(fit)
            fits.append(fit)
            if cfg.objective == 'fuel':
                to_go.append(np.nan_to_num(dv_reference_from_elements(goal, el, cfg.mu,
                                                                      time_s=0.0),
                                           nan=0.0, posinf=0.0))
    f = np.stack(fits)                                    # (P, M)
    worst = np.where(ok, f.max(axis=0), infeasible)
    dv = final.dv_kms
    if cfg.objective == 'fuel':
        clipped = np.maximum(f, tol).sum(axis=0)
        score = clipped + cfg.fuel_weight * (dv + np.sum(to_go, axis=0)) / ev.dv_scale_kms
        lex = np.where(np.all(f <= tol, axis=0), dv,
                       lex_offset + clipped - (f.shape[0] - 1) * tol)
    else:
        score = lex = f.sum(axis=0)
    excess = np.maximum(dv - cfg.dv_budget_kms, 0.0)
    score = np.where(ok, score, infeasible + excess)
    lex = np.where(ok, lex, infeasible + excess)
    return Evaluation(worst, ok, final.elements, dv, score, lex)


def phase_fitness(ev, genes: NDArray[np.int8]) -> list[NDArray[np.float64]]:
    """Each phase's fitness ``(M,)`` of ``genes``, the end goal's last (no feasibility)."""
    out = []
    with np.errstate(all='ignore'):
        for goal, deadline in ev.phases:
            r, v, _ = ev.fly_states(genes[:, :deadline], _coast_s(goal, ev.config))
            out.append(fitness(goal, ev.elements(r, v)))
        r, v, _ = ev.fly_states(genes)
        out.append(fitness(ev.goal, ev.elements(r, v)))
    return out


def _coast_s(goal, cfg) -> float:
    """What a phase's flight coasts after its last slot: to the deadline when its goal is
    time-dependent (``u_deg``), else nothing (the same orbit in two-body motion)."""
    return cfg.slot_s if goal.time_dependent else 0.0
