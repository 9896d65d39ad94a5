"""The simulator's GNSS receivers on the wire: each spacecraft's fixes as
``sensor_msgs/NavSatFix`` on ``/<sc>/gnss/fix`` and its Earth-relative velocity as
``geometry_msgs/TwistWithCovarianceStamped`` on ``/<sc>/gnss/velocity`` (the same stamp;
``orbit_sim.ros.conversions``), published when the step loop reaches a fix time."""
from __future__ import annotations

from geometry_msgs.msg import TwistWithCovarianceStamped
from sensor_msgs.msg import NavSatFix

from orbit_sim.ros import conversions as conv
from orbit_sim.ros.interface import NAV_QOS
from orbit_sim.topics import gnss_fix_topic, gnss_velocity_topic

__all__ = ['GnssOutput']


class GnssOutput:
    """The fix publishers of every spacecraft of ``sim`` that has a receiver."""

    def __init__(self, node, sim) -> None:
        self.sim = sim
        self.pubs = {name: (node.create_publisher(NavSatFix, gnss_fix_topic(name), NAV_QOS),
                            node.create_publisher(TwistWithCovarianceStamped,
                                                  gnss_velocity_topic(name), NAV_QOS))
                     for name in sim.names if name in sim.receivers}

    def publish_due(self) -> int:
        """Publish the fixes due now (``MissionSim.fixes_now``); how many. In an outage the
        fix message says ``STATUS_NO_FIX`` (and no velocity goes out), as a driver's does:
        the navigation then knows that no fix of that time is coming."""
        fixes = self.sim.fixes_now() if self.pubs else []
        for name, fix in fixes:
            fix_pub, vel_pub = self.pubs[name]
            if fix is None:
                fix_pub.publish(conv.no_fix_msg(self.sim.t_s, name))
                continue
            nav, vel = conv.fix_to_msgs(fix, name)
            vel_pub.publish(vel)           # the velocity first: a fix completes the pair
            fix_pub.publish(nav)
        return len(fixes)
