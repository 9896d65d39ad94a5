"""Messages and settings shared by the recording and replay tests."""
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from orbit_sim.ros import conversions as conv

DEEP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2000,
                  reliability=ReliabilityPolicy.RELIABLE)


def _odom(k):
    return conv.state_to_odometry([7000.0 + k, 1.0, 2.0], [0.0, 7.5, 0.001 * k], k * 0.5, 'b')


def _cmd(k):
    return conv.dv_to_command([0.001 * k, 0.0, -0.2], 1200.0 * k)


def _diag(k):
    arr = DiagnosticArray()
    arr.header.stamp = conv.time_msg(k)
    arr.status = [DiagnosticStatus(name=f'n{k}', message='ü' * (k % 5),
                                   values=[KeyValue(key='k', value=str(k))])]
    return arr


MAKERS = {'/b/state': (Odometry, _odom), '/b/dv_command': (Vector3Stamped, _cmd),
          '/b/diag': (DiagnosticArray, _diag)}


def _p(name, value):
    from rclpy.parameter import Parameter
    return Parameter(name, value=value)
