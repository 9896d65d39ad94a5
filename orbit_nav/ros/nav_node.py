"""``orbit_nav``: one spacecraft's onboard navigation, run in its namespace.

A thin adapter over ``orbit_nav.navigator.Navigator`` (the filter and its bookkeeping are
ROS-free). It learns the slot grid, the engine (datasheet thrust, Isp, start mass,
steering) and the mission epoch from the simulator's latched ``/mission``, takes

* ``gnss/fix`` (sensor_msgs/NavSatFix) and ``gnss/velocity``
  (geometry_msgs/TwistWithCovarianceStamped), paired by stamp;
* ``dv_command`` (geometry_msgs/Vector3Stamped): its planner's commands, flown in the
  filter at their slot times as the simulator flies them;

in stamp order: a fix message with ``STATUS_NO_FIX`` (an outage) carries the estimate to its
time by prediction alone, so slot times without a fix are caught up too. Time is what the
fixes say, not ``/clock``: a fast lockstep simulator's clock runs ahead of the queued fixes,
and slots caught up from it would make those fixes stale;

and publishes ``odometry/filtered`` (nav_msgs/Odometry in ``eci``, robot_localization's
name: after every fix, and at every slot time the state before that slot's burn, which
the planner plans from), ``engine/calibration`` (std_msgs/Float64MultiArray
``[t_s, thrust_scale, sigma]``, before each odometry) and ``/diagnostics`` (innovation, NIS,
fixes taken and rejected, resets, time since the last fix, thrust scale).

A managed node like the planner: ``autostart`` (default) configures and activates it;
while inactive it keeps estimating but publishes nothing (its publishers are lifecycle
publishers). A bad GNSS message is logged (one sentence, once per reason) and counted,
never fed to the filter; the filter's resets are WARNs. Nothing non-finite is published.
"""
from __future__ import annotations

import math
import sys

import numpy as np

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import TwistWithCovarianceStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import NavSatFix, NavSatStatus
from std_msgs.msg import Float64MultiArray

from orbit_nav.navigator import Engine, Navigator
from orbit_nav.params import NAV_PARAMS, filter_config
from orbit_sim.earth import gmst_rad, parse_epoch
from orbit_sim.mission import slot_index_at
from orbit_sim.ros import conversions as conv
from orbit_sim.ros import interface as iface
from orbit_sim.ros.node_main import destroy_configured, run_node
from orbit_sim.ros.node_params import declare, default_sim_time, guard
from orbit_sim.topics import CALIBRATION, GNSS_FIX, GNSS_VELOCITY, ODOMETRY

__all__ = ['NavNode', 'main']

_PAIR_WINDOW = 20          # unpaired fix or velocity messages kept, waiting for the other


