"""The flight model's two backends at their seam (orbit_planner.flight): every compiled
formula against its numpy reference, the finite-burn defects against the finite flight, and
the closed loop whose refined plans are predicted as the truth flies them."""
import math
from dataclasses import replace

import numpy as np
import pytest

from orbit_planner.flight import compiled, reference
from orbit_planner.node.params import planner_specs, settings_from
from orbit_planner.onboard.closed_loop import cycles_for, fly_closed_loop
from orbit_planner.types import SlotGrid
from orbit_sim import dynamics as dyn
from orbit_sim.goals import (PRESETS, TERM_KEYS, TERM_NAMES, Goal, dv_reference_from_elements,
                             fitness, signed_goal_terms)
from orbit_sim.mission import MissionSim
from orbit_sim.scenario import DEFAULT_SPACECRAFT

needs_numba = pytest.mark.skipif(not compiled.AVAILABLE, reason='numba is not installed or '
                                 'ORBIT_AUTONOMY_NO_JIT is set: no compiled backend to compare')
MU = dyn.MU_EARTH_KM3_S2
R0, V0 = DEFAULT_SPACECRAFT[0].state_km()
#: Every target, each angle near the wrap (π away), and a timeline-like mix.
GOALS = [*PRESETS.values(),
         Goal('all', {'a_km': 14000.0, 'e': 0.05, 'i_deg': 80.0, 'raan_deg': 200.0,
                      'argp_deg': 181.0, 'u_deg': 359.0}, {'a_km': 2.0, 'u_deg': 0.5})]


def _orbits(n=200, seed=3):
    """Elliptic states over LEO to GEO, every inclination and node, e up to 0.6."""
    rng = np.random.default_rng(seed)
    return dyn.state_from_elements(rng.uniform(7000, 42000, n), rng.uniform(0, 0.6, n),
                                   rng.uniform(0, np.pi, n), rng.uniform(0, 2 * np.pi, n),
                                   rng.uniform(0, 2 * np.pi, n), rng.uniform(0, 2 * np.pi, n))


@needs_numba
@pytest.mark.parametrize('goal', GOALS, ids=lambda g: g.name)
def test_the_compiled_goal_terms_fitness_and_dv_to_go_are_the_references(goal):
    """signed_term and fitness against orbit_sim.goals (the same operations: to 1e-15, the
    wrapping included), dv_to_go against dv_reference_from_elements with no time left."""
    r, v = _orbits()
    el = dyn.elements_from_state(r, v)
    signed = signed_goal_terms(goal, el)
    has, target, weight = compiled.goal_arrays(goal)
    for j in range(r.shape[0]):
        row = (el.a_km[j], el.e[j], el.i_rad[j], el.raan_rad[j], el.argp_rad[j], el.nu_rad[j])
        for key in goal.targets:
            code = compiled.TERM_CODES[key]
            got = compiled.signed_term(code, *row, target[code])
            assert got == pytest.approx(signed[TERM_KEYS[key]][j], abs=1e-15), (key, j)
        assert compiled.fitness(*row, has, target, weight) == pytest.approx(
            float(fitness(goal, el)[j]), abs=1e-15)
    time_s = 0.0 if goal.time_dependent else None
    ref = dv_reference_from_elements(goal, el, MU, time_s=time_s)
    got = [compiled.dv_to_go(el.a_km[j], el.e[j], el.i_rad[j], el.raan_rad[j], el.argp_rad[j],
                             el.nu_rad[j], has, target, MU) for j in range(r.shape[0])]
    np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-15)
    assert set(compiled.TERM_CODES) == set(TERM_NAMES)


@needs_numba
def test_the_compiled_perigee_is_the_references_and_nan_when_not_elliptic():
    r, v = _orbits()
    v[:5] *= 1.6                                         # a few escapes
    ref = reference.perigee_radius_km(r, v, MU)
    got = np.array([compiled.perigee_radius(*r[j], *v[j], MU) for j in range(r.shape[0])])
    assert np.all(np.isnan(ref[:5])) and np.all(np.isnan(got[:5]))
    np.testing.assert_allclose(got[5:], ref[5:], rtol=1e-14)
    np.testing.assert_allclose(got[5:], dyn.perigee_radius_km(r[5:], v[5:]), rtol=1e-12)


