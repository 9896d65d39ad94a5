"""The simulator and planner nodes: closed loop in-process, bad input, and as processes."""
import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from trajectory_msgs.msg import MultiDOFJointTrajectory

from orbit_planner.ros.planner_node import PlannerNode
from orbit_sim.ros import conversions as conv
from orbit_sim.goals import dv_reference_kms, fitness, goal_from_name
from orbit_sim.ros.sim_node import COMMAND_QOS, STATE_QOS, SimNode

from rosutil import (collect_rosout, executor_with, ros_context, spin_until, start_process,
                     stop_process)

# Smaller GA budgets than the defaults keep the suite quick; the goal is the paper's < 0.1.
FAST_GA = [Parameter('generations', value=60), Parameter('replan_generations', value=15),
           Parameter('polish_rounds', value=40),
           # Lockstep missions are deterministic unless a wall-time deadline cuts a plan:
           # a plan took up to 6.8 s on the loaded machine, against the default 10 s.
           Parameter('plan_deadline_s', value=120.0)]


def P(name, value):
    return Parameter(name, value=value)


# The paper's encoding burns 5-6 km/s, more than the bundled tanks hold (1.6x the textbook
# Δv, about 2.3-3.3 km/s): with them the closed loop runs dry and misses the goal (measured
# true fitness 0.26-0.54, 13-15 refused burns each). Tests that fly the paper's profile
# give the simulator 2000 kg of propellant (8.1 km/s); the default fuel profile fits the
# bundled tanks.
BIG_TANKS = [P(f'sat{k}.propellant_kg', 2000.0) for k in range(1, 5)]
PAPER_PLANNER = [P('profile', 'paper'), P('propellant_kg', 2000.0)]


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
            return sim.sim, [{'history': p.history, 'commanded': dict(p.commanded),
                              'kept': p.cycle.kept_slots} for p in planners]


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
    sim, planners = fly('polar_circular',
                        sim_params=[P('truth_model', 'j2'), P('exec_error_magnitude', 0.02),
                                    P('exec_error_pointing_deg', 1.0), P('seed', 3)],
                        planner_params=[P('replan', True)])
    g = goal_from_name('polar_circular')
    # Measured (fuel profile, seed 3, replan when needed): fitness 0.0075 0.0043 0.0075
    # 0.0049 (every-slot replanning gave 0.0069 0.0078 0.0040 0.0078); the closed-loop goal is < 0.02 and <= 1.6 x: bounds 1.5x the
    # worst fitness and the goal's 1.6.
    for name in sim.names:
        sc = sim.craft[name]
        assert float(fitness(g, sim.elements(name))) < 0.012
        assert sc.dv_total_kms < 1.6 * dv_reference_kms(g, *sc.spec.state_km())
        assert sc.refused_burns == 0
    # Every slot after the first was either kept (its prediction met the tolerance) or
    # replanned, and the errors made at least one spacecraft replan. Measured: plans 2 2 1 2.
    assert all(len(p['history']) + p['kept'] == 30 for p in planners)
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


