"""``campaign --scenario FILE`` flies the file's simulator settings (issue #33): the truth's
max_dv, start time, altitudes, step, execution errors, truth model, seed and goal; what a
campaign cannot fly is one sentence and exit 2; the results file records what was flown."""
import json
import pickle

import pytest
import yaml

from orbit_autonomy import cli
from orbit_autonomy.campaign import RESULTS_NAME, config_from_args, read_results, run_one
from orbit_autonomy.campaign import runs as campaign_runs
from orbit_sim.execution import ExecutionError

#: One spacecraft on the bundled sat2's orbit, and every orbit_sim setting at a value other
#: than the campaign's default (the wall-clock ones too: accepted, of no use to a campaign).
FILE_SETTINGS = {'slot_s': 900.0, 'n_slots': 3, 'truth_model': 'two_body',
                 'exec_error_magnitude': 0.03, 'exec_error_pointing_deg': 2.0,
                 'max_dv_mps': 250, 'start_time_s': 3600, 'min_altitude_km': 150.0,
                 'min_perigee_alt_km': 250.0, 'state_period_s': 300.0, 'seed': 7,
                 'goal': 'sma_circular', 'lockstep': True, 'real_time_factor': 0.0,
                 'lockstep_timeout_s': 5.0, 'tick_period_s': 0.01, 'autostart': False,
                 'epoch_utc': '2027-01-01T00:00:00Z', 'gnss': True}
SMALL = ['--generations', '4', '--pop-size', '8', '--polish-rounds', '1',
         '--replan-generations', '2']


def scenario_file(path, **changes):
    """A parameters file flying sat2 with ``FILE_SETTINGS`` (``changes`` over them; None
    removes a key)."""
    params = {'spacecraft': ['sat2'], **FILE_SETTINGS}
    for k, v in changes.items():
        if v is None:
            params.pop(k, None)
        else:
            params[k] = v
    path.write_text(yaml.safe_dump({'orbit_sim': {'ros__parameters': params}}))
    return path


def config_of(*argv):
    return config_from_args(cli._build_parser().parse_args(['campaign', *argv]), 1)


def test_the_campaign_flies_the_files_simulator_settings(tmp_path, monkeypatch):
    """Each setting reaches the MissionSim the runs build, the planners' GA (its execution
    errors, its refined burns capped to max_dv) and the closed loop's truth step."""
    cfg = config_of('--scenario', str(scenario_file(tmp_path / 'f.yaml')), *SMALL)
    assert (cfg.goal, cfg.seed, cfg.truth_model) == ('sma_circular', 7, 'two_body')
    assert (cfg.exec_error_magnitude, cfg.exec_error_pointing_deg) == (0.03, 2.0)
    assert (cfg.max_dv_mps, cfg.start_time_s, cfg.state_period_s) == (250.0, 3600.0, 300.0)
    assert (cfg.min_altitude_km, cfg.min_perigee_alt_km) == (150.0, 250.0)
    assert (cfg.ga.slot_s, cfg.ga.n_slots) == (900.0, 3)
    assert pickle.loads(pickle.dumps(cfg)) == cfg          # as it goes to a Dask worker
    built, steps = [], []
    real_sim, real_loop = campaign_runs.mission_sim, campaign_runs.fly_closed_loop
    monkeypatch.setattr(campaign_runs, 'mission_sim',
                        lambda *a: built.append(real_sim(*a)) or built[-1])
    monkeypatch.setattr(campaign_runs, 'fly_closed_loop',
                        lambda sim, cycles, **kw: steps.append(kw) or real_loop(sim, cycles,
                                                                                **kw))
    (row,) = run_one(cfg, 0)
    (sim,) = built
    assert sim.max_dv_kms == 0.25 and sim.truth_model == 'two_body'
    assert sim.execution_error == ExecutionError(0.03, 2.0)
    assert (sim.min_altitude_km, sim.warn_perigee_alt_km) == (150.0, 250.0)
    # Flown from slot 0 at 3600 s to the end of its 3 slots of 900 s.
    assert (sim.start_time_s, sim.t_s) == (3600.0, 3600.0 + 3 * 900.0)
    assert steps == [{'state_period_s': 300.0, 'navigators': {}}] and row['seed'] == [7, 0]
    assert sim.epoch.isoformat() == '2027-01-01T00:00:00+00:00'
    assert 'nav_position_rms_m' not in row           # truth navigation: no columns
    ga = campaign_runs._planner_ga(cfg, cfg.fleet[0].propulsion)
    assert ga.max_burn_kms == 0.25 and (ga.exec_error_magnitude,
                                        ga.exec_error_pointing_deg) == (0.03, 2.0)
    # max_dv above the planners' own 1 km/s cap leaves it; without a file, as before.
    big = config_of('--scenario', str(scenario_file(tmp_path / 'g.yaml', max_dv_mps=5000.0)))
    assert campaign_runs._planner_ga(big, big.fleet[0].propulsion).max_burn_kms == 1.0
    plain = config_of()
    assert (plain.goal, plain.seed, plain.truth_model, plain.exec_error_magnitude,
            plain.exec_error_pointing_deg, plain.max_dv_mps, plain.start_time_s,
            plain.state_period_s) == ('polar_circular', 0, 'j2', 0.02, 1.0, 1000.0, 0.0, None)


