"""The time-dependent goal term u_deg (argument of latitude at the deadline) and its phasing
reference: the term itself, where the planner scores it, the textbook Δv, and a phasing
plan found by the fuel planner."""
import math

import numpy as np
import pytest

from orbit_planner.search.evaluator import PlanEvaluator
from orbit_planner.search.ga import run_ga
from orbit_planner.search.operators import random_population
from orbit_planner.types import GAConfig
from orbit_planner.node.params import goal_from_values
from orbit_planner.search.profiles import ga_config
from orbit_planner.refine.problem import RefineProblem
from orbit_sim.dynamics import MU_EARTH_KM3_S2 as MU
from orbit_sim.dynamics import elements_from_state, kepler_step_soa, state_from_elements
from orbit_sim.goals import (Goal, PRESETS, argument_of_latitude_rad, dv_reference_kms, fitness,
                             goal_terms, phasing_dv_kms)

RAD = math.pi / 180.0


def _circle(a_km=7000.0, u_deg=0.0, i_deg=55.0, raan_deg=20.0):
    return state_from_elements(a_km, 0.0, i_deg * RAD, raan_deg * RAD, 0.0, u_deg * RAD)


@pytest.mark.parametrize('e, argp_deg, nu_deg', [(0.0, 0.0, 130.0), (1e-9, 40.0, 90.0),
                                                 (0.2, 300.0, 190.0)])
def test_u_is_the_angle_from_the_node_on_circular_and_eccentric_orbits(e, argp_deg, nu_deg):
    r, v = state_from_elements(8000.0, e, 50 * RAD, 10 * RAD, argp_deg * RAD, nu_deg * RAD)
    el = elements_from_state(r, v)
    u = math.fmod(argument_of_latitude_rad(el), 2 * math.pi)
    assert math.isclose(u, math.fmod((argp_deg + nu_deg) * RAD, 2 * math.pi), abs_tol=1e-9)
    # Its term is the wrapped distance: 350° from 10° is 20°, not 340°.
    g = Goal('phase', {'u_deg': (argp_deg + nu_deg + 20.0) % 360.0 - 360.0})
    assert goal_terms(g, el)['u_rad'] == pytest.approx(20 * RAD, abs=1e-9)
    assert g.time_dependent and not PRESETS['polar_circular'].time_dependent


def test_phasing_reference_is_the_linearised_two_burn_phasing_orbit():
    """Against the exact two-burn phasing orbit (vis-viva at the burn point, period
    P(1 − Δu/(2πn))): within 1 % for 10° over 3 revolutions; the drift with no burn is
    counted, and the Δv falls as 1/n with the revolutions available."""
    a = 7000.0
    period_s = 2 * math.pi * math.sqrt(a**3 / MU)
    r, v = _circle(a, u_deg=0.0)
    el = elements_from_state(r, v)
    time_s = 3.2 * period_s                       # 3 whole revolutions; drift of 0.2 turn
    free_u_deg = 0.2 * 360.0
    target = free_u_deg + 10.0                    # 10° ahead of where it would be
    got = float(phasing_dv_kms(el, target * RAD, a, time_s))
    a_ph = (MU * ((period_s * (1 - 10.0 / 360.0 / 3)) / (2 * math.pi))**2)**(1 / 3)
    v_c = math.sqrt(MU / a)
    exact = 2 * abs(math.sqrt(MU * (2 / a - 1 / a_ph)) - v_c)
    assert got == pytest.approx(exact, rel=0.01)
    assert float(phasing_dv_kms(el, free_u_deg * RAD, a, time_s)) == pytest.approx(0, abs=1e-12)
    six = float(phasing_dv_kms(el, (free_u_deg + 10.0) * RAD, a, 6.2 * period_s))
    assert six < got                               # more revolutions, less Δv
    # Added to the plane/shape reference, which needs the time: one sentence without it.
    g = Goal('phase', {'a_km': a, 'e': 0.0, 'u_deg': target})
    assert dv_reference_kms(g, r, v, time_s=time_s) == pytest.approx(got, rel=1e-9)
    with pytest.raises(ValueError, match='needs the time to its deadline'):
        dv_reference_kms(g, r, v)


