"""The paper's results table: four orbits × three goals × N seeds, one plan per run."""
from __future__ import annotations

import json
import sys
from typing import Sequence

import math
from dataclasses import replace

import numpy as np

from orbit_planner.flight.reference import predict_plan
from orbit_planner.flight.thrust import engine_of
from orbit_sim.dynamics import elements_from_state
from orbit_sim.goals import dv_ratio, fitness
from orbit_planner.search.evaluator import PlanEvaluator
from orbit_planner.search.ga import plan_report, run_ga
from orbit_planner.types import GAConfig
from orbit_sim.goals import PRESETS, dv_reference_kms, goal_from_name
from orbit_planner.search.profiles import describe, ga_config, parse_levels_mps, settings_of
from orbit_sim.scenario import DEFAULT_SPACECRAFT, Spacecraft


def run_reproduce(*, seeds: int = 5, orbits: Sequence[str] | None = None,
                  goals: Sequence[str] | None = None, config: GAConfig | None = None,
                  progress=None, fleet: Sequence[Spacecraft] = DEFAULT_SPACECRAFT,
                  thrust_n: float | None = None) -> dict:
    """Run every orbit × goal × seed with one paper-scale plan each; return the runs.

    ``fleet``: the orbits to choose from (the paper's four by default). ``thrust_n``: every
    spacecraft's engine (N): the levels are capped to one slot's burn, and each run also
    gives ``finite_fitness``, its plan flown with finite burns (None: impulses, the
    paper's model).
    """
    cfg = config or GAConfig()
    crafts = [sc for sc in fleet if orbits is None or sc.name in orbits]
    if orbits is not None:
        unknown = sorted(set(orbits) - {sc.name for sc in fleet})
        if unknown:
            raise ValueError(f'unknown orbit {", ".join(unknown)}; expected '
                             f'{", ".join(sc.name for sc in fleet)}')
    goal_objs = [goal_from_name(g) for g in (goals or list(PRESETS))]
    runs = []
    backend = None
    for goal in goal_objs:
        for sc in crafts:
            r0, v0 = sc.state_km()
            # The textbook reference (as plan_report's), from the initial state.
            dv_ref = float(dv_reference_kms(goal, r0, v0, cfg.mu, time_s=cfg.n_slots * cfg.slot_s))
            sc_cfg = _with_engine(cfg, sc, thrust_n)
            for seed in range(seeds):
                ev = PlanEvaluator(r0, v0, goal, sc_cfg)
                backend = ev.backend
                res = run_ga(ev, np.random.default_rng(seed))
                rep = {**plan_report(ev, res.plan), **flown_plan(res)}
                run = {'finite_fitness': _finite_fitness(ev, res, goal),
                       'orbit': sc.name, 'goal': goal.name, 'seed': seed,
                       'fitness': res.fitness, 'feasible': res.feasible,
                       'dv_used_kms': rep['dv_used_kms'], 'dv_ref_kms': dv_ref,
                       'dv_ratio': dv_ratio(rep['dv_used_kms'], dv_ref),   # None: on goal
                       'n_impulses': rep['n_impulses'],
                       'generations': res.generations, 'evaluations': res.evaluations,
                       'wall_s': res.wall_s, 'plan': res.plan.tolist()}
                runs.append(run)
                if progress:
                    progress(run)
    return {'runs': runs, 'settings': settings_of(cfg), 'profile': describe(cfg),
            'backend': backend}


def _with_engine(cfg: GAConfig, sc: Spacecraft, thrust_n: float | None) -> GAConfig:
    """``cfg`` planning with ``sc``'s tank and a ``thrust_n`` engine (None: unchanged)."""
    if thrust_n is None:
        return cfg
    return replace(cfg, engine=engine_of(replace(sc.propulsion, thrust_n=thrust_n)))