def test_the_files_max_dv_caps_the_truth_and_the_planners_levels(tmp_path):
    """--dv-levels 400, unrefined: the default 1000 m/s truth flies 400 m/s burns; a file's
    250 m/s reaches the truth and the planners (their levels capped at it, as a planner node
    takes /mission's), so no command is rejected and no burn is above 250 m/s."""
    rows, burns = {}, {}
    for max_dv in (250.0, 1000.0):
        path = scenario_file(tmp_path / f'{max_dv:g}.yaml', max_dv_mps=max_dv,
                             exec_error_magnitude=0.0, exec_error_pointing_deg=0.0)
        cfg = config_of('--scenario', str(path), '--dv-levels', '400', '--refine', 'none',
                        '--profile', 'fuel', *SMALL)
        assert cfg.max_dv_mps == max_dv
        rows[max_dv], = run_one(cfg, 0)
    # Measured: two 400 m/s burns flown at 1000 m/s; at 250 m/s burns of 250 m/s.
    flown = rows[1000.0]['dv_used_kms']
    assert rows[1000.0]['rejected_commands'] == 0 and flown >= 0.4
    assert flown == pytest.approx(0.4 * round(flown / 0.4), abs=1e-12)
    capped = rows[250.0]['dv_used_kms']
    assert rows[250.0]['rejected_commands'] == 0 and capped >= 0.25
    assert capped == pytest.approx(0.25 * round(capped / 0.25), abs=1e-12)


def test_every_simulator_setting_is_flown_or_accepted_by_a_campaign():
    """A setting orbit_sim gains must be given a meaning here before a file may hold it (a
    campaign refuses one it does not know, rather than ignore it)."""
    from orbit_autonomy.campaign.args import CAMPAIGN_KEYS
    from orbit_sim.parameters import SIM_PARAMS
    assert CAMPAIGN_KEYS == {s.name for s in SIM_PARAMS} - {'spacecraft'}
    assert set(FILE_SETTINGS) == CAMPAIGN_KEYS


def test_an_option_given_wins_over_the_file(tmp_path):
    path = str(scenario_file(tmp_path / 'f.yaml', truth_model='j2'))
    cfg = config_of('--scenario', path, '--seed', '3', '--no-j2', '--exec-error-magnitude',
                    '0', '--exec-error-pointing-deg', '0.5', '--goal', 'sma_circular',
                    '--n-slots', '2')
    assert (cfg.seed, cfg.truth_model, cfg.ga.n_slots) == (3, 'two_body', 2)
    assert (cfg.exec_error_magnitude, cfg.exec_error_pointing_deg) == (0.0, 0.5)
    assert cfg.max_dv_mps == 250.0                              # the rest: the file's
    assert config_of('--scenario', path).truth_model == 'j2'
    two_body = str(scenario_file(tmp_path / 't.yaml', truth_model='two_body'))
    assert config_of('--scenario', two_body, '--j2').truth_model == 'j2'
    with pytest.raises(SystemExit):
        cli._build_parser().parse_args(['campaign', '--j2', '--no-j2'])


