"""``orbit_planner``: the onboard GA planner for one spacecraft, run in its namespace.

A thin adapter over ``orbit_planner.node.core.NodeCore`` (the node's state and decisions
without ROS: the settings in force, the ``/mission`` checks, the slot grid, the goal's
sources) and the ``OnboardCycle`` it builds (the cycle itself: predict, replan, command
one slot ahead, skip stale slots, never command an infeasible plan). This node declares
the parameters, learns the slot grid from the simulator's latched ``/mission``, converts
messages, runs the cycle in a worker thread (``orbit_planner.node.worker``, so the node
keeps serving its subscriptions, parameters and shutdown) and publishes what the cycle
returns: ``dv_command`` (geometry_msgs/Vector3Stamped), ``plan``
(trajectory_msgs/MultiDOFJointTrajectory, latched) and ``/diagnostics``.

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
(its tank) is the Δv budget once it reports; ``/mission``'s ``max_dv_mps`` caps the
levels and the refined burns (one WARN when they exceed it).
"""
from __future__ import annotations

import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from orbit_planner.node.core import NodeCore
from orbit_planner.node.decisions import craft_name, grid_from, report_values, sim_tank_report
from orbit_planner.node.params import PLANNER_PARAMS, planner_specs
from orbit_planner.node.worker import PlannerWorker
from orbit_planner.refine.solve import one_blas_thread_for_process
from orbit_planner.ros.fleet_link import FleetLink
from orbit_planner.ros.nav_input import NavInput
from orbit_planner.types import Command, GAConfig, Level, PlanOut, Report, SlotGrid
from orbit_sim.goals import Goal
from orbit_sim.ros import conversions as conv
from orbit_sim.ros import interface as iface
from orbit_sim.ros.node_main import GIL_SWITCH_INTERVAL_S, destroy_configured, run_node
from orbit_sim.ros.node_params import declare, default_sim_time, guard, merged_values

_LEVELS = {Level.OK: DiagnosticStatus.OK, Level.WARN: DiagnosticStatus.WARN,
           Level.ERROR: DiagnosticStatus.ERROR}


def _of_core(name: str) -> property:
    """The node's read-only view of its core's ``name`` (``NodeCore``, the module docstring)."""
    return property(lambda self: getattr(self.core, name),
                    doc=f'``NodeCore.{name}`` (orbit_planner.node.core), read-only here.')


