"""Timelines (issue #20): phases parsed and refused, scored at their deadline states, flown
in the closed loop with a result per phase, and the textbook reference of the sequence."""
from dataclasses import replace

import numpy as np
import pytest

from orbit_autonomy.campaign.args import planner_timelines
from orbit_planner.onboard.cycle import OnboardCycle
from orbit_planner.types import CycleConfig, Level, SlotGrid
from orbit_planner.onboard.closed_loop import fly_closed_loop
from orbit_planner.flight.thrust import engine_of
from orbit_planner.search.evaluator import PlanEvaluator
from orbit_planner.search.ga import run_ga
from orbit_planner.types import GAConfig
from orbit_planner.node.params import PLANNER_PARAMS, settings_from
from orbit_planner.search.phase_scoring import phase_fitness
from orbit_planner.search.profiles import ga_config
from orbit_planner.refine.problem import RefineProblem, plan_states
from orbit_planner.onboard.timeline import Phase, Timeline, parse_timeline
from orbit_sim.goals import dv_reference_timeline_kms, ideal_end_elements
from orbit_sim.dynamics import elements_from_state
from orbit_sim.goals import PRESETS, Goal, dv_reference_kms, fitness
from orbit_sim.mission import MissionSim
from orbit_sim.scenario import DEFAULT_SPACECRAFT
from orbit_sim.spacecraft import Propulsion

SMA, POLAR = PRESETS['sma_circular'], PRESETS['polar_circular']
SPEC = 'sma_circular@15, polar_circular@30'


# --------------------------------------------------------------------------- the spec

def test_a_spec_parses_to_phases_and_plans_on_the_phases_left():
    tl = parse_timeline(' sma_circular @15,polar_circular@ 30', n_slots=30)
    assert [(p.goal, p.deadline_slot) for p in tl.phases] == [(SMA, 15), (POLAR, 30)]
    assert tl.describe() == SPEC
    # Slot 0: phase 1 due 15 slots on, the end goal last; from slot 15 on, the end goal alone.
    assert tl.plan_phases(0, 30) == (POLAR, ((SMA, 15),))
    assert tl.plan_phases(10, 30) == (POLAR, ((SMA, 5),))
    assert tl.plan_phases(15, 30) == (POLAR, ())
    assert tl.current(14).goal == SMA and tl.current(15).goal == POLAR
    # One goal is the one-phase timeline: it plans as the goal did.
    assert Timeline.single(POLAR, 30).plan_phases(0, 30) == (POLAR, ())
    # A last deadline before the end: its goal stays the goal to the end of the horizon.
    assert parse_timeline('sma_circular@10, polar_circular@20').plan_phases(0, 30) == \
        (POLAR, ((SMA, 10), (POLAR, 20)))


@pytest.mark.parametrize('spec, words', [
    ('sma_circular@15, polar_circular@10', 'must increase'),
    ('sma_circular@15, polar_circular@15', 'must increase'),
    ('sma_circular@0', 'must increase'),
    ('no_such_goal@3', "unknown goal 'no_such_goal'"),
    ('sma_circular@31', 'beyond the mission\'s n_slots 30'),
    ('sma_circular 15', 'is not goal@slot'),
    ('', 'is not goal@slot'),
])
def test_a_bad_spec_is_one_sentence(spec, words):
    with pytest.raises(ValueError, match=words) as info:
        parse_timeline(spec, n_slots=30)
    assert '\n' not in str(info.value)


def test_the_planner_parameter_builds_the_timeline_or_refuses_it():
    values = {s.name: s.default for s in PLANNER_PARAMS}
    assert settings_from(values).timeline is None               # '' = the goal alone
    tl = settings_from({**values, 'timeline': SPEC}).timeline
    assert tl == parse_timeline(SPEC)
    custom = settings_from({**values, 'timeline': 'custom@5, polar_circular@9',
                            'target_a_km': 20000.0}).timeline
    assert custom.phases[0].goal.targets == {'a_km': 20000.0}
    for bad, words in (('polar_circular@9, sma_circular@4', 'must increase'),
                       ('sma_circular@40', 'beyond'), ('nope@3', 'unknown goal')):
        with pytest.raises(ValueError, match=words):
            settings_from({**values, 'timeline': bad, 'n_slots': 30})
    with pytest.raises(ValueError, match='constellation'):
        settings_from({**values, 'timeline': SPEC, 'goal': 'constellation'})


