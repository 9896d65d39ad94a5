"""The burns nobody corrects: the last two slots' burns are sized for the engine's execution
errors (orbit_planner.refine.uncorrected_burns, used by orbit_planner.refine.search.refine_evaluated_plan),
and a kept refined plan is replanned halfway into its margin (keep_tolerance)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from orbit_planner.onboard.cycle import OnboardCycle
from orbit_planner.types import CycleConfig, SlotGrid
from orbit_planner.search.evaluator import PlanEvaluator
from orbit_planner.node.params import PLANNER_PARAMS, settings_from
from orbit_planner.search.profiles import ga_config
from orbit_planner.refine.problem import RefineProblem, plan_states
from orbit_planner.refine.search import refine_evaluated_plan
from orbit_planner.refine.solve import RefineSettings, accept_tolerance
from orbit_planner.refine.uncorrected_burns import (FINAL_BURN_SIGMAS, cut_to_caps,
                                             exec_error_sigma, keep_tolerance,
                                             uncorrected_burn_caps_kms, within_caps)
from orbit_sim.dynamics import MU_EARTH_KM3_S2 as MU
from orbit_sim.goals import Goal
from orbit_sim.parameters import check

R_KM = 7000.0
V_KMS = math.sqrt(MU / R_KM)
HALF_PERIOD_S = math.pi * math.sqrt(R_KM ** 3 / MU)
TILT = Goal('tilt', {'i_deg': 64.0, 'e': 0.0})
SIGMA = exec_error_sigma(0.02, 1.0)            # the campaign's 2 % and 1°: 0.0266
ROOM = 0.0075                                  # refine_margin 0.75 of the tolerance 0.01


def _start():
    """Circular at 7000 km, i = 60°, at the ascending node; a slot every half period, so
    every slot is at a node and the 4° tilt costs the same at each."""
    i = math.radians(60.0)
    return np.array([R_KM, 0.0, 0.0]), V_KMS * np.array([0.0, math.cos(i), math.sin(i)])


def _tilt_at(p: RefineProblem, slot: int) -> np.ndarray:
    """The textbook 4° tilt as one burn at ``slot`` (the rotation of v about r)."""
    r, v = plan_states(p, np.zeros((p.n_slots, 3)))
    dv = np.zeros((p.n_slots, 3))
    for sign in (1.0, -1.0):
        ang = sign * math.radians(4.0)
        rh = r[slot] / np.linalg.norm(r[slot])
        dv[slot] = v[slot] * (math.cos(ang) - 1.0) + np.cross(rh, v[slot]) * math.sin(ang)
        if p.check(dv)[0] < 1e-6:
            return dv
    raise AssertionError('no tilt reaches the goal')


def _problem(n_slots: int = 4) -> RefineProblem:
    r0, v0 = _start()
    return RefineProblem(r0, v0, TILT, n_slots=n_slots, slot_s=HALF_PERIOD_S, mu=MU,
                         goal_tolerance=0.01, rp_min_km=6578.137)


def test_the_cap_bounds_the_fitness_rise_of_a_two_sigma_error_in_any_direction():
    """4000 random error directions of size 2σ|Δv| on the final burn: the largest rise is
    within the bound the cap is set from (room/√2 at the cap, scaled to the burn), and not
    far below it (measured 0.73 of it; a bound from one axis's rise alone, without the root
    sum square, is below the largest rise)."""
    p = _problem()
    dv = _tilt_at(p, 3)
    caps = uncorrected_burn_caps_kms(p, dv, SIGMA, ROOM)
    assert caps.shape == (2,) and np.all(np.isfinite(caps))
    size = float(np.linalg.norm(dv[3]))                      # 0.263 km/s
    bound = ROOM / math.sqrt(2.0) * size / caps[1]
    u = np.random.default_rng(0).normal(size=(4000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    f0 = p.check(dv)[0]
    rises = []
    for d in FINAL_BURN_SIGMAS * SIGMA * size * u:
        probe = dv.copy()
        probe[3] += d
        rises.append(p.check(probe)[0] - f0)
    assert max(rises) <= bound
    assert max(rises) == pytest.approx(0.73 * bound, rel=0.1)
    # The cap itself: measured 247 m/s at the final node (the tilt there is 263 m/s).
    assert caps[1] == pytest.approx(0.247, rel=0.02)


def test_no_errors_no_caps_and_the_cap_shrinks_with_the_error():
    p = _problem()
    dv = _tilt_at(p, 3)
    assert np.all(np.isinf(uncorrected_burn_caps_kms(p, dv, 0.0, ROOM)))
    one = uncorrected_burn_caps_kms(p, dv, SIGMA, ROOM)
    two = uncorrected_burn_caps_kms(p, dv, 2.0 * SIGMA, ROOM)
    np.testing.assert_allclose(two, one / 2.0, rtol=0.05)     # linear in σ, to the kink of e
    assert uncorrected_burn_caps_kms(_problem(1), _tilt_at(_problem(1), 0), SIGMA,
                                     ROOM).shape == (1,)       # a one-slot horizon: one cap


def _evaluator(exec_error: tuple[float, float]) -> PlanEvaluator:
    r0, v0 = _start()
    cfg = ga_config('fuel', n_slots=4, slot_s=HALF_PERIOD_S, refine_margin=0.75,
                    exec_error_magnitude=exec_error[0], exec_error_pointing_deg=exec_error[1])
    return PlanEvaluator(r0, v0, TILT, cfg, backend='numpy')


def _genes_for(ev: PlanEvaluator, slot: int, dv_kms: np.ndarray) -> np.ndarray:
    """The GA plan whose one burn at ``slot`` is closest to ``dv_kms``."""
    best, best_miss = None, math.inf
    for g in range(1, ev.config.n_values):
        genes = np.zeros(ev.config.n_slots, np.int8)
        genes[slot] = g
        miss = np.linalg.norm(ev.impulses_kms(genes[None])[0][slot] - dv_kms)
        if miss < best_miss:
            best, best_miss = genes, miss
    return best


def test_the_refinement_moves_a_burn_out_of_the_uncorrected_slots_at_no_cost():
    """The GA's tilt at the final node: without errors the refinement keeps most of it there
    (400 of 508 m/s); with 2 % and 1° it moves the excess to a node whose errors are measured
    and corrected (each node costs the same here: Δv within 0.5 %, measured 0.1 %), and the
    last two slots' burns are within their caps (measured 241/248 m/s)."""
    plain, robust = _evaluator((0.0, 0.0)), _evaluator((0.02, 1.0))
    genes = _genes_for(plain, 3, _tilt_at(_problem(), 3)[3])
    a = refine_evaluated_plan(plain, genes, settings=RefineSettings(time_limit_s=30.0))
    b = refine_evaluated_plan(robust, genes, settings=RefineSettings(time_limit_s=30.0))
    ma, mb = np.linalg.norm(a.dv_kms, axis=1), np.linalg.norm(b.dv_kms, axis=1)
    caps = uncorrected_burn_caps_kms(RefineProblem.from_evaluator(robust), a.dv_kms, SIGMA,
                                     0.75 * 0.01)             # at the least-Δv plan
    accept = accept_tolerance(RefineProblem.from_evaluator(robust),
                              RefineSettings(tol_margin=0.75))
    assert a.improved and b.improved and b.feasible and b.fitness <= accept
    assert ma[3] > caps[1]                                    # the bound binds
    assert np.all(mb[2:] <= caps * (1 + 1e-9))
    assert b.dv_total_kms == pytest.approx(a.dv_total_kms, rel=0.005)
    assert 'the last slots' in b.message and 'the last slots' not in a.message


