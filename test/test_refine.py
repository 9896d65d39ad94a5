"""Continuous refinement (orbit_planner.refine.search): never worse, never infeasible, textbook
optimum on a pure plane change, vanishing burns dropped, the limit path, `refine: none`,
bad values, and the refined plan through the onboard cycle."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from orbit_planner.onboard.cycle import OnboardCycle
from orbit_planner.types import CycleConfig, Level, PlanOut, Report, SlotGrid
from orbit_planner.search.evaluator import PlanEvaluator
from orbit_planner.search.ga import GAResult, run_ga
from orbit_sim.goals import Goal, fitness, goal_from_name
from orbit_planner.node.params import PLANNER_PARAMS, settings_from
from orbit_planner.search.profiles import ga_config
from orbit_planner.refine.problem import RefineProblem, plan_states
from orbit_planner.refine.search import refine_plan, steepest_burn
from orbit_planner.refine.solve import RefineSettings
from orbit_sim.dynamics import MU_EARTH_KM3_S2 as MU
from orbit_sim.dynamics import elements_from_state, propagate_kepler
from orbit_sim.parameters import check

R_KM = 7000.0
V_KMS = math.sqrt(MU / R_KM)
POLAR = goal_from_name('polar_circular')
TOL = 0.01


def _plane_change_problem(n_slots: int = 6) -> RefineProblem:
    """Circular, i = 60°, at the ascending node at slot 0; goal: polar and circular."""
    i = math.radians(60.0)
    v0 = V_KMS * np.array([0.0, math.cos(i), math.sin(i)])
    return RefineProblem(np.array([R_KM, 0.0, 0.0]), v0, POLAR, n_slots=n_slots, slot_s=1200.0,
                         mu=MU, goal_tolerance=TOL, rp_min_km=6578.137)


def _wasteful_start(p: RefineProblem) -> np.ndarray:
    """The whole 30° turn at the node, and a useless 20 m/s prograde burn at slot 3."""
    dv = np.zeros((p.n_slots, 3))
    dv[0] = V_KMS * np.array([0.0, 0.0, 1.0]) - p.v0
    r, v = plan_states(p, dv)
    dv[3] = 0.02 * v[3] / np.linalg.norm(v[3])
    return dv


def _independent_check(p: RefineProblem, dv: np.ndarray) -> tuple[float, float]:
    """(fitness, lowest perigee km) flown slot by slot with the universal-variable propagator."""
    r, v = p.r0.copy(), p.v0.copy()
    rp_low = math.inf
    for k in range(p.n_slots):
        v = v + dv[k]
        el = elements_from_state(r, v, MU)
        rp_low = min(rp_low, el.a_km * (1.0 - el.e))
        r, v = propagate_kepler(r, v, p.slot_s, MU)
    return float(fitness(p.goal, elements_from_state(r, v, MU))), rp_low


@pytest.fixture(scope='module')
def plane_change():
    p = _plane_change_problem()
    start = _wasteful_start(p)
    return p, start, refine_plan(p, start)


def test_plane_change_at_the_node_refines_to_the_textbook_dv(plane_change):
    p, start, out = plane_change
    # Textbook (Curtis §6.9): one turn at the node, 2 v sin(θ/2), with θ short of 30° by the
    # tolerance (the fitness is |i − 90°| in rad + e).
    textbook = 2.0 * V_KMS * math.sin((math.radians(30.0) - TOL) / 2.0)
    assert out.improved and out.feasible
    assert out.dv_total_kms == pytest.approx(textbook, rel=2e-3)    # measured: within 1e-4
    assert out.dv_total_kms < out.start_dv_kms - 0.08               # 3.93 → 3.83 km/s
    fit, rp_low = _independent_check(p, out.dv_kms)
    assert fit <= TOL * (1 + 1e-6) and rp_low >= p.rp_min_km


def _tilt_problem(i_goal_deg: float, n_slots: int, v_scale: float = 1.0) -> RefineProblem:
    """Circular (or, ``v_scale`` < 1, at apogee), i = 60°, at the ascending node at slot
    0; goal: i = ``i_goal_deg`` and e = 0."""
    i = math.radians(60.0)
    return RefineProblem(np.array([R_KM, 0.0, 0.0]), v_scale * V_KMS *
                         np.array([0.0, math.cos(i), math.sin(i)]),
                         Goal('tilt', {'i_deg': i_goal_deg, 'e': 0.0}), n_slots=n_slots,
                         slot_s=1200.0, mu=MU, goal_tolerance=TOL, rp_min_km=6578.137)


@pytest.mark.parametrize('i_goal_deg, n_slots', [(61.0, 6), (60.6, 30)])
def test_an_idle_start_that_misses_the_goal_starts_from_its_steepest_burn(i_goal_deg,
                                                                         n_slots):
    """A GA plan without burns that misses the goal (late in a campaign mission the smallest
    level, 50 m/s, overshoots a correction of a few m/s, and idle was flown to 0.0101-0.0115):
    the refinement starts from one burn where the fitness falls fastest and finds the
    textbook turn at the node, 2 v sin(Δθ/2) with Δθ the tilt less the tolerance the i term
    gets (the solve scores e = 0 as its smoothing floor, 1 % of the tolerance): one burn,
    57.0 and 4.3 m/s, measured within 1e-5. (With every slot free from no burns instead,
    the 30-slot correction came out as 30 burns of 1.2-1.5 × the Δv.)"""
    p = _tilt_problem(i_goal_deg, n_slots)
    idle = np.zeros((n_slots, 3))
    assert p.check(idle)[0] > TOL
    seed = steepest_burn(p, RefineSettings())     # 1 m/s at the node, down the fitness
    assert np.flatnonzero(np.linalg.norm(seed, axis=1)).tolist() == [0]
    assert p.check(seed)[0] < p.check(idle)[0] - 1e-4
    out = refine_plan(p, idle)
    i_room = TOL - RefineSettings().e_smooth * TOL
    textbook = 2.0 * V_KMS * math.sin((math.radians(i_goal_deg - 60.0) - i_room) / 2.0)
    assert out.improved and out.feasible and out.fitness <= TOL
    assert out.dv_total_kms == pytest.approx(textbook, rel=1e-3)
    assert np.flatnonzero(np.linalg.norm(out.dv_kms, axis=1)).tolist() == [0]


def test_an_idle_start_within_the_goal_or_infeasible_is_kept_without_a_solve():
    """Idle within the tolerance is the least-Δv plan; idle from an orbit whose perigee is
    below the minimum cannot verify whatever the burns (the exact check takes the starting
    orbit's): both are kept, with no SLSQP iteration."""
    within = refine_plan(_tilt_problem(60.3, 6), np.zeros((6, 3)))
    low = _tilt_problem(61.0, 6, v_scale=math.sqrt(2.0 * 6500.0 / (R_KM + 6500.0)))
    below = refine_plan(low, np.zeros((6, 3)))
    assert within.feasible and not within.improved and within.iterations == 0
    assert not below.feasible and not below.improved and below.iterations == 0


def test_a_vanishing_burn_is_dropped(plane_change):
    p, start, out = plane_change
    burns = np.flatnonzero(np.linalg.norm(out.dv_kms, axis=1))
    assert burns.tolist() == [0]              # the 20 m/s burn at slot 3 is gone, not 1e-6


def test_refinement_is_never_worse_nor_infeasible():
    """Random starts, some within the tolerance, some not; short solves that can end anywhere."""
    p = _plane_change_problem(n_slots=5)
    rng = np.random.default_rng(7)
    base = _wasteful_start(p)
    for trial in range(6):
        start = base + rng.normal(scale=0.05, size=base.shape) * (rng.random((5, 1)) < 0.6)
        settings = RefineSettings(max_iter=int(rng.integers(2, 12)), neighbour_moves=False)
        out = refine_plan(p, start, settings)
        ok0, _, dv0 = p.meets(start)
        ok1, fit1, dv1 = p.meets(out.dv_kms)
        if out.improved:
            assert ok1 and out.feasible and fit1 <= TOL, trial
            assert not ok0 or dv1 < dv0, trial
            fit, rp_low = _independent_check(p, out.dv_kms)
            assert fit <= TOL * (1 + 1e-6) and rp_low >= p.rp_min_km, trial
        else:
            np.testing.assert_array_equal(out.dv_kms, start)


def test_the_iteration_limit_keeps_the_best_feasible_plan_and_reports_it():
    p = _plane_change_problem()
    start = _wasteful_start(p)
    out = refine_plan(p, start, RefineSettings(max_iter=4, neighbour_moves=False))
    assert out.limited and 'limit' in out.message and out.iterations == 4
    ok, fit, dv = p.meets(out.dv_kms)
    assert ok and out.feasible and dv <= out.start_dv_kms
    # The planner's report says so: WARN with the iterations.
    cfg = ga_config('fuel', pop_size=8, elite=2)
    cycle = OnboardCycle(POLAR, cfg, SlotGrid(n_slots=6), CycleConfig(backend='numpy'))
    res = GAResult(np.zeros(6, np.int8), fit, True, 1, 1, 0.1, False, [], dv_kms=dv,
                   dv_eci_kms=out.dv_kms, refined=out)
    rep = cycle.report(0, res)
    assert rep.level == Level.WARN and rep.values['refine_iterations'] == 4
    assert rep.values['refine_limited'] is True
    done = replace(out, limited=False)
    assert cycle.report(0, replace(res, refined=done)).level == Level.OK


def _small_fuel(**kw):
    return ga_config('fuel', pop_size=12, elite=2, generations=4, polish_rounds=6, restarts=1,
                     **kw)


def test_refine_none_keeps_the_ga_plan_bit_for_bit():
    from orbit_sim.scenario import DEFAULT_SPACECRAFT
    r0, v0 = DEFAULT_SPACECRAFT[1].state_km()
    runs = {}
    for mode in ('none', 'continuous'):
        ev = PlanEvaluator(r0, v0, POLAR, _small_fuel(refine=mode), backend='numpy')
        runs[mode] = (ev, run_ga(ev, np.random.default_rng(3)))
    ev, plain = runs['none']
    assert plain.refined is None and plain.dv_eci_kms is None
    out = ev.evaluate(plain.plan[None])
    assert plain.fitness == out.fitness[0] and plain.dv_kms == out.dv_kms[0]
    refined = runs['continuous'][1]
    np.testing.assert_array_equal(refined.plan, plain.plan)        # refinement comes after
    assert refined.refined is not None and refined.dv_kms <= plain.dv_kms


@pytest.mark.parametrize('make', [
    lambda: ga_config('fuel', refine='bogus'),
    lambda: ga_config('fuel', objective='paper', refine='continuous'),
    lambda: replace(ga_config('fuel'), refine='discrete'),
])
def test_a_bad_refine_value_is_one_sentence(make):
    with pytest.raises(ValueError, match='refine') as info:
        make()
    assert '\n' not in str(info.value) and str(info.value).count('. ') == 0


def test_a_bad_refine_value_is_rejected_by_the_node_and_the_cli(capsys):
    spec = next(s for s in PLANNER_PARAMS if s.name == 'refine')
    assert check(spec, 'bogus') == "refine must be one of none, continuous, not 'bogus'"
    assert check(spec, 'none') is None and check(spec, '') is None
    values = {s.name: s.default for s in PLANNER_PARAMS}
    assert settings_from({**values, 'refine': 'none'}).ga_config.refine == 'none'
    assert settings_from(values).ga_config.refine == 'continuous'      # the fuel profile's
    from orbit_autonomy.cli import main
    assert main(['reproduce', '--profile', 'fuel', '--refine', 'bogus']) == 2
    err = capsys.readouterr().err.strip()
    assert err == "orbit_autonomy reproduce: unknown refine 'bogus'; expected one of none, " \
                  'continuous'


def test_the_cycle_flies_and_keeps_the_refined_plan():
    """Commands are the refined ECI burns, the plan message carries them, and a replan
    from the predicted state keeps the refined plan (replan_when: needed)."""
    p = _plane_change_problem(n_slots=6)
    tilt = Goal('tilt', {'i_deg': 61.0, 'e': 0.0})          # ~60 m/s: a small GA reaches it
    cycle = OnboardCycle(tilt, _small_fuel(), SlotGrid(n_slots=6),
                         CycleConfig(backend='numpy', refine_margin=0.5))
    outs = list(cycle.handle_slot(0, p.r0, p.v0))
    res = cycle.history[0]
    assert res['refined'] is True
    plan = next(o for o in outs if isinstance(o, PlanOut) and o.first_slot == 0)
    # The plan on the wire is the refined one: its Δv is the refined Δv, below the GA's.
    assert np.linalg.norm(plan.dv_kms, axis=1).sum() == pytest.approx(res['dv_kms'], abs=1e-12)
    assert res['dv_kms'] < res['refine_start_dv_kms'] - 1e-4
    # It leaves that part of the tolerance free (CycleConfig.refine_margin) for errors and J2
    # (at the default 0.75 the GA's plan of this small case is cheaper and is kept).
    assert res['fitness'] <= 0.501 * 0.01
    np.testing.assert_array_equal(plan.dv_kms[1:], cycle.plan_dv_kms)   # kept from slot 1
    sent = {o.slot: o.dv_kms for o in outs if hasattr(o, 'dv_kms') and not isinstance(o, PlanOut)}
    np.testing.assert_array_equal(sent[0], plan.dv_kms[0])
    kept = [o for o in outs if isinstance(o, Report) and o.values.get('kept')]
    assert kept and 'refined' in kept[0].message
    np.testing.assert_array_equal(sent[1], plan.dv_kms[1])
    assert len(cycle.history) == 1                                     # no GA for slot 1


def test_the_slsqp_baseline_finds_the_textbook_plane_change_from_random_starts():
    from orbit_autonomy.baseline import format_comparison, slsqp_multistart
    p = _plane_change_problem(n_slots=3)
    textbook = 2.0 * V_KMS * math.sin((math.radians(30.0) - TOL) / 2.0)
    row = slsqp_multistart(p, textbook, np.random.default_rng(1), starts=2)
    assert row['feasible'] and row['fitness'] <= TOL
    # From random starts at every slot: the node burn, within 1 % (measured 0.01 %).
    assert row['dv_used_kms'] == pytest.approx(textbook, rel=1e-2)
    runs = {'runs': [{'goal': 'g', 'orbit': 'o', 'dv_ratio': x, 'fitness': 0.01, 'wall_s': w}
                     for x, w in ((1.1, 1.0), (1.0, 2.0), (1.2, 3.0))]}
    table = format_comparison(runs, [{'goal': 'g', 'orbit': 'o', 'dv_ratio': 0.8,
                                      'fitness': 0.01, 'wall_s': 20.0}])
    assert 'plan / slsqp Δv: median 1.3750, worst 1.3750' in table and 'median 0.100' in table


def test_a_per_slot_dv_bound_is_respected():
    """The engine's hook: |Δv| at slot 0 at most 3 km/s (the turn there needs 3.83)."""
    free = _plane_change_problem()
    bound = np.full(free.n_slots, np.inf)
    bound[0] = 3.0
    p = RefineProblem(free.r0, free.v0, POLAR, n_slots=free.n_slots, slot_s=free.slot_s, mu=MU,
                      goal_tolerance=TOL, rp_min_km=free.rp_min_km, max_dv_kms=bound)
    start = _wasteful_start(p)
    assert not p.meets(start)[0]                        # its 3.9 km/s turn breaks the bound
    out = refine_plan(p, start)
    mags = np.linalg.norm(out.dv_kms, axis=1)
    assert out.improved and out.feasible and out.fitness <= TOL
    assert mags[0] <= 3.0 * (1 + 1e-9) and np.count_nonzero(mags[1:]) >= 1
    with pytest.raises(ValueError, match='max_dv_kms'):
        RefineProblem(free.r0, free.v0, POLAR, n_slots=6, slot_s=1.0, mu=MU, goal_tolerance=TOL,
                      rp_min_km=1.0, max_dv_kms=np.ones(5))


def test_every_refined_burn_fits_one_command():
    """The simulator rejects a command above its max_dv_mps (1000 m/s by default): the
    refinement keeps every burn within ``max_burn_kms``, here 3 km/s on a 3.83 km/s turn."""
    free = _plane_change_problem()
    ev = PlanEvaluator(free.r0, free.v0, POLAR,
                       ga_config('fuel', n_slots=free.n_slots, max_burn_kms=3.0),
                       backend='numpy')
    bound = np.full(free.n_slots, np.inf)
    bound[2] = 0.5
    p = RefineProblem.from_evaluator(ev, bound)
    assert p.max_dv_kms.tolist() == [3.0, 3.0, 0.5, 3.0, 3.0, 3.0]
    out = refine_plan(p, _wasteful_start(free))
    mags = np.linalg.norm(out.dv_kms, axis=1)
    assert out.improved and out.fitness <= TOL and mags.max() <= 3.0 * (1 + 1e-9)
    assert mags[2] <= 0.5 * (1 + 1e-9)
    with pytest.raises(ValueError, match='max_burn_kms must be > 0'):
        ga_config('fuel', max_burn_kms=0.0)
    with pytest.raises(ValueError, match=r'refine_margin must be in \[0, 1\)'):
        ga_config('fuel', refine_margin=1.0)


def test_a_solve_that_ends_in_a_failing_slsqp_mode_is_named_not_taken_for_convergence(
        monkeypatch):
    """Issue #33: SLSQP's modes 3-8 are failures of the search, not convergence. One solve
    made to end in mode 8: the result records every solve's mode, the message names it, and
    /diagnostics gets them all; the plan is still one that verifies (or the start)."""
    from orbit_planner.refine import solve as refine_solve
    from orbit_planner.refine.search import refine_values
    real, calls = refine_solve.slsqp, []

    def eighth_mode(*args, **kwargs):
        out = real(*args, **kwargs)
        calls.append(out.status)
        return replace(out, status=8) if len(calls) == 1 else out
    monkeypatch.setattr(refine_solve, 'slsqp', eighth_mode)
    p = _plane_change_problem()
    out = refine_plan(p, _wasteful_start(p))
    assert out.modes[0] == 8 and len(out.modes) == len(calls) >= 2
    assert all(m in (0, 9) for m in out.modes[1:]), out.modes
    assert out.message.endswith(f'(1 of {len(calls)} SLSQP solves failed: mode 8, positive '
                                'directional derivative in the line search)'), out.message
    vals = refine_values(out)
    assert vals['refine_slsqp_modes'] == ','.join(str(m) for m in out.modes)
    assert p.meets(out.dv_kms)[0] or np.array_equal(out.dv_kms, _wasteful_start(p))
    monkeypatch.setattr(refine_solve, 'slsqp', real)
    assert refine_plan(p, _wasteful_start(p)).message.endswith('iterations')


def test_a_margin_holds_for_every_plan_returned_even_at_the_iteration_limit():
    p = _plane_change_problem()
    start = _wasteful_start(p)
    for iters in (2, 3, 5, 8, 100):
        out = refine_plan(p, start, RefineSettings(max_iter=iters, tol_margin=0.5))
        assert not out.improved or out.fitness <= 0.501 * TOL, iters
    assert out.improved                      # the full solve finds one within the margin


def test_a_burn_solved_onto_the_command_limit_still_verifies():
    """sat4 → polar from the GA's plan (seed 3): the optimum puts one burn on the 1 km/s limit;
    solved exactly onto it, SLSQP's 1.0000001 km/s failed the check and the start was kept."""
    from orbit_planner.refine.search import refine_evaluated_plan
    from orbit_sim.scenario import DEFAULT_SPACECRAFT
    sc = next(s for s in DEFAULT_SPACECRAFT if s.name == 'sat4')
    genes = np.zeros(30, np.int8)
    genes[[6, 8, 9, 15, 20, 22]] = [59, 59, 59, 13, 61, 69]
    ev = PlanEvaluator(*sc.state_km(), POLAR, ga_config('fuel'), backend='numpy')
    out = refine_evaluated_plan(ev, genes, settings=RefineSettings(time_limit_s=30.0))
    mags = np.linalg.norm(out.dv_kms, axis=1)
    assert out.improved and out.fitness <= TOL and mags.max() <= 1.0
    # From 2.05; measured 1.522 on the refine branch, 1.490 after its merge (the planner,
    # engine and hardening changes); the point is that the solve onto the limit verifies.
    assert out.dv_total_kms == pytest.approx(1.49, abs=0.02)
