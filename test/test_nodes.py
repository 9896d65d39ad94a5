"""The simulator and planner nodes: closed loop in-process, bad input, and as processes."""
import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from trajectory_msgs.msg import MultiDOFJointTrajectory

from orbit_planner.ros.planner_node import PlannerNode
from orbit_sim.ros import conversions as conv
from orbit_sim.goals import dv_reference_kms, fitness, goal_from_name
from orbit_sim.dynamics import propagate_kepler
from orbit_sim.ros.sim_node import COMMAND_QOS, STATE_QOS, SimNode

from rosutil import (executor_with, ros_context, spin_until, start_process,
                     stop_process)

from nodeutil import FAST_GA, P, fly


@pytest.mark.parametrize('goal', ['polar_circular', 'sma_circular', 'raan_circular'])
def test_closed_loop_four_spacecraft_two_body_lockstep(goal):
    sim, planners = fly(goal)
    g = goal_from_name(goal)
    for name in sim.names:
        sc = sim.craft[name]
        true_fit = float(fitness(g, sim.elements(name)))
        ratio = sc.dv_total_kms / dv_reference_kms(g, *sc.spec.state_km())
        # The fuel profile (the default), bundled tanks, this file's reduced budget (60
        # generations per evolution, 40 polish rounds). Measured (sat1..sat4): polar 0.0075
        # 0.0068 0.0034 0.0008, sma 0.0046 0.0027 0.0033 ..., raan 0.0040 0.0006 0.0081
        # 0.0036: within the planner's 0.01 tolerance, which is the bound. Δv/dv_ref measured
        # 1.04-1.35, and 1.54 for sma sat3 (the reduced polish) → 1.6, the closed-loop goal.
        assert true_fit < 0.01, f'{name}: true final fitness {true_fit:.4f}'
        assert ratio < 1.6, f'{name}: dv {sc.dv_total_kms:.2f} km/s is {ratio:.2f} x dv_ref'
        assert sc.rejected == 0 and sc.missed_slots == 0 and sc.refused_burns == 0
    # The truth flew exactly the commanded impulses (no execution error).
    assert all(len(p['commanded']) == 30 for p in planners)
    assert sim.complete and sim.t_s == pytest.approx(36000.0)


def test_closed_loop_j2_and_execution_errors_with_replanning():
    errors = [P('exec_error_magnitude', 0.02), P('exec_error_pointing_deg', 1.0)]
    sim, planners = fly('polar_circular',
                        sim_params=[P('truth_model', 'j2'), *errors, P('seed', 3)],
                        planner_params=[P('replan', True), *errors])
    g = goal_from_name('polar_circular')
    # Measured (fuel profile, seed 3, replan when needed, the planners told the engine's
    # errors as the demo's --exec-error does): fitness 0.0099 0.0029 0.0023 0.0069. Not told
    # them, sat1 flew a 1000 m/s burn at the last slot and ended at 0.0128. The issue's
    # closed-loop goal is < 0.02 and <= 1.6 x: bounds 1.2x the worst fitness and 1.6.
    for name in sim.names:
        sc = sim.craft[name]
        assert float(fitness(g, sim.elements(name))) < 0.012
        assert sc.dv_total_kms < 1.6 * dv_reference_kms(g, *sc.spec.state_km())
        assert sc.refused_burns == 0
    # Every slot from slot 1 (slot 0 flies idle: a 400 N burn centred on t = 0 would ignite
    # before the start) was either planned afresh, kept (its prediction met the tolerance)
    # or replanned, and the errors made at least one spacecraft replan.
    assert all(len(p['history']) + p['kept'] == 29 for p in planners)
    assert any(len(p['history']) > 1 for p in planners)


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
    ([P('spacecraft', ['9bad'])], 'must start with an ASCII letter'),
    ([P('spacecraft', ['sät1'])], "'sät1' is not a ROS name token [A-Za-z][A-Za-z0-9_]*"),
    ([P('truth_model', 'sgp4')], "truth_model must be one of two_body, j2, not 'sgp4'"),
    ([P('sat1.a_km', math.nan)], 'sat1.a_km=nan is not a finite number'),
    ([P('sat1.isp_s', -3.0)], 'sat1.isp_s=-3.0 must be a finite positive number'),
    ([P('sat1.propellant_kg', math.nan)], 'sat1.propellant_kg=nan must be a finite number >= 0'),
    ([P('sat3.dry_mass_kg', 'heavy')], "sat3.dry_mass_kg='heavy' must be a number"),
    ([P('min_altitude_km', -1.0)], 'min_altitude_km = -1 is out of range: 0 to 100000 km'),
])
def test_bad_sim_parameters_stop_start_up_with_one_sentence(overrides, message):
    with ros_context() as ctx:
        with pytest.raises(ValueError) as info:
            SimNode(context=ctx, parameter_overrides=overrides)
        assert message in str(info.value)


