"""Where a planner's states come from (the ``navigation``, ``state_topic`` and
``calibrate_engine`` parameters): the simulator's true ``state``, or ``orbit_nav``'s
``odometry/filtered`` with its covariance and the engine calibration it publishes on
``engine/calibration`` (before each estimate). Both are kept by stamp, so the slot state
the worker plans from carries its own covariance and thrust scale: a state whose
calibration has not arrived yet (the two topics are not ordered) waits for it."""
from __future__ import annotations

from nav_msgs.msg import Odometry
from std_msgs.msg import Float64MultiArray

from orbit_sim.ros import conversions as conv
from orbit_sim.ros import interface as iface
from orbit_sim.topics import CALIBRATION, ODOMETRY

__all__ = ['NavInput']

_KEEP = 64                   # stamps remembered (a few slots of fixes)


class NavInput:
    """The state subscription of a planner and what rides with each state."""

    def __init__(self, node, values) -> None:
        self.node, self.mode = node, values['navigation']
        self.topic = values['state_topic'] or (iface.STATE if self.mode == 'truth' else ODOMETRY)
        self.calibrate = self.mode == 'gnss' and bool(values['calibrate_engine'])
        self._cov: dict[float, object] = {}
        self._scale: dict[float, float] = {}
        self.latest_scale: float | None = None
        self._waiting: dict[float, tuple] = {}   # stamp → (state, route) until calibrated

    def subscriptions(self, on_state) -> list:
        qos = iface.STATE_QOS if self.mode == 'truth' else iface.NAV_QOS
        subs = [self.node.create_subscription(Odometry, self.topic, on_state, qos)]
        if self.calibrate:
            subs.append(self.node.create_subscription(Float64MultiArray, CALIBRATION,
                                                      self._on_calibration, iface.NAV_QOS))
        return subs

    def note(self, msg: Odometry, t_s: float) -> None:
        """A state's covariance (none for the truth's zeros), by its stamp."""
        cov = conv.odometry_covariance(msg)
        if cov is not None:
            _put(self._cov, t_s, cov)

    def _on_calibration(self, msg: Float64MultiArray) -> None:
        try:
            t, scale, _sigma = conv.msg_to_calibration(msg)
        except ValueError as exc:
            self.node.get_logger().error(f'ignored an engine calibration: {exc}.', once=True)
            return
        _put(self._scale, t, scale)
        self.latest_scale = scale
        waiting = self._waiting.pop(t, None)
        if waiting is not None:
            state, route = waiting
            route(*state)

    def route(self, r, v, t_s: float, route) -> None:
        """``route(r, v, t_s)`` now, or once this state's calibration is in."""
        if self.calibrate and t_s not in self._scale:
            _put(self._waiting, t_s, ((r, v, t_s), route))
            return
        route(r, v, t_s)

    def extras(self, t_s: float) -> tuple:
        """(covariance or None, thrust scale or None) of the state stamped ``t_s``."""
        scale = self._scale.get(t_s, self.latest_scale) if self.calibrate else None
        return self._cov.get(t_s), scale


def _put(table: dict, key: float, value) -> None:
    table[key] = value
    while len(table) > _KEEP:
        table.pop(min(table))
