"""Plan encodings (VNB frame, several levels, diagonals), the fuel objective, the Δv budget,
gene validation at the API boundary, profiles, and the GA steps that must happen."""
from dataclasses import replace

import numpy as np
import pytest

from orbit_planner.search.evaluator import (DIRECTIONS, INFEASIBLE, N_GENE_VALUES, PlanEvaluator,
                                            lex_best, lex_better)
from orbit_planner.search.ga import run_ga
from orbit_planner.search.local_search import polish, transfer_count, transfer_neighbours
from orbit_planner.search.operators import mate, random_genes, random_population
from orbit_planner.types import GAConfig
from orbit_planner.flight.encoding import AXES, DIAGONALS, PlanEncoding, validate_genes
from orbit_sim.goals import PRESETS, Goal, dv_reference_from_elements, dv_reference_kms
from orbit_planner.search.profiles import ga_config, parse_levels_mps
from orbit_sim import dynamics as dyn
from orbit_sim import propagators as prop
from orbit_sim.frames import eci_to_vnb, vnb_basis, vnb_to_eci
from orbit_sim.scenario import DEFAULT_SPACECRAFT

from test_ga import BACKENDS, NO_JIT

DEG = np.pi / 180
FUEL = dict(frame='vnb', dv_levels_kms=(0.05, 0.1, 0.2, 0.4), directions='diagonal')


# --------------------------------------------------------------------------- frames

def test_vnb_basis_is_orthonormal_right_handed_and_radial_for_circular():
    rng = np.random.default_rng(0)
    r = rng.normal(size=(50, 3)) * 7000
    v = rng.normal(size=(50, 3)) * 7
    b = vnb_basis(r, v)
    np.testing.assert_allclose(np.einsum('nij,nkj->nik', b, b), np.broadcast_to(np.eye(3),
                                                                               (50, 3, 3)),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(b), 1.0, atol=1e-12)
    np.testing.assert_allclose(b[:, 0], v / np.linalg.norm(v, axis=1, keepdims=True))
    # Circular: V along v, N along h, B = V × N points radially outwards.
    rc, vc = dyn.state_from_elements(7000.0, 0.0, 0.3, 0.2, 0.0, 1.0)
    bc = vnb_basis(rc, vc)
    np.testing.assert_allclose(bc[2], rc / np.linalg.norm(rc), atol=1e-12)
    dv = rng.normal(size=(50, 3))
    np.testing.assert_allclose(eci_to_vnb(r, v, vnb_to_eci(r, v, dv)), dv, atol=1e-12)


def test_vnb_impulses_do_what_their_names_say():
    """+V at periapsis raises the apoapsis only; +N at the ascending node turns i, not RAAN."""
    r, v = dyn.state_from_elements(8000.0, 0.1, 50 * DEG, 30 * DEG, 0.0, 0.0)  # periapsis, node
    enc = PlanEncoding('vnb', (0.1,), 'axes')
    for gene, check in ((1, 'tangential'), (2, 'normal')):
        dv = vnb_to_eci(r, v, enc.table[gene])
        el0 = dyn.elements_from_state(r, v)
        el1 = dyn.elements_from_state(r, v + dv)
        if check == 'tangential':
            assert el1.a_km * (1 - el1.e) == pytest.approx(el0.a_km * (1 - el0.e), rel=1e-9)
            assert el1.a_km > el0.a_km + 100 and el1.i_rad == pytest.approx(el0.i_rad, abs=1e-12)
        else:
            vn = np.linalg.norm(v)
            assert el1.i_rad - el0.i_rad == pytest.approx(np.arctan(0.1 / vn), rel=1e-6)
            assert el1.raan_rad == pytest.approx(el0.raan_rad, abs=1e-9)


# --------------------------------------------------------------------------- encodings

