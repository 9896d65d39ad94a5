"""The planner node's core, free of ROS: the settings in force, the mission and its slot
grid, the goal's two sources, the cycle.

``orbit_planner.ros.planner_node.PlannerNode`` declares the parameters, converts the
messages and publishes; ``NodeCore`` decides, on plain values, what it is handed:

* a parameter set (``check_set``, ``apply_set``): the settings it puts in force from the
  next plan, and what it retargets: a set of one of ``GOAL_KEYS`` retargets the goal and
  drops the rest of the timeline, a ``timeline`` set replaces the timeline, any other set
  keeps the goal in force; for a constellation the fleet's agreement stays the one source
  of the goal (``adopt``, once);
* the simulator's ``/mission`` (``take_mission``, a ``MissionInfo``-like object): a slot
  grid that disagrees with the planner's parameters is an ERROR (the parameters win), an
  engine or steering other than the planner's a WARN, and ``max_dv_mps`` caps the levels
  and the refined burns (``check_max_dv``: one WARN when they exceed it);
* the slot grid (``set_grid``: from ``/mission``, from the grid parameters, or from them
  and the bundled grid once ``mission_wait_s`` has passed without ``/mission``), on which
  it builds the ``OnboardCycle``, a timeline the grid cannot hold flying its goal alone; the
  states that came before it (``hold``, ``take_pending``); the tank reports
  (``measure_tank``).

What it says goes to its host (``CoreHost``: log lines, and ``Report``s for the log and
``/diagnostics``). Its decisions on single values are ``orbit_planner.node.decisions``';
the worker thread that flies the cycle is ``orbit_planner.node.worker``'s. No rclpy here.
"""
from __future__ import annotations

import math
import threading
from dataclasses import replace
from typing import Any, Callable, Mapping, Protocol

import numpy as np

from orbit_planner.fleet.assignment import UNASSIGNED
from orbit_planner.flight.thrust import dv_used_kms
from orbit_planner.node.decisions import (engine_mismatch, grid_from, grid_mismatch,
                                          grid_override_from, max_burn_kms, max_dv_warning)
from orbit_planner.node.params import PlannerSettings, settings_from
from orbit_planner.onboard.cycle import OnboardCycle
from orbit_planner.onboard.timeline import Timeline
from orbit_planner.search.evaluator import PlanEvaluator
from orbit_planner.search.profiles import describe
from orbit_planner.types import GAConfig, Level, Report, SlotGrid
from orbit_sim.goals import Goal

__all__ = ['GOAL_KEYS', 'CoreHost', 'NodeCore']

#: Parameters whose set is a goal set (it replaces the rest of the timeline).
GOAL_KEYS = frozenset({'goal'} | {f'{p}_{k}' for p in ('target', 'weight')
                                  for k in ('a_km', 'e', 'i_deg', 'raan_deg', 'argp_deg')})


class CoreHost(Protocol):
    """What a ``NodeCore`` asks of the node that hosts it."""

    configured: bool                  # its publishers exist: a Report can go on /diagnostics

    def publish(self, out: Any) -> None:
        """Send a ``Report``: logged at its level (WARN, ERROR) and put on /diagnostics."""

    def log_info(self, text: str) -> None: ...

    def log_warning(self, text: str) -> None: ...

    def log_error(self, text: str) -> None: ...