class NavNode(LifecycleNode):
    """Estimates one spacecraft's orbit and engine from its GNSS fixes and commands."""

    def __init__(self, **kwargs) -> None:
        super().__init__('orbit_nav', **kwargs)
        default_sim_time(self)
        v = declare(self, NAV_PARAMS)
        guard(self, NAV_PARAMS)
        ns = self.get_namespace().strip('/')
        self.craft = str(v['spacecraft'] or (ns.split('/')[-1] if ns else ''))
        if not self.craft:
            raise ValueError('orbit_nav needs a namespace (-r __ns:=/sat1) or the spacecraft '
                             'parameter')
        self.config = filter_config(v)
        self.exec_sigma = (float(v['exec_error_magnitude']),
                           float(v['exec_error_pointing_deg']))
        self.diag_period_s = float(v['diagnostics_period_s'])
        self.navigator: Navigator | None = None
        self.mission: iface.MissionInfo | None = None
        self._fixes: dict[int, NavSatFix] = {}
        self._velocities: dict[int, TwistWithCovarianceStamped] = {}
        self._early: list = []                   # messages before /mission: (kind, msg)
        self.bad_messages = 0
        #: Every estimate published (the demo's table compares them with the truth).
        self.estimates: list = []
        self._said: set[str] = set()
        self._next_diag_s = -math.inf
        self._entities: list = []
        self.get_logger().info(f'navigating {self.craft}: UKF, {self.config.truth_model} '
                               f'dynamics, χ² gate {self.config.gate_prob:g}, thrust scale '
                               f'1σ {self.config.scale_sigma0:g}')
        if v['autostart']:
            self.trigger_configure()
            self.trigger_activate()

    # ------------------------------------------------------------------ lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.odom_pub = self.create_lifecycle_publisher(Odometry, ODOMETRY, iface.NAV_QOS)
        self.cal_pub = self.create_lifecycle_publisher(Float64MultiArray, CALIBRATION,
                                                       iface.NAV_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, iface.DIAGNOSTICS_TOPIC,
                                              iface.STATE_QOS)
        self._entities = [
            self.create_subscription(DiagnosticStatus, iface.MISSION_TOPIC, self._on_mission,
                                     iface.MISSION_QOS),
            self.create_subscription(Vector3Stamped, iface.COMMAND, self._on_command,
                                     iface.COMMAND_QOS),
            self.create_subscription(TwistWithCovarianceStamped, GNSS_VELOCITY,
                                     self._on_velocity, iface.NAV_QOS),
            self.create_subscription(NavSatFix, GNSS_FIX, self._on_fix, iface.NAV_QOS)]
        return super().on_configure(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._teardown()
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._teardown()
        return super().on_shutdown(state)

    def _teardown(self) -> None:
        destroy_configured(self, self._entities, ('odom_pub', 'cal_pub'), ('diag_pub',))

    # ------------------------------------------------------------------ inputs
    def _say(self, text: str, *, error: bool = False) -> None:
        """One sentence per distinct reason (a bad receiver would flood the log)."""
        if text not in self._said:
            self._said.add(text)
            (self.get_logger().error if error else self.get_logger().warning)(text)

    def _on_mission(self, msg: DiagnosticStatus) -> None:
        if self.navigator is not None:
            return
        try:
            info = iface.msg_to_mission(msg)
        except ValueError as exc:
            self._say(f'ignored /mission: {exc}.', error=True)
            return
        engine = {e[0]: e[1:] for e in info.engines}.get(self.craft)
        steering = dict(info.steerings).get(self.craft, 'inertial')
        if engine is None or not info.epoch_utc:
            missing = 'the engine of ' + self.craft if engine is None else 'epoch_utc'
            self._say(f'/mission lacks {missing}: {self.craft} cannot be navigated (a '
                      'simulator older than the GNSS receivers?).', error=True)
            return
        thrust_n, isp_s, mass_kg = engine
        self.mission = info
        self.navigator = Navigator(
            Engine(thrust_n, isp_s, mass_kg, steering, *self.exec_sigma),
            theta0_rad=gmst_rad(parse_epoch(info.epoch_utc)),
            start_time_s=info.start_time_s, slot_s=info.slot_s, n_slots=info.n_slots,
            config=self.config)
        early, self._early = self._early, []
        for kind, m in early:
            {'command': self._on_command, 'fix': self._on_fix,
             'velocity': self._on_velocity}[kind](m)

    def _on_command(self, msg: Vector3Stamped) -> None:
        if self.navigator is None:
            self._early.append(('command', msg))
            return
        dv, t_slot, frame = conv.command_to_dv(msg)
        nav = self.navigator
        k = slot_index_at(t_slot, nav.start_time_s, nav.slot_s)
        if frame != conv.FRAME_ID or k is None or not conv.finite(dv) or not np.any(dv):
            return                  # the simulator refuses it, or an idle slot: no burn
        if k < nav.next_slot:
            self._say(f'{self.craft}: the command for slot {k} arrived after the navigation '
                      f'flew that slot: the filter does not know that burn.')
            return
        nav.command(k, dv)

    def _on_velocity(self, msg: TwistWithCovarianceStamped) -> None:
        self._pair(self._velocities, self._fixes, msg, 'velocity')

    def _on_fix(self, msg: NavSatFix) -> None:
        if msg.status.status < NavSatStatus.STATUS_FIX and self.navigator is not None:
            t = conv.time_s(msg.header.stamp)      # no fix of this time is coming
            self._publish(self.navigator.clock(t, inclusive=True), t)
            return
        self._pair(self._fixes, self._velocities, msg, 'fix')

    def _pair(self, mine: dict, other: dict, msg, kind: str) -> None:
        """Keep ``msg`` until its partner of the same stamp is in; then take the fix."""
        if self.navigator is None:
            self._early = (self._early + [(kind, msg)])[-4 * _PAIR_WINDOW:]
            return
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        partner = other.pop(stamp, None)
        if partner is None:
            mine[stamp] = msg
            while len(mine) > _PAIR_WINDOW:
                mine.pop(min(mine))
            return
        nav, vel = (msg, partner) if kind == 'fix' else (partner, msg)
        try:
            fix = conv.msgs_to_fix(nav, vel)
        except ValueError as exc:
            self.bad_messages += 1
            self._say(f'{self.craft}: ignored a GNSS fix: {exc}.')
            return
        stale = self.navigator.stale_fixes
        estimates = self.navigator.fix(fix)
        if self.navigator.stale_fixes > stale:
            self._say(f'{self.craft}: ignored a GNSS fix behind the estimate (it arrived after '
                      'a later time was flown).')
        self._publish(estimates, fix.t_s)

    # ------------------------------------------------------------------ outputs
    def _publish(self, estimates, now_s: float) -> None:
        """Each estimate once per stamp (a fix at a slot time and that slot's estimate are
        the same state), calibration first; the filter's warnings; /diagnostics when due."""
        nav = self.navigator
        for text in nav.pop_warnings():
            self.get_logger().warning(f'{self.craft}: {text}.')
            self._next_diag_s = -math.inf
        by_stamp = {}
        for est in estimates:
            by_stamp[est.t_s] = est                # the slot's (the last) wins
        for est in by_stamp.values():
            if not conv.finite(est.r_km, est.v_kms, est.cov, [est.thrust_scale]):
                self._say(f'{self.craft}: a non-finite estimate was not published.',
                          error=True)
                continue
            self.estimates.append(est)
            self.cal_pub.publish(conv.calibration_to_msg(est.t_s, est.thrust_scale,
                                                         est.thrust_scale_sigma))
            self.odom_pub.publish(conv.state_to_odometry(est.r_km, est.v_kms, est.t_s,
                                                         self.craft, est.cov))
        if nav.filter.rejected and nav.last_nis > nav.filter.gate:
            self._next_diag_s = -math.inf          # a rejected fix is said at once
        if now_s >= self._next_diag_s:
            self._next_diag_s = now_s + self.diag_period_s
            self._publish_diagnostics(now_s)

    def _publish_diagnostics(self, now_s: float) -> None:
        nav = self.navigator
        values = nav.values(now_s)
        values['bad_messages'] = self.bad_messages
        st = DiagnosticStatus(name=f'orbit_nav: {self.craft}', hardware_id=self.craft)
        period = 3.0 * max(self.diag_period_s, 30.0)
        if not nav.filter.started:
            st.level, st.message = DiagnosticStatus.WARN, 'no GNSS fix yet: no estimate'
        elif values['time_since_fix_s'] > period:
            st.level = DiagnosticStatus.WARN
            st.message = f'no GNSS fix for {values["time_since_fix_s"]:.0f} s: predicting only'
        elif nav.last_nis > nav.filter.gate:
            st.level = DiagnosticStatus.WARN
            st.message = f'the last fix failed the χ² gate (NIS {nav.last_nis:.1f})'
        else:
            st.level = DiagnosticStatus.OK
            st.message = f'{values["fixes_accepted"]} fixes taken, thrust scale ' \
                         f'{values["thrust_scale"]:.4f}'
        st.values = [KeyValue(key=k, value=f'{float(x):.6g}' if isinstance(x, float)
                              else str(x)) for k, x in values.items()]
        arr = DiagnosticArray()
        arr.header.stamp = conv.time_msg(max(now_s, 0.0))
        arr.status = [st]
        self.diag_pub.publish(arr)


def main(args: list[str] | None = None) -> int:
    return run_node('orbit_nav', NavNode, args)


if __name__ == '__main__':
    sys.exit(main())
