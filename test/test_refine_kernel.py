"""The refinement's compiled constraint values and Jacobian (orbit_planner.refine.kernel)
against the numpy batch, the e term's smoothing, and the primer vector that tells the
refinement where a burn pays (orbit_planner.refine.problem.primer_kms)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from orbit_planner.refine import kernel as refine_kernel
from orbit_sim.goals import PRESETS, goal_from_name
from orbit_planner.refine.problem import RefineProblem, plan_states
from orbit_planner.refine.search import refine_plan
from orbit_planner.refine.solve import RefineSettings
from orbit_planner.refine.problem import primer_kms
from orbit_sim.goals import Goal
from orbit_sim.dynamics import MU_EARTH_KM3_S2 as MU
from orbit_sim.frames import vnb_basis

R_KM = 7000.0
V_KMS = math.sqrt(MU / R_KM)
TOL = 0.01


def _problem(goal_name: str = 'polar_circular', n_slots: int = 6) -> RefineProblem:
    """Circular, i = 60°, at the ascending node at slot 0 (RAAN 0), 20-minute slots."""
    i = math.radians(60.0)
    v0 = V_KMS * np.array([0.0, math.cos(i), math.sin(i)])
    return RefineProblem(np.array([R_KM, 0.0, 0.0]), v0, goal_from_name(goal_name),
                         n_slots=n_slots, slot_s=1200.0, mu=MU, goal_tolerance=TOL,
                         rp_min_km=6578.137)


@pytest.mark.skipif(not refine_kernel.AVAILABLE, reason='needs numba')
@pytest.mark.parametrize('goal_name', list(PRESETS))
def test_the_compiled_flights_match_the_numpy_batch(goal_name, monkeypatch):
    """Values and central differences, one kernel call against one numpy batch of every
    perturbation (measured: values equal, Jacobians within 2e-9 of entries up to ~1.4)."""
    p = _problem(goal_name, n_slots=30)
    rng = np.random.default_rng(3)
    slots = np.array([0, 2, 5, 9, 20, 21])
    dv = rng.normal(0.0, 0.1, (slots.size, 3))
    vals, jac = p.values(slots, dv, 1e-6, e_smooth=1e-4)
    monkeypatch.setattr(refine_kernel, 'AVAILABLE', False)
    ref_vals, ref_jac = p.values(slots, dv, 1e-6, e_smooth=1e-4)
    assert jac.shape == (len(p.terms) + slots.size, 3 * slots.size)
    np.testing.assert_allclose(vals, ref_vals, rtol=0, atol=1e-12)
    np.testing.assert_allclose(jac, ref_jac, rtol=0, atol=1e-7)
    assert np.abs(jac).max() > 0.1                     # not an all-zero Jacobian
    # A perigee after burn b does not depend on the later burns.
    nt = len(p.terms)
    assert np.all(jac[nt, 3:] == 0.0) and np.any(jac[nt, :3] != 0.0)


@pytest.mark.skipif(not refine_kernel.AVAILABLE, reason='needs numba')
@pytest.mark.parametrize('slots', [[0, 2, 5, 9, 20, 21], [3, 29]])
def test_the_compiled_flights_of_a_phasing_goal_match_the_numpy_batch(slots, monkeypatch):
    """A Walker slot's goal (a, e, i, RAAN and u at the end of the horizon): the kernel
    coasts from the last burn to the horizon's end as ``RefineProblem.fly`` does (measured:
    values equal to 1e-12, Jacobians within 1e-7). Without the coast the u term is off by
    the arc after the last burn."""
    goal = Goal('slot', {'a_km': 7000.0, 'e': 0.0, 'i_deg': 62.0, 'raan_deg': 3.0,
                         'u_deg': 200.0}, {'u_deg': 0.2})
    i = math.radians(60.0)
    p = RefineProblem(np.array([R_KM, 0.0, 0.0]), V_KMS * np.array([0.0, math.cos(i),
                      math.sin(i)]), goal, n_slots=30, slot_s=1200.0, mu=MU,
                      goal_tolerance=TOL, rp_min_km=6578.137)
    assert p.compiled
    rng = np.random.default_rng(5)
    slots = np.array(slots)
    dv = rng.normal(0.0, 0.05, (slots.size, 3))
    vals, jac = p.values(slots, dv, 1e-6, e_smooth=1e-4)
    monkeypatch.setattr(refine_kernel, 'AVAILABLE', False)
    ref_vals, ref_jac = p.values(slots, dv, 1e-6, e_smooth=1e-4)
    np.testing.assert_allclose(vals, ref_vals, rtol=0, atol=1e-12)
    np.testing.assert_allclose(jac, ref_jac, rtol=0, atol=1e-7)
    k = p.terms.index('u_deg')
    assert np.abs(jac[k]).max() > 1.0                  # u moves with every burn's timing


def test_the_e_term_is_smoothed_upwards_only():
    """A goal of e = 0 scores hypot(e, δ) in the solve: never below e (a solve within the
    tolerance is within it unsmoothed), δ at a circular orbit."""
    p = _problem()
    slots = np.array([1])
    k = p.terms.index('e')
    circular = np.zeros((1, 3))
    eccentric = np.array([[0.05, 0.02, 0.0]])
    for dv in (circular, eccentric):
        raw = p.values(slots, dv)[0][k]
        smooth = p.values(slots, dv, e_smooth=1e-4)[0][k]
        assert smooth == pytest.approx(math.hypot(raw, 1e-4), rel=1e-12)
        assert smooth >= raw
    assert p.values(slots, circular, e_smooth=1e-4)[0][k] == pytest.approx(1e-4, rel=1e-6)


def test_the_primer_is_one_along_the_burn_of_a_least_dv_plan():
    """The textbook plane change at the node: |primer| = 1 along the burn, below 1 at every
    other slot (measured: 0.9996 and cos 0.9996 at the node, at most 0.985 elsewhere)."""
    p = _problem()
    start = np.zeros((p.n_slots, 3))
    start[0] = V_KMS * np.array([0.0, 0.0, 1.0]) - p.v0
    out = refine_plan(p, start, RefineSettings(neighbour_moves=False))
    primer = primer_kms(p, out.dv_kms)
    mags = np.linalg.norm(primer, axis=1)
    burn = out.dv_kms[0]
    assert mags[0] == pytest.approx(1.0, abs=0.01)
    assert primer[0] @ burn / (mags[0] * np.linalg.norm(burn)) > 0.995
    assert np.all(mags[1:] < 0.995)


def test_the_primer_moves_an_off_node_turn_to_the_node():
    """The turn flown at slot 2 (32° past the node): the primer exceeds 1 at the node
    (measured 1.30), and the refinement's primer rounds bring the plan from 1.136 to 1.009
    × the textbook 2 v sin(Δi/2); a solve on its own slots alone stays at 1.136."""
    p = _problem()
    turn = V_KMS * np.array([0.0, 0.0, 1.0]) - p.v0
    r, v = plan_states(p, np.zeros((p.n_slots, 3)))
    start = np.zeros((p.n_slots, 3))
    start[2] = vnb_basis(r[2], v[2]).T @ (vnb_basis(r[0], v[0]) @ turn)
    textbook = 2.0 * V_KMS * math.sin((math.radians(30.0) - TOL) / 2.0)
    alone = refine_plan(p, start, RefineSettings(neighbour_moves=False))
    assert alone.dv_total_kms / textbook == pytest.approx(1.136, abs=0.01)
    assert np.linalg.norm(primer_kms(p, alone.dv_kms)[0]) > 1.2
    moved = refine_plan(p, start)
    assert moved.feasible and moved.fitness <= TOL
    assert moved.dv_total_kms / textbook < 1.02
    assert np.linalg.norm(moved.dv_kms[0]) > 0.5 * textbook       # the node carries the turn


def test_no_plan_is_returned_as_feasible_when_the_start_orbit_is_below_the_minimum_perigee():
    """At apogee (7000 km) of an orbit whose perigee (6500 km) is below the minimum: a burn
    can raise every perigee the solve constrains, but the exact check also takes the
    starting orbit's, so no plan verifies. The refinement keeps the start, infeasible."""
    p = _problem()
    a_km = (R_KM + 6500.0) / 2.0
    p.v0 = p.v0 / V_KMS * math.sqrt(MU * (2.0 / R_KM - 1.0 / a_km))
    start = np.zeros((p.n_slots, 3))
    start[0] = np.linalg.norm(p.v0) * np.array([0.0, 0.0, 1.0]) - p.v0
    start[0] += 0.1 * p.v0 / np.linalg.norm(p.v0)           # and a perigee raise
    out = refine_plan(p, start)
    assert not out.improved and not out.feasible
    np.testing.assert_array_equal(out.dv_kms, start)


