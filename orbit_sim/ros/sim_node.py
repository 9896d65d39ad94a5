"""``orbit_sim``: the simulator node. Owns sim time (/clock) and the truth of every spacecraft.

Per spacecraft ``<sc>`` it publishes ``/<sc>/state`` (nav_msgs/Odometry) and
``/<sc>/elements`` (std_msgs/Float64MultiArray) every ``state_period_s`` of sim
time and at every slot time (before that slot's impulse): the ground truth, for plots and
scoring (a planner flying on navigation reads ``/<sc>/odometry/filtered`` instead); its
GNSS receiver's fixes on ``/<sc>/gnss/fix`` and ``/<sc>/gnss/velocity``
(``orbit_sim.ros.gnss_pub``, every ``<sc>.gnss_period_s``); takes
``/<sc>/dv_command`` (geometry_msgs/Vector3Stamped), and reports on
``/diagnostics``. In lockstep it holds its clock for a slot's commands where that
slot's burns could ignite: at ``MissionSim.command_deadline_s`` (half a slot before the
slot time for a finite engine, the slot time for impulses); a command that arrives after
its burn's ignition is refused as late. The step loop runs on a steady-clock timer: sim time is
advanced and the slot impulses are applied inside it, never from a sim-time
timer (rcl skips missed periods when /clock jumps).
"""
from __future__ import annotations

import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from orbit_sim.ros import conversions as conv
from orbit_sim.commanders import CommanderWatch
from orbit_sim.dynamics import elements_from_state
from orbit_sim.goals import dv_reference_kms, fitness, goal_from_name
# Topic names and QoS live in orbit_sim.ros.interface; re-exported here for older imports.
from orbit_sim.ros.interface import (CLOCK_QOS, CLOCK_TOPIC, COMMAND_QOS, DIAGNOSTICS_TOPIC,
                                 MISSION_QOS, MISSION_TOPIC, STATE_QOS, MissionInfo,
                                 command_topic, elements_topic, mission_to_msg, state_topic)
from orbit_sim.burns import burn_values, engines, steerings
from orbit_sim.execution import ExecutionError, execution_streams
from orbit_sim.mission import CommandRejected, MissionSim
from orbit_sim.ros.node_main import run_node
from orbit_sim.ros.node_params import declare, describe_builtin, guard
from orbit_sim.parameters import SIM_PARAMS, craft_specs, sensor_specs
from orbit_sim.ros.gnss_pub import GnssOutput
from orbit_sim.ros.sim_params import sensors_from_parameters, spacecraft_from_parameters