def test_a_scenario_file_gives_timelines_for_all_and_for_one(tmp_path):
    f = tmp_path / 's.yaml'
    f.write_text('/**/orbit_planner:\n  ros__parameters: {timeline: "sma_circular@3"}\n'
                 '/sat2/orbit_planner:\n  ros__parameters: {timeline: "polar_circular@4"}\n'
                 '/sat3/orbit_planner:\n  ros__parameters: {timeline: ""}\n'
                 '/sat4/orbit_planner:\n  ros__parameters: {propellant_kg: 10.0}\n')
    assert planner_timelines(str(f), ['sat1', 'sat2', 'sat3', 'sat4']) == {
        'sat1': 'sma_circular@3', 'sat2': 'polar_circular@4', 'sat4': 'sma_circular@3'}


# --------------------------------------------------------------------------- the reference

def test_the_reference_of_a_sequence_adds_each_change_from_the_last_ideal_orbit():
    sc = DEFAULT_SPACECRAFT[0]                      # a 10000 km, e 0.12, i 70° orbit
    r, v = sc.state_km()
    one = dv_reference_kms(SMA, r, v)
    assert dv_reference_timeline_kms([SMA], r, v) == one
    end = ideal_end_elements(SMA, elements_from_state(r, v))
    assert end.a_km[0] == 15000.0 and end.e[0] == 0.0
    assert end.i_rad[0] == pytest.approx(np.radians(70.0))
    # Then a 20° plane change on a 15000 km circle: 2 v sin(10°) (Curtis §6.9).
    turn = 2 * np.sqrt(398600.4418 / 15000.0) * np.sin(np.radians(10.0))
    assert dv_reference_timeline_kms([SMA, POLAR], r, v) == pytest.approx(one + turn, rel=1e-9)
    # polar_circular circularises at the apoapsis: its ideal end is there.
    end = ideal_end_elements(POLAR, elements_from_state(r, v))
    assert end.a_km[0] == pytest.approx(10000.0 * 1.12) and end.i_rad[0] == np.pi / 2


def test_a_phasing_phase_after_an_element_phase_counts_the_drift_before_it():
    """On a polar 7000 km circle, [polar_circular@10, be at u*@30] where u* is where the
    spacecraft drifts to by slot 30 with no burn: the sequence needs nothing (it needed
    74 m/s when the ideal end orbit kept the initial ν and dropped the drift to slot 10),
    and 10° beyond u* costs the phasing orbit over the 20 slots left."""
    from orbit_sim.dynamics import state_from_elements
    from orbit_sim.goals import phasing_dv_kms
    mu, a = 398600.4418, 7000.0
    r, v = state_from_elements(a, 0.0, np.pi / 2, 0.3, 0.0, 0.2)
    n = np.sqrt(mu / a**3)
    drift_u = 0.2 + n * 30 * 1200.0
    for extra_deg, want in ((0.0, 0.0), (10.0, None)):
        u_goal = Goal('u', {'u_deg': np.degrees(drift_u) + extra_deg})
        got = dv_reference_timeline_kms([POLAR, u_goal], r, v,
                                        deadlines_s=[10 * 1200.0, 30 * 1200.0])
        if want is None:
            at10 = elements_from_state(*state_from_elements(a, 0.0, np.pi / 2, 0.3, 0.0,
                                                            0.2 + n * 12000.0))
            want = float(phasing_dv_kms(at10, np.radians(np.degrees(drift_u) + extra_deg),
                                        a, 20 * 1200.0))
            assert want > 0.01
        assert got == pytest.approx(want, abs=1e-9)


def test_a_time_dependent_last_phase_must_be_due_at_the_end():

    u_goal = Goal('u', {'u_deg': 10.0})
    with pytest.raises(ValueError, match='must be due at n_slots 30'):
        Timeline((Phase(POLAR, 10), Phase(u_goal, 20))).check_slots(30)
    Timeline((Phase(u_goal, 20), Phase(POLAR, 30))).check_slots(30)
    Timeline((Phase(POLAR, 10), Phase(u_goal, 30))).check_slots(30)


# --------------------------------------------------------------------------- the scores

CFG = GAConfig(n_slots=12, slot_s=1200.0, frame='vnb', dv_levels_kms=(0.1, 0.4),
               directions='diagonal', objective='fuel', idle_prob=0.8)


def _evaluators():
    r, v = DEFAULT_SPACECRAFT[1].state_km()
    return (PlanEvaluator(r, v, POLAR, CFG, phases=((SMA, 5),)),
            PlanEvaluator(r, v, POLAR, CFG), PlanEvaluator(r, v, SMA, CFG))