def test_encoding_tables_exact():
    paper = PlanEncoding()
    np.testing.assert_array_equal(paper.table, DIRECTIONS * 0.2)
    assert paper.n_values == N_GENE_VALUES == 7
    enc = PlanEncoding('vnb', (0.05, 0.4), 'diagonal')
    assert enc.n_dir == 18 and enc.n_values == 37
    np.testing.assert_allclose(np.linalg.norm(enc.table, axis=1), enc.magnitudes_kms)
    np.testing.assert_allclose(enc.table[1:19], 0.05 * np.concatenate([AXES, DIAGONALS]))
    np.testing.assert_allclose(enc.table[19:], 0.4 * np.concatenate([AXES, DIAGONALS]))
    g = np.array([0, 1, 18, 19, 36])
    assert enc.level(g).tolist() == [-1, 0, 0, 1, 1]
    assert enc.direction(g).tolist() == [-1, 0, 17, 0, 17]
    assert enc.gene(1, 17) == 36
    with pytest.raises(ValueError, match='frame'):
        PlanEncoding('lvlh', (0.1,))
    with pytest.raises(ValueError, match='finite and > 0'):
        PlanEncoding('vnb', (0.1, -0.2))
    with pytest.raises(ValueError, match='directions'):
        PlanEncoding('vnb', (0.1,), 'all')


def test_genes_are_validated_at_the_boundary():
    ev = PlanEvaluator(*DEFAULT_SPACECRAFT[0].state_km(), PRESETS['polar_circular'],
                          GAConfig())
    for bad, match in (([7] + [0] * 29, r'0\.\.6'), ([-1] + [0] * 29, r'0\.\.6'),
                       ([0] * 29, '30 genes'), ([0.5] + [0] * 29, 'integers')):
        with pytest.raises(ValueError, match=match):
            ev.evaluate(np.array([bad]))
    with pytest.raises(ValueError, match='seed plan 0'):
        run_ga(ev, np.random.default_rng(0), seeds=[[7] * 30])
    assert validate_genes([1, 2, 3], 3, 7).dtype == np.int8


@pytest.mark.parametrize('backend', BACKENDS)
def test_vnb_evaluation_matches_a_step_by_step_flight(backend):
    """Each gene is the table's Δv in the VNB frame of the state at its slot, then two-body."""
    cfg = GAConfig(**FUEL)
    r0, v0 = DEFAULT_SPACECRAFT[2].state_km()
    ev = PlanEvaluator(r0, v0, PRESETS['polar_circular'], cfg, backend=backend)
    plans = random_population(6, 30, np.random.default_rng(4), cfg.n_values, 0.7)
    out = ev.evaluate(plans)
    table = cfg.encoding.table
    for k in range(6):
        r, v = r0.copy(), v0.copy()
        for gene in plans[k]:
            v = v + vnb_to_eci(r, v, table[gene])
            r, v = prop.propagate(r, v, cfg.slot_s)
        el = dyn.elements_from_state(r, v)
        if out.feasible[k]:
            assert out.fitness[k] == pytest.approx(abs(el.i_rad - np.pi / 2) + el.e, rel=1e-8)
    assert out.feasible.sum() >= 3
    # The commands: the inertial Δv per slot, whose VNB components are the table's.
    plan = plans[int(np.argmax(out.feasible))]
    dv = ev.impulses_kms(plan[None])[0]
    rr, vv = ev.trajectory(plan)
    np.testing.assert_allclose(eci_to_vnb(rr[:-1], vv[:-1], dv), table[plan], atol=1e-12)
    assert out.dv_kms[0] == pytest.approx(cfg.encoding.magnitudes_kms[plans[0]].sum())


@NO_JIT
def test_numba_kernel_matches_numpy_in_the_vnb_frame_with_prefix_starts():
    cfg = GAConfig(**FUEL)
    plans = random_population(300, 30, np.random.default_rng(12), cfg.n_values, 0.6)
    for sc in DEFAULT_SPACECRAFT[:2]:
        r0, v0 = sc.state_km()
        out_np = PlanEvaluator(r0, v0, PRESETS['sma_circular'], cfg,
                                  backend='numpy').evaluate(plans)
        jit = PlanEvaluator(r0, v0, PRESETS['sma_circular'], cfg, backend='numba')
        out_jit = jit.evaluate(plans)
        assert out_np.feasible.tolist() == out_jit.feasible.tolist()
        assert 0 < out_np.feasible.sum() < len(plans)
        np.testing.assert_allclose(out_jit.fitness, out_np.fitness, rtol=1e-10, atol=1e-12)
        base = plans[int(np.argmax(out_np.feasible))]
        neigh, start = transfer_neighbours(base, cfg.encoding, with_start=True)
        r, v, ok = jit.prefix_states(base)
        part = jit.evaluate_from(neigh, start, r[start], v[start], ok[start])
        full = jit.evaluate(neigh)
        np.testing.assert_allclose(part.lex, full.lex, rtol=1e-9, atol=1e-12)