def test_when_no_plan_within_the_caps_verifies_the_least_dv_plan_is_flown_and_said():
    """Five SLSQP iterations a solve: the least-Δv plan (the whole 509 m/s tilt at the final
    node) verifies, the capped solve does not; that plan is flown, within the tolerance, and
    the message says the caps were not met and that a solve stopped at its limit."""
    robust = _evaluator((0.02, 1.0))
    genes = _genes_for(robust, 3, _tilt_at(_problem(), 3)[3])
    out = refine_evaluated_plan(robust, genes, settings=RefineSettings(max_iter=5))
    mags = np.linalg.norm(out.dv_kms, axis=1)
    assert out.improved and out.feasible and out.fitness <= 0.0026 and out.limited
    assert mags[3] > 0.3 and 'verified (a capped solve stopped at its limit): flying the ' \
        'least-Δv plan' in out.message


@pytest.mark.parametrize('second', ['cut', 'none'])
def test_when_the_first_capped_guess_fails_the_gas_plan_cut_to_the_caps_is_tried(
        second, monkeypatch):
    """The capped solve from the least-Δv plan with its excess moved (``within_caps``) can
    fail (in the campaign it did, and a plan over its caps flew to 0.013); then it is solved
    again from the GA's plan treated the same way. Here the first guess is made hopeless (one
    small burn at the last slot, whose cap cannot turn the plane): the second verifies within
    the caps. A second guess of None (a GA plan within its caps is solved from as it is) is
    solved once; here that plan's one burn sits at a capped slot, so nothing within the caps
    verifies and the least-Δv plan is flown, said so."""
    import orbit_planner.refine.search as refine
    robust = _evaluator((0.02, 1.0))
    genes = _genes_for(robust, 3, _tilt_at(_problem(), 3)[3])
    tries = []
    real = refine.within_caps

    def first_hopeless(p, plan, caps):
        tries.append(caps)
        if len(tries) == 1:               # one small burn at the last, capped slot only
            hopeless = np.zeros_like(plan)
            hopeless[-1, 0] = 1e-3
            return hopeless
        return real(p, plan, caps) if second == 'cut' else None
    monkeypatch.setattr(refine, 'within_caps', first_hopeless)
    out = refine_evaluated_plan(robust, genes, settings=RefineSettings(time_limit_s=30.0))
    caps = tries[0]
    mags = np.linalg.norm(out.dv_kms, axis=1)
    assert len(tries) == 2 and out.improved and out.feasible and out.fitness <= 0.01
    if second == 'none':
        assert mags[3] > caps[1] and 'flying the least-Δv plan' in out.message
        return
    assert np.all(mags[2:] <= caps * (1 + 1e-9)) and mags[3] > 0.5 * caps[1]
    assert 'the last slots' in out.message and 'flying the least' not in out.message


