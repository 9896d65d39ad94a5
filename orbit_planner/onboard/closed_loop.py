"""The ROS-free closed loop: a ``MissionSim`` flown by one ``OnboardCycle`` per spacecraft.

The same cycle the planner node hosts, driven in lockstep without ROS: campaigns,
the bench and the tests that compare the two hosts use it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from orbit_planner.onboard.cycle import OnboardCycle
from orbit_planner.types import Command, CycleConfig, Report, SlotGrid
from orbit_planner.types import GAConfig
from orbit_sim.goals import Goal
from orbit_planner.flight.thrust import dv_used_kms

__all__ = ['ClosedLoopResult', 'fly_closed_loop', 'cycles_for', 'reported_dv_used_kms']


def reported_dv_used_kms(sc) -> float:
    """The Δv a ``SpacecraftState``'s tank has given, as the planner node learns it: from
    the propellant left the simulator reports on /diagnostics (to the gram, as it prints
    it), with the tank's dry mass and Isp (``planner_core.dv_used_kms``)."""
    return dv_used_kms(sc.spec.propulsion, float(f'{sc.propellant_left_kg:.3f}'))


@dataclass
class ClosedLoopResult:
    """What one ROS-free mission produced: commands per spacecraft and every report."""

    commands: dict[str, dict[int, NDArray[np.float64]]]
    reports: dict[str, list[Report]]
    rejected: dict[str, list[str]]


def fly_closed_loop(sim, cycles: Mapping[str, OnboardCycle], *,
                    state_period_s: float = 60.0) -> ClosedLoopResult:
    """Fly ``sim`` (a fresh ``MissionSim``) to its end with one cycle per spacecraft, lockstep.

    At each slot time every cycle gets its spacecraft's true state and its
    commands are submitted before the slot is applied; after it, the propellant
    left (as the simulator node reports it) is the cycle's measured Δv used. The truth is advanced
    in steps of ``state_period_s`` between slots, as the simulator node does
    (it publishes a state at each), so both hosts take the same truth steps.
    """
    if set(cycles) - set(sim.names):
        raise ValueError(f'cycles for unknown spacecraft {sorted(set(cycles) - set(sim.names))}')
    if not (math.isfinite(state_period_s) and state_period_s > 0):
        raise ValueError('state_period_s must be a positive number of seconds')
    commands = {n: {} for n in cycles}
    reports = {n: [] for n in cycles}
    rejected = {n: [] for n in cycles}
    next_state_t = sim.t_s
    while True:
        # Advance the truth as the node's step loop does: to the next state or slot time.
        while True:
            t_next = min(next_state_t, sim.next_slot_time, sim.end_time_s)
            if t_next > sim.t_s + 1e-9:
                sim.advance_to(t_next)
            if abs(sim.t_s - next_state_t) < 1e-9:
                next_state_t += state_period_s
            if sim.next_slot < sim.n_slots and abs(sim.t_s - sim.next_slot_time) < 1e-9:
                break
            if sim.t_s >= sim.end_time_s - 1e-9:
                _end_of_mission(sim, cycles, reports)
                return ClosedLoopResult(commands, reports, rejected)
        k = sim.next_slot
        for name, cyc in cycles.items():
            sc = sim.craft[name]
            if getattr(sc, 'lost', False):
                continue
            for out in cyc.handle_slot(k, sc.r_km.copy(), sc.v_kms.copy()):
                if isinstance(out, Command):
                    commands[name][out.slot] = out.dv_kms
                    try:
                        sim.submit_command(name, out.dv_kms, out.t_s, 'eci')
                    except ValueError as exc:     # CommandRejected: counted by the sim
                        rejected[name].append(str(exc))
                elif isinstance(out, Report):
                    reports[name].append(out)
        sim.apply_slot()
        for name, cyc in cycles.items():
            cyc.measure_used(sim.next_slot, reported_dv_used_kms(sim.craft[name]))


def _end_of_mission(sim, cycles: Mapping[str, OnboardCycle], reports: dict) -> None:
    """The phases due at the mission's end, scored on each spacecraft's final true state."""
    for name, cyc in cycles.items():
        sc = sim.craft[name]
        if not getattr(sc, 'lost', False):
            reports[name] += list(cyc.phase_reports(sim.n_slots, sc.r_km.copy(),
                                                    sc.v_kms.copy()))


def cycles_for(names: Sequence[str], goal: Goal, ga_config: GAConfig, grid: SlotGrid,
               config: CycleConfig, *, timeline=None) -> dict[str, OnboardCycle]:
    """One cycle per spacecraft with the same settings (lockstep, no sim-time stops);
    ``timeline``: the same ``orbit_planner.onboard.timeline.Timeline`` for each, if given."""
    return {n: OnboardCycle(goal, ga_config, grid, config, timeline=timeline) for n in names}

