"""``orbit_planner``: the onboard GA planner for one spacecraft, run in its namespace.

A thin adapter over ``orbit_planner.onboard.cycle.OnboardCycle`` (the cycle itself:
predict, replan, command one slot ahead, skip stale slots, never command an
infeasible plan). This node declares the parameters, learns the slot grid
from the simulator's latched ``/mission``, converts messages, runs the cycle
in a worker thread (so the node keeps serving its subscriptions, parameters
and shutdown) and publishes what the cycle returns: ``dv_command``
(geometry_msgs/Vector3Stamped), ``plan`` (trajectory_msgs/MultiDOFJointTrajectory,
latched) and ``/diagnostics``.

A managed node: ``autostart`` (default) configures and activates it at once;
deactivating it is the autonomy-off switch. ``~/replan`` (std_srvs/Trigger)
replans now, served as a coroutine in its own callback group: the worker plans
while the coroutine gives the executor back at every wake-up. The group is what lets
the executor go on, single-threaded as it is: rclpy runs one callback of a mutually
exclusive group at a time, and an awaiting coroutine still counts, so in the node's
default group it would hold the state subscription and the fleet timer until the answer
(test_planner_ros's replan-during-the-negotiation test fails without it). Parameters come
from ``orbit_planner.node.params``: bad or inconsistent sets are refused with the
reason, and those that may change take effect at the next plan (a new goal
retargets the spacecraft from the next slot). The simulator's ``/diagnostics``
(its tank) is the Δv budget once it reports; ``/mission``'s ``max_dv_mps`` is
checked against the largest impulse level (one WARN). The ROS-free decisions
are in ``orbit_planner.node.decisions``.
"""
from __future__ import annotations

import math
import sys
import threading
import time
import types
from dataclasses import replace

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from orbit_planner.onboard.cycle import OnboardCycle
from orbit_planner.types import Command, Level, PlanOut, Report, SlotGrid
from orbit_planner.fleet.assignment import UNASSIGNED
from orbit_planner.ros.fleet_link import FleetLink
from orbit_planner.search.evaluator import PlanEvaluator
from orbit_planner.types import GAConfig
from orbit_sim.goals import Goal
from orbit_planner.node.decisions import engine_mismatch
from orbit_planner.node.params import PLANNER_PARAMS, planner_specs, settings_from
from orbit_planner.flight.thrust import dv_used_kms
from orbit_planner.node.decisions import grid_from, grid_mismatch, max_burn_kms, max_dv_warning, sim_tank_report
from orbit_planner.search.profiles import describe
from orbit_planner.refine.solve import one_blas_thread_for_process
from orbit_planner.node.worker import PlannerWorker
from orbit_sim.ros import conversions as conv
from orbit_sim.ros import interface as iface
from orbit_sim.ros.node_main import GIL_SWITCH_INTERVAL_S, run_node
from orbit_sim.ros.node_params import declare, default_sim_time, guard, merged_values

#: Parameters whose set is a goal set (it replaces the rest of the timeline).
_GOAL_KEYS = frozenset({'goal'} | {f'{p}_{k}' for p in ('target', 'weight')
                                   for k in ('a_km', 'e', 'i_deg', 'raan_deg', 'argp_deg')})
_LEVELS = {Level.OK: DiagnosticStatus.OK, Level.WARN: DiagnosticStatus.WARN,
           Level.ERROR: DiagnosticStatus.ERROR}


@types.coroutine
def _next_wake():
    """Give the executor back until it wakes again (a timer, a message, the worker's guard)."""
    yield