def _finite_fitness(ev: PlanEvaluator, res, goal) -> float | None:
    """The fitness of the plan ``res`` flies (refined, else the GA's) flown with its
    evaluator's engine (None: no engine)."""
    if ev.config.engine is None:
        return None
    thrust_n, isp_s, mass_kg = ev.config.engine
    dv = res.dv_eci_kms if res.dv_eci_kms is not None else ev.impulses_kms(res.plan)[0]
    r, v, _ = predict_plan(ev.r0, ev.v0, dv, mass_kg=mass_kg,
                           thrust_n=thrust_n, isp_s=isp_s, slot_s=ev.config.slot_s,
                           mu=ev.config.mu)
    return float(fitness(goal, elements_from_state(r[-1], v[-1], ev.config.mu)))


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
    ratio = _ratios(runs)
    return {'runs': len(runs), 'median_fitness': float(np.median(fit)),
            'worst_fitness': float(fit.max()), 'below_0.1': int(np.sum(fit < 0.1)),
            'within_tolerance': int(np.sum(fit <= tol)), 'tolerance': tol,
            # None when no run had a Δv reference (every spacecraft already on its goal).
            'median_dv_ratio': float(np.median(ratio)) if ratio.size else None,
            'worst_dv_ratio': float(ratio.max()) if ratio.size else None,
            'median_wall_s': float(np.median([r['wall_s'] for r in runs]))}


def _ratios(runs: Sequence[dict]) -> np.ndarray:
    """The defined Δv ratios of ``runs`` (a run already on its goal has none)."""
    return np.array([r['dv_ratio'] for r in runs if r['dv_ratio'] is not None], dtype=float)


def _num(x: float | None, width: int, digits: int = 2) -> str:
    """A number for the table, or '—' for an undefined one."""
    return f'{x:{width}.{digits}f}' if x is not None else f'{"—":>{width}s}'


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
        ratio = _ratios(sel)
        finite = [r['finite_fitness'] for r in sel if r.get('finite_fitness') is not None]
        lines.append(f'{goal:15s} {orbit:6s} {np.median(fit):8.4f} {fit.max():8.4f} '
                     f'{np.median([r["dv_used_kms"] for r in sel]):8.2f} '
                     f'{sel[0]["dv_ref_kms"]:7.2f} '
                     f'{_num(float(np.median(ratio)) if ratio.size else None, 6)} '
                     f'{_num(float(ratio.max()) if ratio.size else None, 6)} '
                     f'{int(np.median([r["n_impulses"] for r in sel])):5d} '
                     f'{np.median([r["wall_s"] for r in sel]):7.3f}'
                     + (f'  finite-burn fitness worst {max(finite):.4f}' if finite else ''))
    s = summary(result)
    lines.append('-' * 86)
    lines.append(f'{s["runs"]} runs: median fitness {s["median_fitness"]:.4f}, worst '
                 f'{s["worst_fitness"]:.4f}, {s["below_0.1"]}/{s["runs"]} below 0.1, '
                 f'{s["within_tolerance"]}/{s["runs"]} within {s["tolerance"]:g}; dv/dv_ref '
                 f'median {_num(s["median_dv_ratio"], 0)}, worst {_num(s["worst_dv_ratio"], 0)}; '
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
    thrust_n = getattr(args, 'thrust_n', None)
    if thrust_n is not None and not math.isinf(thrust_n) and cfg.objective == 'paper':
        raise ValueError("--thrust-n plans for an engine, but the paper's model is impulsive: "
                         'add --profile fuel (or --objective fuel)')

    def progress(run):
        if not args.json:
            print(f'  {run["goal"]:15s} {run["orbit"]} seed {run["seed"]}: fitness '
                  f'{run["fitness"]:.4f}, dv {run["dv_used_kms"]:.2f} km/s '
                  f'({_num(run["dv_ratio"], 0)} x ref) in {run["wall_s"]:.2f} s', file=sys.stderr,
                  flush=True)

    result = run_reproduce(seeds=args.seeds, orbits=args.orbits, goals=args.goals,
                           config=cfg, progress=progress, thrust_n=thrust_n)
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