def test_the_first_capped_guess_keeps_the_moved_burn_within_its_slot_bound():
    """``within_caps`` moves the Δv cut from the last burns to the primer's peak, but never
    beyond that slot's bound (an 1778 m/s guess at a 1000 m/s slot failed its solve in the
    campaign); ``cut_to_caps`` cuts only the burns over their caps."""
    p = _problem()
    plan = _tilt_at(p, 3) * 1.0
    p.max_dv_kms[:2] = 0.1                         # the earlier slots take at most 100 m/s
    caps = np.array([0.05, 0.05])
    guess = within_caps(p, plan, caps)
    mags = np.linalg.norm(guess, axis=1)
    assert mags[3] == pytest.approx(0.999 * 0.05)
    assert 0.0999 * 0.99 < mags[:2].max() <= 0.0999 + 1e-12
    assert cut_to_caps(plan, np.array([np.inf, 1.0])).tolist() == plan.tolist()
    cut = cut_to_caps(plan, np.array([0.0, 0.2]))
    assert np.linalg.norm(cut[3]) == pytest.approx(0.999 * 0.2)
    assert cut[:3].tolist() == plan[:3].tolist() and plan[3].tolist() != cut[3].tolist()


def test_without_a_margin_there_is_no_room_and_no_bound():
    """refine_margin 0 (a library caller's GAConfig default) leaves no room for the errors:
    the last burns are not bounded (bounding them into 1e-4 of the tolerance would forbid
    them: 0.03 m/s)."""
    r0, v0 = _start()
    cfg = ga_config('fuel', n_slots=4, slot_s=HALF_PERIOD_S, exec_error_magnitude=0.02,
                    exec_error_pointing_deg=1.0)
    ev = PlanEvaluator(r0, v0, TILT, cfg, backend='numpy')
    out = refine_evaluated_plan(ev, _genes_for(ev, 3, _tilt_at(_problem(), 3)[3]))
    assert out.improved and 'the last slots' not in out.message
    assert np.linalg.norm(out.dv_kms[3]) > 0.3


