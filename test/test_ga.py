"""GA operators on small arrays, ranking, determinism, goals, and one real convergence."""
import numpy as np
import pytest

from orbit_planner.search import kernel as _kernel

from orbit_planner.search.evaluator import DIRECTIONS, INFEASIBLE, PlanEvaluator
from orbit_planner.search.ga import plan_report, run_ga
from orbit_planner.search.local_search import polish, window_neighbours
from orbit_planner.search.operators import (immigrants, mate, random_population,
                                            rank_probabilities, select_parents)
from orbit_planner.types import GAConfig
from orbit_sim.goals import Goal, PRESETS, dv_reference_kms, fitness, goal_from_name, goal_terms
from orbit_sim import dynamics as dyn
from orbit_sim import propagators as prop
from orbit_sim.scenario import DEFAULT_SPACECRAFT

DEG = np.pi / 180
#: Shown in the pytest summary (-rs) whenever the compiled kernel's cross-checks do not run.
NO_JIT = pytest.mark.skipif(not _kernel.AVAILABLE,
                            reason='numba kernel unavailable or disabled '
                                   '(ORBIT_AUTONOMY_NO_JIT=1): its cross-check against numpy '
                                   'did not run')
BACKENDS = ['numpy', pytest.param('numba', marks=NO_JIT)]


def test_mate_keeps_agreeing_genes_and_randomises_the_rest():
    rng = np.random.default_rng(0)
    mothers = np.zeros((4000, 30), dtype=np.int8)
    fathers = mothers.copy()
    fathers[:, 15:] = 3                          # disagree on the second half
    child = mate(mothers, fathers, 0.0, rng)
    assert np.all(child[:, :15] == 0)
    values, counts = np.unique(child[:, 15:], return_counts=True)
    assert list(values) == list(range(7))        # drawn from all seven values
    expected = child[:, 15:].size / 7
    assert np.all(np.abs(counts - expected) < 5 * np.sqrt(expected))


def test_mutation_rate_within_statistical_bounds():
    rng = np.random.default_rng(1)
    parents = np.full((5000, 30), 2, dtype=np.int8)
    rate = 0.05
    child = mate(parents, parents, rate, rng)
    changed = np.mean(child != 2)
    # A mutated gene lands on the old value 1/7 of the time.
    expected = rate * 6 / 7
    sigma = np.sqrt(expected * (1 - expected) / child.size)
    assert abs(changed - expected) < 5 * sigma
    assert np.all(mate(parents, parents, 0.0, rng) == 2)


def test_immigrants_are_seeded_around_the_parent():
    rng = np.random.default_rng(2)
    parent = np.arange(30, dtype=np.int8) % 7
    imm = immigrants(parent, 2000, 0.8, rng)
    same = np.mean(imm == parent)
    assert abs(same - (0.8 + 0.2 / 7)) < 0.01
    assert imm.shape == (2000, 30) and imm.dtype == np.int8


def test_rank_probabilities_order_and_infeasible_last():
    fit = np.array([0.5, INFEASIBLE, 0.1, 0.3, INFEASIBLE])
    p = rank_probabilities(fit)
    assert p.sum() == pytest.approx(1.0)
    assert p[2] > p[3] > p[0] > p[1] and p[0] > p[4]
    assert p[2] == pytest.approx(5 / 15) and p[3] == pytest.approx(4 / 15)


def test_selection_favours_fitter_plans():
    rng = np.random.default_rng(3)
    p = rank_probabilities(np.arange(10.0))
    mothers, _ = select_parents(p, p, 20000, rng)
    counts = np.bincount(mothers, minlength=10)
    assert counts[0] > counts[5] > counts[9]
    assert counts[0] / counts[9] == pytest.approx(10.0, rel=0.25)