@needs_numba
@pytest.mark.parametrize('vnb', [False, True])
def test_a_plan_flown_slot_by_slot_is_the_same_on_both_backends(vnb):
    """A gene plan through compiled.fly_slots against the reference's impulses and coasts;
    an ECI plan through compiled.fly_eci against reference.slot_states (to 1e-9 km)."""
    rng = np.random.default_rng(1)
    table = np.vstack([np.zeros(3), rng.normal(0, 0.1, (6, 3))])
    genes = rng.integers(0, 7, 30).astype(np.int8)
    r_c, v_c, dv_c = compiled.fly_slots(R0, V0, table, genes, 1200.0, MU, vnb=vnb)
    r, v = R0[None].copy(), V0[None].copy()
    for k, g in enumerate(genes):
        assert np.allclose(r_c[k], r[0], atol=1e-9, rtol=0), k
        dv = reference.impulses_eci(r, v, table[g][None], vnb) if g else np.zeros((1, 3))
        np.testing.assert_allclose(dv_c[k], dv[0], atol=1e-15)
        r, v = reference.coast(r, v + dv, 1200.0, MU)
    np.testing.assert_allclose(r_c[-1], r[0], atol=1e-9, rtol=0)
    r_e, v_e = compiled.fly_eci(R0, V0, dv_c, 1200.0, MU)
    r_n, v_n = reference.slot_states(R0, V0, dv_c, 1200.0, MU)
    # 30 Kepler steps each way: measured within 1.1e-9 km (the two solvers' last bits).
    np.testing.assert_allclose(r_e, r_n, atol=1e-8, rtol=0)
    np.testing.assert_allclose(v_e, v_n, atol=1e-11, rtol=0)


@needs_numba
@pytest.mark.parametrize('with_offsets', [False, True])
def test_burns_at_slots_with_or_without_defects_are_the_same_on_both_backends(with_offsets):
    rng = np.random.default_rng(2)
    gaps = np.array([0.0, 2400.0, 1200.0, 6000.0])
    dv = rng.normal(0, 0.1, (5, 4, 3))
    off = rng.normal(0, 1e-3, (4, 6)) if with_offsets else None
    rc, vc, pc = compiled.fly_burns(R0, V0, gaps, dv, MU, off)
    rn, vn, pn = reference.fly_burns(R0, V0, gaps, dv, MU, off)
    np.testing.assert_allclose(rc, rn, atol=1e-9, rtol=0)
    np.testing.assert_allclose(vc, vn, atol=1e-12, rtol=0)
    np.testing.assert_allclose(pc, pn, rtol=1e-12)
    if with_offsets:                  # the defects change the flight (not a no-op)
        assert np.max(np.abs(rc - compiled.fly_burns(R0, V0, gaps, dv, MU)[0])) > 1e-4


@pytest.mark.parametrize('steering', ['inertial', 'vnb'])
def test_impulses_plus_the_finite_defects_are_the_finite_flight(steering):
    """A plan's defects (finite_defects) added after its impulses give the states the
    finite flight (predict_plan, the truth's core) gives at every slot, to 1e-7 km
    (measured 9e-9 km); the defects of these 400 N burns are 0.72-0.74 km and 0.4-5 m/s
    (VNB steering turns with the frame), those of an idle slot zero."""
    dv = np.zeros((8, 3))
    dv[[1, 2, 5]] = [[0.2, -0.1, 0.05], [0.0, 0.3, 0.0], [-0.1, 0.0, 0.15]]
    engine = dict(mass_kg=440.0, thrust_n=400.0, isp_s=310.0, slot_s=1200.0, steering=steering)
    r_f, v_f, _ = reference.predict_plan(R0, V0, dv, **engine)
    d = reference.finite_defects(R0, V0, dv, **engine)
    assert not np.any(d[[0, 3, 4, 6, 7]])
    assert 0.6 < np.max(np.abs(d[:, :3])) < 0.9 and 3e-4 < np.max(np.abs(d[:, 3:])) < 6e-3
    r, v = R0[None].copy(), V0[None].copy()
    for k in range(8):
        np.testing.assert_allclose(r[0], r_f[k], atol=1e-7, rtol=0)
        r, v = r + d[k, :3], v + dv[k] + d[k, 3:]
        r, v = reference.coast(r, v, 1200.0, MU)
    np.testing.assert_allclose(r[0], r_f[-1], atol=1e-7, rtol=0)


def test_refined_plans_are_predicted_as_the_truth_flies_them():
    """Issue #33: the bundled four at 400 N, two-body, no execution errors, the default
    planner (refined, kept plans): the fitness each refined plan predicts is the true final
    fitness to 1e-8 (measured within 1.4e-11; before the refinement flew finite burns, the
    plans predicted 0.0024 and the truth ended at 0.0026-0.0056)."""
    for sc in DEFAULT_SPACECRAFT:
        st = settings_from({s.name: s.default for s in planner_specs(sc.name)})
        cfg = replace(st.ga_config, dv_budget_kms=sc.propulsion.dv_capacity_kms())
        sim = MissionSim([sc])
        cycles = cycles_for([sc.name], st.goal, cfg, SlotGrid(0.0, 1200.0, 30),
                            st.cycle_config)
        fly_closed_loop(sim, cycles)
        history = cycles[sc.name].history
        true_fit = float(fitness(st.goal, sim.elements(sc.name)))
        assert history[-1]['refined'] and true_fit < 0.01, sc.name
        assert history[-1]['fitness'] == pytest.approx(true_fit, abs=1e-8), sc.name
        assert sim.craft[sc.name].refused_burns == sim.craft[sc.name].late_commands == 0
    assert not math.isnan(true_fit)