def test_transfer_neighbours_exact_set():
    enc = PlanEncoding('vnb', (0.1, 0.2), 'axes')     # 13 values
    plan = np.zeros(4, dtype=np.int8)
    plan[1] = enc.gene(1, 2)                          # 0.2 along +B at slot 1
    neigh, start = transfer_neighbours(plan, enc, with_start=True)
    # Slot 1 becomes idle or 0.1 +B (2 ways); one of 3 other slots takes any of 12 new values.
    assert neigh.shape == (2 * 3 * 12, 4)
    assert set(neigh[:, 1].tolist()) == {0, enc.gene(0, 2)}
    changed = (neigh != plan).sum(axis=1)
    assert changed.tolist() == [2] * neigh.shape[0]
    assert np.all(start == np.minimum(1, np.argmax((neigh != plan) & (np.arange(4) != 1), 1)))
    assert transfer_neighbours(np.zeros(4, dtype=np.int8), enc).shape == (0, 4)
    # Every row is a distinct plan, and the order is burn, cheaper gene, other slot, value.
    assert len({row.tobytes() for row in neigh}) == neigh.shape[0]
    assert neigh[0].tolist() == [1, 0, 0, 0] and neigh[12].tolist() == [0, 0, 1, 0]
    assert neigh[-1].tolist() == [0, enc.gene(0, 2), 0, 12]


def _transfer_moves_by_loops(plan, enc):
    """The transfer neighbourhood by its definition, in its order (the test's oracle)."""
    rows, starts = [], []
    for i in np.flatnonzero(plan):
        cheaper = [0] + [enc.gene(lv, enc.direction(plan[i])) for lv in range(enc.level(plan[i]))]
        for c in cheaper:
            for j in (j for j in range(plan.size) if j != i):
                for val in (x for x in range(enc.n_values) if x != plan[j]):
                    row = plan.copy()
                    row[i], row[j] = c, val
                    rows.append(row)
                    starts.append(min(i, j))
    return np.array(rows, dtype=np.int8).reshape(-1, plan.size), np.array(starts, dtype=int)


def test_a_picked_sample_of_transfer_moves_is_those_rows_of_the_whole_set():
    """The polish samples the neighbourhood by index: the rows and starts built from the
    indices are those of the whole set (checked against nested loops), for several burns."""
    rng = np.random.default_rng(4)
    for enc in (PlanEncoding('vnb', (0.05, 0.1, 0.2, 0.4), 'diagonal'),
                PlanEncoding('eci', (0.2,), 'axes')):
        for n_slots in (1, 3, 9, 30):
            plan = random_genes(n_slots, rng, enc.n_values, 0.5)
            whole, start = _transfer_moves_by_loops(plan, enc)
            built, built_start = transfer_neighbours(plan, enc, with_start=True)
            assert built.tolist() == whole.tolist() and built_start.tolist() == start.tolist()
            assert transfer_count(plan, enc) == whole.shape[0]
            pick = np.sort(rng.choice(max(whole.shape[0], 1), min(40, whole.shape[0]),
                                      replace=False))
            rows, s = transfer_neighbours(plan, enc, with_start=True, pick=pick)
            assert rows.tolist() == whole[pick].tolist() and s.tolist() == start[pick].tolist()
            for bad in ([-1], [whole.shape[0]]):
                with pytest.raises(ValueError, match='pick must index the'):
                    transfer_neighbours(plan, enc, pick=bad)


# --------------------------------------------------------------------------- objective

def test_scores_paper_and_lexicographic_exact():
    ev = PlanEvaluator(*DEFAULT_SPACECRAFT[0].state_km(), PRESETS['polar_circular'],
                          GAConfig(objective='fuel', goal_tolerance=0.01, fuel_weight=0.5))
    fit = np.array([0.005, 0.009, 0.02, 0.5, INFEASIBLE])
    dv = np.array([3.0, 1.0, 0.5, 0.0, 0.1])
    score, lex = ev.scores(fit, dv, np.array([0.0, 0.2, 0.3, 2.0, 0.0]))
    s = ev.dv_scale_kms
    np.testing.assert_allclose(score[:4], [0.01 + 0.5 * 3.0 / s, 0.01 + 0.5 * 1.2 / s,
                                           0.02 + 0.5 * 0.8 / s, 0.5 + 0.5 * 2.0 / s])
    # Within the tolerance: Δv alone (ties go to the fitness, a second key); above it:
    # after every such plan.
    np.testing.assert_allclose(lex[:4], [3.0, 1.0, 1e3 + 0.02, 1e3 + 0.5], rtol=0, atol=0)
    assert score[4] == lex[4] == INFEASIBLE
    assert np.argsort(lex).tolist() == [1, 0, 2, 3, 4]
    paper = PlanEvaluator(ev.r0, ev.v0, ev.goal, GAConfig())
    assert all(np.array_equal(x, fit) for x in paper.scores(fit, dv))