@pytest.mark.skipif(not refine_kernel.AVAILABLE, reason='needs numba')
def test_compiled_plan_positions_equal_the_numpy_plan_states():
    """The kept plan's published positions (compiled) are ``plan_states``' (numpy) to 1 mm
    over a 72-slot plan with burns (measured ~1e-9 km)."""
    from orbit_planner.refine.problem import plan_positions_km
    p = _problem(n_slots=72)
    dv = np.zeros((72, 3))
    dv[[3, 20, 51]] = [[0.05, 0.0, 0.01], [0.0, -0.03, 0.02], [0.01, 0.01, -0.04]]
    want = plan_states(p, dv)[0]
    got = plan_positions_km(p, dv)
    assert got.shape == (73, 3)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)


def _rows_problem(goal: Goal) -> RefineProblem:
    """``_problem``'s start with a Δv budget and per-slot caps (some slots without one)."""
    i = math.radians(60.0)
    caps = np.where(np.arange(30) % 3 == 0, np.inf, 0.3)
    return RefineProblem(np.array([R_KM, 0.0, 0.0]), V_KMS * np.array([0.0, math.cos(i),
                         math.sin(i)]), goal, n_slots=30, slot_s=1200.0, mu=MU,
                         goal_tolerance=TOL, rp_min_km=6578.137, dv_budget_kms=1.5,
                         max_dv_kms=caps)