class SimNode(Node):
    """Simulates the spacecraft listed in the ``spacecraft`` parameter on sim time."""

    def __init__(self, **kwargs) -> None:
        super().__init__('orbit_sim', **kwargs)
        if self.get_parameter('use_sim_time').value:
            raise ValueError('orbit_sim owns /clock and must run with use_sim_time false')
        describe_builtin(self)
        names = declare(self, SIM_PARAMS[:1])['spacecraft']
        specs = [spacecraft_from_parameters(self, name) for name in names]
        sensors = {name: sensors_from_parameters(self, name) for name in names}
        v = declare(self, SIM_PARAMS[1:])
        self.state_period_s = v['state_period_s']
        self.real_time_factor = v['real_time_factor']
        self.lockstep = v['lockstep']
        self.lockstep_timeout_s = v['lockstep_timeout_s']
        self.tick_s = v['tick_period_s']
        self.goal = goal_from_name(v['goal']) if v['goal'] else None
        exec_err = ExecutionError(v['exec_error_magnitude'], v['exec_error_pointing_deg'])
        self.sim = MissionSim(
            specs, slot_s=v['slot_s'], n_slots=v['n_slots'], start_time_s=v['start_time_s'],
            truth_model=v['truth_model'], max_dv_kms=v['max_dv_mps'] / 1000.0,
            execution_error=exec_err, rng=execution_streams(v['seed'], names),
            min_altitude_km=v['min_altitude_km'], warn_perigee_alt_km=v['min_perigee_alt_km'],
            thrust_scale={n: scale for n, (scale, _) in sensors.items()},
            gnss={n: g for n, (_, g) in sensors.items()} if v['gnss'] else {},
            gnss_seed=v['seed'], epoch=v['epoch_utc'])
        # Run-time sets: lockstep_timeout_s and goal (scoring) change; the rest is read-only.
        guard(self, [*SIM_PARAMS, *(c for n in names for c in
                                    [*craft_specs(n, {}), *sensor_specs(n)])],
              applied=self._on_parameters_set)
        self._capacity_short = self._check_propellant_against_goal()

        self.clock_pub = self.create_publisher(ClockMsg, CLOCK_TOPIC, CLOCK_QOS)
        # The slot grid's one source of truth: planners learn it from this latched message.
        self.mission_pub = self.create_publisher(DiagnosticStatus, MISSION_TOPIC, MISSION_QOS)
        self.mission_pub.publish(mission_to_msg(MissionInfo(
            self.sim.start_time_s, self.sim.slot_s, self.sim.n_slots, tuple(self.sim.names),
            self.lockstep, self.real_time_factor, engines=engines(self.sim),
            max_dv_mps=self.sim.max_dv_kms * 1000.0, steerings=steerings(self.sim),
            epoch_utc=v['epoch_utc'])))
        self.gnss = GnssOutput(self, self.sim)
        self.diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, STATE_QOS)
        self.state_pubs, self.elem_pubs = {}, {}
        for name in self.sim.names:
            self.state_pubs[name] = self.create_publisher(Odometry, state_topic(name),
                                                          STATE_QOS)
            self.elem_pubs[name] = self.create_publisher(Float64MultiArray,
                                                         elements_topic(name), STATE_QOS)
            self.create_subscription(Vector3Stamped, command_topic(name),
                                     lambda msg, n=name: self._on_command(n, msg), COMMAND_QOS)
        # Lockstep holds wait for a spacecraft's commander, not for one that has left.
        self.commanders = CommanderWatch(grace_s=1.0)
        self._next_state_t = self.sim.t_s
        self._hold_since: float | None = None     # wall time the clock started holding
        self._released = -1                       # last slot whose lockstep hold has ended
        # Real time: sim time = anchor_sim + factor * (wall - anchor_wall). The anchor is
        # set at start and after every lockstep hold, never per tick, so wall time a tick
        # could not keep up with is made up by the next ones instead of being lost.
        self._anchor_wall = time.monotonic()
        self._anchor_sim = self.sim.t_s
        self._boundary_published = -1             # last slot whose boundary state went out
        self._boundary: tuple | None = None       # (t_s, {name: (r, v)}) of that state
        self._last_boundary_wall = 0.0
        self._last_clock_wall = 0.0
        self.finished = False
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.timer = self.create_timer(self.tick_s, self._tick, clock=steady)
        self.running = bool(v['autostart'])
        if not self.running:
            self.timer.cancel()           # start() or ~/start begins the mission (the demo
                                          # waits for its recorder to subscribe first)
        self.create_service(Trigger, '~/start', self._on_start)
        self.get_logger().info(
            f'simulating {", ".join(self.sim.names)}: {self.sim.n_slots} slots of '
            f'{self.sim.slot_s:g} s, truth {self.sim.truth_model}, '
            f'{"lockstep" if self.lockstep else "free-running"}, real_time_factor '
            f'{self.real_time_factor:g}, lost below {self.sim.min_altitude_km:g} km altitude')
        self._log_events()

    # ------------------------------------------------------------------ parameters
    def _on_parameters_set(self, changed: dict) -> None:
        """A run-time set (checked already): the hold timeout, or the goal that is scored."""
        if 'lockstep_timeout_s' in changed:
            self.lockstep_timeout_s = float(changed['lockstep_timeout_s'])
        if 'goal' in changed:
            self.goal = goal_from_name(changed['goal']) if changed['goal'] else None
            self._capacity_short = self._check_propellant_against_goal()
        self.get_logger().info('set ' + ', '.join(f'{k}={v!r}' for k, v in changed.items()))

    def _check_propellant_against_goal(self) -> dict[str, tuple[float, float]]:
        """Warn at start-up for each spacecraft whose tank cannot fly the goal's textbook Δv."""
        short = {}
        if self.goal is None:
            return short
        for name, sc in self.sim.craft.items():
            ref = dv_reference_kms(self.goal, sc.r_km, sc.v_kms)
            cap = sc.dv_left_kms
            if math.isfinite(ref) and cap < ref:
                short[name] = (cap, ref)
                prop = sc.spec.propulsion
                self.get_logger().warning(
                    f'{name}: {prop.propellant_kg:g} kg of propellant (dry {prop.dry_mass_kg:g} '
                    f'kg, Isp {prop.isp_s:g} s) give {cap * 1000:.0f} m/s, less than the '
                    f'textbook {ref * 1000:.0f} m/s of goal {self.goal.name}.')
        return short

    def start(self) -> bool:
        """Start the step loop (only needed with ``autostart`` false); False if it runs."""
        if self.running:
            return False
        self.running = True
        self._anchor_wall, self._anchor_sim = time.monotonic(), self.sim.t_s
        self.timer.reset()
        return True

    def _on_start(self, _request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        """``~/start`` (std_srvs/Trigger): start a node launched with ``autostart:=false``."""
        if self.finished:
            response.success, response.message = False, 'the mission is already complete'
        elif self.start():
            response.success = True
            response.message = f'mission started at sim time {self.sim.t_s:g} s'
            self.get_logger().info(response.message)
        else:
            response.success, response.message = False, 'the mission is already running'
        return response

    # ------------------------------------------------------------------ inputs
    def _on_command(self, name: str, msg: Vector3Stamped) -> None:
        if self.commanders.command_received(name):
            self._commander_back(name)
        dv, t_slot, frame = conv.command_to_dv(msg)
        try:
            k = self.sim.submit_command(name, dv, t_slot, frame)
        except CommandRejected as exc:
            self.get_logger().warning(f'rejected dv_command for {name}: {exc}.')
            self._publish_diagnostics()
            return
        self.get_logger().debug(f'{name}: command for slot {k} accepted')

    # ------------------------------------------------------------------ loop
    def _tick(self) -> None:
        """Advance sim time for at most ~50 ms of wall time, then yield to the executor."""
        wall = time.monotonic()
        budget_end = wall + 0.05
        if self.real_time_factor > 0:
            horizon = self._anchor_sim + self.real_time_factor * (wall - self._anchor_wall)
        else:
            horizon = math.inf
        while not self.finished and time.monotonic() < budget_end:
            self.gnss.publish_due()       # those due now (the start, a slot it holds at)
            if self._at_deadline():
                if not self._hold_for_commands():
                    break            # holding for commands (lockstep)
                continue
            if self._at_slot():
                if not self._maybe_apply_slot():
                    break            # holding for commands (lockstep)
                continue
            t_next = min(self._next_state_t, self._next_deadline(), self.sim.next_slot_time,
                         self.sim.end_time_s, self.sim.next_fix_time)
            if t_next > horizon:
                if horizon > self.sim.t_s:
                    self.sim.advance_to(horizon)
                    self._publish_clock()
                    if self.sim.events:
                        self._log_events()
                break
            self.sim.advance_to(t_next)
            # The fixes before the clock that passes them (a fix at a slot time is of the
            # state before that slot's burn: orbit_nav flies the slot after it).
            self.gnss.publish_due()
            self._publish_clock()
            if self.sim.events:
                self._log_events()
            if self._at_slot():
                self._publish_boundary()
                continue
            published = abs(self.sim.t_s - self._next_state_t) < 1e-9
            if published:
                self._publish_states()
                self._next_state_t += self.state_period_s
            if self.sim.complete:
                if not published:
                    self._publish_states()     # the final state, once
                self._publish_diagnostics()
                self.finished = True
                self.get_logger().info(f'mission complete at t = {self.sim.t_s:g} s')

    def _next_deadline(self) -> float:
        """Where lockstep holds for the next slot's finite burns before its slot time: their
        earliest ignition (``MissionSim.command_deadline_s``); inf once released or without
        a finite engine (impulses are held for at the slot time)."""
        k = self.sim.next_slot
        if not self.lockstep or k >= self.sim.n_slots or self._released == k:
            return math.inf
        t = self.sim.command_deadline_s(k)
        return t if t < self.sim.slot_time(k) - 1e-9 else math.inf

    def _at_deadline(self) -> bool:
        """At the next slot's command deadline for its finite burns."""
        return abs(self.sim.t_s - self._next_deadline()) < 1e-9

    def _hold_for_commands(self) -> bool:
        """Lockstep at a command deadline: hold until the commands of the spacecraft with a
        finite engine are in (their burns may ignite from here on, and a command must arrive
        before its burn) or the timeout; True once released. They are not held for again at
        the slot time: a command later than this is refused by the core as late."""
        names = self.sim.finite_names()
        if self._holding(names):
            now = time.monotonic()
            if now - self._last_clock_wall > 0.1:
                self._publish_clock()
            if self._boundary is not None and now - self._last_boundary_wall >= 1.0:
                # The last slot's state again, every wall second (as a hold at a slot time
                # sends its own): a planner that starts, or is activated, while the clock
                # holds here plans this slot from it.
                self._last_boundary_wall = now
                t_b, states = self._boundary
                for name, (r, v) in states.items():
                    if not self.sim.craft[name].lost:
                        self.state_pubs[name].publish(conv.state_to_odometry(r, v, t_b, name))
                        self.elem_pubs[name].publish(conv.elements_to_msg(
                            elements_from_state(r, v, self.sim.mu), t_b))
            return False
        self._released = self.sim.next_slot
        return True

    def _holding(self, names=None) -> bool:
        """Whether lockstep still waits for a commander of the next slot among ``names``
        (default all; while the timeout has not passed); a timeout is logged once and the
        slot then flies without them."""
        waiting = self._waited_for(names) if self.lockstep else []
        if not waiting:
            self._hold_since = None
            return False
        now = time.monotonic()
        if self._hold_since is None:
            self._hold_since = now
        if now - self._hold_since < self.lockstep_timeout_s:
            # Real time resumes from here once the hold ends, not from before it.
            self._anchor_wall, self._anchor_sim = now, self.sim.t_s
            return True
        self.get_logger().warning(
            f'slot {self.sim.next_slot}: no command from {", ".join(waiting)} within '
            f'{self.lockstep_timeout_s:g} s of wall time; flying idle.')
        for name in self.commanders.hold_timed_out(waiting):
            self.get_logger().warning(
                f'{name}: no node has ever published {command_topic(name)}: its slots '
                'fly idle without a lockstep hold until a publisher or a command appears.')
        self._hold_since = None
        return False

    def _at_slot(self) -> bool:
        return self.sim.next_slot < self.sim.n_slots and \
            abs(self.sim.t_s - self.sim.next_slot_time) < 1e-9

    def _publish_boundary(self) -> None:
        """The slot's state, once; while the clock holds, again every second of wall time.

        Repeating it lets a planner that starts after the simulator still see
        the slot it must command; planners ignore a slot they have handled.
        """
        k = self.sim.next_slot
        now = time.monotonic()
        if self._boundary_published == k:
            if now - self._last_clock_wall > 0.1:
                self._publish_clock()
            if now - self._last_boundary_wall < 1.0:
                return
        self._boundary_published = k
        self._last_boundary_wall = now
        self._publish_clock()
        self._publish_states()
        self._boundary = (self.sim.t_s, {n: (sc.r_km.copy(), sc.v_kms.copy())
                                         for n, sc in self.sim.craft.items() if not sc.lost})
        if abs(self.sim.t_s - self._next_state_t) < 1e-9:
            self._next_state_t += self.state_period_s
        elif self._next_state_t < self.sim.t_s:
            self._next_state_t = self.sim.t_s + self.state_period_s

    def _maybe_apply_slot(self) -> bool:
        """At a slot time: apply it now, or hold (lockstep) until commands or timeout.

        Spacecraft with a finite engine were held for at the slot's command deadline
        (``_hold_for_commands``), so here only the impulsive ones are waited for."""
        self._publish_boundary()
        early = set(self.sim.finite_names()) if self._released == self.sim.next_slot \
            else set()
        if self._holding([n for n in self.sim.names if n not in early]):
            return False
        self.sim.apply_slot()
        self._log_events()
        self._publish_diagnostics()
        return True

    @property
    def departed(self) -> set[str]:
        """Spacecraft whose commander has left (``orbit_sim.commanders``)."""
        return self.commanders.departed

    def _waited_for(self, names=None) -> list[str]:
        """The spacecraft (of ``names``, default all) this lockstep hold waits for
        (``CommanderWatch.hold``: not those whose commander left). A deactivated lifecycle
        planner keeps its publisher: it is waited for (up to ``lockstep_timeout_s``), so a
        quick off/on loses no slot."""
        hold = self.commanders.hold(self.sim.missing_commands(names),
                                    lambda n: self.count_publishers(command_topic(n)),
                                    time.monotonic())
        for name in hold.back:
            self._commander_back(name)
        for name in hold.departed:
            self.get_logger().warning(
                f'{name}: no node has published {command_topic(name)} for '
                f'{self.commanders.grace_s:g} s (its planner left): its slots fly idle '
                'without a lockstep hold until a publisher or a command is back.')
        return hold.waiting

    def _commander_back(self, name: str) -> None:
        self.get_logger().info(f'{name}: a commander is on {command_topic(name)} (again); '
                               'lockstep holds wait for it.')

    def _log_events(self) -> None:
        """Log what the core recorded (refusals, losses, low perigee), one sentence each."""
        events = self.sim.pop_events()
        log = self.get_logger()
        for ev in events:
            # rclpy binds a logger's severity to the call site: one call per level.
            if ev.level == 'error':
                log.error(ev.text)
            elif ev.level == 'warn':
                log.warning(ev.text)
            else:
                log.info(ev.text)
            if ev.level == 'error' and self.sim.craft[ev.name].lost:
                # A lost spacecraft's last state (at the crossing, stamped then) goes out
                # once; after that it is no longer published.
                sc = self.sim.craft[ev.name]
                self.state_pubs[ev.name].publish(
                    conv.state_to_odometry(sc.r_km, sc.v_kms, sc.lost_time_s, ev.name))
                self.elem_pubs[ev.name].publish(
                    conv.elements_to_msg(self.sim.elements(ev.name), sc.lost_time_s))
        if any(ev.level == 'error' for ev in events):
            self._publish_diagnostics()

    # ------------------------------------------------------------------ outputs
    def _publish_clock(self) -> None:
        self._last_clock_wall = time.monotonic()
        self.clock_pub.publish(ClockMsg(clock=conv.time_msg(self.sim.t_s)))

    def _publish_states(self) -> None:
        t = self.sim.t_s
        for name, sc in self.sim.craft.items():
            if sc.lost:
                continue
            self.state_pubs[name].publish(conv.state_to_odometry(sc.r_km, sc.v_kms, t, name))
            self.elem_pubs[name].publish(conv.elements_to_msg(self.sim.elements(name), t))

    def _publish_diagnostics(self) -> None:
        arr = DiagnosticArray()
        arr.header.stamp = conv.time_msg(self.sim.t_s)
        for name, sc in self.sim.craft.items():
            st = DiagnosticStatus(name=f'orbit_sim: {name}', hardware_id=name)
            warn = (sc.rejected or sc.missed_slots or sc.refused_burns or sc.perigee_low
                    or sc.escaping or name in self._capacity_short or name in self.departed)
            st.level = DiagnosticStatus.ERROR if sc.lost else \
                DiagnosticStatus.WARN if warn else DiagnosticStatus.OK
            if sc.lost:
                st.message = f'lost at t = {sc.lost_time_s:.1f} s: {sc.lost_reason}' + \
                    ('; mission complete' if self.sim.complete else '')
            else:
                st.message = 'mission complete' if self.sim.complete else \
                    f'slot {self.sim.next_slot}/{self.sim.n_slots}'
            values = {
                'slot_index': str(self.sim.next_slot),
                'sim_time_s': f'{self.sim.t_s:.3f}',
                'last_dv_mps': ','.join(f'{x * 1000:.6f}' for x in sc.last_dv_kms),
                'dv_total_mps': f'{sc.dv_total_kms * 1000:.3f}',
                'rejected_commands': str(sc.rejected),
                'missed_slots': str(sc.missed_slots),
                'mass_kg': f'{sc.mass_kg:.3f}',
                'propellant_left_kg': f'{sc.propellant_left_kg:.3f}',
                'propellant_used_kg': f'{sc.propellant_used_kg:.3f}',
                'dv_left_mps': f'{sc.dv_left_kms * 1000:.1f}',
                'refused_burns': str(sc.refused_burns),
                'late_commands': str(sc.late_commands),
                'perigee_alt_km': f'{sc.perigee_alt_km:.1f}',
                'escaping': 'true' if sc.escaping else 'false',
                'commander_left': 'true' if name in self.departed else 'false',
                'lost': 'true' if sc.lost else 'false',
            }
            values.update(burn_values(sc))
            if sc.lost:
                values['lost_time_s'] = f'{sc.lost_time_s:.3f}'
                values['lost_reason'] = sc.lost_reason
            if self.goal is not None:
                values['fitness'] = f'{float(fitness(self.goal, self.sim.elements(name))):.6f}'
                values['goal'] = self.goal.name
            st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
            arr.status.append(st)
        self.diag_pub.publish(arr)


def main(args: list[str] | None = None) -> int:
    return run_node('orbit_sim', SimNode, args)


if __name__ == '__main__':
    sys.exit(main())


__all__ = ['SimNode', 'main', 'STATE_QOS', 'COMMAND_QOS', 'CLOCK_QOS']
