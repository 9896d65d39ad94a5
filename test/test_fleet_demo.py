"""``orbit_autonomy demo --goal constellation``: the JSON contract and the negotiation table."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from orbit_autonomy.ros.demo import run_demo
from orbit_autonomy.demo_table import format_result
from orbit_autonomy.ros.fleet_plots import constellation_figure
from orbit_planner.fleet.constellation import BUNDLED_CONSTELLATION

# A tiny GA and one plan per spacecraft (open loop): this test checks the wiring and the
# fields; the closed-loop accuracy is test_fleet_mission's (and the README's full demo).
# Measured: 15-24 s here (the machine shared).
TINY = {'polish_rounds': 5, 'restarts': 1}


def test_demo_constellation_json_fields_and_table(tmp_path):
    res = run_demo(goal='constellation', out=tmp_path, generations=20, pop_size=20, replan=False,
                   planner={'profile': 'fuel', **TINY}, plots=False)
    json.loads(json.dumps(res, allow_nan=False))      # strict JSON: unreachable is null
    neg = res['negotiation']
    assert set(neg) >= {'costs_kms', 'assignment', 'total_cost_kms', 'rounds', 'wall_s',
                        'messages'}
    c = np.array([[math.inf if x is None else x for x in row] for row in neg['costs_kms']])
    assert c.shape == (4, 4)
    r, k = linear_sum_assignment(c)
    assert neg['total_cost_kms'] == pytest.approx(float(c[r, k].sum()), rel=1e-12)
    assert neg['assignment'] == [0, 1, 2, 3] and neg['agreed']
    assert neg['wall_s'] < 3.0                      # measured 0.08-0.3 s on loopback
    names = [s['name'] for s in res['spacecraft']]
    assert names == ['node1', 'node2', 'node3', 'node4']
    for row, plane in zip(res['spacecraft'], neg['assignment']):
        for key in ('assigned_plane', 'assigned_raan_deg', 'target_i_deg', 'raan_deg', 'i_deg',
                    'e', 'fitness', 'dv_used_kms'):
            assert key in row, key
        assert row['assigned_plane'] == plane
        assert row['assigned_raan_deg'] == pytest.approx(45.0 * plane)
        # Each flew to its own plane (a planner left on the placeholder goal of plane 0 ended
        # 20-65° off). Measured with this tiny open-loop budget: RAAN within 0.2°, fitness
        # 0.004-0.010.
        assert row['raan_error_deg'] < 1.0, row
        assert row['fitness'] < 0.03, row
    # The figure from the recording (the demo's other figures are test_demo's).
    png = constellation_figure(res['mcap'], tmp_path, BUNDLED_CONSTELLATION,
                               dict(zip(names, neg['assignment'])))
    assert png.stat().st_size > 10_000
    text = format_result(res)
    assert 'unreachable' in text and 'centralised optimum 5.730' in text
    # /fleet is in the recording.
    out = subprocess.run([sys.executable, '-m', 'orbit_autonomy.cli', 'info', res['mcap'],
                          '--json'], capture_output=True, text=True, timeout=60)
    assert '/fleet' in out.stdout


def test_demo_unknown_goal_names_constellation_among_the_choices():
    out = subprocess.run([sys.executable, '-m', 'orbit_autonomy.cli', 'demo', '--goal',
                          'constelation', '--no-plots'], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [
        "orbit_autonomy demo: unknown goal 'constelation'; expected constellation or one of "
        'polar_circular, raan_circular, sma_circular']


def test_demo_phased_constellation_reports_slots_and_draws_u_against_raan(tmp_path):
    """Two spacecraft of config/walker12.yaml for the two slots (180° apart) of one plane,
    over ROS: the rows carry assigned_slot, u_deg and u_error_deg, and the figure is drawn."""
    from orbit_autonomy.campaign.args import load_scenario
    from orbit_autonomy.ros.fleet_plots import final_raan_u_deg, slots_figure
    from orbit_planner.fleet.constellation import Constellation
    design = Constellation(1, 'delta', 0.0, 85.0, 7000.0, slots_per_plane=2)
    fleet = load_scenario('config/walker12.yaml')[:2]
    # On the truth: the bounds below are the planner's precision (on GNSS navigation w02
    # ended 0.12 km off its a, a looser keep within the navigation margin; the first test
    # of this file flies the constellation on navigation).
    res = run_demo(goal='constellation', out=tmp_path, replan=True, constellation=design,
                   spacecraft=fleet, mission={'n_slots': 36}, plots=False,
                   planner={'profile': 'fuel', **TINY}, navigation='truth')
    neg = res['negotiation']
    assert neg['agreed'] and neg['targets'] == ['0.0', '0.1']
    assert sorted(neg['assignment']) == [0, 1]
    rows = res['spacecraft']
    for row, target in zip(rows, neg['assignment']):
        assert (row['assigned_plane'], row['assigned_slot']) == (0, target)
        assert row['target_u_deg'] == pytest.approx(180.0 * target)
        # Replanning with a small GA, two-body: measured u within 0.0083°, a within
        # 0.0085 km (open loop, w02's one plan from slot 1 ended at fitness 0.056).
        assert row['u_error_deg'] < 0.1 and row['a_error_km'] < 0.1, row
    final = final_raan_u_deg(res['mcap'])
    for row in rows:     # the figure's points are the rows' final orbits
        assert final[row['name']][1] == pytest.approx(row['u_deg'], abs=1e-6)
    png = slots_figure(res['mcap'], tmp_path, design,
                       {r['name']: (r['assigned_plane'], r['assigned_slot']) for r in rows})
    assert png.stat().st_size > 10_000
    text = format_result(res)
    assert ' 0.1' in text and 'u 0.' in text
