"""``orbit_sim``: the simulator node. Owns sim time (/clock) and the truth of every spacecraft.

Per spacecraft ``<sc>`` it publishes ``/<sc>/state`` (nav_msgs/Odometry) and
``/<sc>/elements`` (std_msgs/Float64MultiArray) every ``state_period_s`` of sim
time and at every slot time (before that slot's impulse), takes
``/<sc>/dv_command`` (geometry_msgs/Vector3Stamped), and reports on
``/diagnostics``. The step loop runs on a steady-clock timer: sim time is
advanced and the slot impulses are applied inside it, never from a sim-time
timer (rcl skips missed periods when /clock jumps).
"""
from __future__ import annotations

import math
import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64MultiArray

from orbit_sim import conversions as conv
from orbit_sim.goals import fitness, goal_from_name
# Topic names and QoS live in orbit_sim.interface; re-exported here for older imports.
from orbit_sim.interface import (CLOCK_QOS, COMMAND_QOS, MISSION_QOS, MISSION_TOPIC,
                                 STATE_QOS, MissionInfo, mission_to_msg)
from orbit_sim.mission import CommandRejected, ExecutionError, MissionSim
from orbit_sim.node_main import run_node
from orbit_sim.scenario import DEFAULT_SPACECRAFT, Spacecraft, validate_name

_ELEMENT_KEYS = ('a_km', 'e', 'i_deg', 'raan_deg', 'argp_deg', 'nu_deg')


