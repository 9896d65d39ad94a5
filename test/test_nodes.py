"""The simulator and planner nodes: closed loop in-process, bad input, and as processes."""
import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from trajectory_msgs.msg import MultiDOFJointTrajectory

from orbit_planner.planner_node import PlannerNode
from orbit_sim import conversions as conv
from orbit_sim.goals import fitness, goal_from_name
from orbit_sim.sim_node import COMMAND_QOS, STATE_QOS, SimNode

from rosutil import executor_with, ros_context, spin_until, start_process, stop_process

# Smaller GA budgets than the defaults keep the suite quick; the goal is the paper's < 0.1.
FAST_GA = [Parameter('generations', value=120), Parameter('replan_generations', value=15),
           Parameter('polish_rounds', value=8),
           # Lockstep missions are deterministic unless a wall-time deadline cuts a plan:
           # a plan took up to 6.8 s on the loaded machine, against the default 10 s.
           Parameter('plan_deadline_s', value=120.0)]


def P(name, value):
    return Parameter(name, value=value)


def fly(goal, sim_params=(), planner_params=(), names=None, timeout_s=240.0):
    """Run sim + one planner per spacecraft to the end; return sim core and planners."""
    with ros_context() as ctx:
        sim_over = [P('goal', goal), *sim_params]
        if names:
            sim_over.append(P('spacecraft', list(names)))
        sim = SimNode(context=ctx, parameter_overrides=sim_over)
        planners = [PlannerNode(context=ctx, namespace=f'/{n}',
                                parameter_overrides=[P('goal', goal), *FAST_GA, *planner_params])
                    for n in sim.sim.names]
        with executor_with(ctx, sim, *planners) as ex:
            assert spin_until(ex, lambda: sim.finished, timeout_s), \
                f'mission did not finish; at slot {sim.sim.next_slot}'
            return sim.sim, [{'history': p.history, 'commanded': dict(p.commanded)}
                             for p in planners]


@pytest.mark.parametrize('goal', ['polar_circular', 'sma_circular', 'raan_circular'])
def test_closed_loop_four_spacecraft_two_body_lockstep(goal):
    sim, planners = fly(goal)
    g = goal_from_name(goal)
    for name in sim.names:
        sc = sim.craft[name]
        true_fit = float(fitness(g, sim.elements(name)))
        # Measured (sat1..sat4): polar 0.0043 0.0032 0.0034 0.0055, sma 0.0031 0.0033
        # 0.0025 0.0022, raan 0.0050 0.0041 0.0051 0.0022; worst 0.0055 → 0.009 bound.
        assert true_fit < 0.009, f'{name}: true final fitness {true_fit:.4f}'
        assert sc.rejected == 0 and sc.missed_slots == 0
    # The truth flew exactly the commanded impulses (no execution error).
    assert all(len(p['commanded']) == 30 for p in planners)
    assert sim.complete and sim.t_s == pytest.approx(36000.0)


def test_closed_loop_j2_and_execution_errors_with_replanning():
    sim, planners = fly('polar_circular',
                        sim_params=[P('truth_model', 'j2'), P('exec_error_magnitude', 0.02),
                                    P('exec_error_pointing_deg', 1.0), P('seed', 3)],
                        planner_params=[P('replan', True)])
    g = goal_from_name('polar_circular')
    # Measured: 0.0072, 0.0037, 0.0114, 0.0062 (seed 3); 1.5x the worst.
    for name in sim.names:
        assert float(fitness(g, sim.elements(name))) < 0.017
    # Replanning ran after every executed slot except the last.
    assert all(len(p['history']) == 30 for p in planners)


