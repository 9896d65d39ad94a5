"""Messages ↔ numpy arrays, in one place. SI on the wire (REP 103), km in the cores.

Message mapping (also in the README):

* state, ``nav_msgs/Odometry``: ``header.frame_id = 'eci'``, ``child_frame_id =
  '<spacecraft>'``; ``pose.pose.position`` in m; attitude is not simulated, so the
  orientation is the identity and the body frame stays aligned with ``eci``:
  ``twist.twist.linear`` (expressed in the child frame, as Odometry defines)
  is then the inertial velocity in m/s.
* elements, ``std_msgs/Float64MultiArray``: ``data = [t_s, a_m, e, i_rad,
  raan_rad, argp_rad, nu_rad]`` (osculating, conventions of
  ``orbit_sim.dynamics``); ``layout.dim[0].label`` names the fields.
* Δv command, ``geometry_msgs/Vector3Stamped``: m/s in ``eci``; ``header.stamp``
  is the sim time of the slot it is for.
* plan, ``trajectory_msgs/MultiDOFJointTrajectory``: ``header.stamp`` = sim time
  of the plan's first slot, ``joint_names = ['<spacecraft>']``, one point per
  slot: ``time_from_start`` = k·slot_s, ``velocities[0].linear`` = Δv (m/s, zero
  for idle), ``transforms[0].translation`` = predicted position at the slot (m).
* state covariance (a navigation estimate, ``/<sc>/odometry/filtered``): the position's
  3×3 in the x, y, z block of ``pose.covariance`` (m²), the velocity's in the linear block
  of ``twist.covariance`` (m²/s²); the orientation is exact by construction (0). Odometry
  has no place for the position–velocity cross-covariance: it is left out (the ROS-free
  loop plans with the same two blocks). The truth's ``/<sc>/state`` has all zeros.
* GNSS fix, ``sensor_msgs/NavSatFix`` (``/<sc>/gnss/fix``, frame ``<sc>/gnss``): WGS-84
  latitude and longitude (deg) and height above the ellipsoid (m), the ENU position
  covariance (m², ``COVARIANCE_TYPE_DIAGONAL_KNOWN``); its velocity relative to the Earth,
  ``geometry_msgs/TwistWithCovarianceStamped`` (``/<sc>/gnss/velocity``, same stamp,
  frame ``<sc>/enu``: east, north, up m/s at the fix; angular not measured, covariance
  −1), as ublox_gps and nmea_navsat_driver publish them.
* engine calibration, ``std_msgs/Float64MultiArray`` (``/<sc>/engine/calibration``):
  ``data = [t_s, thrust_scale, thrust_scale_sigma]``.

Needs the message packages only, not ``rclpy.init``.
"""
from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Transform, Twist, Vector3Stamped
from nav_msgs.msg import Odometry
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from orbit_sim.dynamics import Elements

FRAME_ID = 'eci'
ELEMENT_FIELDS = ('t_s', 'a_m', 'e', 'i_rad', 'raan_rad', 'argp_rad', 'nu_rad')
_KM = 1000.0