_SLOT_GOAL = Goal('slot', {'a_km': 7000.0, 'e': 0.0, 'i_deg': 62.0, 'raan_deg': 3.0,
                           'u_deg': 200.0}, {'u_deg': 0.2})


@pytest.mark.skipif(not refine_kernel.AVAILABLE, reason='needs numba')
@pytest.mark.parametrize('goal', [goal_from_name(g) for g in PRESETS] + [_SLOT_GOAL],
                         ids=list(PRESETS) + ['slot'])
def test_the_compiled_slsqp_rows_equal_the_numpy_assembly(goal):
    """SLSQP's rows, their Jacobian, the cost and its gradient in one compiled call
    (``refine_kernel.SlsqpRows``) against ``_Objective``'s numpy assembly of the same
    flight, with a budget and caps on some burns (measured: equal to ~2e-16)."""
    from orbit_planner.refine.solve import _Objective
    p = _rows_problem(goal)
    slots = np.array([0, 2, 5, 9, 20, 21])         # caps on 2, 5, 20 only
    compiled = _Objective(p, slots, RefineSettings())
    numpy_ = _Objective(p, slots, RefineSettings())
    numpy_._rows = None
    assert compiled._rows is not None and compiled._capped.tolist() == [1, 2, 4]
    rng = np.random.default_rng(11)
    for _ in range(5):
        x = np.concatenate([rng.normal(0.0, 8.0, 18), rng.uniform(0.0, 2.0, p.n_terms)])
        np.testing.assert_allclose(compiled.cons(x), numpy_.cons(x), rtol=0, atol=1e-12)
        np.testing.assert_allclose(compiled.cons_jac(x), numpy_.cons_jac(x), rtol=0,
                                   atol=1e-12)
        assert compiled.cost(x) == pytest.approx(numpy_.cost(x), abs=1e-12)
        np.testing.assert_allclose(compiled.cost_grad(x), numpy_.cost_grad(x), rtol=0,
                                   atol=1e-12)
    x[3 * 1] = 1e3                                  # a burn of 10 km/s: escapes, over cap
    assert np.all(np.isfinite(compiled.cons(x)))
    np.testing.assert_allclose(compiled.cons(x), numpy_.cons(x), rtol=0, atol=1e-12)
    np.testing.assert_allclose(compiled.cons_jac(x), numpy_.cons_jac(x), rtol=0, atol=1e-12)


@pytest.mark.skipif(not refine_kernel.AVAILABLE, reason='needs numba')
def test_the_compiled_watch_notes_the_iterates_the_numpy_one_notes():
    """An iterate is noted (likely to verify) by the compiled check exactly when by the
    numpy one, at the same Σ|Δv|: a refined plan with 1 % more Δv (inside the goal with the
    e term smoothed) is noted; the same plan over a cap of 0.99 of its burn, over a budget
    of 0.99 of its Δv, or with every burn at half its size (off the goal) is not."""
    from orbit_planner.refine.solve import _Objective
    goal = Goal('tilt', {'e': 0.0, 'i_deg': 62.0})
    p = _rows_problem(goal)
    normal = np.cross(p.r0, p.v0) / np.linalg.norm(np.cross(p.r0, p.v0))
    start = np.zeros((30, 3))
    start[[0, 1]] = -0.2 * normal                  # about the 2° tilt, at and after the node
    out = refine_plan(p, start, RefineSettings(neighbour_moves=False))
    assert out.feasible and out.improved
    plan = 1.01 * out.dv_kms
    slots = np.flatnonzero(np.linalg.norm(plan, axis=1) > 0)
    burn = np.linalg.norm(plan[slots[0]])
    tight_cap, tight_budget = _rows_problem(goal), _rows_problem(goal)
    tight_cap.max_dv_kms[slots[0]] = 0.99 * burn
    tight_budget.budget = 0.99 * 1.01 * out.dv_total_kms
    noted = {}
    for name in ('compiled', 'numpy'):
        got = []
        for problem, scale in ((p, 1.0), (tight_cap, 1.0), (tight_budget, 1.0), (p, 0.5)):
            obj = _Objective(problem, slots, RefineSettings())
            if name == 'numpy':
                obj._rows = None
            obj.watch(np.concatenate([scale * plan[slots].reshape(-1) / obj.unit,
                                      np.zeros(p.n_terms)]))
            got.append([total for total, _ in obj.noted])
        noted[name] = got
    assert noted['compiled'][0] == pytest.approx([1.01 * out.dv_total_kms], abs=1e-9)
    assert noted['compiled'][1:] == [[], [], []]
    assert noted['numpy'][1:] == [[], [], []]
    assert noted['numpy'][0] == pytest.approx(noted['compiled'][0], abs=1e-12)