def test_the_planner_scores_a_u_goal_at_the_end_of_the_horizon():
    """The evaluator's fitness of a u goal is the fitness of the state one slot after the
    last impulse (the horizon's end), both backends; an element goal is unchanged."""
    r0, v0 = _circle(7000.0, u_deg=0.0)
    cfg = GAConfig(n_slots=6, dv_levels_kms=(0.02,))
    plans = random_population(40, 6, np.random.default_rng(3), cfg.n_values)
    goal = Goal('phase', {'u_deg': 100.0})
    for backend in ('numpy', 'numba'):
        ev = PlanEvaluator(r0, v0, goal, cfg, backend=backend)
        got = ev.evaluate(plans).fitness
        want = []
        for plan in plans:
            r, v = ev.trajectory(plan[None])
            want.append(float(fitness(goal, elements_from_state(r[-1], v[-1]))))
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    # The same plans one slot earlier are 1200 s of motion (~62°) away: a real difference.
    r, v = ev.trajectory(plans[0][None])
    assert abs(float(fitness(goal, elements_from_state(r[-2], v[-2]))) - got[0]) > 0.5


def test_the_refinement_scores_a_u_goal_at_the_end_of_the_horizon():
    r0, v0 = _circle(7000.0, u_deg=0.0)
    goal = Goal('phase', {'u_deg': 100.0})
    p = RefineProblem(r0, v0, goal, n_slots=6, slot_s=1200.0, mu=MU, goal_tolerance=0.01,
                      rp_min_km=6578.0)
    dv = np.zeros((6, 3))
    dv[2] = [0.0, 0.01, 0.0]
    fit, ok, _ = p.check(dv)
    ev = PlanEvaluator(r0, v0, goal, GAConfig(n_slots=6))
    r_k, v_k = r0.copy(), v0.copy()
    for k in range(6):
        r3, v3, _, _ = kepler_step_soa(r_k[:, None], (v_k + dv[k])[:, None], 1200.0, MU)
        r_k, v_k = r3[:, 0], v3[:, 0]
    assert ok and fit == pytest.approx(float(fitness(goal, elements_from_state(r_k, v_k))),
                                       abs=1e-9)
    assert ev.end_coast_s == 1200.0


def test_target_u_deg_is_a_custom_goal_parameter():
    g = goal_from_values({'goal': 'custom', 'target_u_deg': 45.0, 'weight_u_deg': 0.5,
                          'target_e': 0.0})
    assert g.targets == {'e': 0.0, 'u_deg': 45.0} and g.weight('u_deg') == 0.5


def test_the_fuel_planner_flies_a_phasing_change():
    """90° ahead along a circular 7000 km orbit in 30 slots (~6 revolutions), a* weighed 10
    (a fitness of 0.01 is then at most 7 km of a): the fuel planner ends within the
    tolerance at a Δv near the textbook phasing orbit's. Measured: 215.5 m/s, 1.03 x the
    reference (0.97-1.16 over 30°-180° and two seeds); asserted 0.85-1.3."""
    r0, v0 = _circle(7000.0, u_deg=0.0)
    cfg = ga_config('fuel', n_slots=30)
    n_star = math.sqrt(MU / 7000.0**3)
    free_u_deg = math.degrees(n_star * 30 * 1200.0) % 360.0
    goal = Goal('phase', {'a_km': 7000.0, 'e': 0.0, 'u_deg': free_u_deg + 90.0}, {'a_km': 10.0})
    ref = dv_reference_kms(goal, r0, v0, time_s=30 * 1200.0)
    ev = PlanEvaluator(r0, v0, goal, cfg)
    res = run_ga(ev, np.random.default_rng(1))
    assert res.fitness <= 0.01
    assert 0.85 < res.dv_kms / ref < 1.3, (res.dv_kms, ref)
    # The flown plan (refined burns), flown independently to the horizon's end.
    dv = res.dv_eci_kms if res.dv_eci_kms is not None else ev.impulses_kms(res.plan[None])[0]
    r_k, v_k = r0.copy(), v0.copy()
    for k in range(30):
        r3, v3, _, _ = kepler_step_soa(r_k[:, None], (v_k + dv[k])[:, None], 1200.0, MU)
        r_k, v_k = r3[:, 0], v3[:, 0]
    el = elements_from_state(r_k, v_k)
    assert abs(el.a_km - 7000.0) < 7.0
    assert goal_terms(goal, el)['u_rad'] < 0.01