def test_parents_are_drawn_as_numpy_choice_draws_them():
    """The inverse-CDF draw is ``rng.choice(n, p=prob)``'s, number for number."""
    p = rank_probabilities(np.random.default_rng(1).random(100))
    a, b = np.random.default_rng(7), np.random.default_rng(7)
    for _ in range(5):
        mothers, fathers = select_parents(p, p[::-1], 80, a)
        assert mothers.tolist() == b.choice(100, 80, p=p).tolist()
        assert fathers.tolist() == b.choice(100, 80, p=p[::-1]).tolist()


def _evaluator(sc_index=1, goal='polar_circular', **cfg):
    r, v = DEFAULT_SPACECRAFT[sc_index].state_km()
    return PlanEvaluator(r, v, goal_from_name(goal), GAConfig(**cfg))


def test_evaluation_matches_step_by_step_simulation():
    ev = _evaluator()
    rng = np.random.default_rng(4)
    plans = random_population(5, 30, rng)
    out = ev.evaluate(plans)
    for k in range(5):
        r, v = ev.r0.copy(), ev.v0.copy()
        for g in plans[k]:
            v = v + DIRECTIONS[g] * ev.config.dv_levels_kms[0]
            r, v = prop.propagate(r, v, ev.config.slot_s)
        el = dyn.elements_from_state(r, v)
        want = abs(el.i_rad - np.pi / 2) + el.e
        assert out.fitness[k] == pytest.approx(want, rel=1e-9)


def test_infeasible_plans_get_the_penalty_and_rank_last():
    # From a low orbit, repeated retrograde-ish burns drop the perigee into the atmosphere.
    r, v = dyn.state_from_elements(6878.0, 0.0, 0.5, 0.0, 0.0, 0.0)
    ev = PlanEvaluator(r, v, PRESETS['polar_circular'], GAConfig(dv_levels_kms=(0.3,)))
    idle = np.zeros((1, 30), dtype=np.int8)
    # Burn against the velocity at slot 0: velocity is +y at nu = 0 (raan = argp = 0).
    retro = idle.copy()
    retro[0, 0] = 5
    escape = np.full((1, 30), 2, dtype=np.int8)
    out = ev.evaluate(np.concatenate([idle, retro, escape]))
    assert out.feasible.tolist() == [True, False, False]
    assert out.fitness[1] == INFEASIBLE and out.fitness[2] == INFEASIBLE
    assert np.all(np.isfinite(out.fitness))
    assert rank_probabilities(out.fitness)[0] > rank_probabilities(out.fitness)[1]


def test_same_seed_same_plan_bit_for_bit():
    runs = [run_ga(_evaluator(generations=15, pop_size=30), np.random.default_rng(9))
            for _ in range(2)]
    assert runs[0].plan.tobytes() == runs[1].plan.tobytes()
    assert runs[0].fitness == runs[1].fitness
    other = run_ga(_evaluator(generations=15, pop_size=30), np.random.default_rng(10))
    assert other.plan.tobytes() != runs[0].plan.tobytes()


def test_anytime_callback_stop_flag_and_warm_start():
    seen = []
    ev = _evaluator(generations=50, pop_size=20, elite=4)
    res = run_ga(ev, np.random.default_rng(0), callback=seen.append,
                    should_stop=lambda: len(seen) >= 7)
    assert res.stopped_early and res.generations == 7 and len(seen) == 7
    assert [g.generation for g in seen] == list(range(1, 8))
    assert all(b.best_fitness <= a.best_fitness for a, b in zip(seen, seen[1:]))  # elitism
    # One evaluation after the loop: the chosen plan's final report (polish stopped at once).
    assert seen[-1].evaluations == ev.evaluations - 1
    # A warm start with a good plan can only keep or improve it.
    warm = run_ga(_evaluator(generations=3, pop_size=20, elite=4), np.random.default_rng(1),
                     seeds=[res.plan])
    assert warm.fitness <= res.fitness
    with pytest.raises(ValueError, match='seed plan 0'):
        run_ga(ev, np.random.default_rng(0), seeds=[[9] * 30])