def test_config_mission_yaml_flies_two_body_without_errors_as_it_says():
    cfg = config_of('--scenario', 'config/mission.yaml')
    assert (cfg.truth_model, cfg.exec_error_magnitude, cfg.exec_error_pointing_deg) == \
        ('two_body', 0.0, 0.0)
    assert (cfg.goal, cfg.seed, cfg.state_period_s, cfg.max_dv_mps) == \
        ('polar_circular', 0, 60.0, 1000.0)


@pytest.mark.parametrize('changes, options, message', [
    ({'lockstep': False}, [], 'lockstep false cannot be flown by a campaign, whose closed '
                              'loop is lockstep'),
    ({'real_time_factor': 2}, [], 'real_time_factor 2 cannot be flown by a campaign, which '
                                  'runs as fast as it can'),
    ({}, ['--goal', 'polar_circular'], 'its orbit_sim goal sma_circular disagrees with the '
                                       'goal sat2 flies, polar_circular'),
    ({'goal': 'polar_circular'}, ['--timeline', 'polar_circular@1, sma_circular@3'],
     'its orbit_sim goal polar_circular disagrees with the goal sat2 flies, sma_circular'),
    ({'max_dv': 250}, [], 'max_dv is not a parameter of orbit_sim (it has spacecraft, '),
    ({'max_dv_mps': 0}, [], 'max_dv_mps must be a positive number, not 0.0'),
])
def test_a_setting_a_campaign_cannot_fly_is_one_sentence_and_exit_2(tmp_path, capsys,
                                                                    changes, options,
                                                                    message):
    path = scenario_file(tmp_path / 'bad.yaml', **changes)
    out = tmp_path / 'out'
    assert cli.main(['campaign', '--scenario', str(path), '--runs', '1', '--workers', '0',
                     '--no-plots', '--no-progress', '--out', str(out), *options]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err
    assert not (out / RESULTS_NAME).exists()


def campaign(scenario, out, *extra) -> int:
    """``orbit_autonomy campaign`` of one small run of ``scenario`` into ``out``."""
    return cli.main(['campaign', '--scenario', str(scenario), '--runs', '1', '--workers', '0',
                     '--no-plots', '--no-progress', '--out', str(out), *SMALL, *extra])


def test_the_results_header_records_what_was_flown_and_older_files_still_resume(tmp_path,
                                                                                capsys):
    """The header holds every truth setting; a file written before they were recorded flew
    the defaults, so it resumes (and a header that says another max_dv does not)."""
    from dataclasses import replace

    from orbit_autonomy.campaign import config_from_header, run_campaign
    out = tmp_path / 'out'
    assert campaign(scenario_file(tmp_path / 'f.yaml'), out) == 0
    header, _ = read_results(out / RESULTS_NAME)
    flown = {k: header['campaign'][k] for k in FILE_SETTINGS if k in header['campaign']}
    assert flown == {'truth_model': 'two_body', 'exec_error_magnitude': 0.03,
                     'exec_error_pointing_deg': 2.0, 'max_dv_mps': 250.0,
                     'start_time_s': 3600.0, 'min_altitude_km': 150.0,
                     'min_perigee_alt_km': 250.0, 'state_period_s': 300.0, 'seed': 7,
                     'goal': 'sma_circular', 'epoch_utc': '2027-01-01T00:00:00Z'}
    assert (header['campaign']['ga']['slot_s'], header['campaign']['ga']['n_slots']) == \
        (900.0, 3)
    # An older file flew the defaults of the truth's settings, which it did not record.
    old = tmp_path / 'old'
    plain = scenario_file(tmp_path / 'plain.yaml', max_dv_mps=None, start_time_s=None,
                          min_altitude_km=None, min_perigee_alt_km=None, state_period_s=None)
    assert campaign(plain, old) == 0
    lines = (old / RESULTS_NAME).read_text().splitlines(keepends=True)
    head = json.loads(lines[0])
    for k in ('start_time_s', 'max_dv_mps', 'min_altitude_km', 'min_perigee_alt_km',
              'state_period_s'):
        head['campaign'].pop(k)
    (old / RESULTS_NAME).write_text(json.dumps(head) + '\n' + ''.join(lines[1:]))
    capsys.readouterr()
    assert cli.main(['campaign', '--resume', '--runs', '2', '--workers', '0', '--no-plots',
                     '--no-progress', '--out', str(old)]) == 0, capsys.readouterr().err
    written, rows = read_results(old / RESULTS_NAME)
    assert [r['run'] for r in rows] == [0, 1] and rows[0] == json.loads(lines[1])
    assert written['campaign']['max_dv_mps'] == 1000.0       # rewritten: now it says so
    cfg = config_from_header(head['campaign'], 3)
    with pytest.raises(ValueError, match=r'other settings \(max_dv_mps\)'):
        run_campaign(replace(cfg, max_dv_mps=500.0), old, workers=0, resume=True)


def test_a_gnss_campaign_flies_each_spacecraft_on_its_filter(tmp_path):
    """--navigation gnss (issue #32): every row carries its navigation columns; a 5 % weak
    engine is found (measured to 1e-5 without execution errors); the header records navigation and thrust scale, and a resume flies them on."""
    out = tmp_path / 'out'
    path = scenario_file(tmp_path / 'f.yaml', n_slots=30, slot_s=1200.0, goal=None,
                         exec_error_magnitude=0.0, exec_error_pointing_deg=0.0)
    assert campaign(path, out, '--navigation', 'gnss', '--thrust-scale', '0.95') == 0
    header, rows = read_results(out / RESULTS_NAME)
    assert header['campaign']['navigation'] == 'gnss'
    assert header['campaign']['thrust_scale'] == 0.95
    (row,) = rows
    assert 0.3 < row['nav_position_rms_m'] < 5.0 and row['nav_filter_resets'] == 0
    assert row['thrust_scale_true'] == 0.95
    assert row['thrust_scale_estimate'] == pytest.approx(0.95, abs=0.005)
    assert cli.main(['campaign', '--resume', '--runs', '2', '--workers', '0', '--no-plots',
                     '--no-progress', '--out', str(out)]) == 0
    _, rows = read_results(out / RESULTS_NAME)
    assert [r['run'] for r in rows] == [0, 1] and 'nav_position_rms_m' in rows[1]
    assert rows[1]['thrust_scale_true'] == 0.95


@pytest.mark.parametrize('extra, message', [
    (['--gnss-sigma-m', '-1'], 'orbit_autonomy campaign: --gnss-sigma-m -1.0 must be a '
                               'finite number >= 0'),
    (['--gnss-outage', '500', '100'], 'orbit_autonomy campaign: --gnss-outage [500, 100] s '
                                      'must end after it starts'),
])
def test_bad_navigation_options_are_one_sentence(tmp_path, capsys, extra, message):
    assert campaign(scenario_file(tmp_path / 'f.yaml'), tmp_path / 'o', '--navigation',
                    'gnss', *extra) == 2
    assert message in capsys.readouterr().err


def test_a_file_without_receivers_cannot_fly_gnss_navigation(tmp_path, capsys):
    path = scenario_file(tmp_path / 'f.yaml', gnss=False)
    assert campaign(path, tmp_path / 'o', '--navigation', 'gnss') == 2
    assert "the scenario file's orbit_sim gnss is false" in capsys.readouterr().err
