"""The demo's timelines: the ``--timeline`` check, each row's ``phases`` and the figure.

The figure, from an MCAP recording, shows each phase's goal over time, deadlines marked.
One panel per spacecraft: the fitness of each phase's goal on the recorded true
states (log scale), a vertical line at each phase's deadline in the phase's
colour and the tolerance as a dashed line, so "met at its deadline" reads as the
phase's curve below the dashed line where its vertical line crosses it.
Matplotlib (Agg) is imported here only.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Mapping

import numpy as np

from orbit_autonomy.ros.plots import read_recording
from orbit_planner.onboard.timeline import Timeline, parse_timeline, phase_result
from orbit_sim.goals import dv_reference_timeline_kms
from orbit_sim.dynamics import elements_from_state
from orbit_sim.goals import dv_ratio, fitness
from orbit_sim.scenario import DEFAULT_SPACECRAFT

__all__ = ['FIGURE', 'timeline_figure', 'phase_curves', 'check_timeline', 'add_phases',
           'demo_timeline_figure']

FIGURE = 'timeline_phases.png'


def phase_curves(series, timeline: Timeline) -> tuple[np.ndarray, list[np.ndarray]]:
    """Times ``(T,)`` s of recorded states ``[(t, r_km, v_kms), ...]`` and each phase's
    goal fitness there ``(T,)``, in the timeline's order."""
    t = np.array([s[0] for s in series], dtype=float)
    r = np.array([s[1] for s in series], dtype=float)
    v = np.array([s[2] for s in series], dtype=float)
    el = elements_from_state(r, v)
    return t, [np.asarray(fitness(p.goal, el), dtype=float) for p in timeline.phases]


def timeline_figure(path, out_dir, timelines: Mapping[str, Timeline], *, start_time_s: float,
                    slot_s: float, tolerance: float) -> Path:
    """Draw the figure for the spacecraft in ``timelines``; returns the PNG path."""
    os.environ.setdefault('MPLBACKEND', 'Agg')
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    states = {k: v for k, v in read_recording(path)['states'].items() if v and k in timelines}
    if not states:
        raise ValueError(f'{path} holds no state messages of {", ".join(timelines)} to plot')
    n = len(states)
    cols = 1 if n == 1 else 2
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(6.0 * cols, 3.2 * rows), sharex=True,
                             squeeze=False)
    for ax, (name, series) in zip(axes.flat, sorted(states.items())):
        tl = timelines[name]
        t, curves = phase_curves(series, tl)
        for j, (phase, f) in enumerate(zip(tl.phases, curves)):
            color = f'C{j}'
            ax.semilogy(t / 3600.0, np.maximum(f, 1e-5), color=color,
                        label=f'{phase.goal.name} @ slot {phase.deadline_slot}')
            ax.axvline((start_time_s + phase.deadline_slot * slot_s) / 3600.0, color=color,
                       ls=':', lw=1.5)
        ax.axhline(tolerance, color='grey', ls='--', lw=1, label=f'tolerance {tolerance:g}')
        ax.set_title(name, fontsize=10)
        ax.set_ylabel('goal fitness [–]')
        ax.grid(True, which='both', alpha=0.3)
        ax.legend(fontsize='x-small', loc='upper right')
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel('time [h]')
    fig.suptitle("Each phase's goal on the true orbit; dotted: its deadline", fontsize=11)
    fig.tight_layout()
    out = Path(out_dir) / FIGURE
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def check_timeline(timeline, fleet: bool, n_slots: int, spacecraft=None) -> dict:
    """The demo's timelines by spacecraft name (empty without any): ``timeline`` a spec for
    every spacecraft (``spacecraft``, or the bundled four) or ``{name: spec}``; one
    sentence (ValueError) for a bad one or one given with the constellation goal."""
    if not timeline:
        return {}
    if fleet:
        raise ValueError('--timeline cannot be flown with --goal constellation')
    names = [s.name for s in (spacecraft or DEFAULT_SPACECRAFT)]
    specs = timeline if isinstance(timeline, dict) else {n: timeline for n in names}
    unknown = sorted(set(specs) - set(names))
    if unknown:
        raise ValueError(f'a timeline is given for {", ".join(unknown)}, which the mission '
                         'does not fly')
    return {n: parse_timeline(spec, n_slots=n_slots) for n, spec in specs.items()}


def timeline_parameters(timelines: dict | None, name: str) -> list:
    """Spacecraft ``name``'s planner parameter ``timeline`` from its ``Timeline`` (none
    without one)."""
    from rclpy.parameter import Parameter
    tl = (timelines or {}).get(name)
    return [Parameter('timeline', value=tl.describe())] if tl is not None else []


def timeline_settings(timelines: dict) -> dict:
    """The result's ``settings`` entry: the timeline, or each spacecraft's when they differ."""
    specs = {n: t.describe() for n, t in timelines.items()}
    if not specs:
        return {}
    one = set(specs.values())
    return {'timeline': one.pop() if len(one) == 1 else specs}


def add_phases(rows: list[dict], m, timelines: dict) -> None:
    """The rows of spacecraft with a timeline get ``phases``: the planner's result of each
    phase at its deadline (the true state it measured there; a phase due at the mission's
    end is scored on the final true state when the planner's report has not come yet; an
    earlier one never reported has a null fitness and is not met).
    Their fitness is the last phase's goal on the final state, their Δv reference the
    timeline's (its changes in sequence, ``dv_reference_timeline_kms``)."""
    sim = m.sim.sim
    for row, p in zip(rows, m.planners):
        tl = timelines.get(row['name'])
        if tl is None:
            continue
        tol = p.base_config.goal_tolerance
        sc = sim.craft[row['name']]
        got = {r['deadline_slot']: r for r in (p.cycle.phase_results if p.cycle else [])}
        row['phases'] = [got.get(ph.deadline_slot) or _unreported(ph, sc, tol, sim.n_slots)
                         for ph in tl.phases]
        row['fitness'] = float(fitness(tl.phases[-1].goal, sim.elements(row['name'])))
        ref = dv_reference_timeline_kms([ph.goal for ph in tl.phases],
                                        *m.initial_state[row['name']],
                                        deadlines_s=[ph.deadline_slot * sim.slot_s
                                                     for ph in tl.phases])
        row['dv_ref_kms'], row['dv_ratio'] = ref, dv_ratio(row['dv_used_kms'], ref)


def demo_timeline_figure(mcap_path: Path, run_dir: Path, m, timelines: dict) -> str:
    """The demo's timeline figure (``m``: the demo's ``_Mission``)."""
    sim = m.sim.sim
    return str(timeline_figure(mcap_path, run_dir, timelines, start_time_s=sim.start_time_s,
                               slot_s=sim.slot_s,
                               tolerance=m.planners[0].base_config.goal_tolerance))


def _unreported(phase, sc, tolerance: float, n_slots: int) -> dict:
    """A phase the planner did not report: one due at the mission's end is scored on the
    final true state (its deadline's); an earlier one has no state to score (the planner
    was inactive, retargeted or stopped there), so its fitness is null and it is not met."""
    if phase.deadline_slot == n_slots:
        return phase_result(phase, sc.r_km, sc.v_kms, tolerance)
    return {'goal': phase.goal.name, 'deadline_slot': int(phase.deadline_slot),
            'fitness': None, 'met': False}