def test_planner_ignores_non_finite_and_wrong_frame_states_then_plans():
    with ros_context() as ctx:
        planner = PlannerNode(context=ctx, namespace='/sat1',
                              parameter_overrides=FAST_GA)
        probe = __import__('rclpy').create_node('probe', context=ctx)
        pub = probe.create_publisher(Odometry, '/sat1/state', STATE_QOS)
        plans, diags, logs = [], [], []
        probe.create_subscription(MultiDOFJointTrajectory, '/sat1/plan', plans.append, STATE_QOS)
        probe.create_subscription(DiagnosticArray, '/diagnostics', diags.append, STATE_QOS)
        collect_rosout(probe, logs)

        def ignored() -> list[str]:
            return [text for name, _, text in logs
                    if name == 'sat1.orbit_planner' and text.startswith('ignored')]
        with executor_with(ctx, planner, probe) as ex:
            assert spin_until(ex, lambda: pub.get_subscription_count() > 0, 20)
            r, v = np.array([7000.0, 0, 0]), np.array([0, 7.5, 0])
            pub.publish(conv.state_to_odometry([math.nan, 0, 0], v, 0.0, 'sat1'))
            wrong = conv.state_to_odometry(r, v, 0.0, 'sat1')
            wrong.header.frame_id = 'map'
            pub.publish(wrong)
            # Both were taken and refused (one ERROR each), and nothing was planned from them.
            assert spin_until(ex, lambda: len(ignored()) == 2, 10), logs
            assert ignored()[0] == 'ignored a non-finite state.'
            assert 'map' in ignored()[1], ignored()
            assert not planner._handled and planner.plan is None
            pub.publish(conv.state_to_odometry(r * 1.5, v / np.sqrt(1.5) * 1.05, 0.0, 'sat1'))
            assert spin_until(ex, lambda: len(plans) >= 1, 60)
            t0, offs, dv, pos = conv.msg_to_plan(plans[0])
            assert t0 == 0.0 and offs.tolist() == [1200.0 * k for k in range(30)]
            assert pos[0] == pytest.approx(r * 1.5)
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