def time_msg(t_s: float) -> Time:
    """builtin_interfaces/Time from seconds (t ≥ 0), exact to the nanosecond."""
    ns = int(round(t_s * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def time_s(stamp) -> float:
    """Seconds from a builtin_interfaces/Time."""
    return stamp.sec + stamp.nanosec * 1e-9


def duration_msg(t_s: float) -> Duration:
    ns = int(round(t_s * 1e9))
    return Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def state_to_odometry(r_km, v_kms, t_s: float, name: str, cov=None) -> Odometry:
    """An Odometry message (m, m/s in eci) from a state in km, km/s, and with ``cov``
    ``(6, 6)`` (km², km²/s²) its position and velocity blocks."""
    msg = Odometry()
    if cov is not None:
        c = np.asarray(cov, dtype=np.float64) * _KM ** 2
        pose, twist = np.zeros((6, 6)), np.zeros((6, 6))
        pose[:3, :3], twist[:3, :3] = c[:3, :3], c[3:, 3:]
        msg.pose.covariance = pose.ravel().tolist()
        msg.twist.covariance = twist.ravel().tolist()
    msg.header.stamp = time_msg(t_s)
    msg.header.frame_id = FRAME_ID
    msg.child_frame_id = name
    p = msg.pose.pose.position
    p.x, p.y, p.z = (float(x) * _KM for x in r_km)
    msg.pose.pose.orientation.w = 1.0
    t = msg.twist.twist.linear
    t.x, t.y, t.z = (float(x) * _KM for x in v_kms)
    return msg


def odometry_to_state(msg: Odometry) -> tuple[np.ndarray, np.ndarray, float]:
    """(r_km, v_kms, t_s) from an Odometry in eci; ValueError for another frame."""
    if msg.header.frame_id != FRAME_ID:
        raise ValueError(f"state frame is {msg.header.frame_id!r}, expected '{FRAME_ID}'")
    p, v = msg.pose.pose.position, msg.twist.twist.linear
    return (np.array([p.x, p.y, p.z]) / _KM, np.array([v.x, v.y, v.z]) / _KM,
            time_s(msg.header.stamp))


def odometry_covariance(msg: Odometry) -> np.ndarray | None:
    """The state covariance ``(6, 6)`` (km², km²/s²) of an Odometry: its position and
    velocity blocks (no cross terms); None when both are zero (the truth's state)."""
    pose = np.asarray(msg.pose.covariance, dtype=np.float64).reshape(6, 6)[:3, :3]
    twist = np.asarray(msg.twist.covariance, dtype=np.float64).reshape(6, 6)[:3, :3]
    if not (np.any(pose) or np.any(twist)):
        return None
    out = np.zeros((6, 6))
    out[:3, :3], out[3:, 3:] = pose, twist
    return out / _KM ** 2


def fix_to_msgs(fix, name: str):
    """(NavSatFix, TwistWithCovarianceStamped) of an ``orbit_sim.gnss.GnssFix``."""
    from geometry_msgs.msg import TwistWithCovarianceStamped
    from sensor_msgs.msg import NavSatFix, NavSatStatus
    nav = NavSatFix()
    nav.header.stamp = time_msg(fix.t_s)
    nav.header.frame_id = f'{name}/gnss'
    nav.status.status, nav.status.service = NavSatStatus.STATUS_FIX, NavSatStatus.SERVICE_GPS
    nav.latitude, nav.longitude = math.degrees(fix.lat_rad), math.degrees(fix.lon_rad)
    nav.altitude = float(fix.h_km) * _KM
    nav.position_covariance = (np.eye(3) * fix.position_sigma_m ** 2).ravel().tolist()
    nav.position_covariance_type = NavSatFix.COVARIANCE_TYPE_DIAGONAL_KNOWN
    vel = TwistWithCovarianceStamped()
    vel.header.stamp = nav.header.stamp
    vel.header.frame_id = f'{name}/enu'
    lin = vel.twist.twist.linear
    lin.x, lin.y, lin.z = (float(x) for x in fix.vel_enu_mps)
    cov = np.diag([fix.velocity_sigma_mps ** 2] * 3 + [-1.0] * 3)
    vel.twist.covariance = cov.ravel().tolist()
    return nav, vel


def no_fix_msg(t_s: float, name: str):
    """The NavSatFix of a receiver without a fix at ``t_s``: ``STATUS_NO_FIX``, NaN position,
    ``COVARIANCE_TYPE_UNKNOWN``."""
    from sensor_msgs.msg import NavSatFix, NavSatStatus
    nav = NavSatFix()
    nav.header.stamp = time_msg(t_s)
    nav.header.frame_id = f'{name}/gnss'
    nav.status.status, nav.status.service = NavSatStatus.STATUS_NO_FIX, NavSatStatus.SERVICE_GPS
    nav.latitude = nav.longitude = nav.altitude = math.nan
    nav.position_covariance_type = NavSatFix.COVARIANCE_TYPE_UNKNOWN
    return nav


def msgs_to_fix(nav, vel):
    """The ``GnssFix`` of a NavSatFix and its velocity (same stamp); ValueError, one
    sentence, for no fix, different stamps, a non-finite value or a covariance that is
    not a positive diagonal."""
    from sensor_msgs.msg import NavSatStatus
    from orbit_sim.gnss import GnssFix
    t, tv = time_s(nav.header.stamp), time_s(vel.header.stamp)
    if nav.status.status < NavSatStatus.STATUS_FIX:
        raise ValueError(f'the GNSS message at t = {t:.3f} s has no fix '
                         f'(status {nav.status.status})')
    if abs(t - tv) > 1e-9:
        raise ValueError(f'the GNSS fix (t = {t:.3f} s) and velocity (t = {tv:.3f} s) have '
                         'different stamps')
    pos_var = np.asarray(nav.position_covariance, dtype=np.float64).reshape(3, 3)
    vel_var = np.asarray(vel.twist.covariance, dtype=np.float64).reshape(6, 6)[:3, :3]
    v = [vel.twist.twist.linear.x, vel.twist.twist.linear.y, vel.twist.twist.linear.z]
    values = [nav.latitude, nav.longitude, nav.altitude, *v, *pos_var.ravel(), *vel_var.ravel()]
    if not np.all(np.isfinite(values)):
        raise ValueError(f'the GNSS fix at t = {t:.3f} s has a non-finite value')
    if np.min(np.diag(pos_var)) <= 0 or np.min(np.diag(vel_var)) <= 0:
        raise ValueError(f'the GNSS fix at t = {t:.3f} s has a covariance that is not '
                         'positive')
    return GnssFix(t, float(np.radians(nav.latitude)), float(np.radians(nav.longitude)),
                   nav.altitude / _KM, np.array(v, dtype=np.float64),
                   float(np.sqrt(np.mean(np.diag(pos_var)))),
                   float(np.sqrt(np.mean(np.diag(vel_var)))), False)


CALIBRATION_FIELDS = ('t_s', 'thrust_scale', 'thrust_scale_sigma')


def calibration_to_msg(t_s: float, scale: float, sigma: float) -> Float64MultiArray:
    """The engine calibration: the estimated thrust scale and its 1σ at sim time t_s."""
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=','.join(CALIBRATION_FIELDS), size=3,
                                          stride=3)]
    msg.data = [float(t_s), float(scale), float(sigma)]
    return msg