def test_dv_to_go_is_the_textbook_reference_batched():
    rng = np.random.default_rng(3)
    states = [dyn.state_from_elements(rng.uniform(7500, 30000), rng.uniform(0, 0.4),
                                      rng.uniform(0, np.pi), rng.uniform(0, 2 * np.pi),
                                      rng.uniform(0, 2 * np.pi), rng.uniform(0, 2 * np.pi))
              for _ in range(20)]
    r = np.array([s[0] for s in states])
    v = np.array([s[1] for s in states])
    el = dyn.elements_from_state(r, v)
    for goal in PRESETS.values():
        batched = dv_reference_from_elements(goal, el)
        scalar = [dv_reference_kms(goal, r[k], v[k]) for k in range(20)]
        np.testing.assert_allclose(batched, scalar, rtol=1e-12)


def test_dv_budget_makes_costly_plans_infeasible_and_the_ga_respects_it():
    r0, v0 = DEFAULT_SPACECRAFT[1].state_km()
    goal = PRESETS['polar_circular']
    plans = np.zeros((3, 30), dtype=np.int8)
    plans[1, :5] = 2                                  # 5 × 0.2 km/s = 1.0 km/s
    plans[2, :6] = 2                                  # 1.2 km/s
    ev = PlanEvaluator(r0, v0, goal, GAConfig(dv_budget_kms=1.1))
    out = ev.evaluate(plans)
    assert out.feasible.tolist() == [True, True, False]
    assert out.fitness[2] == INFEASIBLE
    small = GAConfig(dv_budget_kms=0.6, generations=30, pop_size=40, elite=8)
    res = run_ga(PlanEvaluator(r0, v0, goal, small), np.random.default_rng(0))
    assert res.feasible and res.dv_kms <= 0.6 + 1e-12
    # An empty tank: only the idle plan is feasible.
    empty = GAConfig(dv_budget_kms=0.0, generations=5, pop_size=20, elite=4)
    res0 = run_ga(PlanEvaluator(r0, v0, goal, empty), np.random.default_rng(0))
    assert res0.dv_kms == 0.0 or not res0.feasible


def test_fuel_objective_reaches_the_tolerance_with_far_less_dv_than_the_paper():
    """sat2, polar: measured here fuel 1.45 x dv_ref (fitness 0.0075), paper 3.7 x (0.004)."""
    r0, v0 = DEFAULT_SPACECRAFT[1].state_km()
    goal = PRESETS['polar_circular']
    ref = dv_reference_kms(goal, r0, v0)
    fuel = run_ga(PlanEvaluator(r0, v0, goal, ga_config('fuel')),
                     np.random.default_rng(0))
    paper = run_ga(PlanEvaluator(r0, v0, goal, ga_config('paper')),
                      np.random.default_rng(0))
    assert fuel.fitness <= 0.01 and paper.fitness <= 0.01
    assert fuel.dv_kms <= 1.6 * ref                   # measured 1.45 (margin for seeds)
    assert paper.dv_kms >= 2.5 * ref                  # the paper's plans: 2.5-8 x
    # The paper's encoding made fuel-aware lands in between.
    pf = run_ga(PlanEvaluator(r0, v0, goal, ga_config('paper', objective='fuel')),
                   np.random.default_rng(0))
    assert pf.fitness <= 0.01 and fuel.dv_kms < pf.dv_kms < paper.dv_kms


# --------------------------------------------------------------------------- GA steps

def _small(**kw):
    base = dict(generations=40, pop_size=40, elite=8, polish_rounds=0)
    base.update(kw)
    return GAConfig(**base)