def test_bad_commands_are_rejected_counted_and_the_sim_keeps_running():
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=[
            P('spacecraft', ['sat1']), P('lockstep_timeout_s', 600.0)])
        probe = __import__('rclpy').create_node('probe', context=ctx)
        pub = probe.create_publisher(Vector3Stamped, '/sat1/dv_command', COMMAND_QOS)
        diags, states = [], []
        probe.create_subscription(DiagnosticArray, '/diagnostics', diags.append, STATE_QOS)
        probe.create_subscription(Odometry, '/sat1/state', states.append, STATE_QOS)
        with executor_with(ctx, sim, probe) as ex:
            assert spin_until(ex, lambda: states and pub.get_subscription_count() > 0, 20)
            good = conv.dv_to_command([0.0, 0.0, 0.0], 0.0)
            bad = []
            m = conv.dv_to_command([0.1, 0, 0], 0.0)
            m.header.frame_id = 'base_link'
            bad.append(m)                                            # wrong frame
            bad.append(conv.dv_to_command([math.nan, 0, 0], 0.0))    # non-finite
            bad.append(conv.dv_to_command([2.0, 0, 0], 0.0))         # 2000 m/s > limit
            bad.append(conv.dv_to_command([0.1, 0, 0], 10.5))        # not a slot time
            bad.append(conv.dv_to_command([0.1, 0, 0], 36000.0))     # slot 30: beyond the last
            for msg in bad:
                pub.publish(msg)
            assert spin_until(ex, lambda: sim.sim.craft['sat1'].rejected == 5, 20)
            assert sim.sim.next_slot == 0                  # nothing bad was applied
            pub.publish(good)
            assert spin_until(ex, lambda: sim.sim.next_slot == 1, 20)
            pub.publish(good)                              # slot 0 again: now in the past
            assert spin_until(ex, lambda: sim.sim.craft['sat1'].rejected == 6, 20)

            def reported_six():
                return any(kv.key == 'rejected_commands' and kv.value == '6'
                           for d in diags for s in d.status for kv in s.values)
            assert spin_until(ex, reported_six, 20)
            # Still answering: a good command for slot 1 moves it on.
            n_states = len(states)
            pub.publish(conv.dv_to_command([0.0, 0.2, 0.0], 1200.0))
            assert spin_until(ex, lambda: sim.sim.next_slot == 2 and len(states) > n_states, 20)
            assert np.allclose(sim.sim.craft['sat1'].last_dv_kms, [0, 0.2, 0])


@pytest.mark.parametrize('overrides, message', [
    ([P('sat1.e', 1.2)], 'must be in [0, 1)'),
    ([P('sat1.e', -0.1)], 'must be in [0, 1)'),
    ([P('sat1.a_km', 6000.0)], "below the Earth's surface"),
    ([P('spacecraft', ['sat1', 'nosuch'])], "'nosuch' is not bundled"),
    ([P('spacecraft', ['9bad'])], 'must start with a letter'),
    ([P('truth_model', 'sgp4')], "truth_model must be 'two_body' or 'j2'"),
])
def test_bad_sim_parameters_stop_start_up_with_one_sentence(overrides, message):
    with ros_context() as ctx:
        with pytest.raises(ValueError) as info:
            SimNode(context=ctx, parameter_overrides=overrides)
        assert message in str(info.value)


def test_bad_parameters_as_a_process_exit_non_zero_without_traceback(tmp_path):
    proc = start_process('orbit_sim', '--ros-args', '-p', 'sat2.e:=1.5', log=tmp_path / 'log')
    assert proc.wait(timeout=60) == 2
    text = (tmp_path / 'log').read_text()
    assert 'orbit_sim: spacecraft sat2: e=1.5 must be in [0, 1)' in text
    assert 'Traceback' not in text
    proc = start_process('orbit_planner', '--ros-args', '-r', '__ns:=/sat1', '-p', 'goal:=geo',
                         log=tmp_path / 'log2')
    assert proc.wait(timeout=60) == 2
    assert "unknown goal 'geo'" in (tmp_path / 'log2').read_text()
    proc = start_process('orbit_planner', '--ros-args', '-r', '__ns:=/sat1', '-p',
                         'backend:=cuda', log=tmp_path / 'log3')
    assert proc.wait(timeout=60) == 2
    text = (tmp_path / 'log3').read_text()
    assert "orbit_planner: backend must be 'auto', 'numpy' or 'numba'" in text
    assert 'Traceback' not in text


