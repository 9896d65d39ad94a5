"""The planner node's settings from the simulator and its parameters, and the two hosts agree."""

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from trajectory_msgs.msg import MultiDOFJointTrajectory

from orbit_planner.ros.planner_node import PlannerNode
from orbit_sim.ros import conversions as conv
from orbit_sim.goals import fitness, goal_from_name
from orbit_sim.ros.sim_node import STATE_QOS, SimNode

from rosutil import (executor_with, ros_context, spin_until)

from nodeutil import FAST_GA, P


def test_planner_use_sim_time_is_a_default_the_command_line_turns_off():
    with ros_context() as ctx:
        on = PlannerNode(context=ctx, namespace='/sat1')
        off = PlannerNode(context=ctx, namespace='/sat2',
                          cli_args=['--ros-args', '-p', 'use_sim_time:=false'])
        try:
            assert on.get_parameter('use_sim_time').value is True
            assert on.get_clock().ros_time_is_active
            assert off.get_parameter('use_sim_time').value is False
            assert not off.get_clock().ros_time_is_active
        finally:
            on.destroy_node()
            off.destroy_node()


def test_planner_learns_the_slot_grid_from_the_simulators_mission_description():
    """Sim grid 6 slots of 900 s from 600 s; the planner has no grid parameters."""
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=[
            P('spacecraft', ['sat2']), P('start_time_s', 600.0), P('slot_s', 900.0),
            P('n_slots', 6), P('goal', 'polar_circular')])
        planner = PlannerNode(context=ctx, namespace='/sat2', parameter_overrides=FAST_GA)
        with executor_with(ctx, sim, planner) as ex:
            assert spin_until(ex, lambda: sim.finished, 60), sim.sim.next_slot
    from orbit_planner.types import SlotGrid
    assert planner.grid == SlotGrid(600.0, 900.0, 6) and not planner.grid_errors
    assert planner.mission.lockstep and planner.mission.spacecraft == ('sat2',)
    sc = sim.sim.craft['sat2']
    assert sc.missed_slots == 0 and sc.rejected == 0 and sorted(planner.commanded) == list(range(6))


def test_planner_grid_parameters_that_disagree_with_the_simulator_are_an_error():
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=[P('spacecraft', ['sat2']),
                                                        P('n_slots', 6), P('autostart', False)])
        planner = PlannerNode(context=ctx, namespace='/sat2', parameter_overrides=[
            *FAST_GA, P('n_slots', 5), P('slot_s', 1200.0)])
        probe = __import__('rclpy').create_node('probe', context=ctx)
        errors = []
        probe.create_subscription(
            DiagnosticArray, '/diagnostics',
            lambda m: errors.extend(s.message for s in m.status
                                    if s.level == DiagnosticStatus.ERROR), STATE_QOS)
        with executor_with(ctx, sim, planner, probe) as ex:
            assert spin_until(ex, lambda: errors, 20)
    assert 'slot grid disagrees with the simulator: n_slots 5 (simulator: 6)' in errors[0]
    assert planner.grid.n_slots == 5 and planner.grid_errors == errors[:1]


def test_planner_custom_goal_and_plan_deadline_through_parameters():
    """A custom goal reaches the GA; a deadline stops a huge plan early, reported WARN."""
    from orbit_sim.goals import Goal
    from orbit_sim.dynamics import elements_from_state, propagate_kepler
    custom = [P('goal', 'custom'), P('target_a_km', 20000.0), P('target_i_deg', 80.0),
              P('weight_a_km', 2.0), P('generations', 100000), P('plan_deadline_s', 0.5),
              P('replan', False), P('polish_rounds', 0), P('n_slots', 30),
              P('slot_s', 1200.0), P('mission_start_s', 0.0)]
    with ros_context() as ctx:
        planner = PlannerNode(context=ctx, namespace='/sat1', parameter_overrides=custom)
        probe = __import__('rclpy').create_node('probe', context=ctx)
        pub = probe.create_publisher(Odometry, '/sat1/state', STATE_QOS)
        plans, diags = [], []
        probe.create_subscription(MultiDOFJointTrajectory, '/sat1/plan', plans.append, STATE_QOS)
        probe.create_subscription(DiagnosticArray, '/diagnostics', diags.append, STATE_QOS)
        r, v = np.array([10000.0, 0, 0]), np.array([0, 6.0, 1.5])
        t0 = __import__('time').monotonic()
        with executor_with(ctx, planner, probe) as ex:
            assert spin_until(ex, lambda: pub.get_subscription_count() > 0 and planner.ready, 20)
            pub.publish(conv.state_to_odometry(r, v, 0.0, 'sat1'))
            assert spin_until(ex, lambda: plans and any(
                st.message.startswith('planned') for d in diags for st in d.status), 30)
        wall = __import__('time').monotonic() - t0
    assert planner.goal == Goal('custom', {'a_km': 20000.0, 'i_deg': 80.0},
                                {'a_km': 2.0, 'i_deg': 1.0})
    st = next(st for d in diags for st in d.status if st.message.startswith('planned'))
    vals = {kv.key: kv.value for kv in st.values}
    assert st.level == DiagnosticStatus.WARN and 'stopped early' in st.message
    assert vals['stopped_early'] == 'True' and int(vals['generation']) < 100000
    assert wall < 20.0                                # 100000 generations would take minutes
    # The reported fitness is the custom goal's on the plan's own final orbit.
    # The plan is of slots 1..29 (slot 0 flies idle with a finite engine), from the coast.
    _, _, dv, _ = conv.msg_to_plan(plans[0])
    rr, vv = propagate_kepler(r, v, 1200.0)
    for k in range(29):
        vv = vv + dv[k]
        if k < 28:
            rr, vv = propagate_kepler(rr, vv, 1200.0)
    f = float(fitness(planner.goal, elements_from_state(rr, vv)))
    assert float(vals['best_fitness']) == pytest.approx(f, rel=1e-5)


