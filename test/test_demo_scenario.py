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
                 'max_dv_mps': 250, 'seed': 7, 'autostart': True}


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
