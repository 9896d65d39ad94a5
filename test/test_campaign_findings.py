"""Campaign defects of issue #21, one test (or more) per finding, each failing on the defect."""
import json
import logging
import os
from dataclasses import replace

import numpy as np
import pytest
import yaml

from orbit_autonomy import cli
from orbit_autonomy.campaign import (RESULTS_NAME, TIMING_FIELDS, CampaignConfig, Dispersions,
                                     dv_ratio, format_summary, load_scenario, read_results,
                                     run_campaign, run_one, summarize)
from orbit_planner.types import GAConfig
from orbit_sim.dynamics import R_EARTH_KM
from orbit_sim.execution import ExecutionError
from orbit_sim.mission import MissionSim
from orbit_sim.scenario import DEFAULT_SPACECRAFT, Spacecraft
from orbit_sim.spacecraft import Propulsion

TINY_GA = GAConfig(pop_size=12, elite=2, generations=12, polish_rounds=1)
NO_DISPERSION = Dispersions(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
#: A new user's first scenario: one spacecraft already on a polar circular orbit.
POLAR = Spacecraft('polar1', a_km=8000.0, e=0.0, i_deg=90.0, raan_deg=10.0, argp_deg=0.0,
                   nu_deg=0.0, propulsion=Propulsion(150.0, 200.0, 310.0))
ZERO_SIGMAS = [f'--sigma-{k}' for k in ('a-km', 'e', 'i-deg', 'raan-deg', 'argp-deg', 'nu-deg')]
TINY_OPTIONS = ['--no-j2', '--generations', '10', '--pop-size', '12', '--polish-rounds', '1',
                '--replan-generations', '2', '--workers', '0', '--no-progress']


def outcome(rows):
    return [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in rows]


def polar_yaml(path, **extra):
    """A parameters file with the one polar spacecraft (and ``extra`` sections)."""
    own = {'a_km': 8000.0, 'e': 0.0, 'i_deg': 90.0, 'raan_deg': 10.0, 'argp_deg': 0.0,
           'nu_deg': 0.0, 'dry_mass_kg': 150.0, 'propellant_kg': 200.0, 'isp_s': 310.0}
    params = {'spacecraft': ['polar1', *extra], 'polar1': own, **extra}
    path.write_text(yaml.safe_dump({'orbit_sim': {'ros__parameters': params}}))
    return path


# --------------------------------------------------------------------------- scenario files

def test_mission_yaml_spacecraft_fly_their_own_tanks():
    fleet = {s.name: s for s in load_scenario('config/mission.yaml')}
    assert [fleet[n].propulsion.propellant_kg for n in ('sat1', 'sat2', 'sat3', 'sat4')] == \
        [290.0, 230.0, 235.0, 165.0]
    assert all(s.propulsion.isp_s == 310.0 and s.propulsion.dry_mass_kg == 150.0
               for s in fleet.values())
    # A run flies sat3's own tank: what it burned and what is left add up to 235 kg.
    parser = cli._build_parser()
    args = parser.parse_args(['campaign', '--scenario', 'config/mission.yaml', '--spacecraft',
                              'sat3', '--no-j2', '--generations', '6', '--pop-size', '12',
                              '--polish-rounds', '1', '--replan-generations', '2'])
    from orbit_autonomy.campaign import config_from_args
    row = run_one(config_from_args(args, 1), 0)[0]
    assert row['propellant_used_kg'] + row['propellant_left_kg'] == pytest.approx(235.0)


def test_a_campaign_flies_the_scenario_files_slot_grid_and_n_slots_overrides_it(tmp_path):
    """config/walker12.yaml is a 72-slot day: its campaign must not fly the bundled 30 slots
    (it did). --n-slots overrides the file; a bad count is one sentence, exit 2."""
    from orbit_autonomy.campaign import config_from_args
    parser = cli._build_parser()
    doc = yaml.safe_load(open('config/mission.yaml'))
    doc['orbit_sim']['ros__parameters'].update(n_slots=36, slot_s=900.0)
    path = tmp_path / 'grid.yaml'
    path.write_text(yaml.safe_dump(doc))
    cfg = config_from_args(parser.parse_args(['campaign', '--scenario', str(path)]), 1)
    assert (cfg.ga.n_slots, cfg.ga.slot_s) == (36, 900.0)
    cfg = config_from_args(parser.parse_args(['campaign', '--scenario', str(path),
                                              '--n-slots', '40']), 1)
    assert (cfg.ga.n_slots, cfg.ga.slot_s) == (40, 900.0)
    walker = config_from_args(parser.parse_args(['campaign', '--scenario',
                                                 'config/walker12.yaml', '--goal',
                                                 'constellation']), 1)
    assert walker.ga.n_slots == 72
    assert config_from_args(parser.parse_args(['campaign']), 1).ga.n_slots == 30
    with pytest.raises(SystemExit) as exc:
        parser.parse_args(['campaign', '--n-slots', '0'])
    assert exc.value.code == 2


def test_scenario_values_come_from_the_file_not_from_the_bundled_spacecraft(tmp_path):
    # config/mission.yaml holds the bundled values, so it cannot tell "read" from "bundled":
    # here sat2 has a tank and an engine of its own, and a spacecraft that is not bundled.
    doc = yaml.safe_load(open('config/mission.yaml'))
    p = doc['orbit_sim']['ros__parameters']
    p['sat2'].update(propellant_kg=100, isp_s=250.5, dry_mass_kg=120.0)
    p['spacecraft'] = ['sat2', 'extra']
    p['extra'] = {'a_km': 9000.0, 'e': 0.01, 'i_deg': 50.0, 'raan_deg': 0.0, 'argp_deg': 0.0,
                  'nu_deg': 0.0, 'propellant_kg': 80.0}
    path = tmp_path / 'own.yaml'
    path.write_text(yaml.safe_dump(doc))
    sat2, extra = load_scenario(str(path))
    assert sat2.propulsion == Propulsion(120.0, 100.0, 250.5, thrust_n=400.0) and sat2.a_km == 12000.0
    # Not bundled: the simulator's default propulsion for what it does not give.
    assert extra.propulsion == Propulsion(150.0, 80.0, 310.0, thrust_n=400.0) and extra.i_deg == 50.0


@pytest.mark.parametrize('change, message', [
    ({'propellant_kg': -5.0}, 'polar1.propellant_kg = -5 is out of range'),
    ({'isp_s': 'fast'}, "polar1.isp_s must be a number, not 'fast'"),
    ({'propelant_kg': 100.0}, 'polar1.propelant_kg is not a spacecraft parameter of orbit_sim'),
    ({'a_km': float('nan')}, 'polar1.a_km must be a finite number'),
    ({'e': 1.5}, 'polar1.e = 1.5 is out of range'),
    ({'a_km': None}, "spacecraft 'polar1' is not bundled, so its elements must be given; "
                     'polar1.a_km is not set'),
])
def test_a_bad_or_missing_spacecraft_value_is_one_sentence_and_exit_2(change, message, tmp_path,
                                                                     capsys):
    path = polar_yaml(tmp_path / 'bad.yaml')
    doc = yaml.safe_load(path.read_text())
    own = doc['orbit_sim']['ros__parameters']['polar1']
    for k, v in change.items():
        if v is None:
            del own[k]
        else:
            own[k] = v
    path.write_text(yaml.safe_dump(doc))
    code = cli.main(['campaign', '--scenario', str(path), '--runs', '1', '--out',
                     str(tmp_path / 'out'), *TINY_OPTIONS])
    err = capsys.readouterr().err
    assert code == 2 and message in err and 'Traceback' not in err, err
    assert err.count('\n') == 1 and not (tmp_path / 'out' / RESULTS_NAME).exists()


# --------------------------------------------------------------------------- Δv ratio, figures

def test_dv_ratio_is_undefined_without_a_reference():
    assert dv_ratio(1.0, 2.0) == 0.5
    assert dv_ratio(0.0, 0.0) is None and dv_ratio(0.1, 8.9e-16) is None   # on its goal
    assert dv_ratio(1.0, None) is None and dv_ratio(1.0, float('nan')) is None


def test_summary_of_a_spacecraft_on_its_goal_has_no_ratio_and_prints():
    cfg = CampaignConfig(runs=2, fleet=DEFAULT_SPACECRAFT[:1])
    rows = [{'run': i, 'mode': 'replan', 'spacecraft': 'sat1', 'fitness': 1e-15,
             'success': True, 'dv_used_kms': 0.0, 'dv_ref_kms': ref, 'infeasible_plans': 0,
             'missed_slots': 0, 'rejected_commands': 0} for i, ref in enumerate((0.0, 0.0))]
    s = summarize(rows, cfg)
    assert s['replan']['dv_ratio'] == {} and s['replan']['success_rate'] == 1.0
    assert '—' in format_summary(s, cfg)
    # With one spacecraft that had somewhere to go, its ratio alone is the percentile.
    rows[1]['dv_ref_kms'], rows[1]['dv_used_kms'] = 2.0, 3.0
    assert summarize(rows, cfg)['replan']['dv_ratio']['p50'] == 1.5


def test_new_user_one_polar_circular_spacecraft_no_dispersions_one_run_exits_0(tmp_path,
                                                                             capsys):
    """The issue's case: exit 2 with "`bins` must increase monotonically" (the figures)."""
    path = polar_yaml(tmp_path / 'polar.yaml')
    sigmas = [x for k in ZERO_SIGMAS for x in (k, '0')]
    out = tmp_path / 'out'
    code = cli.main(['campaign', '--scenario', str(path), '--runs', '1', '--out', str(out),
                     *sigmas, *TINY_OPTIONS, '--json'])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    res = json.loads(captured.out)
    assert len(res['figures']) == 2 and all(os.path.getsize(f) > 10_000 for f in res['figures'])
    _, rows = read_results(out / RESULTS_NAME)
    # Measured: fitness 2.3e-15, dv_ref 8.9e-16 km/s (float noise), no burn.
    assert rows[0]['fitness'] < 1e-12 and rows[0]['dv_ref_kms'] < 1e-12
    assert rows[0]['dv_ratio'] is None and res['summary']['replan']['dv_ratio'] == {}


def test_figures_draw_when_every_value_is_equal_or_zero(tmp_path):
    from orbit_autonomy.campaign import make_campaign_figures
    cfg = CampaignConfig(runs=3, fleet=DEFAULT_SPACECRAFT[:1])
    for fit, dv in ((2e-15, 0.0), (0.0, 0.0), (0.004, 1.25)):
        rows = [{'run': i, 'mode': 'replan', 'fitness': fit, 'dv_used_kms': dv}
                for i in range(3)] + [{'run': 3, 'mode': 'replan', 'fitness': None,
                                       'dv_used_kms': 0.0}]      # an idle spacecraft
        paths = make_campaign_figures(rows, cfg, tmp_path)
        assert len(paths) == 2 and all(p.stat().st_size > 10_000 for p in paths)


def test_reproduce_of_an_orbit_already_on_its_goal_has_a_null_ratio():
    from orbit_autonomy.reproduce import format_table, run_reproduce, summary
    cfg = replace(GAConfig(), pop_size=10, elite=2, generations=3)
    res = run_reproduce(seeds=1, goals=['polar_circular'], config=cfg, fleet=(POLAR,))
    assert res['runs'][0]['dv_ratio'] is None
    res['summary'] = summary(res)
    assert res['summary']['median_dv_ratio'] is None
    assert json.loads(json.dumps(res))['runs'][0]['dv_ratio'] is None      # JSON null
    assert 'polar1' in format_table(res)


def test_bench_ga_of_an_orbit_already_on_its_goal_has_no_ratio():
    from orbit_autonomy.bench import bench_ga
    rows = bench_ga(repeats=2, spacecraft=POLAR, cases=(('numpy', 'paper', 0),),
                    generations=2, pop_size=10, elite=2)
    assert rows[0]['median_dv_ratio'] is None and rows[0]['runs'] == 1


# --------------------------------------------------------------------------- success

def test_a_lost_spacecraft_is_never_a_success():
    # Circular and polar (polar_circular fitness ~1e-16) but 50 km up: lost at the start,
    # below the 100 km minimum altitude. Its last orbit scores perfectly; it is not a success.
    low = Spacecraft('low', a_km=R_EARTH_KM + 50.0, e=0.0, i_deg=90.0, raan_deg=0.0,
                     argp_deg=0.0, nu_deg=0.0)
    cfg = CampaignConfig(runs=1, fleet=(low,), truth_model='two_body', tolerance=0.5,
                         dispersions=NO_DISPERSION, replan_generations=2,
                         ga=replace(TINY_GA, min_perigee_alt_km=0.0))
    rows = run_one(cfg, 0)
    assert rows[0]['lost'] and rows[0]['fitness'] < 1e-12
    assert rows[0]['success'] is False
    # The summary says so too, whatever a row claims.
    assert summarize([{**rows[0], 'success': True}], cfg)['replan']['success_rate'] == 0.0


# --------------------------------------------------------------------------- results file

def _results_file(path, n_rows=4, header=None):
    header = header or {'campaign': {}, 'runs': 2, 'version': 2}
    rows = [{'run': i // 2, 'mode': 'replan', 'spacecraft': f's{i % 2}'} for i in range(n_rows)]
    lines = [json.dumps(header)] + [json.dumps(r) for r in rows]
    path.write_text(''.join(line + '\n' for line in lines))
    return lines


def test_only_a_torn_last_line_is_dropped_and_said(tmp_path, caplog):
    path = tmp_path / RESULTS_NAME
    _results_file(path)
    with open(path, 'a') as fh:
        fh.write('{"run": 2, "mode": "rep')
    with caplog.at_level(logging.WARNING):
        header, rows = read_results(path)
    assert len(rows) == 4 and 'dropped its torn last line 6' in caplog.text


@pytest.mark.parametrize('bad', ['{"run": 0, "mo', 'not json', '[1, 2]'])
def test_a_bad_line_in_the_middle_is_an_error_naming_it(tmp_path, bad):
    path = tmp_path / RESULTS_NAME
    lines = _results_file(path)
    lines.insert(3, bad)                  # line 4 of 6
    path.write_text(''.join(line + '\n' for line in lines))
    with pytest.raises(ValueError, match=rf'line 4 of {path}'):
        read_results(path)


def test_resume_of_a_file_with_a_bad_middle_line_loses_nothing(tmp_path, capsys):
    cfg = CampaignConfig(runs=3, seed=1, fleet=(POLAR,), truth_model='two_body', ga=TINY_GA,
                         replan_generations=2, dispersions=NO_DISPERSION)
    run_campaign(cfg, tmp_path, workers=0)
    path = tmp_path / RESULTS_NAME
    lines = path.read_text().splitlines(keepends=True)
    lines[1] = lines[1][:20] + '\n'       # run 0's row damaged; runs 1 and 2 after it
    path.write_text(''.join(lines))
    before = path.read_text()
    with pytest.raises(ValueError, match='line 2 of'):
        run_campaign(cfg, tmp_path, workers=0, resume=True)
    assert path.read_text() == before     # not rewritten without runs 1 and 2


# --------------------------------------------------------------------------- build in header

def test_header_records_backend_and_version_and_resume_refuses_another(tmp_path):
    from orbit_autonomy.campaign.config import build_info
    from orbit_sim import _jit
    cfg = CampaignConfig(runs=1, seed=1, fleet=(POLAR,), truth_model='two_body', ga=TINY_GA,
                         replan_generations=2, dispersions=NO_DISPERSION)
    run_campaign(cfg, tmp_path, workers=0)
    path = tmp_path / RESULTS_NAME
    header, _ = read_results(path)
    assert header['build'] == build_info()
    assert header['build']['backend'] == ('numba' if _jit.AVAILABLE else 'numpy')
    from importlib.metadata import version
    assert header['build']['package_version'] == version('orbit_autonomy')
    other = 'numpy' if _jit.AVAILABLE else 'numba'
    lines = path.read_text().splitlines(keepends=True)
    for build, what in (({**header['build'], 'backend': other}, 'the backend differs'),
                        ({**header['build'], 'package_version': '0.0.1'},
                         'the orbit_autonomy version differs'),
                        (None, 'the backend differs (not recorded in the file')):
        h = {**header, 'build': build} if build else {k: v for k, v in header.items()
                                                      if k != 'build'}
        path.write_text(json.dumps(h) + '\n' + ''.join(lines[1:]))
        with pytest.raises(ValueError, match=r'cannot be resumed here: ' + what.replace(
                '(', r'\(')):
            run_campaign(replace(cfg, runs=2), tmp_path, workers=0, resume=True)
    # A file of the previous format (one shared error stream) is refused too.
    path.write_text(json.dumps({**header, 'version': 1}) + '\n' + ''.join(lines[1:]))
    with pytest.raises(ValueError, match='is results format 1, this is format 2'):
        run_campaign(replace(cfg, runs=2), tmp_path, workers=0, resume=True)


def test_a_dask_worker_with_another_backend_is_refused_and_the_env_stays(tmp_path):
    from orbit_autonomy.campaign import dask_client
    from orbit_sim import _jit
    if not _jit.AVAILABLE:
        pytest.skip('this process runs numpy; a numba worker cannot be forced')
    before = {k: os.environ.get(k) for k in ('NUMBA_NUM_THREADS', 'OMP_NUM_THREADS',
                                             'ORBIT_AUTONOMY_NO_JIT')}
    client, cluster = dask_client(1, None, 1, worker_env={'ORBIT_AUTONOMY_NO_JIT': '1'})
    try:
        # The nanny wrote these into this process before spawning; they are undone.
        assert {k: os.environ.get(k) for k in before} == before
        cfg = CampaignConfig(runs=1, seed=1, fleet=(POLAR,), truth_model='two_body',
                             ga=TINY_GA, replan_generations=2, dispersions=NO_DISPERSION)
        with pytest.raises(ValueError, match=r'Dask worker tcp://127\.0\.0\.1:\d+ refused '
                           r'campaign run 0: the backend differs \(numba on the client, numpy '
                           r'on the worker\)'):
            run_campaign(cfg, tmp_path, client=client)
    finally:
        client.close()
        cluster.close()
    _, rows = read_results(tmp_path / RESULTS_NAME)
    assert rows == []


# --------------------------------------------------------------------------- random streams

def test_each_spacecraft_draws_its_own_execution_errors_in_missionsim():
    """A's delivered burns do not depend on whether B burns (B idle vs B burning)."""
    a, b = DEFAULT_SPACECRAFT[:2]
    err = ExecutionError(0.05, 2.0)

    def delivered_a(b_burns: bool, shared: bool):
        rngs = ({'sat1': np.random.default_rng(1), 'sat2': np.random.default_rng(2)}
                if not shared else np.random.default_rng(1))
        sim = MissionSim([a, b], execution_error=err, rng=rngs, n_slots=4)
        sim.apply_slot()             # slot 0 idle: no finite burn ignites before the start
        out = []
        for k in range(1, 4):
            t = sim.slot_time(k)
            sim.advance_to(sim.command_deadline_s(k))   # commands in before any ignition
            sim.submit_command('sat1', np.array([0.0, 0.01, 0.0]), t, 'eci')
            sim.submit_command('sat2', np.array([0.01 if b_burns else 0.0, 0.0, 0.0]), t, 'eci')
            sim.advance_to(t)
            out.append(sim.apply_slot()['sat1'])
        return np.array(out)
    np.testing.assert_array_equal(delivered_a(True, False), delivered_a(False, False))
    # The defect this guards against: one shared stream, B's idle slots shift A's errors.
    assert not np.array_equal(delivered_a(True, True), delivered_a(False, True))


def test_a_spacecraft_row_does_not_depend_on_what_another_spacecraft_burns():
    # sat3 with an empty tank burns nothing (every burn refused); sat2's dispersion, its
    # execution errors and its planner stream are its own, so its row is the same.
    sat2, sat3 = DEFAULT_SPACECRAFT[1:3]
    empty = replace(sat3, propulsion=Propulsion(150.0, 0.0, 310.0))
    base = dict(runs=1, seed=5, truth_model='two_body', ga=TINY_GA, replan_generations=3)
    full = run_one(CampaignConfig(fleet=(sat2, sat3), **base), 0)
    idle = run_one(CampaignConfig(fleet=(sat2, empty), **base), 0)
    assert full[1]['dv_used_kms'] > 1.0 and idle[1]['dv_used_kms'] == 0.0
    assert outcome(full[:1]) == outcome(idle[:1])


def test_each_spacecraft_has_its_own_planner_seed():
    # Two spacecraft alike in every way but the name, no dispersions, no execution errors:
    # with one seed for both their GA streams (so plans and rows) would be the same.
    twin = replace(POLAR, name='twin', i_deg=60.0)
    other = replace(twin, name='other')
    cfg = CampaignConfig(runs=1, seed=2, fleet=(twin, other), truth_model='two_body',
                         ga=TINY_GA, replan_generations=2, dispersions=NO_DISPERSION,
                         exec_error_magnitude=0.0, exec_error_pointing_deg=0.0)
    r1, r2 = run_one(cfg, 0)
    assert r1['initial'] == r2['initial']
    assert (r1['fitness'], r1['dv_used_kms']) != (r2['fitness'], r2['dv_used_kms'])


def test_same_seed_same_rows_bit_for_bit_also_resumed(tmp_path):
    cfg = CampaignConfig(runs=3, seed=11, fleet=DEFAULT_SPACECRAFT[1:3], truth_model='two_body',
                         ga=TINY_GA, replan_generations=2, compare_open_loop=True)
    a = run_campaign(cfg, tmp_path / 'a', workers=0)

    def stop_after_first(i):
        if i == 0:
            raise KeyboardInterrupt
    run_campaign(cfg, tmp_path / 'b', workers=0, on_run=stop_after_first)
    b = run_campaign(cfg, tmp_path / 'b', workers=0, resume=True)
    # JSON text equality: every float the same to the last bit.
    assert json.dumps(outcome(a['rows'])) == json.dumps(outcome(b['rows']))
    assert len(a['rows']) == 3 * 2 * 2


def test_tradeoff_and_constellation_tables_print_a_spacecraft_on_its_goal():
    from orbit_autonomy.fleet_mission import format_constellation, spacecraft_row
    from orbit_autonomy.tradeoff import format_tradeoff
    from orbit_planner.fleet.constellation import Constellation
    from orbit_sim.dynamics import elements_from_state
    text = format_tradeoff({'goal': 'polar_circular', 'points': [
        {'orbit': 'polar1', 'tolerance': 0.01, 'fitness': 0.0, 'dv_used_kms': 0.0,
         'dv_ref_kms': 0.0}]})
    assert 'polar1' in text and '—' in text
    # A spacecraft that starts in the plane it is assigned: dv_ref 0, no ratio.
    design = Constellation(1, 'star', 10.0, 90.0)
    final = elements_from_state(*POLAR.state_km())
    row = spacecraft_row(design, 'polar1', 0, final, dv_used_kms=0.0, dv_ref_kms=0.0)
    neg = {'costs_kms': [[0.0]], 'assignment': [0], 'total_cost_kms': 0.0, 'optimum_kms': 0.0,
           'hash': 'h', 'rounds': 1, 'messages': 1, 'wall_s': 0.0}
    text = format_constellation({'spacecraft': [row], 'negotiation': neg,
                                 'constellation': design.describe()})
    assert 'polar1' in text and '—' in text


def test_a_fleet_naming_one_spacecraft_twice_is_refused_before_any_file(tmp_path, capsys):
    """Review finding: ``--spacecraft sat1 sat1`` failed inside the first run, after the
    results file (with the bad settings in its header) was written."""
    out = tmp_path / 'out'
    code = cli.main(['campaign', '--spacecraft', 'sat1', 'sat1', '--runs', '1', '--out',
                     str(out), *TINY_OPTIONS])
    err = capsys.readouterr().err
    assert code == 2 and 'sat1 more than once' in err and 'Traceback' not in err, err
    assert not (out / RESULTS_NAME).exists()


def test_resume_says_a_torn_last_line_once(tmp_path, capsys, caplog):
    """The header is read alone on --resume; only the resume reads (and warns about) rows."""
    out = tmp_path / 'out'
    args = ['campaign', '--spacecraft', 'sat1', '--runs', '1', '--out', str(out),
            *TINY_OPTIONS, '--no-plots']
    assert cli.main(args) == 0
    with open(out / RESULTS_NAME, 'a') as fh:
        fh.write('{"run": 1, "mo')
    with caplog.at_level(logging.WARNING):
        assert cli.main([*args, '--resume', '--runs', '2']) == 0
    assert caplog.text.count('dropped its torn last line') == 1, caplog.text


def test_a_scenario_without_a_spacecraft_list_flies_the_bundled_four_as_the_simulator(tmp_path):
    """orbit_sim's ``spacecraft`` defaults to the bundled names; the campaign reads the same."""
    path = tmp_path / 'tanks.yaml'
    path.write_text(yaml.safe_dump({'orbit_sim': {'ros__parameters': {
        'sat3': {'propellant_kg': 99.0}}}}))
    fleet = load_scenario(str(path))
    assert [s.name for s in fleet] == [s.name for s in DEFAULT_SPACECRAFT]
    assert fleet[2].propulsion.propellant_kg == 99.0
    assert fleet[0].propulsion == DEFAULT_SPACECRAFT[0].propulsion
