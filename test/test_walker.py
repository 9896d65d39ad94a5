"""The phased Walker pattern: slots and phasing in the design, (plane, slot) targets, bad input."""
import hashlib
import math

import numpy as np
import pytest

from orbit_autonomy import cli
from orbit_autonomy.campaign.args import load_scenario, planner_section
from orbit_planner.fleet.constellation import (BUNDLED_CONSTELLATION, Constellation, cost_row_kms)
from orbit_planner.fleet.assignment import UNASSIGNED, solve_assignment
from orbit_planner.node.params import constellation_from_values

WALKER12 = 'config/walker12.yaml'


def walker12() -> Constellation:
    return constellation_from_values({'goal': 'constellation', **planner_section(WALKER12)})


def test_walker_delta_12_3_1_targets_follow_walkers_notation():
    """i: T/P/F = 85°: 12/3/1: planes 120° apart, slots 90° apart, plane k+1 30° ahead."""
    c = walker12()
    assert (c.n_planes, c.slots_per_plane, c.phasing, c.n_targets) == (3, 4, 1, 12)
    assert c.raans_deg() == pytest.approx([0.0, 120.0, 240.0])
    u = [c.u_deg(*c.plane_slot(t)) for t in range(c.n_targets)]
    assert u == pytest.approx([0, 90, 180, 270, 30, 120, 210, 300, 60, 150, 240, 330])
    # Plane-major numbering, and back.
    assert [c.plane_slot(t) for t in (0, 3, 4, 11)] == [(0, 0), (0, 3), (1, 0), (2, 3)]
    assert c.target_text(6) == 'plane 1 (RAAN 120°), slot 2 (u 210° at the end)'
    assert BUNDLED_CONSTELLATION.target_text(1) == 'plane 1 (RAAN 45°)'
    with pytest.raises(ValueError, match='target 12 is not one of the 12 targets'):
        c.plane_slot(12)


@pytest.mark.parametrize('t, p, f', [(24, 3, 1), (12, 3, 2), (12, 4, 3)])
def test_phasing_between_adjacent_planes_is_f_360_over_t(t, p, f):
    """Walker: a slot of plane k+1 leads the same slot of plane k by F·360°/T, in-plane
    slots are 360°/S apart (Galileo 24/3/1: 15° and 45°)."""
    s = t // p
    c = Constellation(p, 'delta', 10.0, 56.0, 29600.0, slots_per_plane=s, phasing=f,
                      u0_deg=20.0)
    for k in range(p - 1):
        for j in range(s):
            lead = (c.u_deg(k + 1, j) - c.u_deg(k, j)) % 360.0
            assert lead == pytest.approx(f * 360.0 / t)
    assert (c.u_deg(0, 1) - c.u_deg(0, 0)) % 360.0 == pytest.approx(360.0 / s)
    assert c.u_deg(0, 0) == pytest.approx(20.0)


def test_one_slot_per_plane_is_todays_design():
    """S = 1: the same goal (no u, no a weight) and the same key as before slots existed."""
    g = BUNDLED_CONSTELLATION.goal_for(1)
    assert g.name == 'constellation_plane1' and set(g.targets) == {'i_deg', 'raan_deg', 'e'}
    assert dict(g.weights) == {'i_deg': 1.25}
    c = BUNDLED_CONSTELLATION
    old = (f'{c.n_planes}|{c.pattern}|{float(c.raan0_deg).hex()}|{float(c.i_deg).hex()}|'
           f'{float(c.a_km).hex()}|{float(c.weight_i).hex()}')
    assert c.key() == hashlib.sha256(old.encode()).hexdigest()[:12]
    assert c.n_targets == 4 and c.goal_of_target(3) == c.goal_for(3)
    # F and u0 do not count with one slot per plane (planes only), in the key either.
    assert Constellation(4, phasing=3, u0_deg=50.0).key() == c.key()


def test_the_design_key_tells_slots_phasing_and_u0_apart():
    c = walker12()
    keys = {c.key(), Constellation(3, 'delta', 0.0, 55.0, 7000.0, slots_per_plane=4,
                                   phasing=2).key(),
            Constellation(3, 'delta', 0.0, 55.0, 7000.0, slots_per_plane=4, phasing=1,
                          u0_deg=1.0).key(),
            Constellation(3, 'delta', 0.0, 55.0, 7000.0, slots_per_plane=2, phasing=1).key()}
    assert len(keys) == 4


