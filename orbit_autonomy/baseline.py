"""An honest peer for the reproduce table: multi-start SLSQP on the same problem, no GA.

What an engineer would otherwise do with scipy: free Δv vectors (ECI, km/s) at every
slot, least Σ|Δv| subject to the goal tolerance, the minimum perigee and the
propellant, solved by SLSQP from random starts (a seeded ``numpy.random.Generator``);
the cheapest verified plan wins. It uses the planner's own continuous problem
(``orbit_planner.refine.search``: the same two-body flights, constraints and final check),
so the only difference from the GA-plus-refinement is where the starts come from.
"""
from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Sequence

import numpy as np

from orbit_planner.search.evaluator import PlanEvaluator
from orbit_planner.types import GAConfig
from orbit_sim.goals import PRESETS, goal_from_name
from orbit_planner.refine.problem import RefineProblem
from orbit_planner.refine.search import refine_plan
from orbit_planner.refine.solve import RefineSettings
from orbit_sim.scenario import DEFAULT_SPACECRAFT

__all__ = ['BASELINES', 'random_start_kms', 'slsqp_multistart', 'run_baseline',
           'format_comparison']

BASELINES = ('slsqp',)
#: Per start: more iterations than a refinement (90 free variables, a cold start).
BASELINE_SETTINGS = RefineSettings(max_iter=300, time_limit_s=60.0, neighbour_moves=False)


def random_start_kms(n_slots: int, dv_ref_kms: float, rng: np.random.Generator):
    """A random start ``(n_slots, 3)`` km/s: every slot a burn in a uniform random
    direction, the sizes uniform in [0, 2·dv_ref/n_slots] (about dv_ref in all)."""
    d = rng.normal(size=(n_slots, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d * rng.uniform(0.0, 2.0 * dv_ref_kms / n_slots, size=(n_slots, 1))


def slsqp_multistart(problem: RefineProblem, dv_ref_kms: float, rng: np.random.Generator, *,
                     starts: int = 4, settings: RefineSettings = BASELINE_SETTINGS) -> dict:
    """The cheapest verified plan of ``starts`` SLSQP solves from random starts."""
    t0 = time.perf_counter()
    scale = dv_ref_kms if math.isfinite(dv_ref_kms) and dv_ref_kms > 1e-3 else 1.0
    best = None
    iterations = 0
    for _ in range(starts):
        out = refine_plan(problem, random_start_kms(problem.n_slots, scale, rng), settings)
        iterations += out.iterations
        ok = out.feasible and out.fitness <= problem.tol
        if ok and (best is None or out.dv_total_kms < best.dv_total_kms):
            best = out
    wall = time.perf_counter() - t0
    if best is None:
        return {'feasible': False, 'fitness': math.nan, 'dv_used_kms': math.nan,
                'n_impulses': 0, 'iterations': iterations, 'wall_s': wall}
    return {'feasible': True, 'fitness': best.fitness, 'dv_used_kms': best.dv_total_kms,
            'n_impulses': int(np.count_nonzero(np.linalg.norm(best.dv_kms, axis=1))),
            'iterations': iterations, 'wall_s': wall}


def run_baseline(*, seed: int = 0, starts: int = 4, orbits: Sequence[str] | None = None,
                 goals: Sequence[str] | None = None, config: GAConfig, progress=None) -> list:
    """``slsqp_multistart`` per orbit × goal pair, with the same slots and limits as the GA."""
    cfg = replace(config, refine='none')
    crafts = [sc for sc in DEFAULT_SPACECRAFT if orbits is None or sc.name in orbits]
    rng = np.random.default_rng(seed)
    rows = []
    for goal in [goal_from_name(g) for g in (goals or list(PRESETS))]:
        for sc in crafts:
            ev = PlanEvaluator(*sc.state_km(), goal, cfg)
            ref = ev.dv_scale_kms
            row = {'orbit': sc.name, 'goal': goal.name,
                   **slsqp_multistart(RefineProblem.from_evaluator(ev), ref, rng, starts=starts)}
            row['dv_ratio'] = row['dv_used_kms'] / ref
            rows.append(row)
            if progress:
                progress(row)
    return rows


def format_comparison(result: dict, baseline: list) -> str:
    """Per pair: the planner's median Δv/dv_ref, fitness and wall beside the baseline's.

    The plan / peer Δv ratios have four decimals: the two differ by 0.01-0.5 % a pair."""
    lines = ['', f'{"goal":15s} {"orbit":6s} {"plan ratio":>10s} {"fitness":>8s} '
             f'{"wall_s":>7s} | {"slsqp ratio":>11s} {"fitness":>8s} {"wall_s":>7s} '
             f'{"plan/slsqp":>10s}', '-' * 92]
    ratios, walls = [], []
    for b in baseline:
        sel = [r for r in result['runs'] if r['goal'] == b['goal'] and r['orbit'] == b['orbit']]
        ratio = float(np.median([r['dv_ratio'] for r in sel]))
        wall = float(np.median([r['wall_s'] for r in sel]))
        ratios.append(ratio / b['dv_ratio'])
        walls.append(wall / b['wall_s'])
        lines.append(f'{b["goal"]:15s} {b["orbit"]:6s} {ratio:10.3f} '
                     f'{np.median([r["fitness"] for r in sel]):8.4f} {wall:7.2f} | '
                     f'{b["dv_ratio"]:11.3f} {b["fitness"]:8.4f} {b["wall_s"]:7.2f} '
                     f'{ratio / b["dv_ratio"]:10.4f}')
    lines.append('-' * 92)
    lines.append(f'plan / slsqp Δv: median {np.nanmedian(ratios):.4f}, worst '
                 f'{np.nanmax(ratios):.4f}; plan wall / slsqp wall: median '
                 f'{np.nanmedian(walls):.3f} (slsqp: multi-start, all slots free, no GA)')
    return '\n'.join(lines)