@pytest.mark.parametrize('margin', [None])     # 0.0 (the old default): 1-16 rejected here
def test_free_running_real_time_factor_mode(margin):
    """No lockstep: sim time runs at real_time_factor × wall time; commands go a slot ahead."""
    rtf = 3000.0                      # a 1200 s slot every 0.4 s of wall time
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=[
            P('spacecraft', ['sat2']), P('lockstep', False), P('real_time_factor', rtf),
            P('goal', 'polar_circular'), P('autostart', False), *BIG_TANKS[1:2]])
        # The paper's profile: this test is about timing in real time, and its cheaper
        # plans leave the most slack at 0.4 s of wall time per slot.
        planner = PlannerNode(context=ctx, namespace='/sat2', parameter_overrides=[
            *FAST_GA, *PAPER_PLANNER, P('generations', 60), P('replan_generations', 5),
            P('polish_rounds', 2),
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


# --------------------------------------------------------------------------- propellant, safety

# Unbundled test spacecraft given by parameters. 'doomed': perigee 50 km altitude, from
# apoapsis, descends through 100 km at t = 2554 s (between slots 2 and 3). 'leo': perigee
# 272 km, safe until commanded.
DOOMED_ELEMENTS = {'a_km': 7000.0, 'e': 1.0 - 6428.0 / 7000.0, 'i_deg': 51.6,
                   'raan_deg': 10.0, 'argp_deg': 30.0, 'nu_deg': 180.0}
LEO_ELEMENTS = {'a_km': 7000.0, 'e': 0.05, 'i_deg': 51.6, 'raan_deg': 10.0, 'argp_deg': 30.0,
                'nu_deg': 180.0}


def _element_params(name, elements):
    return [P(f'{name}.{k}', v) for k, v in elements.items()]


def _descent_oracle_s(r, v, t_max, r_min):
    """Independent check: DOP853 with a terminal event at |r| = r_min (two-body)."""
    from scipy.integrate import solve_ivp
    from orbit_sim.dynamics import MU_EARTH_KM3_S2 as mu

    def rhs(_t, y):
        return np.concatenate([y[3:], -mu * y[:3] / np.linalg.norm(y[:3]) ** 3])

    def event(_t, y):
        return np.linalg.norm(y[:3]) - r_min
    event.terminal, event.direction = True, -1
    sol = solve_ivp(rhs, (0, t_max), np.concatenate([r, v]), method='DOP853', rtol=1e-12,
                    atol=1e-10, events=event)
    return float(sol.t_events[0][0])


def test_sim_diagnostics_carry_mass_propellant_refusals_and_loss():
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=[
            P('spacecraft', ['sat1', 'doomed']), *_element_params('doomed', DOOMED_ELEMENTS),
            P('sat1.propellant_kg', 1), P('lockstep', False), P('autostart', False),
            P('goal', 'polar_circular')])
        probe = __import__('rclpy').create_node('probe', context=ctx)
        pub = probe.create_publisher(Vector3Stamped, '/sat1/dv_command', COMMAND_QOS)
        diags, doomed_states = [], []
        probe.create_subscription(DiagnosticArray, '/diagnostics', diags.append, STATE_QOS)
        probe.create_subscription(Odometry, '/doomed/state', doomed_states.append, STATE_QOS)
        published = _PublishCount(sim.state_pubs['doomed'])
        sim.state_pubs['doomed'] = published        # counts what the simulator sends
        with executor_with(ctx, sim, probe) as ex:
            # 1 kg cannot give the goal's 2.04 km/s: known at start-up, before any slot.
            assert set(sim._capacity_short) == {'sat1', 'doomed'}
            assert spin_until(ex, lambda: pub.get_subscription_count() > 0, 20)
            pub.publish(conv.dv_to_command([0.2, 0.0, 0.0], 0.0))   # 200 m/s needs 9.6 kg
            assert spin_until(ex, lambda: 0 in sim.sim.craft['sat1'].commands, 20)
            sim.start()
            assert spin_until(ex, lambda: sim.finished, 60)

            def last_status(name):
                return [st for d in diags for st in d.status
                        if st.name == f'orbit_sim: {name}'][-1]
            assert spin_until(ex, lambda: diags and last_status('sat1').message ==
                              'mission complete', 10)
            s1, sd = last_status('sat1'), last_status('doomed')
            v1 = {kv.key: kv.value for kv in s1.values}
            vd = {kv.key: kv.value for kv in sd.values}
            t_lost = sim.sim.craft['doomed'].lost_time_s
            # The simulator has finished: every state it sent has arrived once this many have.
            assert spin_until(ex, lambda: len(doomed_states) == published.count, 10), \
                (len(doomed_states), published.count)
    from diagnostic_msgs.msg import DiagnosticStatus
    assert s1.level == DiagnosticStatus.WARN
    assert v1['refused_burns'] == '1' and v1['lost'] == 'false'
    assert v1['propellant_left_kg'] == '1.000' and v1['propellant_used_kg'] == '0.000'
    assert v1['mass_kg'] == '151.000' and v1['dv_total_mps'] == '0.000'
    assert sd.level == DiagnosticStatus.ERROR and sd.message.startswith('lost at t = 2554.0 s')
    assert vd['lost'] == 'true' and float(vd['lost_time_s']) == pytest.approx(2554.0, abs=0.01)
    assert 'minimum altitude of 100 km' in vd['lost_reason']
    # Its state is no longer published after the loss: the last one is the crossing point.
    stamps = [conv.time_s(m.header.stamp) for m in doomed_states]
    assert stamps[-1] == pytest.approx(t_lost, abs=1e-6)
    assert max(stamps) == stamps[-1] and len(stamps) == 2554 // 60 + 2   # every 60 s, + loss
    assert published.count == len(stamps)


class _PublishCount:
    """A publisher that counts what goes through it (the sender's side of a delivery)."""

    def __init__(self, pub) -> None:
        self.pub, self.count = pub, 0

    def publish(self, msg) -> None:
        self.count += 1
        self.pub.publish(msg)


def test_closed_loop_a_spacecraft_commanded_into_reentry_is_lost_while_others_fly_on():
    """A real planner flies sat2; a probe commands 'leo' retrograde into the atmosphere."""
    n_slots = 6
    retro_kms = 0.15
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=[
            P('spacecraft', ['sat2', 'leo']), *_element_params('leo', LEO_ELEMENTS),
            P('leo.thrust_n', math.inf),        # an impulse: the oracle below is impulsive
            P('n_slots', n_slots), P('goal', 'polar_circular'), P('lockstep_timeout_s', 60.0)])
        planner = PlannerNode(context=ctx, namespace='/sat2', parameter_overrides=[
            P('goal', 'polar_circular'), *FAST_GA, P('n_slots', n_slots)])
        probe = __import__('rclpy').create_node('probe', context=ctx)
        pub = probe.create_publisher(Vector3Stamped, '/leo/dv_command', COMMAND_QOS)
        sent = set()
        leo0 = {}

        def on_sat2_state(msg):
            # At every slot state, command 'leo' for that slot: retrograde at slot 0, then
            # idle (still a command: refused once it is lost).
            t = conv.time_s(msg.header.stamp)
            k = round(t / 1200.0)
            if abs(k * 1200.0 - t) > 1e-6 or k in sent:
                return
            sent.add(k)
            sc = sim.sim.craft['leo']
            if k == 0:
                leo0['r'], leo0['v'] = sc.r_km.copy(), sc.v_kms.copy()
            u = sc.v_kms / np.linalg.norm(sc.v_kms)
            dv = -retro_kms * u if k == 0 else 0.0 * u
            pub.publish(conv.dv_to_command(dv, t))
        probe.create_subscription(Odometry, '/sat2/state', on_sat2_state, STATE_QOS)
        with executor_with(ctx, sim, planner, probe) as ex:
            assert spin_until(ex, lambda: sim.finished, 120), sim.sim.next_slot
            commanded = dict(planner.commanded)
    leo, sat2 = sim.sim.craft['leo'], sim.sim.craft['sat2']
    r_min = 6378.137 + 100.0
    t_oracle = _descent_oracle_s(leo0['r'], leo0['v'] - retro_kms * leo0['v'] /
                                 np.linalg.norm(leo0['v']), 6000.0, r_min)
    # Measured within 1e-8 s of the oracle; 1 ms margin.
    assert leo.lost and leo.lost_time_s == pytest.approx(t_oracle, abs=1e-3)
    assert 1200.0 < leo.lost_time_s < 3600.0           # between slot times
    assert leo.rejected >= 1                            # commands after the loss refused
    assert np.linalg.norm(leo.r_km) == pytest.approx(r_min, abs=1e-5)   # frozen there
    # sat2 flew every slot its planner commanded, without waiting for the lost spacecraft.
    assert not sat2.lost and sat2.missed_slots == 0 and sat2.rejected == 0
    assert len(commanded) == n_slots and sat2.dv_total_kms > 0
    assert sim.sim.complete