def msg_to_calibration(msg: Float64MultiArray) -> tuple[float, float, float]:
    """(t_s, thrust scale, 1σ) of a calibration message; ValueError, one sentence."""
    if len(msg.data) != 3 or not np.all(np.isfinite(msg.data)):
        raise ValueError(f'a calibration message has [t_s, thrust_scale, sigma], not '
                         f'{list(msg.data)}')
    t, scale, sigma = (float(x) for x in msg.data)
    return t, scale, sigma


def elements_to_msg(el: Elements, t_s: float) -> Float64MultiArray:
    """The osculating elements (a in m) with their sim time as the first field."""
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=','.join(ELEMENT_FIELDS),
                                          size=len(ELEMENT_FIELDS), stride=len(ELEMENT_FIELDS))]
    msg.data = [float(t_s), float(el.a_km) * _KM, float(el.e), float(el.i_rad),
                float(el.raan_rad), float(el.argp_rad), float(el.nu_rad)]
    return msg


def msg_to_elements(msg: Float64MultiArray) -> tuple[float, Elements]:
    """(t_s, Elements in km/rad) from an elements message."""
    if len(msg.data) != len(ELEMENT_FIELDS):
        raise ValueError(f'elements message has {len(msg.data)} values, '
                         f'expected {len(ELEMENT_FIELDS)}')
    t, a_m, e, i, raan, argp, nu = msg.data
    return t, Elements(a_m / _KM, e, i, raan, argp, nu)


def dv_to_command(dv_kms, slot_time_s: float) -> Vector3Stamped:
    msg = Vector3Stamped()
    msg.header.stamp = time_msg(slot_time_s)
    msg.header.frame_id = FRAME_ID
    msg.vector.x, msg.vector.y, msg.vector.z = (float(x) * _KM for x in dv_kms)
    return msg