@pytest.mark.parametrize('overrides, message', [
    ([P('frame', 'lvlh')], "frame must be one of eci, vnb, not 'lvlh'"),
    ([P('dv_levels_mps', [-5.0])], 'dv_levels_mps = -5 is out of range: 0 to 100000 m/s'),
    ([P('dv_levels_mps', [0.0, 50.0])], 'impulse levels must be finite and > 0 m/s, got 0'),
    ([P('objective', 'cheap')], "objective must be one of paper, fuel, not 'cheap'"),
    ([P('profile', 'cheap')], "profile must be one of paper, fuel, not 'cheap'"),
    ([P('goal_tolerance', -0.5)], 'goal_tolerance = -0.5 is out of range: 1e-09 to 10'),
    ([P('generations', -5)], 'generations = -5 is out of range: 1 to 100000, or 0 = not set'),
    ([P('pop_size', 10), P('elite', 10)], 'elite must be in [0, pop_size)'),
    ([P('isp_s', -3.0)], 'isp_s'),
    ([P('propellant_kg', -1.0)], 'propellant_kg'),
])
def test_bad_planner_plan_parameters_stop_start_up_with_one_sentence(overrides, message):
    with ros_context() as ctx:
        with pytest.raises(ValueError) as info:
            PlannerNode(context=ctx, namespace='/sat1', parameter_overrides=overrides)
        assert message in str(info.value) and '\n' not in str(info.value)


def test_planner_profiles_and_its_tank_through_parameters():
    with ros_context() as ctx:
        fuel = PlannerNode(context=ctx, namespace='/sat1')
        paper = PlannerNode(context=ctx, namespace='/sat2', parameter_overrides=[
            P('profile', 'paper'), P('objective', 'fuel'), P('goal_tolerance', 0.02),
            P('propellant_kg', 100.0)])
        try:
            f, p = fuel.base_config, paper.base_config
            assert (f.frame, f.directions, f.objective, f.dv_levels_kms) == \
                ('vnb', 'diagonal', 'fuel', (0.05, 0.1, 0.2, 0.4))
            assert (p.frame, p.dv_levels_kms, p.objective, p.goal_tolerance) == \
                ('eci', (0.2,), 'fuel', 0.02)
            # sat1's bundled tank: 290 kg on a 150 kg bus at 310 s → 3.27 km/s.
            assert fuel.propulsion.dv_capacity_kms() == pytest.approx(3.27, abs=0.005)
            assert paper.propulsion.propellant_kg == 100.0
        finally:
            fuel.destroy_node()
            paper.destroy_node()