def test_bad_propulsion_parameters_as_a_process_exit_2_and_a_short_tank_warns(tmp_path):
    import time
    for i, (arg, text) in enumerate([
            ('sat1.isp_s:=-3', 'orbit_sim: sat1.isp_s=-3.0 must be a finite positive number'),
            ('sat2.propellant_kg:=nan',
             'orbit_sim: sat2.propellant_kg=nan must be a finite number >= 0'),
            ('sat1.a_km:=nan', 'orbit_sim: sat1.a_km=nan is not a finite number')]):
        log = tmp_path / f'bad{i}.log'
        proc = start_process('orbit_sim', '--ros-args', '-p', arg, log=log)
        assert proc.wait(timeout=60) == 2
        out = log.read_text()
        assert text in out and 'Traceback' not in out and 'not bundled' not in out, out
        assert len(out.strip().splitlines()) == 1, out
    # A tank that cannot cover the goal's textbook Δv: a WARN with the numbers at start-up.
    log = tmp_path / 'short.log'
    proc = start_process('orbit_sim', '--ros-args', '-p', 'spacecraft:=[sat1]', '-p',
                         'sat1.propellant_kg:=10', '-p', 'goal:=polar_circular', log=log)
    try:
        end = time.monotonic() + 30
        while 'textbook' not in log.read_text() and time.monotonic() < end:
            time.sleep(0.1)            # polling a log file written by another process
    finally:
        assert stop_process(proc) == 0
    assert ('[WARN]' in log.read_text() and 'sat1: 10 kg of propellant (dry 150 kg, Isp 310 s) '
            'give 196 m/s, less than the textbook 2040 m/s of goal polar_circular'
            in log.read_text()), log.read_text()


