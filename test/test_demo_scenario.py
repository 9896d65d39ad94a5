"""``orbit_autonomy demo --scenario FILE --n-slots N``: the mission file reaches the simulator
and each planner; a bad file or count is one sentence and exit 2."""
import json

import pytest

from orbit_autonomy import cli
from orbit_autonomy.campaign.args import load_mission_file

PROBE = """
orbit_sim:
  ros__parameters:
    spacecraft: [probe]
    probe: {a_km: 9000.0, e: 0.05, i_deg: 80.0, raan_deg: 10.0, argp_deg: 0.0, nu_deg: 0.0,
            dry_mass_kg: 100.0, propellant_kg: 50.0, isp_s: 300.0, thrust_n: 50.0,
            steering: vnb}
    slot_s: 900.0
    n_slots: 4
    truth_model: j2
"""


#: A value other than the simulator's default for every orbit_sim setting but the spacecraft
#: list (ints where the simulator takes a double: a YAML file may well say 250, not 250.0).
EVERY_SETTING = {'state_period_s': 30.0, 'real_time_factor': 50.0, 'lockstep': False,
                 'lockstep_timeout_s': 12.5, 'tick_period_s': 0.02, 'goal': 'sma_circular',
                 'min_altitude_km': 150, 'min_perigee_alt_km': 250.0,
                 'exec_error_magnitude': 0.03, 'exec_error_pointing_deg': 2.0,
                 'start_time_s': 3600, 'slot_s': 900.0, 'n_slots': 4, 'truth_model': 'j2',
                 'max_dv_mps': 250, 'seed': 7, 'autostart': True,
                 'epoch_utc': '2027-01-01T00:00:00Z', 'gnss': True}


def every_setting_file(path, **changes):
    """PROBE's spacecraft with ``EVERY_SETTING`` (``changes`` over it; None removes a key)."""
    import yaml
    doc = yaml.safe_load(PROBE)
    params = doc['orbit_sim']['ros__parameters']
    params.update(EVERY_SETTING)
    for k, v in changes.items():
        if v is None:
            params.pop(k, None)
        else:
            params[k] = v
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.fixture
def probe_file(tmp_path):
    path = tmp_path / 'probe.yaml'
    path.write_text(PROBE)
    return path


def test_the_file_gives_the_spacecraft_their_engines_and_the_mission_settings(probe_file):
    from orbit_autonomy.fleet_mission import sim_parameters
    from orbit_autonomy.ros.demo import scenario_of
    from orbit_autonomy.ros.demo_parameters import craft_planner_parameters, with_thrust
    fleet, mission = load_mission_file(str(probe_file))
    assert mission == {'slot_s': 900.0, 'n_slots': 4, 'truth_model': 'j2'}
    (probe,) = fleet
    assert (probe.name, probe.a_km, probe.propulsion.thrust_n, probe.propulsion.steering) == \
        ('probe', 9000.0, 50.0, 'vnb')
    sim = sim_parameters(fleet)
    assert sim['spacecraft'] == ['probe'] and sim['probe.thrust_n'] == 50.0
    assert sim['probe.steering'] == 'vnb' and sim['probe.propellant_kg'] == 50.0
    own = {p.name: p.value for p in craft_planner_parameters(fleet)['probe']}
    assert own == {'dry_mass_kg': 100.0, 'propellant_kg': 50.0, 'isp_s': 300.0,
                   'thrust_n': 50.0}
    assert craft_planner_parameters(None) == {}
    assert with_thrust(fleet, 22.0)[0].propulsion.thrust_n == 22.0
    args = cli._build_parser().parse_args(['demo', '--scenario', str(probe_file),
                                           '--n-slots', '3'])
    assert scenario_of(args)[1]['n_slots'] == 3          # --n-slots over the file's 4
    args = cli._build_parser().parse_args(['demo', '--n-slots', '45'])
    assert scenario_of(args) == (None, {'n_slots': 45})  # the bundled four, 45 slots
    # 'paper' is the campaign's name for the bundled four: no settings of its own.
    assert load_mission_file('paper')[1] == {} and len(load_mission_file('paper')[0]) == 4