def test_interbreeding_immigrants_and_polish_each_happen_and_change_the_result():
    r0, v0 = DEFAULT_SPACECRAFT[0].state_km()
    goal = PRESETS['polar_circular']

    def run(**kw):
        return run_ga(PlanEvaluator(r0, v0, goal, _small(**kw)), np.random.default_rng(5))

    base = run(stagnation_generations=3)
    assert base.interbreed_generations == 40 // 5
    assert [g.interbred for g in base.logbook].count(True) == 8
    assert base.immigrant_generations >= 1
    no_interbreed = run(stagnation_generations=3, interbreed_every=1000)
    assert no_interbreed.interbreed_generations == 0
    assert no_interbreed.plan.tobytes() != base.plan.tobytes()
    no_immigrants = run(stagnation_generations=1000)
    assert no_immigrants.immigrant_generations == 0
    assert no_immigrants.plan.tobytes() != base.plan.tobytes()
    polished = run(stagnation_generations=3, polish_rounds=20)
    assert polished.polish_improvements >= 1 and polished.fitness < base.fitness


def test_polish_past_goal_stops_that_many_rounds_after_the_plan_reaches_the_tolerance(
        monkeypatch):
    """``polish_past_goal`` k: the rounds that reach the tolerance all run, then k more
    (each one batch of neighbours); without it the search runs on and trims more Δv. The
    refined fuel profile sets 2, the unrefined none (its rounds are its only Δv trim)."""
    cfg = ga_config('fuel', refine='none', generations=10, restarts=1)
    assert cfg.polish_past_goal is None and ga_config('fuel').polish_past_goal == 2
    r0, v0 = DEFAULT_SPACECRAFT[0].state_km()
    goal = PRESETS['polar_circular']
    start_ev = PlanEvaluator(r0, v0, goal, replace(cfg, polish_rounds=0))
    start = run_ga(start_ev, np.random.default_rng(2))
    assert start.fitness > 10 * cfg.goal_tolerance        # the polish must reach the goal
    calls = []
    real = PlanEvaluator.evaluate_from
    monkeypatch.setattr(PlanEvaluator, 'evaluate_from',
                        lambda self, *a, **k: calls.append(1) or real(self, *a, **k))
    out = {}
    for k in (0, 2, None):
        calls.clear()
        ev = PlanEvaluator(r0, v0, goal, replace(cfg, polish_past_goal=k))
        p = polish(ev, start.plan, start.score, 200, rng=np.random.default_rng(0),
                      plan_fitness=start.fitness)
        out[k] = (len(calls), p.fitness, float(ev.evaluate(p.plan[None]).dv_kms[0]))
    assert all(fit <= cfg.goal_tolerance for _, fit, _ in out.values())
    # k = 0 stops at the round that reached the tolerance: one round fewer had not.
    ev = PlanEvaluator(r0, v0, goal, cfg)
    short = polish(ev, start.plan, start.score, out[0][0] - 1,
                      rng=np.random.default_rng(0), plan_fitness=start.fitness)
    assert short.fitness > cfg.goal_tolerance
    assert out[2][0] == out[0][0] + 2
    assert out[None][0] > out[2][0] + 2                   # (measured: 0: 6, 2: 8, None: 23)
    assert out[None][2] < out[2][2] < out[0][2]           # (measured: 2.45, 2.50, 2.55 km/s)
    with pytest.raises(ValueError, match='polish_past_goal must be >= 0 or None, not -1'):
        replace(cfg, polish_past_goal=-1)


# --------------------------------------------------------------------------- profiles

