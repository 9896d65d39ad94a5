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

import math
import re
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from orbit_sim.dynamics import MU_EARTH_KM3_S2, Elements, elements_from_state
from orbit_sim.goals import (RAD_PER_DEG, Goal, dv_reference_from_elements, fitness,
                             goal_from_name)

__all__ = ['Phase', 'Timeline', 'parse_timeline', 'ideal_end_elements',
           'dv_reference_timeline_kms', 'phase_result', 'PHASE_RE']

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


def ideal_end_elements(goal: Goal, el: Elements, time_s: float | None = None,
                       mu: float = MU_EARTH_KM3_S2) -> Elements:
    """The orbit a goal's textbook maneuver ends on, from elements ``el`` ``(N,)``, and
    where along it the spacecraft is at the goal's deadline ``time_s`` seconds later.

    Each targeted element takes its target; a goal that circularises (an ``e`` or
    ``a_km`` target) ends circular at a* or, without a*, at the apoapsis (where
    ``dv_reference_from_elements`` circularises); the other elements are kept. The
    argument of latitude is the target's with a u target; without one it moves on by the
    end orbit's mean motion times ``time_s`` (the phasing reference's own assumption:
    on the end orbit from the start), so a later phasing phase starts from where the
    spacecraft then is. ``time_s`` None keeps it.
    """
    t = goal.targets
    a, e = np.atleast_1d(np.asarray(el.a_km, float)), np.atleast_1d(np.asarray(el.e, float))
    circularise = 'e' in t or 'a_km' in t
    a_end = np.full_like(a, t['a_km']) if 'a_km' in t else (a * (1 + e) if circularise else a)
    e_end = np.full_like(e, t.get('e', 0.0)) if circularise else e

    def angle(key: str, now) -> np.ndarray:
        now = np.atleast_1d(np.asarray(now, float))
        return np.full_like(now, t[key] * RAD_PER_DEG) if key in t else now

    argp = angle('argp_deg', el.argp_rad)
    nu = np.atleast_1d(np.asarray(el.nu_rad, float))
    if 'u_deg' in t:                        # at the target argument of latitude u = ω + ν
        nu = np.mod(t['u_deg'] * RAD_PER_DEG - argp, 2.0 * np.pi)
    elif time_s is not None:                # u = ω + ν carried on, ω as the end orbit's
        u_then = np.atleast_1d(np.asarray(el.argp_rad, float)) + nu + \
            np.sqrt(mu / a_end**3) * float(time_s)
        nu = np.mod(u_then - argp, 2.0 * np.pi)
    return Elements(a_end, e_end, angle('i_deg', el.i_rad), angle('raan_deg', el.raan_rad),
                    argp, nu)


def dv_reference_timeline_kms(goals: Sequence[Goal], r_km, v_kms,
                              mu: float = MU_EARTH_KM3_S2, *,
                              deadlines_s: Sequence[float] | None = None) -> float:
    """The textbook Δv of a timeline's changes in sequence (km/s): goal 1's reference
    (``orbit_sim.goals.dv_reference_kms``) from the initial state, plus goal 2's from goal
    1's ideal end orbit (``ideal_end_elements``), and so on. One goal: its reference.

    ``deadlines_s``: each goal's deadline in seconds from the start; a time-dependent
    goal's phasing is counted over the time from the previous deadline to its own.
    """
    el = elements_from_state(np.asarray(r_km, float), np.asarray(v_kms, float), mu)
    el = Elements(*(np.atleast_1d(np.asarray(x, float)) for x in el))
    total, before_s = 0.0, 0.0
    for j, goal in enumerate(goals):
        time_s = None if deadlines_s is None else float(deadlines_s[j]) - before_s
        total += float(np.asarray(dv_reference_from_elements(goal, el, mu, time_s=time_s)
                                  ).reshape(-1)[0])
        before_s += 0.0 if time_s is None else time_s
        el = ideal_end_elements(goal, el, time_s, mu)
    return total if math.isfinite(total) else math.nan


def phase_result(phase: Phase, r_km, v_kms, tolerance: float,
                 mu: float = MU_EARTH_KM3_S2) -> dict:
    """A phase's result at its deadline state (km, km/s): its goal, deadline slot, fitness
    and whether that is within ``tolerance`` (the ``--json`` ``phases`` entry)."""
    el = elements_from_state(np.asarray(r_km, float), np.asarray(v_kms, float), mu)
    fit = float(np.asarray(fitness(phase.goal, el)).reshape(-1)[0])
    return {'goal': phase.goal.name, 'deadline_slot': int(phase.deadline_slot),
            'fitness': fit, 'met': bool(fit <= tolerance)}
