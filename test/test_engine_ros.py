"""The engine through the simulator node: <sc>.thrust_n / <sc>.steering, burns on
/diagnostics, engines on /mission."""
import math

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Vector3Stamped
from rclpy.parameter import Parameter

from orbit_sim.ros import conversions as conv
from orbit_sim.ros.interface import (MISSION_QOS, MISSION_TOPIC, MissionInfo, mission_to_msg,
                                     msg_to_mission)
from orbit_sim.ros.sim_node import COMMAND_QOS, STATE_QOS, SimNode

from rosutil import executor_with, ros_context, spin_until


def P(name, value):
    return Parameter(name, value=value)


@pytest.mark.parametrize('overrides, message', [
    ([P('sat1.thrust_n', -5.0)], 'sat1.thrust_n=-5.0 must be a positive thrust in N (or inf '
                                 'for impulses)'),
    ([P('sat2.thrust_n', 0)], 'sat2.thrust_n=0.0 must be a positive thrust in N'),
    ([P('sat1.thrust_n', math.nan)], 'sat1.thrust_n=nan must be a positive thrust in N'),
    ([P('sat1.thrust_n', 'big')], "sat1.thrust_n='big' must be a number"),
    ([P('sat3.steering', 'body')], "sat3.steering must be one of inertial, vnb, not 'body'"),
])
def test_a_bad_thrust_or_steering_parameter_is_rejected_with_one_sentence(overrides, message):
    with ros_context() as ctx:
        with pytest.raises(ValueError) as info:
            SimNode(context=ctx, parameter_overrides=overrides)
        assert message in str(info.value)
        assert '\n' not in str(info.value)


def test_engines_on_mission_round_trip_and_a_missing_field_is_unknown():
    info = MissionInfo(0.0, 1200.0, 30, ('sat1', 'sat2'), True, 0.0,
                       engines=(('sat1', 400.0, 310.0, 440.0), ('sat2', math.inf, 300.0, 1.5)),
                       max_dv_mps=1000.0)
    assert msg_to_mission(mission_to_msg(info)) == info
    old = mission_to_msg(MissionInfo(0.0, 1200.0, 30, ('sat1',), True, 0.0))
    assert msg_to_mission(old).engines == ()
    bad = mission_to_msg(info)
    bad.values[-1].value = '400.0,310.0'
    with pytest.raises(ValueError, match="sat2.engine='400.0,310.0' is not thrust_n,isp_s"):
        msg_to_mission(bad)