def test_the_file_gives_every_simulator_setting_checked_and_typed_as_the_simulator_does(
        tmp_path):
    """Every key of orbit_sim's table but the spacecraft list comes back (issue #33: only
    slot_s, n_slots and truth_model did), a double as a float; a spacecraft's dotted keys
    are its section's, as ROS reads them."""
    from orbit_autonomy.campaign.args import sim_settings
    from orbit_sim.parameters import SIM_PARAMS
    assert set(EVERY_SETTING) == {s.name for s in SIM_PARAMS} - {'spacecraft'}
    path = every_setting_file(tmp_path / 'every.yaml')
    got = sim_settings(str(path))
    assert got == EVERY_SETTING
    doubles = ('max_dv_mps', 'start_time_s', 'min_altitude_km', 'slot_s', 'state_period_s')
    assert all(type(got[k]) is float for k in doubles)
    assert type(got['n_slots']) is int and type(got['seed']) is int
    assert sim_settings('config/mission.yaml')['max_dv_mps'] == 1000.0
    dotted = every_setting_file(tmp_path / 'dotted.yaml', **{'probe.a_km': 9500.0})
    fleet, settings = load_mission_file(str(dotted))
    assert fleet[0].a_km == 9500.0 and fleet[0].propulsion.thrust_n == 50.0
    assert settings == EVERY_SETTING


def test_a_demo_flies_the_file_with_its_engine_and_the_slot_count(probe_file, capfd):
    """The simulator flies 3 slots of 900 s under J2 for the one spacecraft of the file;
    its planner plans for the file's 50 N engine and 150 kg (its weak-engine WARN)."""
    code = cli.main(['demo', '--scenario', str(probe_file), '--n-slots', '3', '--no-plots',
                     '--generations', '5', '--pop-size', '8', '--refine', 'none',
                     '--out', str(probe_file.parent / 'runs'), '--json'])
    out, err = capfd.readouterr()
    assert code == 0, err
    res = json.loads(out.strip().splitlines()[-1])
    s = res['settings']
    assert (s['n_slots'], s['slot_s'], s['truth_model']) == (3, 900.0, 'j2')
    (row,) = res['spacecraft']
    assert row['name'] == 'probe' and row['initial']['a_km'] == pytest.approx(9000.0)
    assert row['thrust_n'] == 50.0 and row['burn_s_max'] > 0
    assert '(50 N from 150 kg' in err and 'slot  3/3' in err
    # What the simulator flew, as it held it: the file's settings, the bundled defaults.
    assert s['sim']['slot_s'] == 900.0 and s['sim']['max_dv_mps'] == 1000.0
    assert s['exec_error'] is False and s['sim']['exec_error_magnitude'] == 0.0


def demo_call(monkeypatch, argv: list[str]) -> dict:
    """The keyword arguments ``orbit_autonomy demo ARGV`` calls ``run_demo`` with (nothing
    flies: run_demo is replaced)."""
    from orbit_autonomy.ros import demo
    calls = []
    monkeypatch.setattr(demo, 'run_demo', lambda **kw: calls.append(kw) or
                        {'spacecraft': [], 'settings': {}})
    assert cli.main(['demo', *argv, '--json']) == 0
    (kw,) = calls
    return kw


def sim_values(kw: dict) -> dict:
    """The simulator's parameters ``run_demo(**kw)`` starts it with (``sim_node_parameters``)."""
    from orbit_autonomy.ros.demo_parameters import flown_mission, sim_node_parameters
    mission = flown_mission(kw['mission'], j2=kw['j2'], exec_error=kw['exec_error'])
    return {p.name: p.value for p in sim_node_parameters(kw['goal'], False, kw['seed'],
                                                         mission, kw['spacecraft'])}


def built_nodes(ctx, nodes: list, kw: dict, tmp_path):
    """The demo's nodes for ``run_demo(**kw)``, as run_demo builds them, unflown."""
    from orbit_autonomy.ros import demo
    from orbit_autonomy.ros.demo_parameters import flown_mission
    return demo._make_nodes(
        ctx, nodes, goal=kw['goal'], fleet=False, seed=kw['seed'],
        mission=flown_mission(kw['mission'], j2=kw['j2'], exec_error=kw['exec_error']),
        planner=kw['planner'], constellation=None, replan=True, generations=None,
        pop_size=None, mcap_path=tmp_path / 'unflown.mcap', spacecraft=kw['spacecraft'],
        timelines={})


def mission_message(ctx):
    """The latched /mission the simulator in ``ctx`` published, as planners read it."""
    from rclpy.node import Node

    from diagnostic_msgs.msg import DiagnosticStatus
    from orbit_sim.ros.interface import MISSION_QOS, MISSION_TOPIC, msg_to_mission
    from rosutil import executor_with, spin_until
    got = []
    listener = Node('mission_listener', context=ctx)
    listener.create_subscription(DiagnosticStatus, MISSION_TOPIC, got.append, MISSION_QOS)
    with executor_with(ctx, listener) as ex:
        assert spin_until(ex, lambda: got, 10.0), 'no /mission within 10 s'
    return msg_to_mission(got[0])