class SimNode(Node):
    """Simulates the spacecraft listed in the ``spacecraft`` parameter on sim time."""

    def __init__(self, **kwargs) -> None:
        super().__init__('orbit_sim', **kwargs)
        if self.get_parameter('use_sim_time').value:
            raise ValueError('orbit_sim owns /clock and must run with use_sim_time false')
        names = self.declare_parameter('spacecraft', [s.name for s in DEFAULT_SPACECRAFT]).value
        bundled = {s.name: s for s in DEFAULT_SPACECRAFT}
        specs = []
        for name in names:
            validate_name(name)
            base = bundled.get(name)
            vals = {}
            for key in _ELEMENT_KEYS:
                default = getattr(base, key) if base is not None else math.nan
                vals[key] = float(self.declare_parameter(f'{name}.{key}', default).value)
            missing = [k for k, v in vals.items() if math.isnan(v)]
            if missing:
                raise ValueError(f'spacecraft {name!r} is not bundled and its parameters '
                                 f'{", ".join(f"{name}.{k}" for k in missing)} are not set')
            specs.append(Spacecraft(name, **vals))
        p = self.declare_parameter
        self.state_period_s = float(p('state_period_s', 60.0).value)
        self.real_time_factor = float(p('real_time_factor', 0.0).value)
        self.lockstep = bool(p('lockstep', True).value)
        self.lockstep_timeout_s = float(p('lockstep_timeout_s', 30.0).value)
        self.tick_s = float(p('tick_period_s', 0.005).value)
        goal_name = str(p('goal', '').value)
        self.goal = goal_from_name(goal_name) if goal_name else None
        exec_err = ExecutionError(float(p('exec_error_magnitude', 0.0).value),
                                  float(p('exec_error_pointing_deg', 0.0).value))
        if not (math.isfinite(self.state_period_s) and self.state_period_s > 0):
            raise ValueError('state_period_s must be a positive number of sim seconds')
        if not (math.isfinite(self.real_time_factor) and self.real_time_factor >= 0):
            raise ValueError('real_time_factor must be >= 0 (0 runs as fast as possible)')
        if not (self.lockstep_timeout_s > 0 and self.tick_s > 0):
            raise ValueError('lockstep_timeout_s and tick_period_s must be positive')
        self.sim = MissionSim(
            specs, slot_s=float(p('slot_s', 1200.0).value), n_slots=int(p('n_slots', 30).value),
            start_time_s=float(p('start_time_s', 0.0).value),
            truth_model=str(p('truth_model', 'two_body').value),
            max_dv_kms=float(p('max_dv_mps', 1000.0).value) / 1000.0,
            execution_error=exec_err, rng=np.random.default_rng(int(p('seed', 0).value)))

        self.clock_pub = self.create_publisher(ClockMsg, '/clock', CLOCK_QOS)
        # The slot grid's one source of truth: planners learn it from this latched message.
        self.mission_pub = self.create_publisher(DiagnosticStatus, MISSION_TOPIC, MISSION_QOS)
        self.mission_pub.publish(mission_to_msg(MissionInfo(
            self.sim.start_time_s, self.sim.slot_s, self.sim.n_slots, tuple(self.sim.names),
            self.lockstep, self.real_time_factor)))
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', STATE_QOS)
        self.state_pubs, self.elem_pubs = {}, {}
        for name in self.sim.names:
            self.state_pubs[name] = self.create_publisher(Odometry, f'/{name}/state', STATE_QOS)
            self.elem_pubs[name] = self.create_publisher(Float64MultiArray, f'/{name}/elements',
                                                         STATE_QOS)
            self.create_subscription(Vector3Stamped, f'/{name}/dv_command',
                                     lambda msg, n=name: self._on_command(n, msg), COMMAND_QOS)
        self._next_state_t = self.sim.t_s
        self._hold_since: float | None = None     # wall time the clock started holding
        self._last_wall = time.monotonic()
        self._boundary_published = -1             # last slot whose boundary state went out
        self._last_boundary_wall = 0.0
        self._last_clock_wall = 0.0
        self.finished = False
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.timer = self.create_timer(self.tick_s, self._tick, clock=steady)
        if not bool(p('autostart', True).value):
            self.timer.cancel()           # start() begins the mission (the demo waits for
                                          # its recorder to subscribe first)
        self.get_logger().info(
            f'simulating {", ".join(self.sim.names)}: {self.sim.n_slots} slots of '
            f'{self.sim.slot_s:g} s, truth {self.sim.truth_model}, '
            f'{"lockstep" if self.lockstep else "free-running"}, real_time_factor '
            f'{self.real_time_factor:g}')

    def start(self) -> None:
        """Start the step loop (only needed with ``autostart`` false)."""
        self._last_wall = time.monotonic()
        self.timer.reset()

    # ------------------------------------------------------------------ inputs
    def _on_command(self, name: str, msg: Vector3Stamped) -> None:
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
        elapsed_wall = wall - self._last_wall
        self._last_wall = wall
        if self.real_time_factor > 0:
            horizon = self.sim.t_s + self.real_time_factor * elapsed_wall
        else:
            horizon = math.inf
        while not self.finished and time.monotonic() < budget_end:
            if self._at_slot():
                if not self._maybe_apply_slot():
                    break            # holding for commands (lockstep)
                continue
            t_next = min(self._next_state_t, self.sim.next_slot_time, self.sim.end_time_s)
            if t_next > horizon:
                if horizon > self.sim.t_s:
                    self.sim.advance_to(horizon)
                    self._publish_clock()
                break
            self.sim.advance_to(t_next)
            self._publish_clock()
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
        if abs(self.sim.t_s - self._next_state_t) < 1e-9:
            self._next_state_t += self.state_period_s
        elif self._next_state_t < self.sim.t_s:
            self._next_state_t = self.sim.t_s + self.state_period_s

    def _maybe_apply_slot(self) -> bool:
        """At a slot time: apply it now, or hold (lockstep) until commands or timeout."""
        self._publish_boundary()
        if self.lockstep and not self.sim.has_commands_for_next_slot():
            now = time.monotonic()
            if self._hold_since is None:
                self._hold_since = now
            if now - self._hold_since < self.lockstep_timeout_s:
                return False
            self.get_logger().warning(
                f'slot {self.sim.next_slot}: no command from '
                f'{", ".join(self.sim.missing_commands())} within '
                f'{self.lockstep_timeout_s:g} s of wall time; flying idle.')
        self._hold_since = None
        self.sim.apply_slot()
        self._publish_diagnostics()
        return True

    # ------------------------------------------------------------------ outputs
    def _publish_clock(self) -> None:
        self._last_clock_wall = time.monotonic()
        self.clock_pub.publish(ClockMsg(clock=conv.time_msg(self.sim.t_s)))

    def _publish_states(self) -> None:
        t = self.sim.t_s
        for name, sc in self.sim.craft.items():
            self.state_pubs[name].publish(conv.state_to_odometry(sc.r_km, sc.v_kms, t, name))
            self.elem_pubs[name].publish(conv.elements_to_msg(self.sim.elements(name), t))

    def _publish_diagnostics(self) -> None:
        arr = DiagnosticArray()
        arr.header.stamp = conv.time_msg(self.sim.t_s)
        for name, sc in self.sim.craft.items():
            st = DiagnosticStatus(name=f'orbit_sim: {name}', hardware_id=name)
            st.level = DiagnosticStatus.WARN if sc.rejected or sc.missed_slots else \
                DiagnosticStatus.OK
            st.message = 'mission complete' if self.sim.complete else \
                f'slot {self.sim.next_slot}/{self.sim.n_slots}'
            values = {
                'slot_index': str(self.sim.next_slot),
                'sim_time_s': f'{self.sim.t_s:.3f}',
                'last_dv_mps': ','.join(f'{x * 1000:.6f}' for x in sc.last_dv_kms),
                'dv_total_mps': f'{sc.dv_total_kms * 1000:.3f}',
                'rejected_commands': str(sc.rejected),
                'missed_slots': str(sc.missed_slots),
            }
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