def test_planner_ignores_non_finite_and_wrong_frame_states_then_plans():
    with ros_context() as ctx:
        planner = PlannerNode(context=ctx, namespace='/sat1',
                              parameter_overrides=FAST_GA)
        probe = __import__('rclpy').create_node('probe', context=ctx)
        pub = probe.create_publisher(Odometry, '/sat1/state', STATE_QOS)
        plans, diags = [], []
        probe.create_subscription(MultiDOFJointTrajectory, '/sat1/plan', plans.append, STATE_QOS)
        probe.create_subscription(DiagnosticArray, '/diagnostics', diags.append, STATE_QOS)
        with executor_with(ctx, planner, probe) as ex:
            assert spin_until(ex, lambda: pub.get_subscription_count() > 0, 20)
            r, v = np.array([7000.0, 0, 0]), np.array([0, 7.5, 0])
            pub.publish(conv.state_to_odometry([math.nan, 0, 0], v, 0.0, 'sat1'))
            wrong = conv.state_to_odometry(r, v, 0.0, 'sat1')
            wrong.header.frame_id = 'map'
            pub.publish(wrong)
            spin_until(ex, lambda: False, 1.0)
            assert not planner._handled and planner.plan is None
            pub.publish(conv.state_to_odometry(r * 1.5, v / np.sqrt(1.5) * 1.05, 0.0, 'sat1'))
            assert spin_until(ex, lambda: len(plans) >= 1, 60)
            t0, offs, dv, pos = conv.msg_to_plan(plans[0])
            assert t0 == 0.0 and offs.tolist() == [1200.0 * k for k in range(30)]
            assert pos[0] == pytest.approx(r * 1.5)
            np.testing.assert_allclose(np.linalg.norm(dv, axis=1)[np.any(dv != 0, axis=1)], 0.2)
            # Progress while the GA runs, then the finished plan, on /diagnostics.
            assert spin_until(ex, lambda: any(st.message.startswith('planned') for d in diags
                                              for st in d.status), 10)
            progress = [{kv.key: kv.value for kv in st.values} for d in diags for st in d.status
                        if st.message.startswith('planning')]
            assert progress and {'generation', 'best_fitness', 'evaluations',
                                 'wall_s'} <= set(progress[0])


def test_nodes_as_separate_processes_close_the_loop_over_dds(tmp_path):
    """orbit_sim and one orbit_planner per spacecraft as console scripts, as a user runs them."""
    names = ['sat2', 'sat4']
    ga_args = ['-p', 'generations:=100', '-p', 'replan_generations:=10',
               '-p', 'polish_rounds:=6']
    procs = [start_process('orbit_sim', '--ros-args', '-p', f'spacecraft:=[{",".join(names)}]',
                           '-p', 'goal:=polar_circular', '-p', 'lockstep_timeout_s:=60.0',
                           log=tmp_path / 'sim.log')]
    procs += [start_process('orbit_planner', '--ros-args', '-r', f'__ns:=/{n}', *ga_args,
                            log=tmp_path / f'{n}.log') for n in names]
    done = {}
    try:
        with ros_context() as ctx:
            probe = __import__('rclpy').create_node('probe', context=ctx)

            def on_diag(msg):
                for st in msg.status:
                    vals = {kv.key: kv.value for kv in st.values}
                    if st.name.startswith('orbit_sim: ') and st.message == 'mission complete':
                        done[st.hardware_id] = float(vals['fitness'])
            probe.create_subscription(DiagnosticArray, '/diagnostics', on_diag, STATE_QOS)
            with executor_with(ctx, probe) as ex:
                ok = spin_until(ex, lambda: len(done) == len(names), 240, step_s=0.1)
    finally:
        codes = [stop_process(p) for p in procs]
    logs = {f.name: f.read_text()[-2000:] for f in tmp_path.glob('*.log')}
    assert ok, f'mission did not complete over DDS: {done} {logs}'
    assert all(f < 0.1 for f in done.values()), done
    assert codes == [0, 0, 0], (codes, logs)


def test_parameters_file_sets_the_orbits_and_the_planner(tmp_path):
    from pathlib import Path
    import yaml
    import rclpy
    from rclpy.context import Context
    src = Path(__file__).resolve().parent.parent / 'config' / 'mission.yaml'
    doc = yaml.safe_load(src.read_text())
    doc['orbit_sim']['ros__parameters']['spacecraft'] = ['sat1', 'extra']
    doc['orbit_sim']['ros__parameters']['extra'] = {
        'a_km': 30000.0, 'e': 0.3, 'i_deg': 10.0, 'raan_deg': 1.0, 'argp_deg': 2.0, 'nu_deg': 3.0}
    doc['/**/orbit_planner']['ros__parameters']['goal'] = 'raan_circular'
    path = tmp_path / 'mission.yaml'
    path.write_text(yaml.safe_dump(doc))
    ctx = Context()
    rclpy.init(context=ctx, args=['--ros-args', '--params-file', str(path)])
    try:
        sim = SimNode(context=ctx)
        planner = PlannerNode(context=ctx, namespace='/extra')
        assert sim.sim.names == ['sat1', 'extra']
        assert sim.sim.craft['extra'].spec.a_km == 30000.0
        assert sim.sim.craft['sat1'].spec.i_deg == 70.0
        assert planner.goal.name == 'raan_circular' and planner.craft == 'extra'
        sim.destroy_node()
        planner.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize('margin', [None])     # 0.0 (the old default): 1-16 rejected here