def test_bad_parameters_as_a_process_exit_non_zero_without_traceback(tmp_path):
    proc = start_process('orbit_sim', '--ros-args', '-p', 'sat2.e:=1.5', log=tmp_path / 'log')
    assert proc.wait(timeout=60) == 2
    text = (tmp_path / 'log').read_text()
    assert 'orbit_sim: spacecraft sat2: e=1.5 must be in [0, 1)' in text
    assert 'Traceback' not in text
    proc = start_process('orbit_planner', '--ros-args', '-r', '__ns:=/sat1', '-p', 'goal:=geo',
                         log=tmp_path / 'log2')
    assert proc.wait(timeout=60) == 2
    assert "goal must be one of custom, constellation, polar_circular, raan_circular, " \
        "sma_circular, not 'geo'" in (tmp_path / 'log2').read_text()
    proc = start_process('orbit_planner', '--ros-args', '-r', '__ns:=/sat1', '-p',
                         'backend:=cuda', log=tmp_path / 'log3')
    assert proc.wait(timeout=60) == 2
    text = (tmp_path / 'log3').read_text()
    assert "orbit_planner: backend must be one of auto, numba, numpy, not 'cuda'" in text
    assert 'Traceback' not in text


def test_planner_ignores_non_finite_and_wrong_frame_states_then_plans(capfd):
    with ros_context() as ctx:
        planner = PlannerNode(context=ctx, namespace='/sat1',
                              parameter_overrides=FAST_GA)
        probe = __import__('rclpy').create_node('probe', context=ctx)
        pub = probe.create_publisher(Odometry, '/sat1/state', STATE_QOS)
        plans, diags, stderr = [], [], []
        probe.create_subscription(MultiDOFJointTrajectory, '/sat1/plan', plans.append, STATE_QOS)
        probe.create_subscription(DiagnosticArray, '/diagnostics', diags.append, STATE_QOS)

        def ignored() -> list[str]:
            """The planner's 'ignored' log lines as its logger wrote them (the console, not
            /rosout: one full run's /rosout reader got the lines logged before and not these
            two within 10 s, while the console had them)."""
            stderr.append(capfd.readouterr().err)
            tag = '[sat1.orbit_planner]: '
            return [line.split(tag, 1)[1] for line in ''.join(stderr).splitlines()
                    if tag + 'ignored' in line]
        with executor_with(ctx, planner, probe) as ex:
            assert spin_until(ex, lambda: pub.get_subscription_count() > 0, 20)
            r, v = np.array([7000.0, 0, 0]), np.array([0, 7.5, 0])
            pub.publish(conv.state_to_odometry([math.nan, 0, 0], v, 0.0, 'sat1'))
            wrong = conv.state_to_odometry(r, v, 0.0, 'sat1')
            wrong.header.frame_id = 'map'
            pub.publish(wrong)
            # Both were taken and refused (one ERROR each), and nothing was planned from them.
            assert spin_until(ex, lambda: len(ignored()) == 2, 10), "".join(stderr)
            assert ignored()[0] == 'ignored a non-finite state.'
            assert 'map' in ignored()[1], ignored()
            assert not planner.worker.handled and planner.plan is None
            pub.publish(conv.state_to_odometry(r * 1.5, v / np.sqrt(1.5) * 1.05, 0.0, 'sat1'))
            assert spin_until(ex, lambda: len(plans) >= 1, 60)
            t0, offs, dv, pos = conv.msg_to_plan(plans[0])
            # From slot 1 (slot 0 flies idle with a finite engine), predicted by a coast.
            assert t0 == 1200.0 and offs.tolist() == [1200.0 * k for k in range(29)]
            r1, _ = propagate_kepler(r * 1.5, v / np.sqrt(1.5) * 1.05, 1200.0)
            assert pos[0] == pytest.approx(r1, abs=1e-6)
            # The default fuel profile: every burn is one of its levels (m/s on the wire).
            mags = np.linalg.norm(dv, axis=1)[np.any(dv != 0, axis=1)]
            assert mags.size and np.all(np.min(np.abs(mags[:, None] - np.array(
                [0.05, 0.1, 0.2, 0.4])), axis=1) < 1e-9), mags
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
    ga_args = ['-p', 'generations:=50', '-p', 'replan_generations:=10',
               '-p', 'polish_rounds:=20']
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
    # Measured 0.0054 and 0.0030: within the planner's 0.01 tolerance, the bound.
    assert all(f < 0.01 for f in done.values()), done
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


