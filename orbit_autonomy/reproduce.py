"""The paper's results table: four orbits × three goals × N seeds, one plan per run."""
from __future__ import annotations

import json
import sys
from typing import Sequence

import numpy as np

from orbit_planner.ga import GAConfig, PlanEvaluator, plan_report, run_ga
from orbit_planner.goals import PRESETS, goal_from_name
from orbit_planner.profiles import describe, ga_config, parse_levels_mps, settings_of
from orbit_sim.scenario import DEFAULT_SPACECRAFT


def run_reproduce(*, seeds: int = 5, orbits: Sequence[str] | None = None,
                  goals: Sequence[str] | None = None, config: GAConfig | None = None,
                  progress=None) -> dict:
    """Run every orbit × goal × seed with one paper-scale plan each; return the runs."""
    cfg = config or GAConfig()
    crafts = [sc for sc in DEFAULT_SPACECRAFT if orbits is None or sc.name in orbits]
    if orbits is not None:
        unknown = sorted(set(orbits) - {sc.name for sc in DEFAULT_SPACECRAFT})
        if unknown:
            raise ValueError(f'unknown orbit {", ".join(unknown)}; expected '
                             f'{", ".join(sc.name for sc in DEFAULT_SPACECRAFT)}')
    goal_objs = [goal_from_name(g) for g in (goals or list(PRESETS))]
    runs = []
    backend = None
    for goal in goal_objs:
        for sc in crafts:
            r0, v0 = sc.state_km()
            for seed in range(seeds):
                ev = PlanEvaluator(r0, v0, goal, cfg)
                backend = ev.backend
                res = run_ga(ev, np.random.default_rng(seed))
                rep = {**plan_report(ev, res.plan), **flown_plan(res)}
                run = {'orbit': sc.name, 'goal': goal.name, 'seed': seed,
                       'fitness': res.fitness, 'feasible': res.feasible,
                       'dv_used_kms': rep['dv_used_kms'], 'dv_bound_kms': rep['dv_bound_kms'],
                       'dv_ratio': rep['dv_used_kms'] / rep['dv_bound_kms'],
                       'n_impulses': rep['n_impulses'],
                       'generations': res.generations, 'evaluations': res.evaluations,
                       'wall_s': res.wall_s, 'plan': res.plan.tolist()}
                runs.append(run)
                if progress:
                    progress(run)
    return {'runs': runs, 'settings': settings_of(cfg), 'profile': describe(cfg),
            'backend': backend}


def flown_plan(res) -> dict:
    """Δv and burns of the plan that flies: the refined one when there is one."""
    if res.dv_eci_kms is None:
        return {}
    return {'dv_used_kms': res.dv_kms,
            'n_impulses': int(np.count_nonzero(np.linalg.norm(res.dv_eci_kms, axis=1)))}


def summary(result: dict) -> dict:
    """Success counts, Δv-ratio and wall-time statistics over all runs."""
    runs = result['runs']
    tol = result['settings']['goal_tolerance']
    fit = np.array([r['fitness'] for r in runs])
    ratio = np.array([r['dv_ratio'] for r in runs])
    return {'runs': len(runs), 'median_fitness': float(np.median(fit)),
            'worst_fitness': float(fit.max()), 'below_0.1': int(np.sum(fit < 0.1)),
            'within_tolerance': int(np.sum(fit <= tol)), 'tolerance': tol,
            'median_dv_ratio': float(np.median(ratio)), 'worst_dv_ratio': float(ratio.max()),
            'median_wall_s': float(np.median([r['wall_s'] for r in runs]))}


def format_table(result: dict) -> str:
    """The per-orbit, per-goal table with medians and worst cases, and a summary line."""
    runs = result['runs']
    lines = [f'profile: {result["profile"]}',
             f'{"goal":15s} {"orbit":6s} {"median":>8s} {"worst":>8s} {"dv_used":>8s} '
             f'{"dv_ref":>7s} {"ratio":>6s} {"worst":>6s} {"burns":>5s} {"wall_s":>7s}',
             '-' * 86]
    keys = []
    for r in runs:
        if (r['goal'], r['orbit']) not in keys:
            keys.append((r['goal'], r['orbit']))
    for goal, orbit in keys:
        sel = [r for r in runs if r['goal'] == goal and r['orbit'] == orbit]
        fit = np.array([r['fitness'] for r in sel])
        ratio = np.array([r['dv_ratio'] for r in sel])
        lines.append(f'{goal:15s} {orbit:6s} {np.median(fit):8.4f} {fit.max():8.4f} '
                     f'{np.median([r["dv_used_kms"] for r in sel]):8.2f} '
                     f'{sel[0]["dv_bound_kms"]:7.2f} {np.median(ratio):6.2f} {ratio.max():6.2f} '
                     f'{int(np.median([r["n_impulses"] for r in sel])):5d} '
                     f'{np.median([r["wall_s"] for r in sel]):7.3f}')
    s = summary(result)
    lines.append('-' * 86)
    lines.append(f'{s["runs"]} runs: median fitness {s["median_fitness"]:.4f}, worst '
                 f'{s["worst_fitness"]:.4f}, {s["below_0.1"]}/{s["runs"]} below 0.1, '
                 f'{s["within_tolerance"]}/{s["runs"]} within {s["tolerance"]:g}; dv/dv_ref '
                 f'median {s["median_dv_ratio"]:.2f}, worst {s["worst_dv_ratio"]:.2f}; '
                 f'median plan wall time {s["median_wall_s"]:.3f} s ({result["backend"]})')
    lines.append('dv in km/s; dv_ref is the textbook single-revolution estimate (see README); '
                 'ratio = dv_used / dv_ref.')
    return '\n'.join(lines)


def config_from_args(args, default_profile: str) -> GAConfig:
    """The GA settings named by the shared --profile/--frame/... options (one clear error)."""
    levels = parse_levels_mps(args.dv_levels) if args.dv_levels is not None else None
    return ga_config(args.profile or default_profile, frame=args.frame, dv_levels_kms=levels,
                     directions=args.directions, objective=args.objective,
                     goal_tolerance=args.tolerance, refine=getattr(args, 'refine', None),
                     generations=args.generations,
                     pop_size=args.pop_size,
                     elite=None if args.pop_size is None else max(1, args.pop_size // 5))


def main_reproduce(args) -> int:
    cfg = config_from_args(args, 'paper')

    def progress(run):
        if not args.json:
            print(f'  {run["goal"]:15s} {run["orbit"]} seed {run["seed"]}: fitness '
                  f'{run["fitness"]:.4f}, dv {run["dv_used_kms"]:.2f} km/s '
                  f'({run["dv_ratio"]:.2f} x ref) in {run["wall_s"]:.2f} s', file=sys.stderr,
                  flush=True)

    result = run_reproduce(seeds=args.seeds, orbits=args.orbits, goals=args.goals,
                           config=cfg, progress=progress)
    result['summary'] = summary(result)
    if args.baseline:
        from orbit_autonomy.baseline import format_comparison, run_baseline
        result['baseline'] = run_baseline(starts=args.baseline_starts, orbits=args.orbits,
                                          goals=args.goals, config=cfg)
    if args.json:
        json.dump(result, sys.stdout)
        print()
    else:
        print(format_table(result))
        if args.baseline:
            print(format_comparison(result, result['baseline']))
    return 0
