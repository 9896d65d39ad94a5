"""The navigation on ROS (issue #32): the simulator's GNSS messages, the orbit_nav node and
a planner that flies on its estimate, in-process; and the ROS and ROS-free hosts agree."""
from __future__ import annotations

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistWithCovarianceStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import NavSatFix

from orbit_nav.navigator import navigators_for
from orbit_nav.ros.nav_node import NavNode
from orbit_planner.onboard.closed_loop import fly_closed_loop
from orbit_planner.onboard.cycle import OnboardCycle
from orbit_planner.ros.planner_node import PlannerNode
from orbit_planner.types import CycleConfig, SlotGrid
from orbit_sim.execution import ExecutionError, execution_streams
from orbit_sim.gnss import GnssConfig
from orbit_sim.goals import fitness, goal_from_name
from orbit_sim.mission import MissionSim
from orbit_sim.ros import conversions as conv
from orbit_sim.ros.interface import NAV_QOS, STATE_QOS
from orbit_sim.ros.sim_node import SimNode
from orbit_sim.scenario import DEFAULT_SPACECRAFT

from nodeutil import P
from rosutil import executor_with, ros_context, spin_until

NAMES = ['sat4']
GA = dict(generations=30, replan_generations=5, polish_rounds=2, pop_size=20, elite=4)
SIM = [P('spacecraft', NAMES), P('truth_model', 'j2'), P('seed', 5),
       P('exec_error_magnitude', 0.02), P('exec_error_pointing_deg', 1.0),
       P('sat4.thrust_scale', 0.95)]
NAV = [P('exec_error_magnitude', 0.02), P('exec_error_pointing_deg', 1.0)]
PLANNER = [P('goal', 'polar_circular'), P('navigation', 'gnss'), P('seed', 11),
           P('plan_deadline_s', 120.0), P('mission_wait_s', 30.0),
           P('exec_error_magnitude', 0.02), P('exec_error_pointing_deg', 1.0),
           *(P(k, v) for k, v in GA.items())]


@pytest.fixture(scope='module')
def ros_mission():
    """sim + orbit_nav + planner for sat4 (J2, 2 %/1° execution errors, a 5 % weak engine),
    with what the wire carried."""
    got = {'fix': [], 'vel': [], 'odom': [], 'diag': []}
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=SIM)
        nav = NavNode(context=ctx, namespace='/sat4', parameter_overrides=NAV)
        planner = PlannerNode(context=ctx, namespace='/sat4', parameter_overrides=PLANNER)
        tap = rclpy_node(ctx)
        tap.create_subscription(NavSatFix, '/sat4/gnss/fix', got['fix'].append, NAV_QOS)
        tap.create_subscription(TwistWithCovarianceStamped, '/sat4/gnss/velocity',
                                got['vel'].append, NAV_QOS)
        tap.create_subscription(Odometry, '/sat4/odometry/filtered', got['odom'].append,
                                NAV_QOS)
        tap.create_subscription(DiagnosticArray, '/diagnostics', got['diag'].append,
                                STATE_QOS)
        with executor_with(ctx, sim, nav, planner, tap) as ex:
            assert spin_until(ex, lambda: sim.finished, 300), sim.sim.next_slot
            spin_until(ex, lambda: False, 0.3)
        yield sim.sim, nav, planner, got


def rclpy_node(ctx):
    from rclpy.node import Node
    return Node('nav_tap', context=ctx)


def test_the_wire_carries_gnss_and_the_estimate(ros_mission):
    sim, nav, planner, got = ros_mission
    # A fix and a velocity every 30 s over 36 000 s (none lost in-process), same stamps.
    assert len(got['fix']) == len(got['vel']) == 1201
    assert got['fix'][5].header.stamp == got['vel'][5].header.stamp
    assert got['fix'][5].header.frame_id == 'sat4/gnss'
    assert got['fix'][5].position_covariance[0] == pytest.approx(100.0)   # (10 m)²
    odom = got['odom'][-1]
    assert odom.header.frame_id == 'eci' and odom.child_frame_id == 'sat4'
    cov = conv.odometry_covariance(odom)
    assert 0.5 < math.sqrt(cov[0, 0]) * 1000 < 10.0       # m: a few metres per axis
    assert np.all(np.isfinite([o.pose.pose.position.x for o in got['odom']]))
    status = [s for a in got['diag'] for s in a.status if s.name == 'orbit_nav: sat4']
    values = {kv.key: kv.value for kv in status[-1].values}
    assert float(values['thrust_scale']) == pytest.approx(0.95, abs=0.02)
    assert int(values['fixes_accepted']) >= 1190 and int(values['filter_resets']) == 0


def test_the_planner_flies_on_the_estimate_and_calibrates(ros_mission):
    sim, nav, planner, got = ros_mission
    sc = sim.craft['sat4']
    assert sc.missed_slots == 0 and sc.rejected == 0 and sc.late_commands == 0
    # J2, 2 % and 1° execution errors and a 5 % weak engine the planner is not told:
    # measured fitness 0.0036 here; the goal is 0.01.
    assert float(fitness(goal_from_name('polar_circular'), sim.elements('sat4'))) < 0.01
    assert planner.cycle.thrust_scale == pytest.approx(0.95, abs=0.02)
    assert planner.cycle.thrust_scale != 1.0