def _fly_free_running_with_stalls(rtf, stall_s, every_s, state_period_s, timeout_s=60.0):
    """A free-running sim sharing its executor with a callback that blocks ``stall_s``.

    Returns (wall seconds from start to mission end, [(wall since start, sim time)]).
    A stall is what a slow callback or a GA thread holding the GIL does to the executor;
    catching up on it takes more than one tick's 50 ms budget at these settings.
    """
    import time
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=[
            P('spacecraft', ['sat1']), P('lockstep', False), P('real_time_factor', rtf),
            P('state_period_s', state_period_s), P('autostart', False)])
        hog = __import__('rclpy').create_node('hog', context=ctx)
        hog.create_timer(every_s, lambda: time.sleep(stall_s))
        samples = []
        with executor_with(ctx, sim, hog) as ex:
            sim.start()
            wall0 = time.monotonic()
            end = wall0 + timeout_s
            while not sim.finished and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.01)
                samples.append((time.monotonic() - wall0, sim.sim.t_s))
            assert sim.finished, f'not finished within {timeout_s} s: t = {sim.sim.t_s}'
            return samples[-1][0], samples


def test_free_running_sim_time_is_factor_times_wall_time_despite_stalls():
    """Wall time a tick cannot catch up with in its budget is made up later, not lost.

    rtf 9000 with the default 60 s state period, and a 0.5 s stall every 1.0 s: catching
    up on a stall is 75 state steps of ~2 ms here, 3x the 50 ms budget of one tick.
    """
    rtf, tick_s, stall_s = 9000.0, 0.005, 0.5
    wall_s, samples = _fly_free_running_with_stalls(rtf, stall_s=stall_s, every_s=1.0,
                                                    state_period_s=60.0)
    ideal_s = 36000.0 / rtf
    # Measured here: ends 4.0-4.7 s after start (ideal 4.0 s; late when the last stall
    # falls at the end); with the anchor reset every tick (the old drift) 6.0 s. Bound:
    # one stall, its catch-up (~0.15 s) and some load, and never early.
    assert ideal_s - tick_s <= wall_s <= ideal_s + stall_s + 0.5, wall_s
    # Never ahead of factor x wall time (the sample is taken after the tick ran).
    assert all(t <= rtf * w + 1e-6 for w, t in samples)


def test_sim_with_autostart_false_starts_through_its_start_service(tmp_path):
    """orbit_sim as a process with autostart:=false waits; ~/start (std_srvs/Trigger) starts it."""
    from rosgraph_msgs.msg import Clock as ClockMsg
    from std_srvs.srv import Trigger
    from orbit_sim.ros.sim_node import CLOCK_QOS
    proc = start_process('orbit_sim', '--ros-args', '-p', 'spacecraft:=[sat1]',
                         '-p', 'autostart:=false', log=tmp_path / 'sim.log')
    try:
        with ros_context() as ctx:
            probe = __import__('rclpy').create_node('probe', context=ctx)
            clocks = []
            probe.create_subscription(ClockMsg, '/clock', clocks.append, CLOCK_QOS)
            client = probe.create_client(Trigger, '/orbit_sim/start')
            with executor_with(ctx, probe) as ex:
                assert spin_until(ex, lambda: client.service_is_ready()
                                  and probe.count_publishers('/clock') > 0, 30)

                def call():
                    future = client.call_async(Trigger.Request())
                    assert spin_until(ex, future.done, 10)
                    return future.result()
                # Not started: a running sim publishes /clock at least every 0.1 s of wall
                # time (even while it holds), so 1.5 s without one means it waits.
                spin_until(ex, lambda: bool(clocks), 1.5)
                assert clocks == []
                first = call()
                assert first.success and first.message == 'mission started at sim time 0 s'
                assert spin_until(ex, lambda: len(clocks) >= 3, 10)
                second = call()
                assert not second.success and second.message == 'the mission is already running'
    finally:
        code = stop_process(proc)
    assert code == 0, (tmp_path / 'sim.log').read_text()


