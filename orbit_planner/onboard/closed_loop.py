"""The ROS-free closed loop: a ``MissionSim`` flown by one ``OnboardCycle`` per spacecraft.

The same cycle the planner node hosts, driven in lockstep without ROS: campaigns,
the bench and the tests that compare the two hosts use it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from orbit_planner.onboard.cycle import OnboardCycle
from orbit_planner.types import Command, CycleConfig, Level, Report, SlotGrid
from orbit_planner.types import GAConfig
from orbit_sim.goals import Goal
from orbit_planner.flight.thrust import dv_used_kms

__all__ = ['ClosedLoopResult', 'NavRecord', 'fly_closed_loop', 'cycles_for',
           'reported_dv_used_kms']


def reported_dv_used_kms(sc) -> float:
    """The Δv a ``SpacecraftState``'s tank has given, as the planner node learns it: from
    the propellant left the simulator reports on /diagnostics (to the gram, as it prints
    it), with the tank's dry mass and Isp (``planner_core.dv_used_kms``)."""
    return dv_used_kms(sc.spec.propulsion, float(f'{sc.propellant_left_kg:.3f}'))


@dataclass
class ClosedLoopResult:
    """What one ROS-free mission produced: commands per spacecraft and every report; with
    navigation, every estimate beside the truth at its time (``NavRecord``)."""

    commands: dict[str, dict[int, NDArray[np.float64]]]
    reports: dict[str, list[Report]]
    rejected: dict[str, list[str]]
    navigation: dict[str, list['NavRecord']] = field(default_factory=dict)


@dataclass(frozen=True)
class NavRecord:
    """A navigation estimate and the truth then: sim time (s), the error (estimate − truth)
    in position (km) and velocity (km/s) ``(6,)``, the estimate's covariance ``(6, 6)``, its
    thrust scale, and the slot when it is a slot's estimate (else None)."""

    t_s: float
    error: NDArray[np.float64]
    cov: NDArray[np.float64]
    thrust_scale: float
    slot: int | None


def fly_closed_loop(sim, cycles: Mapping[str, OnboardCycle], *, state_period_s: float = 60.0,
                    navigators: Mapping | None = None, calibrate: bool = True
                    ) -> ClosedLoopResult:
    """Fly ``sim`` (a fresh ``MissionSim``) to its end with one cycle per spacecraft, lockstep.

    At each slot time every cycle gets its spacecraft's state and its commands are
    submitted before the slot is applied; after it, the propellant left (as the simulator
    node reports it) is the cycle's measured Δv used. The truth is advanced in steps of
    ``state_period_s`` between slots, as the simulator node does (it publishes a state at
    each), so both hosts take the same truth steps. The state is the truth's, or with
    ``navigators`` (name → an ``orbit_nav.navigator.Navigator``, duck-typed: the planner
    never imports the navigation) its estimate: the truth also stops at every GNSS fix,
    each fix goes to its navigator, a cycle plans from its slot estimate and its
    covariance, and with ``calibrate`` flies the estimated thrust scale.
    """
    if set(cycles) - set(sim.names):
        raise ValueError(f'cycles for unknown spacecraft {sorted(set(cycles) - set(sim.names))}')
    if not (math.isfinite(state_period_s) and state_period_s > 0):
        raise ValueError('state_period_s must be a positive number of seconds')
    navs = dict(navigators or {})
    out = ClosedLoopResult({n: {} for n in cycles}, {n: [] for n in cycles},
                           {n: [] for n in cycles}, {n: [] for n in navs})
    next_state_t = sim.t_s
    while True:
        next_state_t, at_slot = _advance(sim, next_state_t, state_period_s, navs, out)
        if not at_slot:
            _end_of_mission(sim, cycles, out.reports)
            return out
        k = sim.next_slot
        for name, cyc in cycles.items():
            if not getattr(sim.craft[name], 'lost', False):
                _fly_slot(sim, name, cyc, k, navs.get(name), out, calibrate)
        sim.apply_slot()
        for name, cyc in cycles.items():
            cyc.measure_used(sim.next_slot, reported_dv_used_kms(sim.craft[name]))


