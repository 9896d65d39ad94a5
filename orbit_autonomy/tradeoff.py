"""``orbit_autonomy tradeoff``: final fitness against Δv as the goal tolerance is swept.

For each bundled orbit and each tolerance, the fuel objective plans from the
initial state (two-body, one plan per seed); the figure shows the fitness
each plan reaches against the Δv it uses, per orbit, with the textbook Δv
reference marked. It is the picture an engineer asks for first: how much Δv
each extra digit of the goal costs.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from orbit_planner.search.evaluator import PlanEvaluator
from orbit_planner.search.ga import run_ga
from orbit_planner.types import GAConfig
from orbit_sim.goals import dv_reference_kms, goal_from_name
from orbit_sim.scenario import DEFAULT_SPACECRAFT

DEFAULT_TOLERANCES = (0.1, 0.05, 0.02, 0.01, 0.005)


def run_tradeoff(config: GAConfig, *, goal: str = 'polar_circular',
                 tolerances: Sequence[float] = DEFAULT_TOLERANCES, seeds: int = 1,
                 orbits: Sequence[str] | None = None, progress=None) -> dict:
    """Plan every orbit × tolerance × seed with the fuel objective; return the points."""
    from dataclasses import replace
    if not tolerances or not all(np.isfinite(t) and t > 0 for t in tolerances):
        raise ValueError('tolerances must be finite and > 0')
    g = goal_from_name(goal)
    crafts = [sc for sc in DEFAULT_SPACECRAFT if orbits is None or sc.name in orbits]
    if not crafts:
        raise ValueError(f'no bundled orbit among {list(orbits or [])}')
    points = []
    for sc in crafts:
        r0, v0 = sc.state_km()
        dv_ref = float(dv_reference_kms(g, r0, v0, config.mu,   # textbook, as plan_report
                                         time_s=config.n_slots * config.slot_s))
        for tol in tolerances:
            cfg = replace(config, objective='fuel', goal_tolerance=float(tol))
            for seed in range(seeds):
                ev = PlanEvaluator(r0, v0, g, cfg)
                res = run_ga(ev, np.random.default_rng(seed))
                point = {'orbit': sc.name, 'tolerance': float(tol), 'seed': seed,
                         'fitness': res.fitness, 'dv_used_kms': res.dv_kms,  # flown plan
                         'dv_ref_kms': dv_ref, 'wall_s': res.wall_s}
                points.append(point)
                if progress:
                    progress(point)
    return {'goal': goal, 'points': points}


def format_tradeoff(result: dict) -> str:
    lines = [f'goal {result["goal"]}: fitness reached and dv used per tolerance',
             f'{"orbit":6s} {"tolerance":>9s} {"fitness":>8s} {"dv_used":>8s} {"dv_ref":>7s} '
             f'{"ratio":>6s}']
    for p in result['points']:
        lines.append(f'{p["orbit"]:6s} {p["tolerance"]:9.3g} {p["fitness"]:8.4f} '
                     f'{p["dv_used_kms"]:8.2f} {p["dv_ref_kms"]:7.2f} '
                     f'{_ratio_cell(p["dv_used_kms"], p["dv_ref_kms"])}')
    return '\n'.join(lines)


def _ratio_cell(dv_used_kms: float, dv_ref_kms: float) -> str:
    """Δv used / reference for the table; '—' for an orbit already on its goal."""
    from orbit_sim.goals import dv_ratio
    ratio = dv_ratio(dv_used_kms, dv_ref_kms)
    return f'{ratio:6.2f}' if ratio is not None else f'{"—":>6s}'


def plot_tradeoff(result: dict, path: Path) -> Path:
    """Fitness (log) against Δv per orbit; a dashed line at each orbit's Δv reference."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.5))
    orbits = list(dict.fromkeys(p['orbit'] for p in result['points']))
    for k, orbit in enumerate(orbits):
        sel = [p for p in result['points'] if p['orbit'] == orbit]
        sel.sort(key=lambda p: p['dv_used_kms'])
        color = f'C{k}'
        ax.plot([p['dv_used_kms'] for p in sel], [max(p['fitness'], 1e-5) for p in sel],
                'o-', color=color, label=orbit)
        ax.axvline(sel[0]['dv_ref_kms'], color=color, linestyle='--', linewidth=1)
    ax.set_yscale('log')
    ax.set_xlabel('Δv used [km/s] (dashed: textbook reference)')
    ax.set_ylabel(f'final fitness ({result["goal"]})')
    ax.set_title('Fuel objective: fitness reached against Δv as the tolerance is swept')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main_tradeoff(args) -> int:
    from orbit_autonomy.reproduce import config_from_args
    cfg = config_from_args(args, 'fuel')

    def progress(p):
        if not args.json:
            print(f'  {p["orbit"]} tolerance {p["tolerance"]:g} seed {p["seed"]}: fitness '
                  f'{p["fitness"]:.4f}, dv {p["dv_used_kms"]:.2f} km/s', file=sys.stderr,
                  flush=True)

    result = run_tradeoff(cfg, goal=args.goal, tolerances=args.tolerances, seeds=args.seeds,
                          orbits=args.orbits, progress=progress)
    if not args.no_plots:
        result['figure'] = str(plot_tradeoff(result, Path(args.out) / 'tradeoff.png'))
    if args.json:
        json.dump(result, sys.stdout)
        print()
    else:
        print(format_tradeoff(result))
        if 'figure' in result:
            print(f'figure: {result["figure"]}')
    return 0