def test_ros_and_ros_free_navigation_loops_agree(ros_mission):
    """The same seeds through the same filter core: the same commands and final state. The
    ROS-free loop is fed what the wire carries (fixes through NavSatFix in degrees and
    metres, states and covariances through Odometry), so both hosts see the same bits."""
    ros, nav, planner, _ = ros_mission
    free = MissionSim([s for s in DEFAULT_SPACECRAFT if s.name in NAMES], truth_model='j2',
                      execution_error=ExecutionError(0.02, 1.0), rng=execution_streams(5, NAMES),
                      gnss={'sat4': GnssConfig()}, gnss_seed=5, thrust_scale={'sat4': 0.95})
    navs = navigators_for(free, magnitude_sigma=0.02, pointing_sigma_deg=1.0)
    fix_of = navs['sat4'].fix

    def over_the_wire(fix):
        return fix_of(conv.msgs_to_fix(*conv.fix_to_msgs(fix, 'sat4')))
    navs['sat4'].fix = over_the_wire
    command_of = navs['sat4'].command
    navs['sat4'].command = lambda k, dv: command_of(k, conv.command_to_dv(
        conv.dv_to_command(dv, 0.0))[0])

    class OverTheWire(OnboardCycle):
        def handle_slot(self, k, r_km, v_kms, cov=None):
            msg = conv.state_to_odometry(r_km, v_kms, 0.0, 'x', cov)
            r, v, _ = conv.odometry_to_state(msg)
            return super().handle_slot(k, r, v, conv.odometry_covariance(msg))

    cfg = planner.cycle.calibration.nominal(planner.cycle.ga_config)
    cycles = {'sat4': OverTheWire(goal_from_name('polar_circular'), cfg, SlotGrid(),
                                  CycleConfig(replan_generations=5, seed=11))}
    res = fly_closed_loop(free, cycles, state_period_s=60.0, navigators=navs)
    assert [h['fitness'] for h in planner.history] == pytest.approx(
        [h['fitness'] for h in cycles['sat4'].history], rel=1e-9)
    # The planned (delivered) Δv; what went to the engine is that over the thrust scale,
    # and the equal final truths say it was the same too.
    ros_dv = np.array([planner.commanded[k] for k in range(30)])
    free_dv = np.array([cycles['sat4'].commanded[k] for k in range(30)])
    np.testing.assert_array_equal(ros_dv, free_dv)
    assert np.count_nonzero(np.linalg.norm(free_dv, axis=1)) >= 3
    sent = np.array([np.linalg.norm(res.commands['sat4'][k]) for k in range(30)])
    assert np.max(sent / np.maximum(np.linalg.norm(free_dv, axis=1), 1e-30)) > 1.03
    np.testing.assert_array_equal(ros.craft['sat4'].r_km, free.craft['sat4'].r_km)
    assert nav.navigator.filter.thrust_scale == navs['sat4'].filter.thrust_scale


def test_orbit_nav_refuses_bad_messages_and_needs_a_namespace():
    """A GNSS message with NaN, a non-positive covariance or two stamps apart is one logged
    sentence and counted, never fed to the filter; no namespace is one sentence, exit 2."""
    import subprocess
    import sys
    from rclpy.node import Node
    from orbit_sim.gnss import GnssFix
    from orbit_sim.ros.interface import MISSION_QOS, MissionInfo, mission_to_msg
    from diagnostic_msgs.msg import DiagnosticStatus
    with ros_context() as ctx:
        nav = NavNode(context=ctx, namespace='/sat1')
        pub = Node('feeder', context=ctx)
        mission = pub.create_publisher(DiagnosticStatus, '/mission', MISSION_QOS)
        fix_pub = pub.create_publisher(NavSatFix, '/sat1/gnss/fix', NAV_QOS)
        vel_pub = pub.create_publisher(TwistWithCovarianceStamped, '/sat1/gnss/velocity',
                                       NAV_QOS)
        odom = []
        pub.create_subscription(Odometry, '/sat1/odometry/filtered', odom.append, NAV_QOS)
        mission.publish(mission_to_msg(MissionInfo(
            0.0, 1200.0, 30, ('sat1',), True, 0.0, engines=(('sat1', 400.0, 310.0, 440.0),),
            epoch_utc='2026-03-20T12:00:00Z')))
        good = GnssFix(0.0, 0.3, 1.2, 600.0, np.array([10.0, 7000.0, 5.0]), 10.0, 0.05, False)
        bad_nan = good._replace(t_s=30.0, lat_rad=float('nan'))
        with executor_with(ctx, nav, pub) as ex:
            assert spin_until(ex, lambda: nav.navigator is not None, 10)
            for fix in (good, bad_nan):
                f, v = conv.fix_to_msgs(fix, 'sat1')
                vel_pub.publish(v)
                fix_pub.publish(f)
            f, v = conv.fix_to_msgs(good._replace(t_s=60.0), 'sat1')
            v.header.stamp = conv.time_msg(61.0)           # never pairs: kept, not taken
            vel_pub.publish(v)
            fix_pub.publish(f)
            f, v = conv.fix_to_msgs(good._replace(t_s=90.0), 'sat1')
            f.position_covariance = [0.0] * 9
            vel_pub.publish(v)
            fix_pub.publish(f)
            assert spin_until(ex, lambda: nav.bad_messages == 2 and odom, 10), nav.bad_messages
            spin_until(ex, lambda: False, 0.3)
        assert nav.navigator.filter.accepted == 0 and nav.navigator.filter.started
        assert len(odom) == 1 and all(np.isfinite(odom[0].pose.covariance))
    run = subprocess.run([sys.executable, '-m', 'orbit_nav.ros.nav_node'], capture_output=True,
                         text=True, timeout=60)
    assert run.returncode == 2
    assert run.stderr.strip().endswith('orbit_nav needs a namespace (-r __ns:=/sat1) or the '
                                       'spacecraft parameter')