def _advance(sim, next_state_t: float, state_period_s: float, navs: dict, out):
    """The truth to the next slot time as the node's step loop takes it (states, fixes);
    (the next state time, True at a slot, False at the mission's end)."""
    while True:
        # The node's loop stops at fix times too (its receivers publish them), with a
        # navigator or not: the same truth steps.
        t_next = min(next_state_t, sim.next_slot_time, sim.end_time_s,
                     getattr(sim, 'next_fix_time', math.inf))
        if t_next > sim.t_s + 1e-9:
            sim.advance_to(t_next)
        if abs(sim.t_s - next_state_t) < 1e-9:
            next_state_t += state_period_s
        if hasattr(sim, 'fixes_now'):
            for name, fix in sim.fixes_now():
                if name in navs and fix is not None:     # None: no fix (an outage)
                    _record(sim, name, navs[name].fix(fix), out)
        if sim.next_slot < sim.n_slots and abs(sim.t_s - sim.next_slot_time) < 1e-9:
            return next_state_t, True
        if sim.t_s >= sim.end_time_s - 1e-9:
            return next_state_t, False


def _record(sim, name: str, estimates, out) -> list:
    """Each estimate beside the truth now (estimates come at the current time)."""
    sc = sim.craft[name]
    truth = np.concatenate([sc.r_km, sc.v_kms])
    for est in estimates:
        out.navigation[name].append(NavRecord(
            est.t_s, np.concatenate([est.r_km, est.v_kms]) - truth, est.cov,
            est.thrust_scale, est.slot))
    return list(estimates)


def _fly_slot(sim, name: str, cyc: OnboardCycle, k: int, nav, out, calibrate: bool) -> None:
    """One cycle's outputs for slot k, from the truth or the navigator's slot estimate."""
    sc = sim.craft[name]
    r, v, cov = sc.r_km.copy(), sc.v_kms.copy(), None
    if nav is not None:
        _record(sim, name, nav.clock(sim.t_s), out)
        est = nav.slot_estimates.get(k)
        if est is None:                # no fix yet: no state to plan from; the slot flies idle
            _no_estimate(sim, name, cyc, k, nav, out)
            return
        r, v, cov = est.r_km, est.v_kms, est.cov.copy()
        cov[:3, 3:] = cov[3:, :3] = 0.0     # as nav_msgs/Odometry carries it to a ROS planner
        if calibrate:
            cyc.calibrate(est.thrust_scale)
    outputs = cyc.handle_slot(k, r, v) if cov is None else cyc.handle_slot(k, r, v, cov)
    for item in outputs:
        if isinstance(item, Command):
            out.commands[name][item.slot] = item.dv_kms
            if nav is not None:
                nav.command(item.slot, item.dv_kms)
            try:
                sim.submit_command(name, item.dv_kms, item.t_s, 'eci')
            except ValueError as exc:     # CommandRejected: counted by the sim
                out.rejected[name].append(str(exc))
        elif isinstance(item, Report):
            out.reports[name].append(item)


def _no_estimate(sim, name: str, cyc: OnboardCycle, k: int, nav, out) -> None:
    """A slot without a navigation estimate (no fix yet): zero commands for it (and the
    next, so a lockstep simulator does not wait), one WARN."""
    out.reports[name].append(Report(k, Level.WARN, f'slot {k}: no navigation estimate yet '
                                    '(no GNSS fix): flying it idle'))
    for j in (k, k + 1):
        if j < cyc.grid.n_slots and j not in cyc.commanded:
            cyc.commanded[j] = np.zeros(3)
            nav.command(j, np.zeros(3))
            sim.submit_command(name, np.zeros(3), cyc.grid.time_s(j), 'eci')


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