class PlannerNode(LifecycleNode):
    """Plans and commands one spacecraft's slots: a managed (lifecycle) node.

    Parameters are declared in ``__init__`` (from ``orbit_planner.node.params``); with
    ``autostart`` (default) the node configures and activates itself, so
    ``ros2 run`` just works. Configure creates the topics, ``~/replan`` and the GA
    worker; deactivate is the operator's autonomy-off switch (no commands, the
    running GA stops); activate again replans from the next slot. What the node
    decides lives in ``core`` (a ``NodeCore``); the attributes below read it.
    """

    goal = _of_core('goal')
    timeline = _of_core('timeline')            # None: the goal alone
    base_config = _of_core('base_config')
    cycle_config = _of_core('cycle_config')
    propulsion = _of_core('propulsion')
    constellation = _of_core('constellation')
    mission = _of_core('mission')              # /mission's MissionInfo, once received
    grid = _of_core('grid')
    cycle = _of_core('cycle')
    grid_errors = _of_core('grid_errors')
    config_warnings = _of_core('config_warnings')   # e.g. levels above the sim's max_dv_mps
    history = _of_core('history')
    commanded = _of_core('commanded')
    plan = _of_core('plan')

    def __init__(self, **kwargs) -> None:
        super().__init__('orbit_planner', **kwargs)
        default_sim_time(self)
        first = declare(self, PLANNER_PARAMS[:1])
        self.craft = craft_name(first['spacecraft'], self.get_namespace())
        self.specs = planner_specs(self.craft)
        values = {**first, **declare(self, self.specs[1:])}
        self.core = NodeCore(self.craft, values, self)   # fails now for bad parameters
        self.nav = NavInput(self, values)        # the truth's state or orbit_nav's estimate
        guard(self, self.specs, consistent=self.core.check_set,
              applied=self._on_parameters_set)
        # goal constellation: the fleet negotiates the plane (orbit_planner.ros.fleet_link).
        self.fleet: FleetLink | None = None
        self.active = False
        self.active_lock = threading.Lock()
        self._latest_state: tuple | None = None   # (r_km, v_kms, t_s): for ~/replan
        self.worker: PlannerWorker | None = None  # this configuration's (orbit_planner.node)
        self._entities: list = []
        self._last_progress = 0.0
        self.get_logger().info(self.core.describe())
        if values['autostart']:
            self.trigger_configure()
            self.trigger_activate()

    def _reset(self) -> None:
        """The per-mission state: empty until the grid is known."""
        self.core.reset()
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
            *self.nav.subscriptions(self._on_state),
            self.create_subscription(DiagnosticStatus, iface.MISSION_TOPIC, self._on_mission,
                                     iface.MISSION_QOS),
            self.create_timer(0.1, self._check_mission_wait, clock=steady),
            self.create_service(Trigger, '~/replan', self._on_replan,
                                callback_group=MutuallyExclusiveCallbackGroup()),
            self._wake]
        if self.constellation is not None and self.fleet is None:   # kept across cleanup
            self.fleet = FleetLink(self, self.craft, self.constellation,
                                   **self.core.fleet_options)
        self.worker = PlannerWorker(self, name=f'ga-{self.craft}')
        if len(self.core.grid_override) == 3:     # fully given: no need to wait for /mission
            self._set_grid(grid_from(self.core.grid_override))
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
        destroy_configured(self, self._entities, ('plan_pub', 'cmd_pub'), ('diag_pub',))
        self._reset()

    # ------------------------------------------------------------------ parameters
    def _on_parameters_set(self, changed: dict) -> None:
        """Run-time parameter changes (already checked): they take effect at the next plan."""
        self.core.apply_set(changed, merged_values(self, self.specs))

    def retarget(self, goal: Goal | None) -> None:
        """The one place the planner's goal changes, from the next slot (``NodeCore.retarget``)."""
        self.core.retarget(goal)

    def _cycle_ga_config(self) -> GAConfig:
        """The GA settings the cycle plans with (``NodeCore.cycle_ga_config``)."""
        return self.core.cycle_ga_config()

    # ------------------------------------------------------------------ the slot grid
    def _set_grid(self, grid: SlotGrid) -> None:
        """The slot grid is known: the core builds the cycle, this configuration's worker
        flies it, from the states that came before the grid on."""
        worker = self.worker
        cycle = self.core.set_grid(
            grid, sim_now=self._sim_now,
            should_stop=lambda: worker.stop.is_set() or not self.active,
            on_progress=self._on_progress)
        worker.attach(cycle, grid, self.core.lockstep)
        for r, v, t in self.core.take_pending():
            self._route(r, v, t)

    def _on_mission(self, msg: DiagnosticStatus) -> None:
        try:
            info = iface.msg_to_mission(msg)
        except ValueError as exc:
            self.core.grid_error(f'ignored the mission description: {exc}')
            return
        grid = self.core.take_mission(info)
        if grid is not None:
            self._set_grid(grid)

    def _check_mission_wait(self) -> None:
        """No /mission within mission_wait_s of the first state: fall back, with a warning."""
        if self.core.mission_overdue(time.monotonic()):
            grid = grid_from(self.core.grid_override)
            self.get_logger().warning(f'no mission description on {iface.MISSION_TOPIC} within '
                                      f'{self.core.mission_wait_s:g} s; using the slot grid '
                                      f'{grid}')
            self._set_grid(grid)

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
                self.core.measure_tank(*tank)

    def _on_state(self, msg: Odometry) -> None:
        try:
            r, v, t = conv.odometry_to_state(msg)
        except ValueError as exc:
            self.get_logger().error(f'ignored state: {exc}.')
            return
        if not conv.finite(r, v, [t]):
            self.get_logger().error('ignored a non-finite state.')
            return
        self.nav.note(msg, t)
        if self.core.grid is None:
            self.core.hold(r, v, t, time.monotonic())
            return
        self.nav.route(r, v, t, self._route)     # with its calibration, when it has one

    # ------------------------------------------------------------------ the worker's host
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
        k = self.worker.route(r, v, t, active=self.active, extras=self.nav.extras(t))
        if k is not None and self.fleet is not None:
            self.fleet.start(r, v, self.propulsion.dv_capacity_kms(), self.core.expected_fleet(),
                             time_s=self.core.time_left_s(t))

    @property
    def configured(self) -> bool:
        """The publishers exist (configure made them; cleanup destroys them)."""
        return hasattr(self, 'diag_pub')

    def publish(self, out) -> None:
        self._publish(out)

    def log_info(self, text: str) -> None:
        self.get_logger().info(text)

    def log_warning(self, text: str) -> None:
        self.get_logger().warning(text)

    def log_error(self, text: str) -> None:
        self.get_logger().error(text)

    def replan_done(self) -> None:
        self._wake.trigger()              # the executor resumes ~/replan's coroutine

    def warm_up(self) -> None:
        """Load or compile the GA kernels now, so the first slot is not late."""
        self.core.warm_up()

    def fleet_goal(self, k: int, r, v, stopped) -> bool:
        """Constellation (worker side): ``NodeCore.fleet_goal`` over the fleet's link; True
        without a fleet."""
        return self.fleet is None or self.core.fleet_goal(self.fleet, k, r, v, stopped)

    def _adopt(self, ag) -> None:
        """Once: plan for the agreed target (``NodeCore.adopt``, ordered with parameter sets)."""
        self.core.adopt(ag.target_of(self.craft))

    # ------------------------------------------------------------------ ~/replan
    async def _on_replan(self, _request: Trigger.Request, response: Trigger.Response
                         ) -> Trigger.Response:
        """``~/replan`` (std_srvs/Trigger): replan now from the latest state; answer the fitness.

        A coroutine in its own callback group: the worker plans (one GA run, at most
        plan_deadline_s of wall time) while this awaits it (``PlannerWorker.replan``)
        without holding the executor or the default group's callbacks (the module docstring).
        """
        why = ('the planner is not active' if not self.active else
               'no slot grid yet (no /mission)' if self.cycle is None else
               'no state received yet' if self._latest_state is None else '')
        if why:
            response.success, response.message = False, f'cannot replan: {why}'
            return response
        response.success, response.message = await self.worker.replan(   # this configuration's
            self._latest_state, self.cycle_config.plan_deadline_s + 30.0)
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
        st.values = [KeyValue(key=key, value=value) for key, value in
                     report_values(rep, self.core.goal_in_force().name, self.active)]
        arr.status.append(st)
        self.diag_pub.publish(arr)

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