def test_lockstep_timeout_flies_the_slot_idle_and_reports_it():
    """No planner for sat1: the sim holds slot 0 for lockstep_timeout_s of wall time, then
    idles; as no commander has ever appeared for sat1, slot 1 is not held for it (issue #21:
    one planner never started must not stall every slot)."""
    import time
    timeout_s = 0.6
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=[
            P('spacecraft', ['sat1', 'sat2']), P('lockstep_timeout_s', timeout_s),
            P('autostart', False)])
        probe = __import__('rclpy').create_node('probe', context=ctx)
        diags = []
        probe.create_subscription(DiagnosticArray, '/diagnostics', diags.append, STATE_QOS)
        pub = probe.create_publisher(Vector3Stamped, '/sat2/dv_command', COMMAND_QOS)
        applied = {}                      # slot -> wall time it was applied
        with executor_with(ctx, sim, probe) as ex:
            assert spin_until(ex, lambda: pub.get_subscription_count() > 0, 20)
            # sat2 commands slots 0 and 1; sat1 never does.
            pub.publish(conv.dv_to_command([0.0, 0.2, 0.0], 0.0))
            pub.publish(conv.dv_to_command([0.0, 0.0, 0.2], 1200.0))
            assert spin_until(ex, lambda: len(sim.sim.craft['sat2'].commands) == 2, 10)
            sim.start()
            t0 = time.monotonic()
            end = t0 + 20
            while sim.sim.next_slot < 2 and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.005)
                applied.setdefault(sim.sim.next_slot, time.monotonic())
            assert sim.sim.next_slot == 2
            assert spin_until(ex, lambda: any(
                st.hardware_id == 'sat1' and st.values and
                {kv.key: kv.value for kv in st.values}['missed_slots'] == '2'
                for d in diags for st in d.status), 10)
    # Slot 0 waited the timeout for sat1 (measured ~0.61 s), not longer than 0.5 s more;
    # slot 1 (sat2's command already there) did not hold (measured 0.00x s).
    waits = [applied[1] - t0, applied[2] - applied[1]]
    assert timeout_s <= waits[0] < timeout_s + 0.5 and waits[1] < timeout_s / 2, waits
    s1, s2 = sim.sim.craft['sat1'], sim.sim.craft['sat2']
    assert s1.missed_slots == 2 and s1.dv_total_kms == 0.0      # flown idle
    assert s2.missed_slots == 0 and s2.dv_total_kms == pytest.approx(0.4)
    warn = [st for d in diags for st in d.status if st.hardware_id == 'sat1'][-1]
    assert warn.level == DiagnosticStatus.WARN