def command_to_dv(msg: Vector3Stamped) -> tuple[np.ndarray, float, str]:
    """(dv_kms, slot time s, frame id) from a command; no validation here."""
    v = msg.vector
    return np.array([v.x, v.y, v.z]) / _KM, time_s(msg.header.stamp), msg.header.frame_id


def plan_to_msg(name: str, first_slot_time_s: float, slot_s: float, dv_kms,
                positions_km) -> MultiDOFJointTrajectory:
    """A plan: ``dv_kms`` ``(n, 3)`` per slot and predicted positions ``(n, 3)`` at each slot."""
    msg = MultiDOFJointTrajectory()
    msg.header.stamp = time_msg(first_slot_time_s)
    msg.header.frame_id = FRAME_ID
    msg.joint_names = [name]
    for k, (dv, pos) in enumerate(zip(np.asarray(dv_kms), np.asarray(positions_km))):
        pt = MultiDOFJointTrajectoryPoint()
        tf = Transform()
        tf.translation.x, tf.translation.y, tf.translation.z = (float(x) * _KM for x in pos)
        tf.rotation.w = 1.0
        tw = Twist()
        tw.linear.x, tw.linear.y, tw.linear.z = (float(x) * _KM for x in dv)
        pt.transforms = [tf]
        pt.velocities = [tw]
        pt.time_from_start = duration_msg(k * slot_s)
        msg.points.append(pt)
    return msg


def msg_to_plan(msg: MultiDOFJointTrajectory) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """(first slot time s, offsets s (n,), dv_kms (n, 3), positions_km (n, 3))."""
    offs = np.array([p.time_from_start.sec + p.time_from_start.nanosec * 1e-9
                     for p in msg.points])
    dv = np.array([[p.velocities[0].linear.x, p.velocities[0].linear.y,
                    p.velocities[0].linear.z] for p in msg.points]).reshape(-1, 3) / _KM
    pos = np.array([[p.transforms[0].translation.x, p.transforms[0].translation.y,
                     p.transforms[0].translation.z] for p in msg.points]).reshape(-1, 3) / _KM
    return time_s(msg.header.stamp), offs, dv, pos


def finite(*arrays) -> bool:
    return all(np.all(np.isfinite(np.asarray(a, dtype=float))) for a in arrays)


def markers_to_msg(geoms, t_s: float):
    """visualization_msgs/MarkerArray from ``orbit_sim.markers.MarkerGeom`` rows (km → m).

    Frame ``eci``, metres as every other topic; ``lifetime`` 0 (until replaced).
    """
    from geometry_msgs.msg import Point
    from std_msgs.msg import ColorRGBA
    from visualization_msgs.msg import Marker, MarkerArray
    kinds = {'sphere': Marker.SPHERE, 'line_strip': Marker.LINE_STRIP, 'arrow': Marker.ARROW}
    arr = MarkerArray()
    stamp = time_msg(t_s)
    for g in geoms:
        m = Marker()
        m.header.stamp = stamp
        m.header.frame_id = FRAME_ID
        m.ns, m.id = g.ns, int(g.id)
        if g.kind == 'delete':
            m.action = Marker.DELETE
            arr.markers.append(m)
            continue
        m.action = Marker.ADD
        m.type = kinds[g.kind]
        m.pose.orientation.w = 1.0
        m.scale.x, m.scale.y, m.scale.z = (float(x) * _KM for x in g.scale_km)
        m.color = ColorRGBA(r=float(g.rgba[0]), g=float(g.rgba[1]), b=float(g.rgba[2]),
                            a=float(g.rgba[3]))
        if g.kind == 'sphere':
            m.pose.position.x, m.pose.position.y, m.pose.position.z = \
                (float(x) * _KM for x in g.points_km[0])
        else:
            m.points = [Point(x=float(p[0]) * _KM, y=float(p[1]) * _KM, z=float(p[2]) * _KM)
                        for p in g.points_km]
        arr.markers.append(m)
    return arr
