"""Messages <-> arrays (orbit_sim/ros/conversions.py): round trips and units, no rclpy.init.

Every message goes through CDR serialization as well, so a field that a
conversion writes but the wire does not carry (or carries in other units)
shows up here.
"""
import numpy as np
import pytest
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from orbit_sim.ros import conversions as conv
from orbit_sim import dynamics as dyn


def _wire(msg, cls):
    """The message as a subscriber receives it."""
    return deserialize_message(serialize_message(msg), cls)


@pytest.mark.parametrize('t_s, sec, nanosec', [
    (0.0, 0, 0), (1200.0, 1200, 0), (36000.000000001, 36000, 1), (0.5, 0, 500_000_000),
    (1234.999999999, 1234, 999_999_999)])
def test_time_is_exact_to_the_nanosecond(t_s, sec, nanosec):
    msg = conv.time_msg(t_s)
    assert (msg.sec, msg.nanosec) == (sec, nanosec)
    assert conv.time_s(msg) == pytest.approx(t_s, abs=1e-9)
    d = conv.duration_msg(t_s)
    assert (d.sec, d.nanosec) == (sec, nanosec)


def test_state_round_trip_in_si_on_the_wire():
    r_km, v_kms = np.array([7000.123, -1.5, 2.25]), np.array([0.001, 7.5, -0.3])
    msg = _wire(conv.state_to_odometry(r_km, v_kms, 1200.25, 'sat3'), Odometry)
    assert msg.header.frame_id == 'eci' and msg.child_frame_id == 'sat3'
    assert msg.pose.pose.position.x == 7000123.0                # m (REP 103)
    assert msg.twist.twist.linear.y == 7500.0                   # m/s
    q = msg.pose.pose.orientation
    assert (q.x, q.y, q.z, q.w) == (0.0, 0.0, 0.0, 1.0)         # body aligned with eci
    r2, v2, t = conv.odometry_to_state(msg)
    np.testing.assert_allclose(r2, r_km, rtol=1e-15)
    np.testing.assert_allclose(v2, v_kms, rtol=1e-15)
    assert t == pytest.approx(1200.25, abs=1e-9)


def test_state_in_another_frame_is_refused():
    msg = conv.state_to_odometry([7000.0, 0, 0], [0, 7.5, 0], 0.0, 'sat1')
    msg.header.frame_id = 'map'
    with pytest.raises(ValueError, match="state frame is 'map', expected 'eci'"):
        conv.odometry_to_state(msg)


def test_elements_round_trip_with_the_field_layout():
    el = dyn.elements_from_state(*dyn.state_from_elements(12000.0, 0.2, 1.3, 5.9, 2.1, 0.7))
    msg = _wire(conv.elements_to_msg(el, 3600.0), Float64MultiArray)
    assert msg.layout.dim[0].label == 't_s,a_m,e,i_rad,raan_rad,argp_rad,nu_rad'
    assert msg.layout.dim[0].size == 7
    assert msg.data[1] == pytest.approx(12_000_000.0, rel=1e-12)        # a in m
    t, back = conv.msg_to_elements(msg)
    assert t == 3600.0
    np.testing.assert_allclose(back, el, rtol=1e-15)
    short = Float64MultiArray(data=[1.0, 2.0])
    with pytest.raises(ValueError, match='elements message has 2 values, expected 7'):
        conv.msg_to_elements(short)


def test_command_round_trip_keeps_slot_stamp_and_frame():
    msg = _wire(conv.dv_to_command([0.0, -0.2, 0.05], 2400.0), Vector3Stamped)
    assert (msg.vector.x, msg.vector.y, msg.vector.z) == (0.0, -200.0, 50.0)    # m/s
    dv, t, frame = conv.command_to_dv(msg)
    np.testing.assert_allclose(dv, [0.0, -0.2, 0.05], rtol=1e-15)
    assert t == 2400.0 and frame == 'eci'


def test_plan_round_trip_one_point_per_slot():
    rng = np.random.default_rng(3)
    dv = np.zeros((30, 3))
    dv[np.arange(30), rng.integers(0, 3, 30)] = rng.choice([-0.2, 0.0, 0.2], 30)
    pos = rng.uniform(-30000, 30000, (30, 3))
    msg = _wire(conv.plan_to_msg('sat2', 1200.0, 600.0, dv, pos), MultiDOFJointTrajectory)
    assert msg.joint_names == ['sat2'] and msg.header.frame_id == 'eci'
    assert len(msg.points) == 30
    assert msg.points[3].time_from_start.sec == 1800
    t0, offs, dv2, pos2 = conv.msg_to_plan(msg)
    assert t0 == 1200.0
    assert offs.tolist() == [600.0 * k for k in range(30)]
    np.testing.assert_allclose(dv2, dv, rtol=1e-15, atol=0)
    np.testing.assert_allclose(pos2, pos, rtol=1e-15)
    empty = conv.msg_to_plan(conv.plan_to_msg('sat2', 0.0, 1200.0, np.zeros((0, 3)),
                                              np.zeros((0, 3))))
    assert empty[1].shape == (0,) and empty[2].shape == (0, 3)


def test_finite():
    assert conv.finite([1.0, 2.0], 3.0)
    assert not conv.finite([1.0, np.nan])
    assert not conv.finite([np.inf])