def test_free_running_real_time_factor_mode(margin):
    """No lockstep: sim time runs at real_time_factor × wall time; commands go a slot ahead."""
    rtf = 3000.0                      # a 1200 s slot every 0.4 s of wall time
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=[
            P('spacecraft', ['sat2']), P('lockstep', False), P('real_time_factor', rtf),
            P('goal', 'polar_circular'), P('autostart', False)])
        planner = PlannerNode(context=ctx, namespace='/sat2', parameter_overrides=[
            *FAST_GA, P('generations', 60), P('replan_generations', 5), P('polish_rounds', 2),
            *([] if margin is None else [P('command_margin_s', margin)])])
        with executor_with(ctx, sim, planner) as ex:
            # Start once the planner's kernels are loaded (~1 s = 2.5 slots at this factor).
            assert spin_until(ex, lambda: planner.ready, 30)
            sim.start()
            t_wall0 = __import__('time').monotonic()
            assert spin_until(ex, lambda: sim.sim.t_s >= 6000.0, 30)
            ratio = sim.sim.t_s / (__import__('time').monotonic() - t_wall0)
            assert spin_until(ex, lambda: sim.finished, 60)
    sc = sim.sim.craft['sat2']
    # Sim time ran at about the requested factor (loose: the machine is shared).
    assert 0.5 * rtf < ratio < 1.2 * rtf
    # The first plan cannot beat slot 0 in real time (the sim does not wait); after that,
    # commands arrive a slot ahead. One more slot of slack for a slow first plan.
    assert sc.missed_slots <= 3, sc.missed_slots
    assert sc.dv_total_kms > 1.0
    # The default command margin stops each plan early enough that its command arrives
    # before its slot: none is rejected as past-slot over the whole mission.
    assert sc.rejected == 0, sc.rejected


# --------------------------------------------------------------------------- planner side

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
    from orbit_planner.autonomy import SlotGrid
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
    from orbit_planner.goals import Goal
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
    _, _, dv, _ = conv.msg_to_plan(plans[0])
    rr, vv = r, v
    for k in range(30):
        vv = vv + dv[k]
        if k < 29:
            rr, vv = propagate_kepler(rr, vv, 1200.0)
    f = float(fitness(planner.goal, elements_from_state(rr, vv)))
    assert float(vals['best_fitness']) == pytest.approx(f, rel=1e-5)


def test_ros_closed_loop_and_ros_free_loop_agree():
    """Same seeds, lockstep: the same commands and the same true final states."""
    from orbit_planner.autonomy import CycleConfig, OnboardCycle, SlotGrid, fly_closed_loop
    from orbit_planner.ga import GAConfig
    from orbit_sim.mission import ExecutionError, MissionSim
    from orbit_sim.scenario import DEFAULT_SPACECRAFT
    names = ['sat4']
    ga = dict(generations=30, replan_generations=5, polish_rounds=2, pop_size=20, elite=4)
    sim_params = [P('spacecraft', names), P('truth_model', 'j2'), P('seed', 5),
                  P('exec_error_magnitude', 0.02), P('exec_error_pointing_deg', 1.0)]
    planner_params = [P(k, v) for k, v in ga.items()] + [P('seed', 11),
                                                         P('plan_deadline_s', 120.0)]
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=sim_params)
        planners = [PlannerNode(context=ctx, namespace=f'/{n}', parameter_overrides=[
            P('goal', 'polar_circular'), *planner_params]) for n in names]
        with executor_with(ctx, sim, *planners) as ex:
            assert spin_until(ex, lambda: sim.finished, 180), sim.sim.next_slot
    ros = sim.sim
    free = MissionSim([s for s in DEFAULT_SPACECRAFT if s.name in names], truth_model='j2',
                      execution_error=ExecutionError(0.02, 1.0), rng=np.random.default_rng(5))
    cfg = GAConfig(pop_size=20, elite=4, generations=30, polish_rounds=2)
    cycles = {n: OnboardCycle(goal_from_name('polar_circular'), cfg, SlotGrid(),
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
