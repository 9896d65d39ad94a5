"""A spacecraft's mission as a timeline: phases, each a goal and a deadline slot.

``sma_circular@15, polar_circular@30`` says: be on ``sma_circular`` at slot 15,
then on ``polar_circular`` at slot 30. Phase p with deadline slot d is scored on
the state at t0 + d·slot_s, after the burns of slots < d and before slot d's. A
single goal is the one-phase timeline with deadline ``n_slots`` (today's goal).
After the last phase's deadline its goal stays the goal to the end of the
horizon (it is also scored there).

The planner scores a plan on every phase it spans (``PlanEvaluator``'s
``phases``: each phase's goal at its deadline state, Δv counted once). The
textbook reference of a timeline (``dv_reference_timeline_kms``) is the
changes in sequence: goal 1's reference from the initial state, then goal 2's
from goal 1's ideal end orbit (``ideal_end_elements``), and so on. Pure numpy.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Callable

import numpy as np

from orbit_sim.dynamics import MU_EARTH_KM3_S2, elements_from_state
from orbit_sim.goals import Goal, fitness, goal_from_name

__all__ = ['Phase', 'Timeline', 'parse_timeline', 'phase_result', 'PHASE_RE']

#: One phase of a spec: a goal name, '@', a deadline slot (an integer).
PHASE_RE = re.compile(r'^\s*([A-Za-z_][A-Za-z0-9_]*)\s*@\s*([0-9]+)\s*$')


@dataclass(frozen=True)
class Phase:
    """A goal to be met at the state of ``deadline_slot`` (before that slot's burn)."""

    goal: Goal
    deadline_slot: int


@dataclass(frozen=True)
class Timeline:
    """Phases with strictly increasing deadline slots, all in 1..n_slots."""

    phases: tuple[Phase, ...]

    def __post_init__(self) -> None:
        if not self.phases:
            raise ValueError('a timeline needs at least one phase')
        d = [p.deadline_slot for p in self.phases]
        if d[0] < 1 or any(b <= a for a, b in zip(d, d[1:])):
            raise ValueError(f'the timeline\'s deadline slots must increase from 1 or more, '
                             f'not {", ".join(map(str, d))}')

    @classmethod
    def single(cls, goal: Goal, n_slots: int) -> 'Timeline':
        """Today's single goal: one phase with deadline ``n_slots``."""
        return cls((Phase(goal, int(n_slots)),))

    @property
    def last_deadline(self) -> int:
        return self.phases[-1].deadline_slot

    def check_slots(self, n_slots: int) -> None:
        """One sentence (ValueError) when a deadline is beyond the mission's ``n_slots``, or
        when the last phase is time-dependent and due before it: its goal stays the goal to
        the end of the horizon, and a u target cannot hold at two epochs."""
        if self.last_deadline > n_slots:
            raise ValueError(f'the timeline\'s deadline slot {self.last_deadline} is beyond '
                             f'the mission\'s n_slots {n_slots}')
        last = self.phases[-1]
        if last.goal.time_dependent and last.deadline_slot < n_slots:
            raise ValueError(f'the timeline\'s last phase {last.goal.name}@{last.deadline_slot} '
                             f'has a u_deg target, so it must be due at n_slots {n_slots} (its '
                             'goal is kept to the end of the horizon) or be followed by another '
                             'phase')

    def current(self, k: int) -> Phase:
        """The phase in force at slot k: the first whose deadline is after k (the last
        phase once every deadline has passed)."""
        return next((p for p in self.phases if p.deadline_slot > k), self.phases[-1])

    def due_at(self, k: int) -> list[Phase]:
        """The phases whose deadline is slot k."""
        return [p for p in self.phases if p.deadline_slot == k]

    def plan_phases(self, k: int, n_slots: int) -> tuple[Goal, tuple[tuple[Goal, int], ...]]:
        """What a plan of slots k..n_slots-1 is scored on: (the goal at the end of the
        horizon, the phases before it as (goal, deadline relative to k)).

        Phases whose deadline is k or earlier are done; the last phase's goal is the
        end goal, so a one-phase timeline (or its last phase) plans exactly as a goal.
        """
        inner = tuple((p.goal, p.deadline_slot - k) for p in self.phases
                      if k < p.deadline_slot < n_slots)
        return self.phases[-1].goal, inner

    def describe(self) -> str:
        return ', '.join(f'{p.goal.name}@{p.deadline_slot}' for p in self.phases)


def parse_timeline(spec: str, *, goal_of: Callable[[str], Goal] = goal_from_name,
                   n_slots: int | None = None) -> Timeline:
    """A timeline from ``'goal@slot, goal@slot, ...'`` (one sentence, ValueError, if bad).

    ``goal_of`` turns a name into a goal (default: the presets; the planner also
    knows ``custom``). With ``n_slots``, a deadline beyond it is refused too.
    """
    parts = [s for s in str(spec).split(',')]
    phases = []
    for part in parts:
        m = PHASE_RE.match(part)
        if m is None:
            raise ValueError(f'timeline phase {part.strip()!r} is not goal@slot (for example '
                             "'sma_circular@15, polar_circular@30')")
        try:
            goal = goal_of(m.group(1))
        except ValueError as exc:
            raise ValueError(f'timeline phase {part.strip()!r}: {exc}') from None
        phases.append(Phase(goal, int(m.group(2))))
    timeline = Timeline(tuple(phases))
    if n_slots is not None:
        timeline.check_slots(n_slots)
    return timeline


def phase_result(phase: Phase, r_km, v_kms, tolerance: float,
                 mu: float = MU_EARTH_KM3_S2) -> dict:
    """A phase's result at its deadline state (km, km/s): its goal, deadline slot, fitness
    and whether that is within ``tolerance`` (the ``--json`` ``phases`` entry)."""
    el = elements_from_state(np.asarray(r_km, float), np.asarray(v_kms, float), mu)
    fit = float(np.asarray(fitness(phase.goal, el)).reshape(-1)[0])
    return {'goal': phase.goal.name, 'deadline_slot': int(phase.deadline_slot),
            'fitness': fit, 'met': bool(fit <= tolerance)}