def test_each_phase_is_scored_at_its_deadline_state_and_dv_is_counted_once():
    timed, end_only, sma_only = _evaluators()
    plans = np.random.default_rng(3).integers(0, CFG.n_values, (40, CFG.n_slots), dtype=np.int8)
    plans[:, 5:] = np.where(plans[:, 5:] % 3 == 0, plans[:, 5:], 0)
    out, ref = timed.evaluate(plans), end_only.evaluate(plans)
    per = phase_fitness(timed, plans)
    for j in range(plans.shape[0]):
        rr, vv = timed.trajectory(plans[j])
        at5 = float(fitness(SMA, elements_from_state(rr[5], vv[5])))
        assert per[0][j] == pytest.approx(at5, rel=1e-9, abs=1e-12)
    ok = out.feasible
    assert np.array_equal(ok, ref.feasible)
    assert np.allclose(out.fitness[ok], np.maximum(per[0], per[1])[ok], rtol=1e-12)
    assert np.array_equal(out.dv_kms, ref.dv_kms)                 # the whole plan's, once
    both = ok & (per[0] <= CFG.goal_tolerance) & (per[1] <= CFG.goal_tolerance)
    assert np.array_equal(out.lex[both], out.dv_kms[both])
    assert np.all(out.lex[ok & ~both] > 999.0)
    # The timeline's scale is the sequence's textbook Δv.
    assert timed.dv_ref_kms == pytest.approx(dv_reference_timeline_kms(
        [SMA, POLAR], timed.r0, timed.v0), rel=1e-12)


def test_a_plan_that_only_meets_the_end_goal_loses_to_one_that_meets_both():
    """The end goal's cheapest plan skips phase 1: the timeline ranks it behind its own plan,
    which meets both phases (tolerance on every phase first, then Δv)."""
    cfg = ga_config('fuel', refine='none')
    r, v = DEFAULT_SPACECRAFT[1].state_km()
    timed = PlanEvaluator(r, v, POLAR, cfg, phases=((SMA, 15),))
    end_only = PlanEvaluator(r, v, POLAR, cfg)
    p_end = run_ga(end_only, np.random.default_rng(1)).plan
    p_tl = run_ga(timed, np.random.default_rng(1)).plan
    tol = cfg.goal_tolerance
    per_end, per_tl = (phase_fitness(timed, p[None]) for p in (p_end, p_tl))
    assert per_end[1][0] <= tol < per_end[0][0]            # the end goal only
    assert per_tl[0][0] <= tol and per_tl[1][0] <= tol     # both phases
    both = timed.evaluate(np.stack([p_end, p_tl]))
    assert both.lex[0] > 999.0 and both.lex[1] == both.dv_kms[1] < 10.0
    assert end_only.evaluate(p_end[None]).lex[0] < 10.0


def test_the_refinement_checks_every_phase():
    timed, _, _ = _evaluators()
    plan = np.zeros(CFG.n_slots, dtype=np.int8)
    plan[[1, 7]] = [3, 5]
    problem = RefineProblem.from_evaluator(timed)
    single = RefineProblem.from_evaluator(_evaluators()[1])
    dv = timed.impulses_kms(plan[None])[0]
    fit, ok, total = problem.check(dv)
    r, v = plan_states(problem, dv)
    at5 = float(fitness(SMA, elements_from_state(r[5], v[5])))
    end = single.check(dv)[0]
    assert fit == pytest.approx(max(at5, end), rel=1e-9) and total == single.check(dv)[2]
    assert problem.n_terms == 4 and len(problem.groups) == 2 and single.n_terms == 2
    # An end goal the start already meets (i = 75°): the idle plan's fitness is phase 1's.
    here = RefineProblem(timed.r0, timed.v0, Goal('here', {'i_deg': 75.0}), n_slots=12,
                         slot_s=1200.0, mu=398600.4418, goal_tolerance=0.01, rp_min_km=6578.0,
                         phases=((SMA, 5),))
    idle = here.check(np.zeros((12, 3)))[0]
    start = float(fitness(SMA, elements_from_state(timed.r0, timed.v0)))
    assert idle == pytest.approx(start, rel=1e-9) and start > 0.3
    slots = np.array([1, 7])
    terms = problem.timeline_terms(slots, dv[slots][None], *problem.fly(slots, dv[slots][None])[:2])
    assert np.abs(terms[0, :2]).sum() == pytest.approx(at5, rel=1e-9)


# --------------------------------------------------------------------------- the closed loop

def _fleet(name, propellant_kg):
    sc = next(s for s in DEFAULT_SPACECRAFT if s.name == name)
    return replace(sc, propulsion=Propulsion(150.0, propellant_kg, 310.0, 400.0))