def test_ga_reaches_paper_result_on_one_orbit():
    ev = _evaluator(sc_index=1)
    res = run_ga(ev, np.random.default_rng(0))
    # Measured 0.0076 (the reproduce table's worst over 60 runs is 0.0097); the paper's 0.1
    # would let a GA that barely works pass.
    assert res.feasible and res.fitness < 0.01
    rep = plan_report(ev, res.plan)
    assert rep['dv_used_kms'] == pytest.approx(rep['n_impulses'] * ev.config.dv_levels_kms[0])
    assert rep['fitness'] == pytest.approx(res.fitness)


def test_goal_terms_by_hand():
    el = dyn.Elements(np.array([16500.0]), np.array([0.02]), np.array([80 * DEG]),
                      np.array([350 * DEG]), np.array([0.0]), np.array([0.0]))
    assert fitness(PRESETS['polar_circular'], el)[0] == pytest.approx(10 * DEG + 0.02)
    assert fitness(PRESETS['sma_circular'], el)[0] == pytest.approx(1500 / 15000 + 0.02)
    # RAAN 350° is 10° from 0 across the wrap, not 350°.
    assert fitness(PRESETS['raan_circular'], el)[0] == pytest.approx(10 * DEG + 0.02)
    custom = Goal('custom', {'a_km': 15000.0, 'i_deg': 90.0}, {'a_km': 2.0})
    assert fitness(custom, el)[0] == pytest.approx(2 * 0.1 + 10 * DEG)
    # The terms are keyed by their own units: a relative error and radians, not km/degrees.
    terms = goal_terms(Goal('all', {'a_km': 15000.0, 'e': 0.0, 'i_deg': 90.0,
                                    'raan_deg': 0.0, 'argp_deg': 0.0}), el)
    assert list(terms) == ['a_rel', 'e', 'i_rad', 'raan_rad', 'argp_rad']
    assert [float(x[0]) for x in terms.values()] == pytest.approx(
        [0.1, 0.02, 10 * DEG, 10 * DEG, 0.0], rel=1e-12, abs=1e-15)
    with pytest.raises(ValueError, match='unknown goal term'):
        Goal('bad', {'mass': 1.0})
    with pytest.raises(ValueError, match='unknown goal'):
        goal_from_name('geo')