def test_sim_flies_a_finite_burn_and_reports_it_on_diagnostics():
    """sat1 at 100 N, sat2 impulsive (inf): a 200 m/s command at slot 1 is a 853 s burn
    centred on t = 1200 s for sat1 and an impulse for sat2; /mission carries both engines."""
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=[
            P('spacecraft', ['sat1', 'sat2']), P('sat1.thrust_n', 100.0),
            P('sat2.thrust_n', math.inf), P('sat1.steering', 'vnb'), P('n_slots', 3),
            P('lockstep', False), P('autostart', False)])
        assert sim.sim.craft['sat1'].spec.propulsion.steering == 'vnb'
        probe = __import__('rclpy').create_node('probe', context=ctx)
        pubs = {n: probe.create_publisher(Vector3Stamped, f'/{n}/dv_command', COMMAND_QOS)
                for n in ('sat1', 'sat2')}
        diags, missions = [], []
        probe.create_subscription(DiagnosticArray, '/diagnostics', diags.append, STATE_QOS)
        probe.create_subscription(DiagnosticStatus, MISSION_TOPIC, missions.append, MISSION_QOS)
        with executor_with(ctx, sim, probe) as ex:
            assert spin_until(ex, lambda: missions, 20), 'no /mission'
            assert msg_to_mission(missions[0]).engines == (('sat1', 100.0, 310.0, 440.0),
                                                           ('sat2', math.inf, 310.0, 380.0))
            assert spin_until(ex, lambda: all(p.get_subscription_count() for p in
                                              pubs.values()), 20)
            for p in pubs.values():
                p.publish(conv.dv_to_command([0.0, 0.2, 0.0], 1200.0))
            assert spin_until(ex, lambda: all(1 in sc.commands for sc in
                                              sim.sim.craft.values()), 20)
            sim.start()
            assert spin_until(ex, lambda: sim.finished, 60), 'the mission did not finish'

            def last(name):
                st = [s for d in diags for s in d.status if s.name == f'orbit_sim: {name}']
                return {kv.key: kv.value for kv in st[-1].values} if st else {}
            assert spin_until(ex, lambda: last('sat2').get('burn_slot') == '1' and
                              last('sat1').get('burn_slot') == '1', 10)
            v1, v2 = last('sat1'), last('sat2')
    t_b = 440.0 * 310 * 9.80665 * -math.expm1(-200 / (310 * 9.80665)) / 100.0     # 852.6 s
    assert float(v1['burn_duration_s']) == pytest.approx(t_b, abs=1e-3)
    assert float(v1['burn_start_s']) == pytest.approx(1200 - t_b / 2, abs=1e-3)
    assert float(v1['burn_end_s']) == pytest.approx(1200 + t_b / 2, abs=1e-3)
    assert v1['burn_dv_mps'] == '200.000' and v1['thrust_n'] == '100'
    assert v1['burn_s_max'] == v1['burn_s_total'] == v1['burn_duration_s']
    assert v2['thrust_n'] == 'inf' and v2['burn_duration_s'] == '0.000'
    assert v2['burn_start_s'] == v2['burn_end_s'] == '1200.000'
    assert v2['burn_dv_mps'] == '200.000'


def test_demo_thrust_option_parameters_and_burn_columns(capsys):
    """--thrust-n: one sentence and exit 2 when bad; every spacecraft (and its planner) gets
    the thrust; the demo row's burn columns come from the truth's burn record."""
    from dataclasses import replace

    from orbit_autonomy import cli
    from orbit_autonomy.demo_table import engine_columns
    from orbit_autonomy.ros.demo_parameters import engine_parameters
    from orbit_sim.mission import MissionSim
    from orbit_sim.scenario import DEFAULT_SPACECRAFT
    for bad in ('0', '-3', 'nan', 'big'):
        with pytest.raises(SystemExit) as exc:
            cli._build_parser().parse_args(['demo', '--thrust-n', bad])
        assert exc.value.code == 2
        assert 'must be a' in capsys.readouterr().err
    assert cli._build_parser().parse_args(['demo', '--thrust-n', 'inf']).thrust_n == math.inf
    sim_p, plan_p = engine_parameters(22.0, [P('spacecraft', ['node1', 'node2'])])
    assert [(p.name, p.value) for p in sim_p] == [('node1.thrust_n', 22.0),
                                                  ('node2.thrust_n', 22.0)]
    assert [(p.name, p.value) for p in plan_p] == [('thrust_n', 22.0)]
    assert len(engine_parameters(100.0, [])[0]) == 4 and engine_parameters(None, []) == ([], [])
    s = DEFAULT_SPACECRAFT[0]
    sim = MissionSim([replace(s, propulsion=replace(s.propulsion, thrust_n=100.0))], n_slots=3)
    sim.apply_slot()                  # slot 0 idle: no finite burn ignites before the start
    for k, dv in enumerate(([0.0, 0.0, 0.1], [0.05, 0.0, 0.0]), start=1):
        sim.advance_to(sim.command_deadline_s(k))
        sim.submit_command('sat1', dv, sim.slot_time(k), 'eci')
        sim.advance_to(sim.slot_time(k))
        sim.apply_slot()
    cols = engine_columns(sim.craft['sat1'])
    t0 = 440.0 * 310 * 9.80665 * -math.expm1(-100 / (310 * 9.80665)) / 100.0     # 432.8 s
    assert cols['burn_s_max'] == pytest.approx(t0, abs=1e-6)
    assert cols['burn_s_total'] == pytest.approx(t0 + sim.craft['sat1'].last_burn.duration_s)
    # Σ delivered |Δv| − |equivalent impulse|: second order in the burn length, either sign
    # (measured −0.683 m/s for these burns at slots 1 and 2).
    assert cols['finite_burn_loss_mps'] == pytest.approx(-0.683, abs=1e-3)
    assert cols['thrust_n'] == 100.0