def test_profiles_and_overrides():
    fuel = ga_config('fuel')
    assert (fuel.frame, fuel.directions, fuel.objective) == ('vnb', 'diagonal', 'fuel')
    assert fuel.dv_levels_kms == (0.05, 0.1, 0.2, 0.4) and fuel.idle_prob is not None
    paper = ga_config('paper')
    assert (paper.frame, paper.dv_levels_kms, paper.objective, paper.idle_prob) == \
        ('eci', (0.2,), 'paper', None)
    assert paper == GAConfig()                     # the paper's settings are the defaults
    mixed = ga_config('paper', objective='fuel', goal_tolerance=0.02)
    assert (mixed.frame, mixed.objective, mixed.goal_tolerance) == ('eci', 'fuel', 0.02)
    # Refined, the fuel objective evolves once for 30 generations; unrefined, three of 67;
    # the user's count wins either way.
    assert (fuel.refine, fuel.restarts, fuel.generations) == ('continuous', 1, 30)
    assert (ga_config('fuel', refine='none').restarts,
            ga_config('fuel', refine='none').generations) == (3, 67)
    assert (mixed.refine, mixed.generations) == ('none', 67)
    assert ga_config('paper', objective='fuel', refine='continuous').generations == 30
    assert ga_config('fuel', generations=80).generations == 80
    assert paper.generations == 200
    assert parse_levels_mps('50, 100,400') == (0.05, 0.1, 0.4)
    for bad, match in (('fast', 'numbers'), ('-5', 'finite and > 0'), ('nan', 'finite'),
                       ('', 'at least one')):
        with pytest.raises(ValueError, match=match):
            parse_levels_mps(bad)
    for kw, match in (({'frame': 'lvlh'}, 'frame'), ({'objective': 'cheap'}, 'objective'),
                      ({'goal_tolerance': float('nan')}, 'goal_tolerance'),
                      ({'goal_tolerance': -1.0}, 'goal_tolerance')):
        with pytest.raises(ValueError, match=match):
            ga_config('fuel', **kw)
    with pytest.raises(ValueError, match='unknown profile'):
        ga_config('cheap')


# --------------------------------------------------------------------------- command line

@pytest.mark.parametrize('argv, sentence', [
    (['reproduce', '--dv-levels', '-5'], 'impulse levels must be finite and > 0 m/s, got -5'),
    (['reproduce', '--tolerance', 'nan'], 'goal_tolerance must be finite and > 0, got nan'),
    (['tradeoff', '--tolerances', '0.01', '0'], 'tolerances must be finite and > 0'),
    (['reproduce', '--orbits', 'sat9'], 'unknown orbit sat9'),
])
def test_planner_options_bad_input_is_one_sentence_exit_2(argv, sentence, capsys):
    from orbit_autonomy.cli import main
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err == f'orbit_autonomy {argv[0]}: {sentence}' or sentence in err
    assert '\n' not in err and 'Traceback' not in err


