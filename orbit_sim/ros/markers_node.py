"""``orbit_markers``: the fleet as ``visualization_msgs/MarkerArray`` on ``/orbits``.

Subscribes to each spacecraft's ``state`` and (latched) ``plan`` and publishes
the Earth, the osculating orbits, the predicted paths and the plan's burns
(``orbit_sim.markers``) in frame ``eci``, in metres, latched. It publishes
when a plan arrives and every ``period_s`` of sim time of states. The
spacecraft come from ``/mission`` unless the ``spacecraft`` parameter names them.
"""
from __future__ import annotations

import sys

from diagnostic_msgs.msg import DiagnosticStatus
from nav_msgs.msg import Odometry
from rclpy.node import Node
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import MarkerArray

from orbit_sim.ros import conversions as conv
from orbit_sim.ros import interface as iface
from orbit_sim.markers import fleet_markers
from orbit_sim.ros.node_main import run_node
from orbit_sim.ros.node_params import declare, default_sim_time
from orbit_sim.parameters import MARKERS_PARAMS

__all__ = ['MarkersNode', 'main']


class MarkersNode(Node):
    """Draws the fleet for RViz or Foxglove (see the module docstring)."""

    def __init__(self, **kwargs) -> None:
        super().__init__('orbit_markers', **kwargs)
        default_sim_time(self)
        v = declare(self, MARKERS_PARAMS)
        self.period_s = v['period_s']
        self.orbit_points = v['orbit_points']
        self.path_points = v['path_points_per_slot']
        self.pub = self.create_publisher(MarkerArray, iface.ORBITS_TOPIC, iface.ORBITS_QOS)
        self.states: dict[str, tuple] = {}
        self.plans: dict[str, tuple] = {}
        self.drawn: dict[str, tuple] = {}           # the states the last publication drew
        self.names: list[str] = []
        self.grid = (0.0, 1200.0, 30)               # start_s, slot_s, n_slots
        self.published = 0
        self.ignored_states: dict[str, int] = {}   # per spacecraft: bad states not drawn
        self._last_t = -float('inf')
        named = [n for n in v['spacecraft'] if n]
        if named:
            self._follow(named)
        self.create_subscription(DiagnosticStatus, iface.MISSION_TOPIC, self._on_mission,
                                 iface.MISSION_QOS)

    def _on_mission(self, msg: DiagnosticStatus) -> None:
        try:
            info = iface.msg_to_mission(msg)
        except ValueError as exc:
            self.get_logger().warning(f'ignored the mission description: {exc}')
            return
        self.grid = (info.start_time_s, info.slot_s, info.n_slots)
        if not self.names:
            self._follow(list(info.spacecraft))

    def _follow(self, names: list[str]) -> None:
        self.names = names
        for n in names:
            self.create_subscription(Odometry, iface.state_topic(n),
                                     lambda m, n=n: self._on_state(n, m), iface.STATE_QOS)
            self.create_subscription(MultiDOFJointTrajectory, iface.plan_topic(n),
                                     lambda m, n=n: self._on_plan(n, m), iface.PLAN_QOS)

    def _on_state(self, name: str, msg: Odometry) -> None:
        try:
            r, v, t = conv.odometry_to_state(msg)
        except ValueError as exc:              # another frame
            self._ignore_state(name, str(exc))
            return
        if not conv.finite(r, v, [t]):
            self._ignore_state(name, 'the state is not finite')
            return
        self.states[name] = (r, v, t)
        if t >= self._last_t + self.period_s - 1e-6:
            self.publish(t)

    def _ignore_state(self, name: str, why: str) -> None:
        """Count a state that is not drawn; say why the first time for each spacecraft
        (states come every state_period_s: one WARN each would flood the log)."""
        n = self.ignored_states[name] = self.ignored_states.get(name, 0) + 1
        if n == 1:
            self.get_logger().warning(f'{name}: ignored a state ({why}); further ones are '
                                      'counted in ignored_states, not logged.')

    def _on_plan(self, name: str, msg: MultiDOFJointTrajectory) -> None:
        t0, offs, dv, pos = conv.msg_to_plan(msg)
        if not conv.finite(dv, pos, offs):
            return
        start, slot_s, _ = self.grid
        first = int(round((t0 - start) / slot_s))
        self.plans[name] = (first, t0 + offs, dv, pos)
        t = max((s[2] for s in self.states.values()), default=t0)
        self.publish(t)

    def publish(self, t_s: float) -> None:
        """Publish the whole fleet's markers stamped ``t_s``."""
        self._last_t = t_s
        geoms = fleet_markers(self.states, self.plans, n_slots=self.grid[2],
                              orbit_points=self.orbit_points,
                              path_points_per_slot=self.path_points, order=self.names or None)
        self.pub.publish(conv.markers_to_msg(geoms, t_s))
        self.published += 1
        self.drawn = dict(self.states)


def main(args: list[str] | None = None) -> int:
    return run_node('orbit_markers', MarkersNode, args)


if __name__ == '__main__':
    sys.exit(main())