def test_every_setting_of_the_file_reaches_the_simulator_the_demo_builds(monkeypatch,
                                                                         tmp_path):
    """Issue #33: max_dv_mps: 250 in the file flew 1000 m/s, and so for every setting but
    slot_s, n_slots and truth_model. Now each is a parameter of the demo's SimNode, its core
    flies it, /mission says it, the execution errors reach every planner, and the result's
    settings record it. autostart stays the demo's (it starts the mission itself)."""
    from orbit_sim.execution import ExecutionError
    from rosutil import ros_context
    path = every_setting_file(tmp_path / 'every.yaml')
    kw = demo_call(monkeypatch, ['--scenario', str(path)])
    # No --goal, --seed: the file's; 600 s per 30 slots and 3600 s of sim time at 50x.
    assert (kw['goal'], kw['seed']) == ('sma_circular', 7)
    assert kw['timeout_s'] == pytest.approx(600.0 + 4 * 900.0 / 50.0)
    values = sim_values(kw)
    assert {k: values[k] for k in EVERY_SETTING} == {**EVERY_SETTING, 'autostart': False}
    with ros_context() as ctx:
        nodes = []
        try:
            m = built_nodes(ctx, nodes, kw, tmp_path)
            info = mission_message(ctx)
        finally:
            for n in nodes:
                n.destroy_node()
    sim, core = m.sim, m.sim.sim
    assert core.max_dv_kms == 0.25 and info.max_dv_mps == 250.0
    assert (core.start_time_s, info.start_time_s) == (3600.0, 3600.0)
    assert (core.slot_s, core.n_slots, info.slot_s, info.n_slots) == (900.0, 4, 900.0, 4)
    assert (info.lockstep, info.real_time_factor) == (False, 50.0)
    assert core.truth_model == 'j2' and core.execution_error == ExecutionError(0.03, 2.0)
    assert (core.min_altitude_km, core.warn_perigee_alt_km) == (150.0, 250.0)
    assert (sim.state_period_s, sim.real_time_factor, sim.lockstep) == (30.0, 50.0, False)
    assert (sim.lockstep_timeout_s, sim.tick_s, sim.goal.name) == (12.5, 0.02, 'sma_circular')
    assert sim.get_parameter('seed').value == 7 and not sim.running
    (planner,) = m.planners
    assert [planner.get_parameter(k).value for k in ('exec_error_magnitude',
                                                      'exec_error_pointing_deg', 'seed')] \
        == [0.03, 2.0, 7]
    assert m.sim_settings == {k: v for k, v in EVERY_SETTING.items() if k != 'autostart'}


def test_an_option_given_wins_over_the_file_and_the_file_over_the_demos_defaults(
        monkeypatch, tmp_path):
    """--seed, --n-slots, --no-j2/--j2 and --exec-error over the file (the errors for the
    planners too); without a file the demo's defaults as before: polar_circular, seed 0,
    two-body, no errors."""
    from rosutil import ros_context
    path = every_setting_file(tmp_path / 'every.yaml')
    kw = demo_call(monkeypatch, ['--scenario', str(path), '--seed', '3', '--n-slots', '2',
                                 '--no-j2', '--exec-error', '--goal', 'sma_circular'])
    values = sim_values(kw)
    assert (values['seed'], values['n_slots'], values['truth_model']) == (3, 2, 'two_body')
    assert (values['exec_error_magnitude'], values['exec_error_pointing_deg']) == (0.02, 1.0)
    assert values['max_dv_mps'] == 250.0 and kw['seed'] == 3      # the rest: the file's
    with ros_context() as ctx:
        nodes = []
        try:
            m = built_nodes(ctx, nodes, kw, tmp_path)
            (planner,) = m.planners
            assert [planner.get_parameter(k).value for k in (
                'exec_error_magnitude', 'exec_error_pointing_deg', 'seed')] == [0.02, 1.0, 3]
            assert m.sim.sim.execution_error.magnitude_sigma == 0.02
        finally:
            for n in nodes:
                n.destroy_node()
    two_body = every_setting_file(tmp_path / 'two_body.yaml', truth_model='two_body')
    assert sim_values(demo_call(monkeypatch, ['--scenario', str(two_body), '--j2'])
                      )['truth_model'] == 'j2'
    kw = demo_call(monkeypatch, [])
    assert (kw['goal'], kw['seed'], kw['mission'], kw['j2'], kw['exec_error']) == \
        ('polar_circular', 0, {}, False, False)
    values = sim_values(kw)
    assert (values['goal'], values['truth_model'], values['seed']) == \
        ('polar_circular', 'two_body', 0)
    assert 'exec_error_magnitude' not in values and 'max_dv_mps' not in values