def test_ros_closed_loop_and_ros_free_loop_agree():
    """Same seeds, lockstep: the same commands and the same true final states."""
    from orbit_planner.onboard.cycle import OnboardCycle
    from orbit_planner.types import CycleConfig, SlotGrid
    from orbit_planner.onboard.closed_loop import fly_closed_loop
    from orbit_sim.execution import ExecutionError, execution_streams
    from orbit_sim.mission import MissionSim
    from orbit_sim.scenario import DEFAULT_SPACECRAFT
    names = ['sat4']
    ga = dict(generations=30, replan_generations=5, polish_rounds=2, pop_size=20, elite=4)
    sim_params = [P('spacecraft', names), P('truth_model', 'j2'), P('seed', 5),
                  P('exec_error_magnitude', 0.02), P('exec_error_pointing_deg', 1.0)]
    # mission_wait_s: under load /mission can take longer than the default 2 s to arrive;
    # the planner would then fall back to its own grid without knowing that the simulator
    # holds its clock, and stop plans on sim time (as it must in real time).
    planner_params = [P(k, v) for k, v in ga.items()] + [P('seed', 11),
                                                         P('plan_deadline_s', 120.0),
                                                         P('mission_wait_s', 30.0)]
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=sim_params)
        planners = [PlannerNode(context=ctx, namespace=f'/{n}', parameter_overrides=[
            P('goal', 'polar_circular'), *planner_params]) for n in names]
        with executor_with(ctx, sim, *planners) as ex:
            assert spin_until(ex, lambda: sim.finished, 180), sim.sim.next_slot
    ros = sim.sim
    from orbit_sim.gnss import GnssConfig
    # As the node: one stream each, and its GNSS receivers (on by default: the loop steps
    # to their fix times, so the truth takes the node's steps; the planners fly on truth).
    free = MissionSim([s for s in DEFAULT_SPACECRAFT if s.name in names], truth_model='j2',
                      execution_error=ExecutionError(0.02, 1.0),
                      rng=execution_streams(5, names), gnss={n: GnssConfig() for n in names},
                      gnss_seed=5)
    # The planner node's own GA settings (the fuel profile with these overrides, and its
    # tank's Δv budget), so both hosts plan with the same configuration.
    cfg = planners[0].cycle.ga_config
    assert cfg.objective == 'fuel' and cfg.pop_size == 20 and cfg.dv_budget_kms < 3.0

    class OverTheWire(OnboardCycle):
        """The ROS-free cycle fed the state as the node gets it: through Odometry in m.

        km → m → km can move a coordinate by an ulp, and the fuel objective's near-ties
        (equal Δv, fitness apart by ~1e-5) can then pick another plan: the hosts agree bit
        for bit on the same measured inputs, which this gives both."""

        def handle_slot(self, k, r_km, v_kms):
            r, v, _ = conv.odometry_to_state(conv.state_to_odometry(r_km, v_kms, 0.0, 'x'))
            return super().handle_slot(k, r, v)

    cycles = {n: OverTheWire(goal_from_name('polar_circular'), cfg, SlotGrid(),
                             CycleConfig(replan_generations=5, seed=11)) for n in names}
    res = fly_closed_loop(free, cycles, state_period_s=60.0)
    for n, p in zip(names, planners):
        assert ros.craft[n].missed_slots == 0 and ros.craft[n].rejected == 0
        # Same plans, slot by slot: the genes are equal (the GA's choices did not differ).
        assert [h['fitness'] for h in p.history] == pytest.approx(
            [h['fitness'] for h in cycles[n].history], rel=1e-9)
        ros_dv = np.array([p.commanded[k] for k in range(30)])
        free_dv = np.array([res.commands[n][k] for k in range(30)])
        np.testing.assert_array_equal(ros_dv, free_dv)
        # Measured: bit for bit (max difference 0.0). Both take the same 60 s truth steps
        # and draw the same execution errors; a difference here could only come from the
        # m <-> km conversion on the wire, which rounded nothing on this mission.
        np.testing.assert_array_equal(ros.craft[n].r_km, free.craft[n].r_km)
        np.testing.assert_array_equal(ros.craft[n].v_kms, free.craft[n].v_kms)