class NodeCore:
    """One planner node's state and decisions, on plain values (the module docstring).

    ``values`` are the node's parameters as declared; a bad or inconsistent one, a bad
    grid override or backend is a ValueError of one sentence, before anything runs.
    """

    def __init__(self, craft: str, values: Mapping[str, Any], host: CoreHost) -> None:
        settings = settings_from(values)
        self.craft, self.host = craft, host
        self.goal = settings.goal
        self.timeline = settings.timeline          # None: the goal alone (onboard.timeline)
        self.base_config = settings.ga_config
        self.propulsion = settings.propulsion
        self.cycle_config = settings.cycle_config
        # goal constellation: the fleet negotiates the plane first (orbit_planner.ros.fleet_link,
        # made at configure); settings.goal is target 0, standing in until then.
        self.constellation = settings.constellation
        self.fleet_options = dict(settings.fleet_options)
        self.fleet_target: int | None = None       # the agreed target, once planned for
        # Orders the two goal sources: a parameter set and the fleet's agreement.
        self.goal_lock = threading.Lock()
        # The slot grid comes from the simulator's /mission; these parameters, when set,
        # override it (and a disagreement is reported as an ERROR).
        self.grid_override = grid_override_from(values)
        self.mission_wait_s = float(values['mission_wait_s'])
        self.backend = self.cycle_config.backend
        # Fails now, with one sentence, for a bad grid override or backend.
        grid_from(self.grid_override)
        PlanEvaluator(np.array([7000.0, 0.0, 0.0]), np.array([0.0, 7.6, 0.0]), self.goal,
                      self.base_config, backend=self.backend)
        self.mission = None                        # /mission's MissionInfo, once received
        self.grid_errors: list[str] = []
        self.config_warnings: list[str] = []       # e.g. levels above the sim's max_dv_mps
        self._max_dv_checked: tuple | None = None  # (largest level, cap, max_dv_mps) warned
        self.reset()

    def reset(self) -> None:
        """The per-mission state: empty until the grid is known."""
        self.grid: SlotGrid | None = None
        self.cycle: OnboardCycle | None = None
        self._pending: list[tuple] = []            # states that arrived before the grid
        self._pending_since: float | None = None
        self._tank: tuple[int, float] | None = None   # (next slot, Δv used km/s) measured

    def describe(self) -> str:
        """The start-up line: the goal, the GA's settings, replanning and the propellant."""
        goal_text = (self.goal.name if self.constellation is None else
                     f'constellation ({self.constellation.describe()}; plane negotiated)')
        return (f'planning {self.craft} for goal {goal_text} ({describe(self.base_config)}), '
                f'replan {"on" if self.cycle_config.replan else "off"}, propellant '
                f'{self.propulsion.propellant_kg:g} kg = '
                f'{self.propulsion.dv_capacity_kms() * 1000:.0f} m/s')

    # ------------------------------------------------------------------ parameters
    def check_set(self, values: Mapping[str, Any]) -> None:
        """``settings_from``, and the constellation goal only from start-up (it negotiates once);
        a timeline within the slot grid once it is known."""
        s = settings_from(values)
        if s.timeline is not None and self.grid is not None:
            s.timeline.check_slots(self.grid.n_slots)
        if values.get('goal') == 'constellation' and self.constellation is None:
            raise ValueError('goal constellation can only be set at start-up (the fleet '
                             'negotiates the planes once)')

    def apply_set(self, changed: Mapping[str, Any], values: Mapping[str, Any]) -> None:
        """A run-time parameter set (``changed``, already checked; ``values``: every parameter
        after it): it takes effect at the next plan (the module docstring)."""
        s = settings_from(values)
        self.base_config, self.cycle_config = s.ga_config, s.cycle_config
        self.host.log_info(f'set {", ".join(f"{k}={v!r}" for k, v in changed.items())}: '
                           'takes effect at the next plan')
        with self.goal_lock:         # after or before an agreement, never in its middle
            goal = s.goal
            if GOAL_KEYS & set(changed):
                self.timeline = None   # a goal set replaces the rest of the timeline
            else:
                goal = None            # no goal set: the timeline (or goal) in force stays
                if 'timeline' in changed:
                    self._retarget_timeline(s)
            if values['goal'] == 'constellation':
                # The agreement is the one source of a constellation goal: before it (or
                # without a plane) the goal stays; settings.goal is only plane 0's stand-in.
                plane = self.fleet_target
                goal = (self.constellation.goal_of_target(plane)
                        if plane not in (None, UNASSIGNED) else None)
            self.retarget(goal)
        self.check_max_dv()

    def retarget(self, goal: Goal | None) -> None:
        """The one place the planner's goal changes: from the next slot on.

        Also hands the current GA and cycle settings to the cycle (``goal`` None:
        only those). Called after a parameter set (with the goal the parameters
        describe) and by the fleet's agreement (the agreed plane's goal).
        """
        if goal is not None:
            if goal != self.goal:
                self.host.log_info(f'{self.craft}: new goal {goal.name}, retargeting from the '
                                   'next slot')
            self.goal = goal
        if self.cycle is not None:
            self.cycle.retarget(goal, self.cycle_ga_config(), self.cycle_config)

    def _retarget_timeline(self, s: PlannerSettings) -> None:
        """A ``timeline`` set: the new phases from the next slot (empty: the goal alone)."""
        self.timeline = s.timeline
        if self.cycle is not None:
            self.cycle.retarget(timeline=s.timeline or Timeline.single(s.goal,
                                                                        self.grid.n_slots))

    def fleet_goal(self, fleet, k: int, r, v, stopped: Callable[[], bool]) -> bool:
        """Constellation (worker side): wait for ``fleet``'s agreement (its ``negotiate``, as
        ``orbit_planner.ros.fleet_link.FleetLink``'s), then plan for its target (``adopt``).

        False (slot k flies idle: zero commands, so a lockstep simulator does not wait)
        while the spacecraft has no target (plane, or plane and slot).
        """
        ag = fleet.negotiate(r, v, self.propulsion.dv_capacity_kms(), self.expected_fleet(),
                             time_s=self.time_left_s(self.grid.time_s(k)), should_stop=stopped)
        if ag is None and not stopped():
            self.host.publish(Report(k, Level.ERROR, 'the fleet did not agree within 60 s; '
                                     'flying idle and waiting for it again at the next slot'))
        elif ag is not None:
            self.adopt(ag.target_of(self.craft))
        return ag is not None and ag.target_of(self.craft) != UNASSIGNED

    def adopt(self, target: int) -> None:
        """The fleet's agreement, once: plan for the agreed ``target``'s goal (none for
        UNASSIGNED), ordered with parameter sets by the goal lock."""
        with self.goal_lock:
            if self.fleet_target is not None:
                return
            self.fleet_target = target
            if target != UNASSIGNED:
                self.retarget(self.constellation.goal_of_target(target))

    def cycle_ga_config(self) -> GAConfig:
        """The GA settings the cycle plans with: the tank's Δv budget and, once /mission says
        it, no command above the simulator's max_dv_mps (``decisions.max_burn_kms``)."""
        limit = self.mission.max_dv_mps if self.mission is not None else math.nan
        return replace(self.base_config,
                       dv_budget_kms=float(self.propulsion.dv_capacity_kms()),
                       max_burn_kms=max_burn_kms(limit, self.base_config.max_burn_kms))

    # ------------------------------------------------------------------ the mission
    def take_mission(self, info) -> SlotGrid | None:
        """The simulator's ``/mission``, checked (the module docstring); the grid to build the
        cycle on when there is none yet, else None."""
        self.mission = info
        if self.craft not in info.spacecraft:
            self.host.log_warning(f'the simulator does not fly {self.craft} '
                                  f'(it flies {", ".join(info.spacecraft)})')
        engine_warn = engine_mismatch(info.engines, self.craft, self.propulsion,
                                      info.steerings)
        if engine_warn and engine_warn not in self.config_warnings:
            self.config_warnings.append(engine_warn)
            self.host.publish(Report(-1, Level.WARN, engine_warn))
        diff = grid_mismatch(self.grid_override, info)
        if self.grid is not None and not diff:
            sim_grid = SlotGrid(info.start_time_s, info.slot_s, info.n_slots)
            if sim_grid != self.grid:
                diff = [f'grid {self.grid} (simulator: {sim_grid})']
        if diff:
            self.grid_error('slot grid disagrees with the simulator: ' + '; '.join(diff)
                            + '; using the planner\'s parameters')
        self.check_max_dv()
        return grid_from(self.grid_override, info) if self.grid is None else None

    def check_max_dv(self) -> None:
        """The simulator's max_dv_mps caps the levels and the refined burns (the cycle takes
        it at its next plan); one WARN when the levels or the refinement's own cap exceed it."""
        if self.mission is None:
            return
        if self.cycle is not None:
            self.cycle.retarget(ga_config=self.cycle_ga_config())
        cap = self.base_config.max_burn_kms if self.base_config.refine != 'none' else None
        key = (max(self.base_config.dv_levels_kms), cap, self.mission.max_dv_mps)
        text = max_dv_warning(self.base_config.dv_levels_kms, self.mission.max_dv_mps, cap)
        if text is None or key == self._max_dv_checked:
            return
        self._max_dv_checked = key
        self.config_warnings.append(text)
        if self.host.configured:                  # a set may come before configure
            self.host.publish(Report(-1, Level.WARN, text))
        else:
            self.host.log_warning(text)

    def grid_error(self, text: str) -> None:
        """A slot-grid (or ``/mission``) problem: kept in ``grid_errors``, logged, reported."""
        self.grid_errors.append(text)
        self.host.log_error(text)
        self.host.publish(Report(-1, Level.ERROR, text))

    def lockstep(self) -> bool:
        """The simulator holds its clock for the commands (``/mission``; False before it)."""
        return self.mission is not None and self.mission.lockstep

    def mission_overdue(self, now_s: float) -> bool:
        """No grid ``mission_wait_s`` (monotonic seconds) after the first state arrived."""
        return self.grid is None and self._pending_since is not None and \
            now_s - self._pending_since > self.mission_wait_s

    # ------------------------------------------------------------------ the cycle
    def set_grid(self, grid: SlotGrid, *, sim_now: Callable[[], float],
                 should_stop: Callable[[], bool],
                 on_progress: Callable[[Report], None]) -> OnboardCycle:
        """The slot grid is known: build the cycle (with the tank measured so far). A
        timeline the grid cannot hold (a deadline beyond it, a u target due before its end:
        ``Timeline.check_slots``) is an ERROR, and the goal is flown alone."""
        self.grid = grid
        if self.timeline is not None:
            try:
                self.timeline.check_slots(grid.n_slots)
            except ValueError as exc:
                self.grid_error(f'the timeline {self.timeline.describe()} does not fit the '
                                f'mission\'s {grid.n_slots} slots ({exc}); flying goal '
                                f'{self.goal.name} alone')
                self.timeline = None
        self.cycle = OnboardCycle(
            self.goal, self.cycle_ga_config(), grid, self.cycle_config, sim_now=sim_now,
            clock_holds=self.lockstep, should_stop=should_stop, on_progress=on_progress,
            timeline=self.timeline)
        if self._tank is not None:
            self.cycle.measure_used(*self._tank)
        return self.cycle

    @property
    def history(self) -> list[dict]:
        """The cycle's plans (none before the grid)."""
        return self.cycle.history if self.cycle else []

    @property
    def commanded(self) -> dict:
        """The cycle's commands by slot (none before the grid)."""
        return self.cycle.commanded if self.cycle else {}

    @property
    def plan(self):
        """The cycle's plan in force (None before the grid)."""
        return self.cycle.plan if self.cycle else None

    def hold(self, r_km, v_kms, t_s: float, now_s: float) -> None:
        """A state before the grid is known (the newest 200 are kept; ``now_s`` monotonic
        starts the ``mission_wait_s`` clock)."""
        if self._pending_since is None:
            self._pending_since = now_s
        self._pending = (self._pending + [(r_km, v_kms, t_s)])[-200:]

    def take_pending(self) -> list[tuple]:
        """The states held before the grid, oldest first; none are held after."""
        pending, self._pending = self._pending, []
        return pending

    def measure_tank(self, slot: int, propellant_left_kg: float) -> None:
        """The simulator's tank before ``slot``: the cycle's measured Δv used."""
        self._tank = (slot, dv_used_kms(self.propulsion, propellant_left_kg))
        if self.cycle is not None:
            self.cycle.measure_used(*self._tank)

    def time_left_s(self, t_s: float) -> float:
        """Sim seconds from ``t_s`` to the mission's end (the phased targets' epoch)."""
        return self.grid.time_s(self.grid.n_slots) - float(t_s)

    def expected_fleet(self) -> tuple[str, ...]:
        """The spacecraft the simulator flies (``/mission``): the fleet's members."""
        return self.mission.spacecraft if self.mission is not None else ()

    def goal_in_force(self) -> Goal:
        """The goal diagnostics name: a timeline's phase in force, else the goal."""
        cyc = self.cycle
        return cyc.goal if cyc is not None and cyc.report_phases else self.goal

    def warm_up(self) -> None:
        """Load or compile the GA kernels now, so the first slot is not late."""
        r, v = np.array([7000.0, 0.0, 0.0]), np.array([0.0, 7.6, 0.0])
        ev = PlanEvaluator(r, v, self.goal, replace(self.base_config, n_slots=2),
                           backend=self.backend)
        ev.evaluate(np.zeros((2, 2), dtype=np.int8))
        plan, start = np.zeros(2, dtype=np.int8), np.zeros(1, dtype=np.int64)
        rr, vv, ok = ev.prefix_states(plan)
        ev.evaluate_from(plan[None], start, rr[start], vv[start], ok[start])