class PlannerNode(LifecycleNode):
    """Plans and commands one spacecraft's slots: a managed (lifecycle) node.

    Parameters are declared in ``__init__`` (from ``orbit_planner.node.params``); with
    ``autostart`` (default) the node configures and activates itself, so
    ``ros2 run`` just works. Configure creates the topics, ``~/replan`` and the GA
    worker; deactivate is the operator's autonomy-off switch (no commands, the
    running GA stops); activate again replans from the next slot.
    """

    def __init__(self, **kwargs) -> None:
        super().__init__('orbit_planner', **kwargs)
        default_sim_time(self)
        first = declare(self, PLANNER_PARAMS[:1])
        ns = self.get_namespace().strip('/')
        self.craft = str(first['spacecraft'] or (ns.split('/')[-1] if ns else ''))
        if not self.craft:
            raise ValueError('orbit_planner needs a namespace (-r __ns:=/sat1) or the '
                             'spacecraft parameter')
        self.specs = planner_specs(self.craft)
        values = {**first, **declare(self, self.specs[1:])}
        settings = settings_from(values)
        self.goal = settings.goal
        self.timeline = settings.timeline          # None: the goal alone (orbit_planner.onboard.timeline)
        self.base_config = settings.ga_config
        self.propulsion = settings.propulsion
        self.cycle_config = settings.cycle_config
        # goal constellation: the fleet negotiates the plane first (orbit_planner.ros.fleet_link,
        # made at configure); settings.goal is target 0, standing in until then.
        self.constellation = settings.constellation
        self.fleet_options = dict(settings.fleet_options)
        self.fleet: FleetLink | None = None
        self._fleet_target: int | None = None       # the agreed target, once planned for
        # Orders the two goal sources: a parameter set and the fleet's agreement.
        self._goal_lock = threading.Lock()
        # The slot grid comes from the simulator's /mission; these parameters, when set,
        # override it (and a disagreement is reported as an ERROR).
        grid_params = {'mission_start_s': values['mission_start_s'],
                       'slot_s': values['slot_s'], 'n_slots': float(values['n_slots'])}
        self.grid_override = {k: v for k, v in grid_params.items()
                              if not (math.isnan(v) or (k == 'n_slots' and v == 0))}
        self.mission_wait_s = float(values['mission_wait_s'])
        self.backend = self.cycle_config.backend
        # Fails now, with one sentence, for a bad grid override or backend.
        grid_from(self.grid_override)
        PlanEvaluator(np.array([7000.0, 0.0, 0.0]), np.array([0.0, 7.6, 0.0]), self.goal,
                      self.base_config, backend=self.backend)
        guard(self, self.specs, consistent=self._consistent, applied=self._on_parameters_set)

        self.mission: iface.MissionInfo | None = None
        self.grid: SlotGrid | None = None
        self.cycle: OnboardCycle | None = None
        self.grid_errors: list[str] = []
        self.config_warnings: list[str] = []       # e.g. levels above the sim's max_dv_mps
        self._max_dv_checked: tuple | None = None  # (largest level, max_dv_mps) warned about
        self.active = False
        self.active_lock = threading.Lock()
        self._latest_state: tuple | None = None   # (r_km, v_kms, t_s): for ~/replan
        self.worker: PlannerWorker | None = None  # this configuration's (orbit_planner.node)
        self._entities: list = []
        self._reset()
        goal_text = (self.goal.name if self.constellation is None else
                     f'constellation ({self.constellation.describe()}; plane negotiated)')
        self.get_logger().info(f'planning {self.craft} for goal {goal_text} ('
                               f'{describe(self.base_config)}), replan '
                               f'{"on" if self.cycle_config.replan else "off"}, propellant '
                               f'{self.propulsion.propellant_kg:g} kg = '
                               f'{self.propulsion.dv_capacity_kms() * 1000:.0f} m/s')
        if values['autostart']:
            self.trigger_configure()
            self.trigger_activate()

    def _reset(self) -> None:
        """The per-mission state: empty until the grid is known."""
        self.grid, self.cycle = None, None
        self._pending: list[tuple] = []           # states that arrived before the grid
        self._pending_since: float | None = None
        self._tank: tuple[int, float] | None = None   # (next slot, Δv used km/s) measured
        self._last_progress = 0.0

    # ------------------------------------------------------------------ lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Topics, ~/replan and the GA worker (the plan is latched for late joiners)."""
        self._reset()
        self.plan_pub = self.create_lifecycle_publisher(MultiDOFJointTrajectory, iface.PLAN,
                                                        iface.PLAN_QOS)
        self.cmd_pub = self.create_lifecycle_publisher(Vector3Stamped, iface.COMMAND,
                                                       iface.COMMAND_QOS)
        # Diagnostics stay on while inactive: they say that autonomy is off.
        self.diag_pub = self.create_publisher(DiagnosticArray, iface.DIAGNOSTICS_TOPIC,
                                              iface.STATE_QOS)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._wake = self.create_guard_condition(lambda: None)   # a ~/replan is answered
        self._entities = [
            # Before the state: the tank after slot k-1 is taken before slot k's state.
            self.create_subscription(DiagnosticArray, iface.DIAGNOSTICS_TOPIC,
                                     self._on_diagnostics, iface.STATE_QOS),
            self.create_subscription(Odometry, iface.STATE, self._on_state, iface.STATE_QOS),
            self.create_subscription(DiagnosticStatus, iface.MISSION_TOPIC, self._on_mission,
                                     iface.MISSION_QOS),
            self.create_timer(0.1, self._check_mission_wait, clock=steady),
            self.create_service(Trigger, '~/replan', self._on_replan,
                                callback_group=MutuallyExclusiveCallbackGroup()),
            self._wake]
        if self.constellation is not None and self.fleet is None:   # kept across cleanup
            self.fleet = FleetLink(self, self.craft, self.constellation, **self.fleet_options)
        self.worker = PlannerWorker(self, name=f'ga-{self.craft}')
        if len(self.grid_override) == 3:          # fully given: no need to wait for /mission
            self._set_grid(grid_from(self.grid_override))
        self.worker.start()
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        with self.active_lock:
            self.active = True
        self.get_logger().info(f'{self.craft}: autonomy on (planning from the next slot)')
        result = super().on_activate(state)
        self._publish_diag(Report(-1, Level.OK, 'active: autonomy on'))
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        with self.active_lock:
            self.active = False                   # the worker sends nothing from now on
        self.get_logger().warning(f'{self.craft}: autonomy off (no commands until activated)')
        self._publish_diag(Report(-1, Level.WARN, 'inactive: autonomy off, no commands'))
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._teardown()
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        with self.active_lock:
            self.active = False
        self._teardown()
        return super().on_shutdown(state)

    def _teardown(self) -> None:
        """Stop the worker and destroy what configure created."""
        self._stop_worker()
        for e in self._entities:
            kind = type(e).__name__
            {'Subscription': self.destroy_subscription, 'Timer': self.destroy_timer,
             'Service': self.destroy_service,
             'GuardCondition': self.destroy_guard_condition}[kind](e)
        self._entities = []
        for pub in ('plan_pub', 'cmd_pub'):
            if hasattr(self, pub):
                self.destroy_lifecycle_publisher(getattr(self, pub))
                delattr(self, pub)
        if hasattr(self, 'diag_pub'):
            self.destroy_publisher(self.diag_pub)
            del self.diag_pub
        self._reset()

    # ------------------------------------------------------------------ parameters
    def _consistent(self, values: dict) -> None:
        """``settings_from``, and the constellation goal only from start-up (it negotiates once);
        a timeline within the slot grid once it is known."""
        s = settings_from(values)
        if s.timeline is not None and self.grid is not None:
            s.timeline.check_slots(self.grid.n_slots)
        if values.get('goal') == 'constellation' and self.constellation is None:
            raise ValueError('goal constellation can only be set at start-up (the fleet '
                             'negotiates the planes once)')

    def _on_parameters_set(self, changed: dict) -> None:
        """Run-time parameter changes (already checked): they take effect at the next plan."""
        values = merged_values(self, self.specs)
        s = settings_from(values)
        self.base_config, self.cycle_config = s.ga_config, s.cycle_config
        self.get_logger().info(f'set {", ".join(f"{k}={v!r}" for k, v in changed.items())}: '
                               'takes effect at the next plan')
        with self._goal_lock:        # after or before an agreement, never in its middle
            goal = s.goal
            if _GOAL_KEYS & set(changed):
                self.timeline = None   # a goal set replaces the rest of the timeline
            else:
                goal = None            # no goal set: the timeline (or goal) in force stays
                if 'timeline' in changed:
                    self._retarget_timeline(s)
            if values['goal'] == 'constellation':
                # The agreement is the one source of a constellation goal: before it (or
                # without a plane) the goal stays; settings.goal is only plane 0's stand-in.
                plane = self._fleet_target
                goal = (self.constellation.goal_of_target(plane)
                        if plane not in (None, UNASSIGNED) else None)
            self.retarget(goal)
        self._check_max_dv()

    def retarget(self, goal: Goal | None) -> None:
        """The one place the planner's goal changes: from the next slot on.

        Also hands the current GA and cycle settings to the cycle (``goal`` None:
        only those). Called after a parameter set (with the goal the parameters
        describe) and by the fleet's agreement (the agreed plane's goal).
        """
        if goal is not None:
            if goal != self.goal:
                self.get_logger().info(f'{self.craft}: new goal {goal.name}, retargeting '
                                       'from the next slot')
            self.goal = goal
        if self.cycle is not None:
            self.cycle.retarget(goal, self._cycle_ga_config(), self.cycle_config)

    def _retarget_timeline(self, s) -> None:
        """A ``timeline`` set: the new phases from the next slot (empty: the goal alone)."""
        self.timeline = s.timeline
        if self.cycle is not None:
            from orbit_planner.onboard.timeline import Timeline
            self.cycle.retarget(timeline=s.timeline or Timeline.single(s.goal,
                                                                        self.grid.n_slots))

    def _cycle_ga_config(self) -> GAConfig:
        """The GA settings the cycle plans with: the tank's Δv budget and, once /mission says
        it, no command above the simulator's max_dv_mps (``planner_core.max_burn_kms``)."""
        limit = self.mission.max_dv_mps if self.mission is not None else math.nan
        return replace(self.base_config,
                       dv_budget_kms=float(self.propulsion.dv_capacity_kms()),
                       max_burn_kms=max_burn_kms(limit, self.base_config.max_burn_kms))

    # ------------------------------------------------------------------ the slot grid
    def _set_grid(self, grid: SlotGrid) -> None:
        """The slot grid is known: build the cycle. A timeline the grid cannot hold (a
        deadline beyond it, a u target due before its end: ``Timeline.check_slots``) is an
        ERROR, and the goal is flown alone."""
        self.grid = grid
        if self.timeline is not None:
            try:
                self.timeline.check_slots(grid.n_slots)
            except ValueError as exc:
                self._grid_error(f'the timeline {self.timeline.describe()} does not fit the '
                                 f'mission\'s {grid.n_slots} slots ({exc}); flying goal '
                                 f'{self.goal.name} alone')
                self.timeline = None
        worker = self.worker
        lockstep = (lambda: self.mission is not None and self.mission.lockstep)
        self.cycle = OnboardCycle(
            self.goal, self._cycle_ga_config(), grid, self.cycle_config, sim_now=self._sim_now,
            clock_holds=lockstep,
            should_stop=lambda: worker.stop.is_set() or not self.active,
            on_progress=self._on_progress, timeline=self.timeline)
        worker.attach(self.cycle, grid, lockstep)
        if self._tank is not None:
            self.cycle.measure_used(*self._tank)
        pending, self._pending = self._pending, []
        for r, v, t in pending:
            self._route(r, v, t)

    def _on_mission(self, msg: DiagnosticStatus) -> None:
        try:
            info = iface.msg_to_mission(msg)
        except ValueError as exc:
            self._grid_error(f'ignored the mission description: {exc}')
            return
        self.mission = info
        if self.craft not in info.spacecraft:
            self.get_logger().warning(f'the simulator does not fly {self.craft} '
                                      f'(it flies {", ".join(info.spacecraft)})')
        engine_warn = engine_mismatch(info.engines, self.craft, self.propulsion,
                                      info.steerings)
        if engine_warn and engine_warn not in self.config_warnings:   # node.decisions
            self.config_warnings.append(engine_warn)
            self.get_logger().warning(engine_warn)
            self._publish_diag(Report(-1, Level.WARN, engine_warn))
        diff = grid_mismatch(self.grid_override, info)
        if self.grid is not None and not diff:
            sim_grid = SlotGrid(info.start_time_s, info.slot_s, info.n_slots)
            if sim_grid != self.grid:
                diff = [f'grid {self.grid} (simulator: {sim_grid})']
        if diff:
            self._grid_error('slot grid disagrees with the simulator: ' + '; '.join(diff)
                             + '; using the planner\'s parameters')
        self._check_max_dv()
        if self.grid is None:
            self._set_grid(grid_from(self.grid_override, info))

    def _check_max_dv(self) -> None:
        """The simulator's max_dv_mps caps the levels and the refined burns (the cycle takes
        it at its next plan); one WARN when the levels or the refinement's own cap exceed it."""
        if self.mission is None:
            return
        if self.cycle is not None:
            self.cycle.retarget(ga_config=self._cycle_ga_config())
        cap = self.base_config.max_burn_kms if self.base_config.refine != 'none' else None
        key = (max(self.base_config.dv_levels_kms), cap, self.mission.max_dv_mps)
        text = max_dv_warning(self.base_config.dv_levels_kms, self.mission.max_dv_mps, cap)
        if text is None or key == self._max_dv_checked:
            return
        self._max_dv_checked = key
        self.config_warnings.append(text)
        self.get_logger().warning(text)
        if hasattr(self, 'diag_pub'):              # configured (a set may come before)
            self._publish_diag(Report(-1, Level.WARN, text))

    def _check_mission_wait(self) -> None:
        """No /mission within mission_wait_s of the first state: fall back, with a warning."""
        if self.grid is None and self._pending_since is not None and \
                time.monotonic() - self._pending_since > self.mission_wait_s:
            grid = grid_from(self.grid_override)
            self.get_logger().warning(f'no mission description on {iface.MISSION_TOPIC} within '
                                      f'{self.mission_wait_s:g} s; using the slot grid {grid}')
            self._set_grid(grid)

    def _grid_error(self, text: str) -> None:
        self.grid_errors.append(text)
        self.get_logger().error(text)
        self._publish(Report(-1, Level.ERROR, text))

    # ------------------------------------------------------------------ input
    def _on_diagnostics(self, arr: DiagnosticArray) -> None:
        """The simulator's tank report for this spacecraft: the cycle's measured Δv used."""
        for st in arr.status:
            try:
                tank = sim_tank_report(self.craft, st.name,
                                       {kv.key: kv.value for kv in st.values})
            except ValueError as exc:
                self.get_logger().warning(f'ignored a tank report: {exc}', once=True)
                continue
            if tank is not None:
                self._tank = (tank[0], dv_used_kms(self.propulsion, tank[1]))
                if self.cycle is not None:
                    self.cycle.measure_used(*self._tank)

    def _on_state(self, msg: Odometry) -> None:
        try:
            r, v, t = conv.odometry_to_state(msg)
        except ValueError as exc:
            self.get_logger().error(f'ignored state: {exc}.')
            return
        if not conv.finite(r, v, [t]):
            self.get_logger().error('ignored a non-finite state.')
            return
        if self.grid is None:
            if self._pending_since is None:
                self._pending_since = time.monotonic()
            self._pending = (self._pending + [(r, v, t)])[-200:]
            return
        self._route(r, v, t)

    # ------------------------------------------------------------------ the worker's host
    @property
    def history(self) -> list[dict]:
        return self.cycle.history if self.cycle else []

    @property
    def commanded(self) -> dict:
        return self.cycle.commanded if self.cycle else {}

    @property
    def plan(self):
        return self.cycle.plan if self.cycle else None

    @property
    def ready(self) -> bool:
        """The worker has its GA kernels loaded."""
        return self.worker is not None and self.worker.ready

    @property
    def busy(self) -> bool:
        """The worker is in a job (planning, negotiating)."""
        return self.worker is not None and self.worker.busy

    def _route(self, r, v, t) -> None:
        """A measured state (executor side): kept for ~/replan; its slot to the worker once,
        if active (and, with a fleet, the negotiation started while the kernels warm up)."""
        self._latest_state = (r, v, t)
        if self.worker is None:
            return
        k = self.worker.route(r, v, t, active=self.active)
        if k is not None and self.fleet is not None:
            self.fleet.start(r, v, self.propulsion.dv_capacity_kms(), self._fleet_expected(),
                             time_s=self._time_left_s(t))

    def publish(self, out) -> None:
        self._publish(out)

    def log_warning(self, text: str) -> None:
        self.get_logger().warning(text)

    def log_error(self, text: str) -> None:
        self.get_logger().error(text)

    def replan_done(self) -> None:
        self._wake.trigger()              # the executor resumes ~/replan's coroutine

    def warm_up(self) -> None:
        """Load or compile the GA kernels now, so the first slot is not late."""
        r, v = np.array([7000.0, 0.0, 0.0]), np.array([0.0, 7.6, 0.0])
        ev = PlanEvaluator(r, v, self.goal, replace(self.base_config, n_slots=2),
                           backend=self.backend)
        ev.evaluate(np.zeros((2, 2), dtype=np.int8))
        plan, start = np.zeros(2, dtype=np.int8), np.zeros(1, dtype=np.int64)
        rr, vv, ok = ev.prefix_states(plan)
        ev.evaluate_from(plan[None], start, rr[start], vv[start], ok[start])

    def _time_left_s(self, t_s: float) -> float:
        """Sim seconds from ``t_s`` to the mission's end (the phased targets' epoch)."""
        return self.grid.time_s(self.grid.n_slots) - float(t_s)

    def _fleet_expected(self) -> tuple[str, ...]:
        return self.mission.spacecraft if self.mission is not None else ()

    def fleet_goal(self, k: int, r, v, stopped) -> bool:
        """Constellation (worker side): wait for the agreement, then plan for its target.

        False (slot k flies idle: zero commands, so a lockstep simulator does not wait)
        while the spacecraft has no target (plane, or plane and slot); True without a fleet.
        """
        if self.fleet is None:
            return True
        ag = self.fleet.negotiate(r, v, self.propulsion.dv_capacity_kms(),
                                  self._fleet_expected(),
                                  time_s=self._time_left_s(self.grid.time_s(k)),
                                  should_stop=stopped)
        if ag is None and not stopped():
            self._publish(Report(k, Level.ERROR, 'the fleet did not agree within 60 s; '
                                 'flying idle and waiting for it again at the next slot'))
        elif ag is not None:
            self._adopt(ag)
        return ag is not None and ag.target_of(self.craft) != UNASSIGNED

    def _adopt(self, ag) -> None:
        """Once: plan for the agreed target (ordered with parameter sets by the goal lock)."""
        with self._goal_lock:
            if self._fleet_target is not None:
                return
            self._fleet_target = ag.target_of(self.craft)
            if self._fleet_target != UNASSIGNED:
                self.retarget(self.constellation.goal_of_target(self._fleet_target))

    # ------------------------------------------------------------------ ~/replan
    async def _on_replan(self, _request: Trigger.Request, response: Trigger.Response
                         ) -> Trigger.Response:
        """``~/replan`` (std_srvs/Trigger): replan now from the latest state; answer the fitness.

        A coroutine in its own callback group: the worker plans (one GA run, at most
        plan_deadline_s of wall time) while this awaits the worker's guard condition
        without holding the executor or the default group's callbacks, so the fleet
        timer, states and parameters go on meanwhile (the module docstring).
        """
        why = ('the planner is not active' if not self.active else
               'no slot grid yet (no /mission)' if self.cycle is None else
               'no state received yet' if self._latest_state is None else '')
        if why:
            response.success, response.message = False, f'cannot replan: {why}'
            return response
        worker = self.worker                              # this configuration's
        done, result = threading.Event(), {}
        worker.request_replan(self._latest_state, done, result)
        deadline = time.monotonic() + self.cycle_config.plan_deadline_s + 30.0
        while not done.is_set():
            if time.monotonic() > deadline or worker.stop.is_set():
                response.success, response.message = False, 'the replan did not finish in time'
                return response
            await _next_wake()
        response.success = bool(result.get('success'))
        response.message = result.get('message', '')
        return response

    def _sim_now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # ------------------------------------------------------------------ output
    def _publish(self, out) -> None:
        if isinstance(out, Command):
            self.cmd_pub.publish(conv.dv_to_command(out.dv_kms, out.t_s))
        elif isinstance(out, PlanOut):
            self.plan_pub.publish(conv.plan_to_msg(self.craft, out.t_s, out.slot_s, out.dv_kms,
                                                   out.positions_km))
        elif isinstance(out, Report):
            if out.level == Level.ERROR:
                self.get_logger().error(out.message)
            elif out.level == Level.WARN:
                self.get_logger().warning(out.message)
            self._publish_diag(out)

    def _on_progress(self, rep: Report) -> None:
        if time.monotonic() - self._last_progress > 0.5:
            self._last_progress = time.monotonic()
            self._publish_diag(rep)

    def _publish_diag(self, rep: Report) -> None:
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        st = DiagnosticStatus(name=f'orbit_planner: {self.craft}', hardware_id=self.craft,
                              level=_LEVELS[rep.level], message=rep.message)
        st.values = [KeyValue(key='slot_index', value=str(rep.slot)),
                     KeyValue(key='goal', value=self._goal_in_force().name),
                     KeyValue(key='active', value='true' if self.active else 'false')]
        st.values += [KeyValue(key=key, value=f'{val:.6g}' if isinstance(val, float) else str(val))
                      for key, val in rep.values.items()]
        arr.status.append(st)
        self.diag_pub.publish(arr)

    def _goal_in_force(self) -> Goal:
        """The goal diagnostics name: a timeline's phase in force, else the goal."""
        cyc = self.cycle
        return cyc.goal if cyc is not None and cyc.report_phases else self.goal

    def destroy_node(self) -> None:
        self._stop_worker()
        super().destroy_node()

    def _stop_worker(self, timeout_s: float = 5.0) -> None:
        """Stop this configuration's worker; one ERROR if it is still in a job after
        ``timeout_s`` (it then ends with that job, taking no other and sending nothing)."""
        worker, self.worker = self.worker, None
        if worker is not None and not worker.shutdown(timeout_s):
            self.get_logger().error(
                f'{self.craft}: the GA worker did not stop within {timeout_s:g} s; it ends with '
                'its current job and sends nothing more')


def main(args: list[str] | None = None) -> int:
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)   # see orbit_sim.ros.node_main
    # The refinement's QPs on one BLAS thread for the whole process: its per-solve limit
    # races on OpenBLAS's process-wide pool when threads refine at once (refine_solve).
    one_blas_thread_for_process()
    return run_node('orbit_planner', PlannerNode, args)


if __name__ == '__main__':
    sys.exit(main())