def test_a_kept_refined_plan_is_replanned_halfway_into_its_margin():
    """A refined plan aimed at tol·(1 − m) is kept while its prediction is within
    tol·(1 − m/2) and replanned above (the old rule kept it up to the tolerance: in the
    campaign plans predicted at 0.005-0.0099 were flown, and their last burns' errors took
    them over). Here m = 0.5 (at the default 0.75 the GA's discrete plan of this small case
    is cheaper than any refined one and is kept unrefined)."""
    assert keep_tolerance(0.01, 0.75) == pytest.approx(0.00625)
    assert keep_tolerance(0.01, 0.0) == 0.01
    r0, v0 = _start()
    cycle = OnboardCycle(TILT, ga_config('fuel', n_slots=4, slot_s=HALF_PERIOD_S,
                                         pop_size=20, elite=4, generations=10),
                         SlotGrid(slot_s=HALF_PERIOD_S, n_slots=4),
                         CycleConfig(backend='numpy', refine_margin=0.5))
    list(cycle.handle_slot(0, r0, v0))
    assert cycle.plan_refined and cycle.plan_start == 1
    r1, v1 = cycle.predict(r0, v0, cycle.commanded[0])
    r2, v2 = cycle.predict(r1, v1, cycle.commanded[1])
    tail = cycle.plan_dv_kms[1:]

    def tilted(deg):           # the state at slot 2 with v turned about r (i changes)
        ang = math.radians(deg)
        rh = r2 / np.linalg.norm(r2)
        return v2 * math.cos(ang) + np.cross(rh, v2) * math.sin(ang)

    def predicted(v):
        return RefineProblem(r2, v, TILT, n_slots=2, slot_s=HALF_PERIOD_S, mu=MU,
                             goal_tolerance=0.01, rp_min_km=6578.137).check(tail)[0]

    turns = np.linspace(-0.6, 0.6, 121)
    fits = np.array([predicted(tilted(d)) for d in turns])
    between = turns[(fits > 0.0078) & (fits < 0.0095)]
    inside = turns[fits < 0.007]
    assert between.size and inside.size
    assert cycle.keep_plan(2, r2, tilted(between[0])) is None          # replanned
    kept = cycle.keep_plan(2, r2, tilted(inside[0]))
    assert kept is not None and kept[1].values['best_fitness'] < 0.007


def test_the_planner_parameters_reach_the_refinement_and_bad_values_are_one_sentence():
    values = {s.name: s.default for s in PLANNER_PARAMS}
    values.update(exec_error_magnitude=0.02, exec_error_pointing_deg=1.0)
    cfg = settings_from(values).ga_config
    assert (cfg.exec_error_magnitude, cfg.exec_error_pointing_deg) == (0.02, 1.0)
    with pytest.raises(ValueError, match=r'^exec_error_magnitude must be in \[0, 1\), not 1.0$'):
        ga_config('fuel', exec_error_magnitude=1.0)
    spec = next(s for s in PLANNER_PARAMS if s.name == 'exec_error_pointing_deg')
    assert check(spec, 95.0) is not None                      # refused by its descriptor
    assert spec.read_only                   # the engine's accuracy is hardware, as thrust_n


def test_campaign_planners_know_their_engines_errors():
    """The campaign gives each planner the truth's execution errors, as it gives the engine
    (the accuracy of a thruster is on its data sheet); without errors none are assumed."""
    from orbit_autonomy.campaign.config import CampaignConfig
    from orbit_autonomy.campaign.runs import _planner_ga
    from orbit_sim.scenario import DEFAULT_SPACECRAFT
    sc = DEFAULT_SPACECRAFT[0]
    cfg = CampaignConfig(runs=1, fleet=(sc,), exec_error_magnitude=0.03,
                         exec_error_pointing_deg=0.5)
    ga = _planner_ga(cfg, sc.propulsion)
    assert (ga.exec_error_magnitude, ga.exec_error_pointing_deg) == (0.03, 0.5)
    quiet = CampaignConfig(runs=1, fleet=(sc,), exec_error_magnitude=0.0,
                           exec_error_pointing_deg=0.0)
    ga = _planner_ga(quiet, sc.propulsion)
    assert (ga.exec_error_magnitude, ga.exec_error_pointing_deg) == (0.0, 0.0)
