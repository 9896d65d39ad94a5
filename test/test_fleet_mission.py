"""The constellation mission without ROS: negotiate, then fly every plane (J2, errors, replan)."""
import time

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from orbit_autonomy.fleet_mission import fly_constellation, negotiation_table
from orbit_planner.constellation import BUNDLED_CONSTELLATION
from orbit_planner.profiles import ga_config
from orbit_sim.mission import ExecutionError

# A smaller GA budget than the defaults (22 s for this mission here); measured 13 s.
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
    text = negotiation_table(neg, [s['name'] for s in res['spacecraft']],
                             BUNDLED_CONSTELLATION.raans_deg())
    assert 'unreachable' in text and '5.730' in text
    print(f'constellation closed loop: {wall:.1f} s')
