"""The constellation mission without ROS: negotiate, then fly every plane (J2, errors, replan)."""
import time

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from orbit_autonomy.fleet_mission import fly_constellation, negotiation_table
from orbit_planner.fleet.constellation import BUNDLED_CONSTELLATION
from orbit_planner.search.profiles import ga_config
from orbit_sim.execution import ExecutionError

# A smaller GA budget than the defaults (10-22 s for this mission here); measured 7-13 s.
SMALL_GA = ga_config('fuel', generations=60, pop_size=60, elite=12, polish_rounds=60, restarts=1)


def test_constellation_closed_loop_with_j2_errors_and_replanning():
    t0 = time.monotonic()
    res = fly_constellation(ga=SMALL_GA, replan_generations=20, truth_model='j2',
                            exec_error=ExecutionError(0.02, 1.0), seed=0)
    wall = time.monotonic() - t0
    neg = res['negotiation']
    c = np.array([[np.inf if x is None else x for x in row] for row in neg['costs_kms']])
    r, k = linear_sum_assignment(c)
    assert neg['total_cost_kms'] == pytest.approx(float(c[r, k].sum()), rel=1e-12)
    assert neg['assignment'] == [0, 1, 2, 3]
    for row in res['spacecraft']:
        # The bounds with J2, execution errors and replanning: 2°, 1°, 0.02.
        # Measured (seed 0): RAAN 0.02-0.19°, i 0.01-0.15°, e 0.0026-0.0070.
        assert row['raan_error_deg'] < 2.0, row
        assert row['i_error_deg'] < 1.0, row
        assert row['e'] < 0.02, row
        assert row['fitness'] < 0.015, row           # measured 0.0076-0.011
        assert row['dv_used_kms'] < 1.6 * row['dv_ref_kms'], row   # measured 1.21-1.37
    text = negotiation_table(neg, [s['name'] for s in res['spacecraft']])
    assert 'unreachable' in text and '5.730' in text
    print(f'constellation closed loop: {wall:.1f} s')


def test_constellation_campaign_run_negotiates_from_dispersed_states():
    """A campaign run with five spacecraft for four planes: one gets none and is not scored."""
    from orbit_autonomy.campaign import CampaignConfig, run_one, summarize
    from orbit_planner.fleet.constellation import CONSTELLATION_FLEET
    from orbit_sim.scenario import Spacecraft
    spare = Spacecraft('node5', a_km=21000.0, e=0.10, i_deg=90.0, raan_deg=70.0, argp_deg=90.0,
                       nu_deg=0.0)
    tiny = ga_config('fuel', generations=8, pop_size=12, elite=2, polish_rounds=1, restarts=1)
    cfg = CampaignConfig(runs=1, seed=3, fleet=CONSTELLATION_FLEET + (spare,),
                         goal='constellation', truth_model='two_body', ga=tiny,
                         replan_generations=2)
    rows = run_one(cfg, 0)
    planes = {r['spacecraft']: r['assigned_plane'] for r in rows}
    assert sorted(planes.values()) == [-1, 0, 1, 2, 3]
    assert all(r['negotiation_optimal'] for r in rows)
    idle = [r for r in rows if r['assigned_plane'] == -1]
    assert idle[0]['fitness'] is None and idle[0]['dv_used_kms'] == 0.0
    summary = summarize(rows, cfg)['replan']
    assert summary['spacecraft_runs'] == 4 and summary['unassigned'] == 1


def test_campaign_cli_constellation_defaults_to_its_fleet(tmp_path, capsys):
    from orbit_autonomy import cli
    code = cli.main(['campaign', '--runs', '1', '--goal', 'constellation', '--no-j2',
                     '--generations', '6', '--pop-size', '12', '--polish-rounds', '1',
                     '--replan-generations', '2', '--workers', '0', '--no-plots',
                     '--no-progress', '--json', '--out', str(tmp_path)])
    assert code == 0
    from orbit_autonomy.campaign import read_results
    header, rows = read_results(tmp_path / 'results.jsonl')
    assert [f['name'] for f in header['campaign']['fleet']] == ['node1', 'node2', 'node3',
                                                                 'node4']
    assert sorted(r['assigned_plane'] for r in rows) == [0, 1, 2, 3]


def test_a_constellation_of_ones_own_from_the_cli_and_from_a_parameters_file(tmp_path, capsys):
    """--constellation-* design the planes; a parameters file's planner section does too
    (the options win). Two delta planes from RAAN 20° are at 20° and 200°: the bundled nodes
    (near-polar at RAAN 24-28° and 111-116°) can reach only the first (the second is the same
    polar plane flown backwards, a ~180° turn), so one spacecraft flies it, three idle."""
    import yaml

    from orbit_autonomy import cli
    from orbit_autonomy.campaign import config_from_args, config_from_header, read_results
    from orbit_planner.fleet.constellation import Constellation
    code = cli.main(['campaign', '--runs', '1', '--goal', 'constellation', '--no-j2',
                     '--constellation-planes', '2', '--constellation-pattern', 'delta',
                     '--constellation-raan0-deg', '20', '--generations', '6', '--pop-size',
                     '12', '--polish-rounds', '1', '--replan-generations', '2', '--workers',
                     '0', '--no-plots', '--no-progress', '--json', '--out', str(tmp_path / 'c')])
    assert code == 0
    header, rows = read_results(tmp_path / 'c' / 'results.jsonl')
    design = Constellation(2, 'delta', 20.0)
    assert config_from_header(header['campaign'], 1).constellation == design
    assert header['campaign']['constellation']['a_km'] is None      # not given, valid JSON
    flying = [r for r in rows if r['assigned_plane'] != -1]
    assert len(flying) == 1 and flying[0]['spacecraft'] in ('node1', 'node2')
    assert flying[0]['assigned_raan_deg'] == pytest.approx(20.0)
    # The parameters file's design, then an option over it.
    doc = yaml.safe_load(open('config/constellation.yaml'))
    doc['/**/orbit_planner']['ros__parameters'].update(
        constellation_planes=3, constellation_i_deg=85.0, constellation_a_km=20000.0)
    path = tmp_path / 'mine.yaml'
    path.write_text(yaml.safe_dump(doc))
    parser = cli._build_parser()
    args = parser.parse_args(['campaign', '--goal', 'constellation', '--scenario', str(path)])
    assert config_from_args(args, 1).constellation == Constellation(3, 'star', 0.0, 85.0,
                                                                    20000.0)
    args = parser.parse_args(['campaign', '--goal', 'constellation', '--scenario', str(path),
                              '--constellation-planes', '5'])
    assert config_from_args(args, 1).constellation.n_planes == 5
    # A design for another goal, or a bad design: one sentence, exit 2.
    for extra, message in ((['--constellation-planes', '3'], 'for --goal constellation only'),
                           (['--goal', 'constellation', '--constellation-planes', '0'],
                            'a constellation needs 1 to 64 planes, not 0')):
        assert cli.main(['campaign', '--runs', '1', '--workers', '0', '--out',
                         str(tmp_path / 'x'), *extra]) == 2
        err = capsys.readouterr().err
        assert message in err and 'Traceback' not in err, err