def test_reproduce_and_tradeoff_print_dv_beside_the_reference(capsys, tmp_path):
    import json
    from orbit_autonomy.cli import main
    assert main(['reproduce', '--seeds', '1', '--orbits', 'sat2', '--goals', 'sma_circular',
                 '--profile', 'fuel', '--generations', '30', '--json']) == 0
    out = json.loads(capsys.readouterr().out)
    run = out['runs'][0]
    assert out['settings']['frame'] == 'vnb' and out['settings']['objective'] == 'fuel'
    assert run['dv_ratio'] == pytest.approx(run['dv_used_kms'] / run['dv_ref_kms'])
    assert out['summary']['runs'] == 1
    assert main(['tradeoff', '--orbits', 'sat2', '--tolerances', '0.05', '--generations', '20',
                 '--out', str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert 'sat2' in text and (tmp_path / 'tradeoff.png').stat().st_size > 10_000


def test_sparse_random_genes_for_the_fuel_objective():
    """idle_prob: that share of random genes is idle, the rest uniform over the impulses."""
    rng = np.random.default_rng(7)
    g = random_genes((400, 30), rng, 73, 0.9)
    assert abs(np.mean(g == 0) - 0.9) < 0.005             # 12000 draws: sd 0.0017
    burns = g[g > 0]
    counts = np.bincount(burns, minlength=73)[1:]
    assert counts.min() > 0 and burns.max() == 72
    # Mating keeps agreeing genes; the disagreeing ones are redrawn sparse.
    m = np.zeros((2000, 30), dtype=np.int8)
    f = m.copy()
    f[:, 15:] = 5
    child = mate(m, f, 0.0, rng, 73, 0.9)
    assert np.all(child[:, :15] == 0)
    assert abs(np.mean(child[:, 15:] == 0) - 0.9) < 0.01


# --------------------------------------------------------------------------- issue #21

@pytest.mark.parametrize('levels', [(0.4, 0.05), (0.05, 0.4), (0.2, 0.05, 0.1)])
def test_transfer_moves_make_a_burn_cheaper_whatever_order_the_levels_come_in(levels):
    """dv_levels_mps:=[400, 50] must not make the "cheaper" transfer moves dearer: the burn
    a move makes cheaper becomes idle or a smaller impulse in its own direction."""
    enc = PlanEncoding('vnb', levels, 'diagonal')
    mags = enc.magnitudes_kms
    for lv in levels:
        plan = np.zeros(6, dtype=np.int8)
        plan[2] = enc.gene(enc.levels_kms.index(lv), 3)
        rows = transfer_neighbours(plan, enc)
        smaller = sum(x < lv for x in levels)
        assert rows.shape[0] == transfer_count(plan, enc) == \
            (1 + smaller) * 5 * (enc.n_values - 1)
        assert np.all(mags[rows[:, 2]] < lv), (lv, sorted(set(mags[rows[:, 2]])))
        assert set(enc.direction(rows[:, 2][rows[:, 2] > 0])) <= {3}
    assert enc.levels_kms == tuple(sorted(levels))
    assert GAConfig(dv_levels_kms=levels).dv_levels_kms == tuple(sorted(levels))


def test_the_lexicographic_order_never_lets_the_fitness_buy_dv():
    """Within the tolerance Δv comes first, exactly: a plan 5 m/s dearer is never better,
    however much nearer the goal (the old dv + 1·fitness let 0.009 of fitness buy 9 m/s)."""
    ev = PlanEvaluator(*DEFAULT_SPACECRAFT[0].state_km(), PRESETS['polar_circular'],
                          GAConfig(objective='fuel', goal_tolerance=0.01,
                                      dv_levels_kms=(0.005,)))
    fit = np.array([0.009, 0.0, 0.004])
    dv = np.array([0.010, 0.015, 0.010 + 1e-16])    # the third: the first's Δv, rounded
    _, lex = ev.scores(fit, dv)
    assert lex_best(lex, fit) == 2                 # least Δv; of those, nearest the goal
    assert not lex_better(lex[1], fit[1], lex[0], fit[0])
    assert lex_better(lex[0], fit[0], lex[1], fit[1])
    assert lex_better(lex[2], fit[2], lex[0], fit[0], min_gain=1e-4)
    assert not lex_better(lex[0], fit[0], lex[2], fit[2])


@pytest.mark.parametrize('backend', BACKENDS)
def test_polish_keeps_the_least_dv_plan_when_a_burn_would_near_the_goal(backend):
    """A goal whose fitness falls 0.06 per 5 m/s burn, every plan within the tolerance: the
    idle plan (0 m/s) is the lexicographic optimum and the polish must not leave it."""
    goal = Goal('steep', {'a_km': 15000.0, 'e': 0.0}, {'a_km': 100.0})
    cfg = GAConfig(n_slots=6, objective='fuel', goal_tolerance=100.0,
                      dv_levels_kms=(0.005,), frame='vnb')
    ev = PlanEvaluator(*DEFAULT_SPACECRAFT[0].state_km(), goal, cfg, backend=backend)
    idle = np.zeros(6, dtype=np.int8)
    one_burn = idle.copy()
    one_burn[0] = 1                                   # +V, 5 m/s: a rises ~9 km
    out = ev.evaluate(np.stack([idle, one_burn]))
    assert out.fitness[0] - out.fitness[1] > 0.05     # the burn buys fitness ...
    plan, lex, fit, _ = polish(ev, idle, float(out.lex[0]), 10, rng=np.random.default_rng(0))
    assert plan.tolist() == idle.tolist() and lex == 0.0   # ... but never Δv
    assert fit == out.fitness[0]


@NO_JIT
def test_compiled_and_numpy_lexicographic_scores_are_the_dv_within_the_tolerance():
    """Every feasible plan within a wide tolerance: the lexicographic score is its Δv alone,
    to the bit, in both backends (the tie-break is the fitness, a second key)."""
    cfg = GAConfig(objective='fuel', goal_tolerance=100.0, frame='vnb', n_slots=12,
                      dv_levels_kms=(0.005, 0.05), directions='diagonal')
    r0, v0 = DEFAULT_SPACECRAFT[1].state_km()
    genes = random_population(300, 12, np.random.default_rng(5), cfg.n_values, 0.7)
    ref, jit = (PlanEvaluator(r0, v0, PRESETS['polar_circular'], cfg, backend=b)
                .evaluate(genes) for b in ('numpy', 'numba'))
    ok = ref.feasible
    assert jit.feasible.tolist() == ok.tolist() and ok.sum() > 200
    assert ref.lex[ok].tolist() == ref.dv_kms[ok].tolist()
    assert jit.lex.tolist() == ref.lex.tolist()
