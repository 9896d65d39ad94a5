"""The paper's results table: four orbits × three goals × N seeds, one plan per run."""
from __future__ import annotations

import json
import sys
from typing import Sequence

import numpy as np

from orbit_planner.ga import GAConfig, PlanEvaluator, plan_report, run_ga
from orbit_planner.goals import PRESETS, goal_from_name
from orbit_sim.scenario import DEFAULT_SPACECRAFT


def run_reproduce(*, seeds: int = 5, orbits: Sequence[str] | None = None,
                  goals: Sequence[str] | None = None, config: GAConfig | None = None,
                  progress=None) -> dict:
    """Run every orbit × goal × seed with the default, paper-scale GA; return the runs."""
    cfg = config or GAConfig()
    crafts = [sc for sc in DEFAULT_SPACECRAFT if orbits is None or sc.name in orbits]
    if orbits is not None:
        unknown = sorted(set(orbits) - {sc.name for sc in DEFAULT_SPACECRAFT})
        if unknown:
            raise ValueError(f'unknown orbit {", ".join(unknown)}; expected '
                             f'{", ".join(sc.name for sc in DEFAULT_SPACECRAFT)}')
    goal_objs = [goal_from_name(g) for g in (goals or list(PRESETS))]
    runs = []
    for goal in goal_objs:
        for sc in crafts:
            r0, v0 = sc.state_km()
            for seed in range(seeds):
                ev = PlanEvaluator(r0, v0, goal, cfg)
                res = run_ga(ev, np.random.default_rng(seed))
                rep = plan_report(ev, res.plan)
                run = {'orbit': sc.name, 'goal': goal.name, 'seed': seed,
                       'fitness': res.fitness, 'feasible': res.feasible,
                       'dv_used_kms': rep['dv_used_kms'], 'dv_bound_kms': rep['dv_bound_kms'],
                       'generations': res.generations, 'evaluations': res.evaluations,
                       'wall_s': res.wall_s, 'plan': res.plan.tolist()}
                runs.append(run)
                if progress:
                    progress(run)
    settings = {k: getattr(cfg, k) for k in cfg.__dataclass_fields__}
    return {'runs': runs, 'settings': settings, 'backend': PlanEvaluator(
        np.array([7000.0, 0, 0]), np.array([0, 7.5, 0]), goal_objs[0], cfg).backend}


def format_table(result: dict) -> str:
    """The per-orbit, per-goal table with medians and worst cases, and a summary line."""
    runs = result['runs']
    lines = [f'{"goal":15s} {"orbit":6s} {"median":>8s} {"worst":>8s} {"dv_used":>8s} '
             f'{"dv_ref":>7s} {"gens":>5s} {"wall_s":>7s}',
             '-' * 72]
    keys = []
    for r in runs:
        if (r['goal'], r['orbit']) not in keys:
            keys.append((r['goal'], r['orbit']))
    for goal, orbit in keys:
        sel = [r for r in runs if r['goal'] == goal and r['orbit'] == orbit]
        fit = np.array([r['fitness'] for r in sel])
        lines.append(f'{goal:15s} {orbit:6s} {np.median(fit):8.4f} {fit.max():8.4f} '
                     f'{np.median([r["dv_used_kms"] for r in sel]):8.2f} '
                     f'{sel[0]["dv_bound_kms"]:7.2f} '
                     f'{int(np.median([r["generations"] for r in sel])):5d} '
                     f'{np.median([r["wall_s"] for r in sel]):7.3f}')
    fit = np.array([r['fitness'] for r in runs])
    lines.append('-' * 72)
    lines.append(f'{len(runs)} runs: median fitness {np.median(fit):.4f}, worst {fit.max():.4f}, '
                 f'{int(np.sum(fit < 0.1))}/{len(runs)} below 0.1, '
                 f'{int(np.sum(fit < 0.01))}/{len(runs)} below 0.01; '
                 f'median plan wall time {np.median([r["wall_s"] for r in runs]):.3f} s '
                 f'({result["backend"]})')
    lines.append('dv in km/s; dv_ref is the textbook single-revolution estimate (see README).')
    return '\n'.join(lines)


def main_reproduce(args) -> int:
    cfg = GAConfig(**{k: v for k, v in (('dv_kms', args.dv_kms),
                                         ('generations', args.generations),
                                         ('pop_size', args.pop_size)) if v is not None})

    def progress(run):
        if not args.json:
            print(f'  {run["goal"]:15s} {run["orbit"]} seed {run["seed"]}: '
                  f'fitness {run["fitness"]:.4f} in {run["wall_s"]:.2f} s', file=sys.stderr,
                  flush=True)

    result = run_reproduce(seeds=args.seeds, orbits=args.orbits, goals=args.goals,
                           config=cfg, progress=progress)
    if args.json:
        json.dump(result, sys.stdout)
        print()
    else:
        print(format_table(result))
    return 0