def test_dv_reference_textbook_cases():
    # Circular LEO, 28.5° → polar-like 90°: pure plane change 2 v sin(Δi/2) at r.
    r, v = dyn.state_from_elements(7000.0, 0.0, 28.5 * DEG, 0.0, 0.0, 0.0)
    vc = np.sqrt(dyn.MU_EARTH_KM3_S2 / 7000.0)
    want = 2 * vc * np.sin(61.5 * DEG / 2)
    assert dv_reference_kms(PRESETS['polar_circular'], r, v) == pytest.approx(want, rel=1e-9)
    # Coplanar circular 7000 → 15000 km: the Hohmann total.
    r, v = dyn.state_from_elements(7000.0, 0.0, 90 * DEG, 0.0, 0.0, 0.0)
    mu = dyn.MU_EARTH_KM3_S2
    at = 11000.0
    hohmann = (np.sqrt(mu * (2 / 7000 - 1 / at)) - np.sqrt(mu / 7000)) + \
        (np.sqrt(mu / 15000) - np.sqrt(mu * (2 / 15000 - 1 / at)))
    assert dv_reference_kms(PRESETS['sma_circular'], r, v) == pytest.approx(hohmann, rel=1e-9)
    # Already there: zero.
    r, v = dyn.state_from_elements(15000.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    assert dv_reference_kms(PRESETS['raan_circular'], r, v) == pytest.approx(0.0, abs=1e-9)


def test_dv_reference_plane_only_node_and_descending_cases():
    mu = dyn.MU_EARTH_KM3_S2
    # Plane only (no e or a term): the turn is made at apoapsis, where the orbit is slowest.
    # a = 10 000 km, e = 0.3: ra = 13 000 km, vis-viva v_a = sqrt(μ (2/ra − 1/a)) = 4.6328 km/s;
    # from i = 60° to 90°: Δv = 2 v_a sin(15°) = 2.3981 km/s.
    r, v = dyn.state_from_elements(10000.0, 0.3, 60 * DEG, 0.0, 0.0, 1.0)
    v_a = np.sqrt(mu * (2 / 13000.0 - 1 / 10000.0))
    plane = Goal('plane', {'i_deg': 90.0})
    assert dv_reference_kms(plane, r, v) == pytest.approx(2 * v_a * np.sin(15 * DEG), rel=1e-9)
    # With e = 0 wanted too (polar_circular), circularise and turn together at apoapsis, one
    # burn from v_a to v_c = sqrt(μ/ra) turned by 30°: the law of cosines (Curtis §6.9).
    v_c = np.sqrt(mu / 13000.0)
    combined = np.sqrt(v_a**2 + v_c**2 - 2 * v_a * v_c * np.cos(30 * DEG))      # 2.7734 km/s
    assert dv_reference_kms(PRESETS['polar_circular'], r, v) == pytest.approx(combined,
                                                                               rel=1e-9)
    # A node and an inclination target from a circular orbit: the turn is the angle between
    # the two orbit normals (vector geometry: h/|h| against the target plane's normal
    # (sin Ω sin i, −cos Ω sin i, cos i)), made at the orbit's speed: 2 v sin(θ/2).
    r, v = dyn.state_from_elements(8000.0, 0.0, 88 * DEG, 28 * DEG, 0.0, 0.5)
    h = np.cross(r, v) / np.linalg.norm(np.cross(r, v))
    n_target = np.array([np.sin(45 * DEG), -np.cos(45 * DEG), 0.0])      # i = 90°, Ω = 45°
    theta = np.arccos(np.dot(h, n_target))                               # 17.0° here
    node = Goal('node', {'i_deg': 90.0, 'raan_deg': 45.0, 'e': 0.0})
    want = 2 * np.sqrt(mu / 8000.0) * np.sin(theta / 2)
    assert dv_reference_kms(node, r, v) == pytest.approx(want, rel=1e-9)
    # Coplanar circular 15000 → 7000 km: a Hohmann transfer down costs what the one up costs
    # (the same two speed changes, reversed).
    r, v = dyn.state_from_elements(15000.0, 0.0, 90 * DEG, 0.0, 0.0, 0.0)
    at = 11000.0
    hohmann = (np.sqrt(mu * (2 / 7000 - 1 / at)) - np.sqrt(mu / 7000)) + \
        (np.sqrt(mu / 15000) - np.sqrt(mu * (2 / 15000 - 1 / at)))
    down = Goal('down', {'a_km': 7000.0, 'e': 0.0})
    assert dv_reference_kms(down, r, v) == pytest.approx(hohmann, rel=1e-9)


def test_dv_reference_is_zero_not_nan_on_the_goal_orbit():
    # Already on the goal (circular, polar, RAAN 0) with a node and an inclination target:
    # no Δv is needed. The law of cosines v² + v_c² − 2 v v_c cos θ with v = v_c, θ = 0
    # rounded to a tiny negative number here, and its square root to NaN.
    r, v = dyn.state_from_elements(8000.0, 0.0, 90 * DEG, 0.0, 0.0, 0.3)
    node = Goal('node', {'i_deg': 90.0, 'raan_deg': 0.0, 'e': 0.0})
    assert dv_reference_kms(node, r, v) == pytest.approx(0.0, abs=1e-9)


def test_bad_config_is_one_clear_error():
    with pytest.raises(ValueError, match='impulse levels'):
        GAConfig(dv_levels_kms=(float('nan'),))
    with pytest.raises(ValueError, match='elite'):
        GAConfig(pop_size=10, elite=10)
    with pytest.raises(ValueError, match='finite'):
        PlanEvaluator([np.nan, 0, 0], [0, 7, 0], PRESETS['polar_circular'], GAConfig())


@NO_JIT
def test_numba_backend_matches_numpy_backend():
    rng = np.random.default_rng(12)
    plans = random_population(300, 30, rng)
    starts = [sc.state_km() for sc in DEFAULT_SPACECRAFT]
    starts.append(dyn.state_from_elements(7200.0, 0.05, 0.5, 0.1, 0.2, 0.3))  # low: some crash
    mixed = False
    for r0, v0 in starts:
        for goal in (*PRESETS.values(), Goal('phase', {'u_deg': 200.0, 'e': 0.0})):
            cfg = GAConfig(dv_levels_kms=(0.35,))
            out_np = PlanEvaluator(r0, v0, goal, cfg, backend='numpy').evaluate(plans)
            out_jit = PlanEvaluator(r0, v0, goal, cfg, backend='numba').evaluate(plans)
            assert out_np.feasible.tolist() == out_jit.feasible.tolist()
            mixed |= out_np.feasible.any() and not out_np.feasible.all()
            np.testing.assert_allclose(out_jit.fitness, out_np.fitness, rtol=1e-10, atol=1e-12)
    assert mixed  # both outcomes were compared


@NO_JIT
@pytest.mark.parametrize('objective, n_slots', [('paper', 30), ('fuel', 30), ('fuel', 1),
                                                ('fuel', 5), ('fuel', 17), ('paper', 129)])
def test_compiled_scoring_equals_numpy_scoring(objective, n_slots):
    """``_kernel.score_plans`` against ``PlanEvaluator._finish_numpy`` on the same final
    states: every goal term, weights, a short tank, crashes, escapes and NaN states.

    Measured: feasibility, fitness and Δv equal to the bit; the scores equal to the bit
    except with a node target (≤ 4.3e-16 relative: numpy's arccos is a SIMD routine on
    AVX-512 machines, the kernel's is libm's), so 1e-13 is asserted there. Replans have
    1-29 slots (Δv adds < 8 genes one by one, more in numpy's pairwise blocks) and numpy
    takes over the sum above 128 slots."""
    from orbit_planner.search.profiles import ga_config
    rng = np.random.default_rng(21)
    goals = [*PRESETS.values(), Goal('plane', {'i_deg': 80.0}), Goal('node', {'raan_deg': 45.0}),
             Goal('phase', {'u_deg': 250.0}), Goal('phase_a', {'a_km': 12000.0, 'u_deg': -30.0}),
             Goal('all', {'a_km': 9000.0, 'e': 0.01, 'i_deg': 60.0, 'raan_deg': 30.0,
                          'argp_deg': 200.0, 'u_deg': 100.0}, {'a_km': 2.0, 'argp_deg': 0.3})]
    seen = {'infeasible': 0, 'over_budget': 0, 'to_go': 0}
    for budget in (np.inf, 0.02 + 0.03 * n_slots):            # 1.0 km/s for 30 slots
        cfg = ga_config('fuel', objective=objective, dv_budget_kms=budget, n_slots=n_slots)
        for sc in DEFAULT_SPACECRAFT[::3]:
            r0, v0 = sc.state_km()
            for goal in goals:
                ev = PlanEvaluator(r0, v0, goal, cfg, backend='numba')
                genes = random_population(400, n_slots, rng, cfg.n_values,
                                             1.0 - min(0.3, 9.0 / n_slots))
                r, v, ok = _kernel.evaluate_plans(r0, v0, ev._dv_table, genes, cfg.slot_s,
                                                     cfg.mu, ev.rp_min_km, vnb=True)
                v[:5] *= 1.5                                    # escapes
                r[5:8] = np.nan                                 # a failed flight
                ok[8:10] = False                                # a crash on the way
                jit, ref = ev._finish(genes, r, v, ok), ev._finish_numpy(genes, r, v, ok)
                assert jit.feasible.tolist() == ref.feasible.tolist()
                assert jit.fitness.tolist() == ref.fitness.tolist()
                assert jit.dv_kms.tolist() == ref.dv_kms.tolist()
                tol = 1e-13 if 'raan_deg' in goal.targets else 0.0
                np.testing.assert_allclose(jit.score, ref.score, rtol=tol, atol=0)
                np.testing.assert_allclose(jit.lex, ref.lex, rtol=tol, atol=0)
                el = dyn.elements_from_state(r, v)          # numpy's, not the evaluator's
                got, want = (np.column_stack(x)[ref.feasible] for x in (jit.elements, el))
                np.testing.assert_allclose(got[:, :3], want[:, :3], rtol=1e-12, atol=1e-12)
                # Angles modulo 2π: at ν ≈ 0 (sat1 starts at perigee) one atan2 gives -1e-16
                # (wrapped to 0) and the other -1e-15 (wrapped to 2π - 1e-15).
                turn = np.mod(got[:, 3:] - want[:, 3:] + np.pi, 2 * np.pi) - np.pi
                np.testing.assert_allclose(turn, 0.0, rtol=0, atol=1e-12)
                seen['infeasible'] += int((~ref.feasible).sum())
                seen['over_budget'] += int((ref.dv_kms > budget).sum())
                seen['to_go'] += int((ref.score - np.maximum(ref.fitness, 0.01)
                                      > ev.config.fuel_weight * ref.dv_kms / ev.dv_scale_kms
                                      + 1e-9)[ref.feasible].sum())
    assert seen['infeasible'] and seen['over_budget']
    assert (seen['to_go'] > 0) == (objective == 'fuel')    # the Δv to go was scored


def test_window_neighbours_exact_sets():
    plan = np.zeros(4, dtype=np.int8)
    w1 = window_neighbours(plan, 1)
    assert w1.shape == (4 * 6, 4)
    assert np.all(np.count_nonzero(w1, axis=1) == 1)
    w2, start = window_neighbours(plan, 2, with_start=True)
    assert w2.shape == (3 * 48, 4) and start.tolist() == sorted(start.tolist())
    for row, s in zip(w2, start):
        assert np.all(np.delete(row, [s, s + 1]) == 0) and row[s:s + 2].any()


@pytest.mark.parametrize('backend', BACKENDS)
def test_evaluating_from_a_shared_prefix_equals_full_evaluation(backend):
    ev = _evaluator(sc_index=0, dv_levels_kms=(0.35,))
    ev = PlanEvaluator(ev.r0, ev.v0, ev.goal, ev.config, backend=backend)
    base = random_population(1, 30, np.random.default_rng(5))[0]
    neigh, start = window_neighbours(base, 2, with_start=True)
    r, v, ok = ev.prefix_states(base)
    part = ev.evaluate_from(neigh, start, r[start], v[start], ok[start])
    full = ev.evaluate(neigh)
    assert part.feasible.tolist() == full.feasible.tolist()
    np.testing.assert_allclose(part.fitness, full.fitness, rtol=1e-9, atol=1e-12)


def test_polish_never_worsens_and_is_deterministic():
    ev = _evaluator(sc_index=2)
    plan = random_population(1, 30, np.random.default_rng(8))[0]
    f0 = ev.evaluate(plan[None]).fitness[0]
    p1, f1, _, n1 = polish(ev, plan, f0, 6)
    p2, f2, _, _ = polish(ev, plan, f0, 6)
    assert f1 < f0 and n1 >= 1 and p1.tobytes() == p2.tobytes() and f1 == f2
    assert ev.evaluate(p1[None]).fitness[0] == pytest.approx(f1, rel=1e-12)


@NO_JIT
def test_numba_kernel_is_safe_from_concurrent_threads():
    """Four planners in one process evaluate at once (the demo's layout)."""
    import threading
    plans = random_population(400, 30, np.random.default_rng(3))
    ev = _evaluator(sc_index=3)
    want = ev.evaluate(plans).fitness
    got, errors = [None] * 4, []

    def work(k):
        try:
            e = PlanEvaluator(ev.r0, ev.v0, ev.goal, ev.config, backend='numba')
            for _ in range(20):
                got[k] = e.evaluate(plans).fitness
        except Exception as exc:  # pragma: no cover - shown by the assert
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    for g in got:
        np.testing.assert_array_equal(g, want)