@pytest.mark.parametrize('kw, words', [
    ({'slots_per_plane': 0}, '1 to 64 slots per plane, not 0'),
    ({'slots_per_plane': 2.5}, 'slots per plane'),
    ({'slots_per_plane': 4}, 'needs a common semi-major axis (constellation_a_km)'),
    ({'slots_per_plane': 4, 'a_km': 7000.0, 'phasing': 3}, 'phasing F must be an integer '
                                                           'in 0..2'),
    ({'slots_per_plane': 4, 'a_km': 7000.0, 'u0_deg': math.nan}, 'u0_deg must be finite')])
def test_bad_slot_designs_are_one_sentence(kw, words):
    with pytest.raises(ValueError, match=words.replace('(', r'\(').replace(')', r'\)')):
        Constellation(3, 'delta', **kw)


def test_a_phased_cost_row_needs_the_time_left():
    c = walker12()
    sc = load_scenario(WALKER12)[0]
    with pytest.raises(ValueError, match='time left'):
        cost_row_kms(c, *sc.state_km(), sc.propulsion.dv_capacity_kms())


@pytest.mark.parametrize('extra, message', [
    (['--constellation-slots', '0'], '1 to 64 slots per plane, not 0'),
    (['--constellation-slots', '4'], 'needs a common semi-major axis'),
    (['--constellation-slots', '4', '--constellation-a-km', '7000', '--constellation-phasing',
      '4'], 'phasing F must be an integer in 0..3')])
def test_bad_slot_options_exit_2_with_one_sentence(extra, message, tmp_path, capsys):
    assert cli.main(['campaign', '--runs', '1', '--workers', '0', '--out', str(tmp_path / 'x'),
                     '--goal', 'constellation', *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and 'Traceback' not in err, err


def test_more_spacecraft_than_slots_leaves_the_extra_unassigned():
    """Five spacecraft for a 2/1/0 pattern of two slots: the three costliest rows get none."""
    costs = np.array([[0.1, 0.2], [0.3, 0.1], [0.5, 0.6], [np.inf, 0.4], [0.7, np.inf]])
    plan, total = solve_assignment(costs)
    assert plan == (0, 1, UNASSIGNED, UNASSIGNED, UNASSIGNED) and total == pytest.approx(0.2)


def test_the_bundled_walker12_scenario_is_three_launches_of_four():
    fleet = load_scenario(WALKER12)
    assert len(fleet) == 12
    for launch in range(3):
        group = fleet[4 * launch:4 * launch + 4]
        raan = np.array([s.raan_deg for s in group])
        assert np.ptp(raan) < 0.05 and np.ptp([s.i_deg for s in group]) < 0.05
        assert abs(raan.mean() - 120.0 * launch) < 0.5          # near its plane
        u = np.array([(s.argp_deg + s.nu_deg) % 360.0 for s in group])
        assert np.ptp(u) < 6.0                                  # close together along it
        assert all(abs(s.a_km - 7000.0) < 15.0 and s.e < 0.002 for s in group)


def test_two_spacecraft_phase_into_the_two_slots_of_one_plane_without_ros():
    """fly_constellation on a 2/1/0 pattern (two slots 180° apart) for w01 and w02 of the
    bundled scenario, over 36 slots (12 h), two-body: each ends in its slot, the agreed
    assignment is the centralised optimum of the same matrix."""
    from orbit_autonomy.fleet_mission import fly_constellation
    from orbit_planner.search.profiles import ga_config
    fleet = load_scenario(WALKER12)[:2]
    design = Constellation(1, 'delta', 0.0, 85.0, 7000.0, slots_per_plane=2)
    res = fly_constellation(fleet, design, ga=ga_config('fuel', n_slots=36))
    neg = res['negotiation']
    costs = np.array([[np.inf if c is None else c for c in row] for row in neg['costs_kms']])
    assert neg['assignment'] == list(solve_assignment(costs)[0])
    assert neg['targets'] == ['0.0', '0.1']
    rows = res['spacecraft']
    assert sorted((r['assigned_plane'], r['assigned_slot']) for r in rows) == [(0, 0), (0, 1)]
    for r in rows:
        # The two-body bounds: 1°, 0.5°, 0.01, 10 km, 2° of u. Measured: RAAN
        # 0.06-0.14°, i <= 0.063°, e 0.0000, a <= 0.013 km, u <= 0.004°; Δv 0.91 x the refs.
        assert r['raan_error_deg'] < 1.0 and r['i_error_deg'] < 0.5 and r['e'] < 0.01, r
        assert r['a_error_km'] < 10.0 and r['u_error_deg'] < 2.0, r
        assert r['target_u_deg'] == pytest.approx(180.0 * r['assigned_slot'])
    used, ref = (sum(r[k] for r in rows) for k in ('dv_used_kms', 'dv_ref_kms'))
    assert used <= 1.5 * ref, (used, ref)