def _fly(sc, cycle_for, n_slots=30):
    sim = MissionSim([sc], slot_s=1200.0, n_slots=n_slots)
    grid = SlotGrid(0.0, 1200.0, n_slots)
    ga = replace(ga_config('fuel', refine='none'),
                 dv_budget_kms=sc.propulsion.dv_capacity_kms(), engine=engine_of(sc.propulsion))
    cyc = cycle_for(ga, grid)
    res = fly_closed_loop(sim, {sc.name: cyc}, state_period_s=1200.0)
    return sim, cyc, res.reports[sc.name]


def test_the_timeline_meets_each_phase_at_its_deadline_within_the_reference():
    """sat2 with a tank for both changes: each phase met at its deadline's true state, Δv
    within 1.3x the sequence's textbook Δv. Measured (GA alone, two-body, 400 N, slot 0
    idle: a finite burn there would ignite before the start): 0.0081 and 0.0075 (0.0034
    for phase 1 when slot 0 could burn), against dv_ref 2.00 km/s. Phase 1 is asserted
    below 0.0095: the loop is deterministic here, but another machine's last bits can turn
    a near tie among the GA's plans."""
    sc = _fleet('sat2', 600.0)
    tl = parse_timeline(SPEC, n_slots=30)
    sim, cyc, reports = _fly(sc, lambda ga, grid: OnboardCycle(
        SMA, ga, grid, CycleConfig(), timeline=tl))
    res = cyc.phase_results
    assert [(p['goal'], p['deadline_slot'], p['met']) for p in res] == [
        ('sma_circular', 15, True), ('polar_circular', 30, True)]
    assert res[0]['fitness'] <= 0.0095 and res[1]['fitness'] <= 0.01     # 0.0081, 0.0075
    phase_reports = [r for r in reports if 'phase_index' in r.values]
    assert [(r.slot, r.level) for r in phase_reports] == [(15, Level.OK), (30, Level.OK)]
    # The phase's fitness is that of the true state at its deadline (the sim's at the end).
    assert res[1]['fitness'] == pytest.approx(float(fitness(POLAR, sim.elements('sat2'))),
                                              rel=1e-12)
    ref = dv_reference_timeline_kms([SMA, POLAR], *sc.state_km())
    assert ref == pytest.approx(2.004, abs=1e-3)
    assert sim.craft['sat2'].dv_total_kms <= 1.3 * ref


def test_a_missed_phase_is_an_error_with_its_numbers_and_the_mission_goes_on():
    """polar_circular by slot 1 is out of one slot's burn (1.4 km/s textbook, 400 N): an
    ERROR at slot 1; the next phase is planned and reported at the end."""
    sc = _fleet('sat2', 400.0)
    tl = parse_timeline('polar_circular@1, sma_circular@12', n_slots=12)
    _, cyc, reports = _fly(sc, lambda ga, grid: OnboardCycle(
        POLAR, ga, grid, CycleConfig(), timeline=tl), n_slots=12)
    first, second = [r for r in reports if 'phase_index' in r.values]
    assert first.slot == 1 and first.level == Level.ERROR and not first.values['phase_met']
    assert 'missed' in first.message and f'{first.values["phase_fitness"]:.4g}' in first.message
    assert first.values['phase_fitness'] > 0.1
    assert second.slot == 12 and second.values['phase_goal'] == 'sma_circular'
    assert second.level == Level.OK and cyc.phase_results[1]['met']


def test_a_goal_set_replaces_the_rest_of_the_timeline():
    grid = SlotGrid(0.0, 1200.0, 30)
    cyc = OnboardCycle(SMA, CFG, grid, timeline=parse_timeline(SPEC))
    assert cyc.goal == SMA and cyc.report_phases
    cyc.retarget(PRESETS['raan_circular'])
    assert cyc._take_pending()
    assert cyc.timeline == Timeline.single(PRESETS['raan_circular'], 30)
    cyc.retarget(timeline=parse_timeline('sma_circular@20'))
    assert cyc._take_pending() and cyc.timeline.phases[0].deadline_slot == 20
    with pytest.raises(ValueError, match='beyond'):
        cyc.retarget(timeline=parse_timeline('sma_circular@31'))
    # Without a timeline nothing is reported per phase (today's cycle).
    plain = OnboardCycle(SMA, CFG, grid)
    assert not plain.report_phases and list(plain.phase_reports(30, *DEFAULT_SPACECRAFT[0]
                                                                .state_km())) == []