@pytest.mark.parametrize('changes, options, message', [
    ({'autostart': False}, [], 'the demo cannot fly autostart false: it starts the mission '
                               'itself once its recorder listens'),
    ({}, ['--goal', 'polar_circular'], "the scenario's orbit_sim goal sma_circular disagrees "
                                       "with the demo's goal polar_circular"),
    ({'max_dv': 250}, [], 'max_dv is not a parameter of orbit_sim (it has spacecraft, '),
    ({'gnss': False}, [], "the scenario's orbit_sim gnss is false (no GNSS receivers), so the "
                          'demo cannot fly --navigation gnss'),
])
def test_a_setting_the_demo_cannot_fly_is_one_sentence_and_exit_2_from_the_cli(
        tmp_path, changes, options, message):
    """Through the real command line, before any node starts."""
    import subprocess
    import sys
    path = every_setting_file(tmp_path / 'bad.yaml', **changes)
    run = subprocess.run([sys.executable, '-m', 'orbit_autonomy.cli', 'demo', '--scenario',
                          str(path), '--no-plots', '--out', str(tmp_path / 'runs'), *options],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2, run.stderr
    err = run.stderr.strip()
    assert message in err and len(err.splitlines()) == 1, err
    assert err.startswith('orbit_autonomy demo: ') and not (tmp_path / 'runs').exists()


@pytest.mark.parametrize('changes, options, message', [
    ({'goal': 'polar_circular'}, ['--timeline', 'polar_circular@2, sma_circular@4'],
     "orbit_sim goal polar_circular disagrees with the demo's goal sma_circular"),
    ({'spacecraft': None, 'probe': None, 'goal': 'polar_circular'},
     ['--goal', 'constellation'],
     "orbit_sim goal polar_circular disagrees with the demo's goal constellation"),
])
def test_the_file_goal_must_be_the_goal_the_simulator_scores(tmp_path, capsys, changes,
                                                             options, message):
    """A timeline's last phase is the simulator's goal; the fleet's goal has none."""
    path = every_setting_file(tmp_path / 'bad.yaml', **changes)
    assert cli.main(['demo', '--scenario', str(path), '--no-plots', '--out',
                     str(tmp_path / 'runs'), *options]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err


@pytest.mark.parametrize('text, message', [
    (None, "neither 'paper', 'constellation' nor a parameters file"),
    ('orbit_sim: [unclosed', 'is not YAML'),
    ('other: {}', 'lacks an orbit_sim.ros__parameters section'),
    (PROBE.replace('n_slots: 4', 'n_slots: 0'), 'n_slots = 0 is out of range'),
    (PROBE.replace('n_slots: 4', 'n_slots: 2.5'), 'n_slots must be a whole number'),
    (PROBE.replace('slot_s: 900.0', 'slot_s: fast'), 'slot_s must be a number'),
    (PROBE.replace('truth_model: j2', 'truth_model: hpop'), 'truth_model must be one of'),
    (PROBE.replace('thrust_n: 50.0', 'thrust_n: 0.0'), 'probe.thrust_n=0.0 must be a positive'),
    (PROBE.replace('steering: vnb', 'steering: sun'), 'steering must be one of'),
    (PROBE.replace('isp_s: 300.0', 'isp: 300.0'), 'probe.isp is not a spacecraft parameter'),
    (PROBE + '    max_dv: 250\n', 'max_dv is not a parameter of orbit_sim (it has spacecraft, '
                                  'state_period_s,'),
    (PROBE + '    lockstep: yes please\n', "lockstep must be true or false, not 'yes please'"),
    (PROBE + '    seed: 2.5\n', 'seed must be a whole number, not 2.5'),
    (PROBE + '    max_dv_mps: lots\n', "max_dv_mps must be a number, not 'lots'"),
    (PROBE + '    max_dv_mps: 100001\n', 'max_dv_mps = 100001 is out of range: 0 to 100000 m/s'),
    (PROBE + '    goal: polar\n', 'goal must be one of polar_circular, sma_circular'),
    (PROBE + '    use_sim_time: true\n', 'its use_sim_time must be false'),
])
def test_a_bad_scenario_file_is_one_sentence_and_exit_2(tmp_path, capsys, text, message):
    path = tmp_path / 'bad.yaml'
    if text is not None:
        path.write_text(text)
    assert cli.main(['demo', '--scenario', str(path), '--out', str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err


@pytest.mark.parametrize('value', ['0', '2.5', 'many', '100001'])
def test_a_bad_slot_count_is_one_sentence_and_exit_2(capsys, value):
    with pytest.raises(SystemExit) as exc:
        cli._build_parser().parse_args(['demo', '--n-slots', value])
    assert exc.value.code == 2
    assert '--n-slots' in capsys.readouterr().err