def test_a_planner_that_assumes_another_engine_than_the_simulator_warns_on_diagnostics():
    """The simulator flies sat1 at 100 N, its planner assumes the bundled 400 N: one WARN on
    /diagnostics naming both engines, not repeated when /mission comes again; a planner told
    100 N stays quiet."""
    from orbit_planner.ros.planner_node import PlannerNode
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=[
            P('spacecraft', ['sat1', 'sat2']), P('sat1.thrust_n', 100.0), P('sat2.thrust_n', 100.0),
            P('n_slots', 2), P('autostart', False)])
        small = [P('generations', 2), P('pop_size', 8), P('elite', 2)]
        wrong = PlannerNode(context=ctx, namespace='/sat1', parameter_overrides=small)
        right = PlannerNode(context=ctx, namespace='/sat2',
                            parameter_overrides=small + [P('thrust_n', 100.0)])
        probe = __import__('rclpy').create_node('probe', context=ctx)
        warns, inactive = [], set()

        def on_diagnostics(arr):
            for st in arr.status:
                if st.level == DiagnosticStatus.WARN and 'planner assumes' in st.message:
                    warns.append((st.hardware_id, st.message))
                elif st.message.startswith('inactive: autonomy off'):
                    inactive.add(st.hardware_id)
        probe.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, STATE_QOS)
        with executor_with(ctx, sim, wrong, right, probe) as ex:
            assert spin_until(ex, lambda: warns and wrong.mission and right.mission, 20), warns
            # /mission again, as a restarted simulator sends it. Once both planners have taken
            # it, each goes inactive: its 'inactive' diagnostic comes after any second WARN
            # it would have sent (one publisher, reliable, in order).
            first = wrong.mission, right.mission
            sim.mission_pub.publish(mission_to_msg(first[0]))
            assert spin_until(ex, lambda: wrong.mission is not first[0]
                              and right.mission is not first[1], 20)
            wrong.trigger_deactivate()
            right.trigger_deactivate()
            assert spin_until(ex, lambda: inactive == {'sat1', 'sat2'}, 20), inactive
    assert warns == [('sat1', 'sat1: the simulator flies thrust 100 N, Isp 310 s, 440 kg, but '
                      'the planner assumes 400 N, 310 s, 440 kg: set thrust_n, isp_s, '
                      'dry_mass_kg and propellant_kg to match')]
    assert wrong.config_warnings == [warns[0][1]] and right.config_warnings == []


@pytest.mark.parametrize('exe, args, expected', [
    ('orbit_planner', ['-r', '__ns:=/sat1', '-p', 'burn_model:=rocket'],
     "burn_model must be one of finite, impulsive, not 'rocket'"),
    ('orbit_planner', ['-r', '__ns:=/sat1', '-p', 'thrust_n:=0.0'],
     'thrust_n=0.0 must be a positive thrust in N'),
    ('orbit_sim', ['-p', 'sat1.steering:=body'],
     "sat1.steering must be one of inertial, vnb, not 'body'"),
    ('orbit_sim', ['-p', 'sat2.thrust_n:=.nan'], 'sat2.thrust_n=nan must be a positive thrust'),
])
def test_a_bad_engine_parameter_stops_the_node_with_one_sentence_and_exit_2(tmp_path, exe, args,
                                                                           expected):
    from rosutil import start_process
    log = tmp_path / 'node.log'
    proc = start_process(exe, '--ros-args', *args, log=log)
    try:
        code = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    text = log.read_text()
    assert code == 2, text
    assert expected in text and text.count('\n') == 1 and 'Traceback' not in text, text