def test_lockstep_stops_waiting_for_a_commander_that_left_and_waits_again_when_one_is_back():
    """A planner that shuts down must not stall the mission by lockstep_timeout_s per slot:
    once sat1's command topic has had a publisher and has had none for the 1 s grace, the
    clock no longer holds for sat1 (sat2's commander, present, still paces the slots). A
    commander that is back, seen in the graph or by its command, is waited for again."""
    import time
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=[
            P('spacecraft', ['sat1', 'sat2']), P('n_slots', 8), P('lockstep_timeout_s', 30.0),
            P('autostart', False)])
        probe = __import__('rclpy').create_node('probe', context=ctx)
        diags = []
        probe.create_subscription(DiagnosticArray, '/diagnostics', diags.append, STATE_QOS)
        sat2_stamps = []
        probe.create_subscription(Odometry, '/sat2/state',
                                  lambda m: sat2_stamps.append(conv.time_s(m.header.stamp)),
                                  STATE_QOS)
        pubs = {}

        def join(name):
            pubs[name] = probe.create_publisher(Vector3Stamped, f'/{name}/dv_command',
                                                COMMAND_QOS)
            assert spin_until(ex, lambda: pubs[name].get_subscription_count() > 0, 10)

        def command(name, k):
            pubs[name].publish(conv.dv_to_command([0.0, 0.01, 0.0], k * 1200.0))

        def holds(k):
            """True if the clock holds at slot k: while it holds, the simulator sends the
            slot's state again every second of wall time (the timeout is 30 s)."""
            return spin_until(ex, lambda: sat2_stamps.count(k * 1200.0) >= 2, 5) and \
                sim.sim.next_slot == k

        with executor_with(ctx, sim, probe) as ex:
            join('sat1')
            join('sat2')
            command('sat1', 0)
            command('sat2', 0)
            sim.start()
            assert spin_until(ex, lambda: sim.sim.next_slot >= 1, 10)
            command('sat2', 1)
            assert holds(1) and not sim.departed          # sat1's commander is there, silent
            # It leaves: slot 1 flies after the 1 s grace, not after the 30 s timeout.
            probe.destroy_publisher(pubs.pop('sat1'))
            t0 = time.monotonic()
            assert spin_until(ex, lambda: sim.sim.next_slot == 2, 10)
            assert 1.0 <= time.monotonic() - t0 < 5.0 and sim.departed == {'sat1'}
            command('sat2', 2)                             # sat2 alone paces slot 2
            assert spin_until(ex, lambda: sim.sim.next_slot == 3, 5)
            # Back in the graph, silent: slot 3 waits for it again.
            join('sat1')
            command('sat2', 3)
            assert holds(3) and not sim.departed
            probe.destroy_publisher(pubs.pop('sat1'))     # gone again: slot 3 flies idle
            assert spin_until(ex, lambda: sim.sim.next_slot == 4, 10) and sim.departed
            # Back with a command before its slot's hold: the command alone brings it back.
            join('sat1')
            command('sat1', 4)
            assert spin_until(ex, lambda: 4 in sim.sim.craft['sat1'].commands, 10)
            assert not sim.departed
            command('sat2', 4)
            assert spin_until(ex, lambda: sim.sim.next_slot == 5, 10)
            for p in list(pubs.values()):                 # both leave: the rest flies idle
                probe.destroy_publisher(p)
            assert spin_until(ex, lambda: sim.finished, 20)
            # The probe's copies of the last statuses may still be queued behind the sim.
            assert spin_until(ex, lambda: any(kv.key == 'slot_index' and kv.value == '8'
                                              for d in diags for st in d.status
                                              for kv in st.values if st.hardware_id == 'sat1'),
                              5)
    s1, s2 = sim.sim.craft['sat1'], sim.sim.craft['sat2']
    assert (s1.missed_slots, s2.missed_slots) == (6, 3)
    assert s1.dv_total_kms == pytest.approx(0.02) and s2.dv_total_kms == pytest.approx(0.05)
    # /diagnostics after each slot: commander_left for slots flown without sat1's commander.
    left = {}
    for d in diags:
        for st in d.status:
            v = {kv.key: kv.value for kv in st.values}
            if st.hardware_id == 'sat1' and 'commander_left' in v:
                left[int(v['slot_index'])] = v['commander_left']
    assert (left[2], left[4], left[5], left[8]) == ('true', 'true', 'false', 'true'), left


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
    from orbit_planner.autonomy import CycleConfig, OnboardCycle, SlotGrid
    from orbit_planner.closed_loop import fly_closed_loop
    from orbit_sim.mission import ExecutionError, MissionSim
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
    free = MissionSim([s for s in DEFAULT_SPACECRAFT if s.name in names], truth_model='j2',
                      execution_error=ExecutionError(0.02, 1.0), rng=np.random.default_rng(5))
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
