"""The planner's ROS-free onboard cycle (orbit_planner/autonomy.py) and its closed loop."""
import math
from dataclasses import replace

import numpy as np
import pytest

from orbit_planner.onboard.cycle import OnboardCycle
from orbit_planner.types import Command, CycleConfig, Level, PlanOut, Report, SlotGrid
from orbit_planner.onboard.closed_loop import fly_closed_loop
from orbit_planner.search.evaluator import PlanEvaluator
from orbit_planner.types import GAConfig
from orbit_sim.goals import goal_from_name
from orbit_sim.dynamics import propagate_kepler
from orbit_sim.goals import fitness
from orbit_sim.execution import ExecutionError
from orbit_sim.mission import MissionSim
from orbit_sim.scenario import DEFAULT_SPACECRAFT, Spacecraft
from orbit_sim.spacecraft import Propulsion

GOAL = goal_from_name('polar_circular')


@pytest.fixture(autouse=True, scope='module')
def one_numba_thread():
    """One kernel thread, as a campaign worker runs: on a shared 2-core machine the
    parallel kernel's threads wait for each other and the loop runs 2-3x slower."""
    try:
        import numba
    except ImportError:
        yield
        return
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(before)
SMALL_GA = GAConfig(pop_size=24, elite=5, generations=40, polish_rounds=2)
GRID = SlotGrid()


def small_cycle(**kw) -> OnboardCycle:
    cfg = kw.pop('config', CycleConfig(replan_generations=6))
    return OnboardCycle(GOAL, kw.pop('ga', SMALL_GA), kw.pop('grid', GRID), cfg, **kw)


def fly(names=('sat2',), *, ga=SMALL_GA, config=CycleConfig(replan_generations=6),
        truth='two_body', exec_error=ExecutionError(), seed=0, tank_kg=2000.0):
    """The ROS-free loop; ``tank_kg`` of propellant each (the paper's encoding used here
    burns 5-6 km/s, more than the bundled tanks hold: these tests check the cycle)."""
    crafts = [replace(s, propulsion=Propulsion(s.propulsion.dry_mass_kg, tank_kg,
                                               s.propulsion.isp_s))
              for s in DEFAULT_SPACECRAFT if s.name in names]
    sim = MissionSim(crafts, truth_model=truth, execution_error=exec_error,
                     rng=np.random.default_rng(seed))
    cycles = {n: OnboardCycle(GOAL, ga, GRID, config) for n in sim.names}
    res = fly_closed_loop(sim, cycles, state_period_s=GRID.slot_s)
    return sim, cycles, res


def test_first_slot_plans_commands_it_then_commands_the_next_one_ahead():
    r, v = DEFAULT_SPACECRAFT[1].state_km()
    cyc = small_cycle()
    outs = list(cyc.handle_slot(0, r, v))
    kinds = [type(o).__name__ for o in outs]
    # plan 0.., command 0 at once, then its plan and report; the same for slot 1 (replan).
    assert kinds == ['Command', 'PlanOut', 'Report', 'Command', 'PlanOut', 'Report']
    cmd0, cmd1 = outs[0], outs[3]
    assert (cmd0.slot, cmd0.t_s, cmd1.slot, cmd1.t_s) == (0, 0.0, 1, 1200.0)
    # Slot 1 was planned from the state predicted with the commanded ECI vector of slot 0.
    plan1 = outs[4]
    r1, _ = propagate_kepler(r, v + cmd0.dv_kms, 1200.0)
    np.testing.assert_allclose(plan1.positions_km[0], r1, rtol=0, atol=1e-9)
    # The command is the evaluator's impulse for that slot of the current plan.
    ev = PlanEvaluator(r1, propagate_kepler(r, v + cmd0.dv_kms, 1200.0)[1], GOAL,
                       replace(cyc.ga_config, n_slots=29))
    np.testing.assert_array_equal(plan1.dv_kms, ev.impulses_kms(cyc.plan[None])[0])
    np.testing.assert_array_equal(cmd1.dv_kms, plan1.dv_kms[0])
    assert plan1.dv_kms.shape == (29, 3) and outs[5].level == Level.OK


def test_an_infeasible_plan_is_never_commanded_flies_idle_and_replans_each_slot():
    # A minimum perigee above every reachable orbit: the GA can only return infeasible plans.
    ga = GAConfig(pop_size=12, elite=2, generations=4, polish_rounds=1,
                  min_perigee_alt_km=60000.0)
    sim, cycles, res = fly(ga=ga, config=CycleConfig(replan=False, replan_generations=1))
    cyc = cycles['sat2']
    assert len(res.commands['sat2']) == 30
    assert all(np.all(dv == 0.0) for dv in res.commands['sat2'].values())
    assert sim.craft['sat2'].dv_total_kms == 0.0 and sim.craft['sat2'].missed_slots == 0
    errors = [r for r in res.reports['sat2'] if r.level == Level.ERROR]
    # Planned again at every slot (even with replan off) with the full budget: 30 plans.
    assert len(errors) == len(cyc.history) == 30
    assert all(h['generations'] == 4 and not h['feasible'] for h in cyc.history)
    assert 'no feasible plan' in errors[0].message


def test_a_stale_slot_is_flown_idle_and_planning_starts_from_the_next():
    r, v = DEFAULT_SPACECRAFT[1].state_km()
    cyc = small_cycle(sim_now=lambda: 30.0, clock_holds=lambda: False)   # slot 0 was at 0 s
    outs = list(cyc.handle_slot(0, r, v))
    reports = [o for o in outs if isinstance(o, Report)]
    assert reports[0].level == Level.WARN and 'slot 0 passed' in reports[0].message
    assert np.all(cyc.commanded[0] == 0) and cyc.missed_slots == 1
    assert [c.slot for c in outs if isinstance(c, Command)] == [1]
    # The plan after a missed slot is a fresh full plan, reported as WARN.
    assert cyc.history[0]['slot'] == 1 and cyc.history[0]['generations'] == SMALL_GA.generations
    assert reports[-1].level == Level.WARN


def test_plan_deadline_stops_a_plan_early_and_reports_warn():
    r, v = DEFAULT_SPACECRAFT[1].state_km()
    ga = GAConfig(pop_size=24, elite=5, generations=100000, polish_rounds=0)
    cyc = small_cycle(ga=ga, config=CycleConfig(plan_deadline_s=0.3, replan=False))
    outs = list(cyc.handle_slot(0, r, v))
    h = cyc.history[0]
    # 100000 generations would take minutes; the deadline ends it (measured ~0.3 s).
    assert h['stopped_early'] and 1 <= h['generations'] < 100000 and h['wall_s'] < 3.0
    rep = next(o for o in outs if isinstance(o, Report))
    assert rep.level == Level.WARN and 'stopped early' in rep.message


def test_sim_time_margin_stops_only_when_the_clock_does_not_hold():
    r, v = DEFAULT_SPACECRAFT[1].state_km()
    now = [1200.0 - 100.0]               # inside the default 300 s margin before slot 1
    held = small_cycle(sim_now=lambda: now[0], clock_holds=lambda: True)
    free = small_cycle(sim_now=lambda: now[0], clock_holds=lambda: False)
    # Both have slot 0 commanded already (as if planned a slot earlier).
    for cyc in (held, free):
        cyc.commanded[0] = np.zeros(3)
        list(cyc.handle_slot(0, r, v))
    assert not held.history[0]['stopped_early'] and held.history[0]['generations'] == 40
    assert free.history[0]['stopped_early'] and free.history[0]['generations'] == 0


def test_lockstep_loop_commands_every_slot_before_it_is_applied_and_is_deterministic():
    ga = GAConfig(pop_size=16, elite=3, generations=30, polish_rounds=1)
    sim_a, cyc_a, res_a = fly(names=('sat2', 'sat4'), ga=ga)
    sim_b, _, res_b = fly(names=('sat2', 'sat4'), ga=ga)
    for n in ('sat2', 'sat4'):
        sc = sim_a.craft[n]
        assert sc.missed_slots == 0 and sc.rejected == 0 and not res_a.rejected[n]
        assert sorted(res_a.commands[n]) == list(range(30))
        # Two-body truth, no errors: the truth received exactly the commanded Δv.
        total = sum(float(np.linalg.norm(dv)) for dv in res_a.commands[n].values())
        assert sc.dv_total_kms == pytest.approx(total, rel=1e-12)
        np.testing.assert_array_equal(sc.r_km, sim_b.craft[n].r_km)
        assert all(np.array_equal(res_a.commands[n][k], res_b.commands[n][k]) for k in range(30))
        # Measured (seeded, numba and numpy alike): sat2 0.00653, sat4 0.01130; 25 % margin
        # for platform rounding. (The paper's encoding on sat4 stops short of 0.01.)
        measured = {'sat2': 0.00653, 'sat4': 0.01130}[n]
        assert float(fitness(GOAL, sim_a.elements(n))) < 1.25 * measured


def test_replanning_beats_open_loop_with_j2_and_execution_errors():
    """Median and worst over 3 seeds × 2 spacecraft, same errors and first plans."""
    ga = GAConfig(pop_size=30, elite=6, generations=80, polish_rounds=3)
    err = ExecutionError(0.02, 1.0)
    fits = {}
    for replan in (True, False):
        vals = []
        for seed in range(3):
            sim, _, _ = fly(names=('sat2', 'sat4'), ga=ga, truth='j2', exec_error=err,
                            seed=seed, config=CycleConfig(replan=replan, replan_generations=8,
                                                          seed=seed))
            vals += [float(fitness(GOAL, sim.elements(n))) for n in sim.names]
        fits[replan] = np.array(vals)
    med_r, med_o = np.median(fits[True]), np.median(fits[False])
    worst_r, worst_o = fits[True].max(), fits[False].max()
    # Measured: replan median 0.0060, worst 0.0085; open loop median 0.0166, worst 0.0320.
    # Measured: replan median 0.0045, worst 0.0080; open loop median 0.0145, worst 0.0187
    # (seeded, so these repeat; the margins absorb platform rounding, not chance).
    assert med_r < 0.0065 and worst_r < 0.011, fits[True]
    assert med_o > 0.011 and worst_o > 0.015, fits[False]
    assert med_r < 0.5 * med_o and worst_r < 0.6 * worst_o, (fits[True], fits[False])


def test_bad_cycle_settings_are_one_sentence():
    with pytest.raises(ValueError, match='command_margin_s must be >= 0'):
        CycleConfig(command_margin_s=-1.0)
    with pytest.raises(ValueError, match='plan_deadline_s must be > 0'):
        CycleConfig(plan_deadline_s=0.0)
    with pytest.raises(ValueError, match='slot_s must be a positive'):
        SlotGrid(0.0, math.nan, 30)
    with pytest.raises(ValueError, match='backend must be'):
        small_cycle(config=CycleConfig(backend='cuda'))


def test_the_cycle_plans_within_the_tank_and_warns_when_it_is_short():
    """A 0.6 km/s budget (polar for sat2 needs 1.413 textbook): never more commanded, one WARN."""
    ga = replace(SMALL_GA, dv_budget_kms=0.6)
    sim, cycles, res = fly(names=('sat2',), ga=ga)
    cyc = cycles['sat2']
    total = sum(float(np.linalg.norm(dv)) for dv in res.commands['sat2'].values())
    assert 0.0 < total <= 0.6 + 1e-9
    # Each plan had what was left: the budget falls by what was commanded before it.
    # (From the tank the simulator reports, to its 1 g: ~1e-6 km/s of rounding.)
    budgets = [h['dv_budget_kms'] for h in cyc.history]
    assert budgets[0] == pytest.approx(0.6) and all(b2 <= b1 + 1e-5 for b1, b2 in
                                                     zip(budgets, budgets[1:]))
    warns = [r for r in res.reports['sat2'] if r.level == Level.WARN and 'propellant' in r.message]
    assert len(warns) == 1 and 'less than the textbook 1413 m/s' in warns[0].message


#: A small fuel-objective GA (VNB, four levels): a first plan in ~1 s here.
SMALL_FUEL = GAConfig(frame='vnb', dv_levels_kms=(0.05, 0.1, 0.2, 0.4), objective='fuel',
                      idle_prob=0.9, fuel_weight=0.5, pop_size=30, elite=6, generations=40,
                      polish_rounds=40, polish_width=1)


def test_fuel_plans_are_kept_while_they_meet_the_tolerance_and_replanned_when_not():
    """replan_when 'auto' = 'needed' for the fuel objective: no GA while the plan's
    prediction from the measured state meets the tolerance; a replan when it does not."""
    cfg = CycleConfig(replan_generations=8)
    sim, cycles, res = fly(ga=SMALL_FUEL, config=cfg)
    cyc = cycles['sat2']
    # Perfect execution, two-body truth: the first plan holds to the end, no GA after it.
    assert cyc.history[0]['fitness'] <= SMALL_FUEL.goal_tolerance
    assert (len(cyc.history), cyc.kept_slots) == (1, 29)
    kept = [r for r in res.reports['sat2'] if r.values.get('kept')]
    assert len(kept) == 29 and all(r.level == Level.OK for r in kept)
    # Large execution errors (5 %, 3°): the prediction leaves the tolerance twice, and
    # each time the GA replans. Measured: plans at slots 0, 16, 19; final fitness 0.0086
    # (the last burns' errors are never corrected, hence a margin over the tolerance).
    sim, cycles, _ = fly(ga=SMALL_FUEL, config=cfg, exec_error=ExecutionError(0.05, 3.0))
    cyc = cycles['sat2']
    assert 2 <= len(cyc.history) <= 6 and cyc.kept_slots == 30 - len(cyc.history)
    assert float(fitness(GOAL, sim.elements('sat2'))) < 0.0105
    # The paper's objective replans every slot under 'auto'.
    assert OnboardCycle(GOAL, SMALL_GA, GRID, cfg).keep_plan(1, *DEFAULT_SPACECRAFT[1].state_km()) \
        is None


def test_a_kept_plan_is_published_again_as_flown_from_the_new_state():
    """A kept slot sends its command, then the plan from that slot with the positions
    predicted from the measured state (the latched plan shows what is flown), then the
    report."""
    cyc = OnboardCycle(GOAL, SMALL_FUEL, GRID, CycleConfig(replan_generations=8))
    r, v = DEFAULT_SPACECRAFT[1].state_km()
    first = list(cyc.handle_slot(0, r, v))
    old_plan = [o for o in first if isinstance(o, PlanOut)][-1]
    # Slot 0 flown 0.5 m/s off: the plan still meets the tolerance from there (measured).
    r1, v1 = propagate_kepler(r, v + cyc.commanded[0] + np.array([0.0, 5e-4, 0.0]),
                              GRID.slot_s)
    outs = list(cyc.handle_slot(1, r1, v1))
    assert [type(o) for o in outs] == [Command, PlanOut, Report] and outs[2].values['kept']
    cmd, plan = outs[0], outs[1]
    assert (cmd.slot, plan.first_slot, plan.dv_kms.shape) == (2, 2, (28, 3))
    np.testing.assert_array_equal(plan.dv_kms[0], cmd.dv_kms)
    # Every predicted position: the plan's Δv flown from the predicted slot-2 state with the
    # numpy Kepler step (the cycle used the compiled one: 1e-6 km is far above their 1e-10).
    r, v = cyc.predict(r1, v1, cyc.commanded[1])
    for k in range(28):
        np.testing.assert_allclose(plan.positions_km[k], r, rtol=0, atol=1e-6)
        r, v = propagate_kepler(r, v + plan.dv_kms[k], GRID.slot_s)
    # Not the old plan's prediction: the 0.5 m/s moved slot 2 by about 0.6 km, and its VNB
    # impulses are resolved at the new states (same sizes, directions turned a little).
    old = slice(2 - old_plan.first_slot, None)           # its rows from slot 2 on
    assert np.linalg.norm(old_plan.positions_km[old][0] - plan.positions_km[0]) > 0.1
    burns = np.linalg.norm(plan.dv_kms, axis=1) > 0
    np.testing.assert_allclose(np.linalg.norm(plan.dv_kms, axis=1),
                               np.linalg.norm(old_plan.dv_kms[old], axis=1), rtol=1e-12)
    turned = np.abs(plan.dv_kms - old_plan.dv_kms[old])[burns].max(axis=1)
    assert burns.any() and np.all(turned > 1e-9), turned


def test_a_shared_plan_cache_computes_a_first_plan_once_and_changes_nothing():
    """A campaign's replanning and open-loop runs of one spacecraft share their first plan."""
    r, v = DEFAULT_SPACECRAFT[1].state_km()
    cache = {}
    first = small_cycle(plan_cache=cache)
    out_first = list(first.handle_slot(0, r, v))
    n_cached = len(cache)                          # slot 0's plan and slot 1's replan
    second = small_cycle(config=CycleConfig(replan=False), plan_cache=cache)
    out_second = list(second.handle_slot(0, r, v))
    alone = small_cycle(config=CycleConfig(replan=False))
    out_alone = list(alone.handle_slot(0, r, v))
    assert n_cached == 2 and len(cache) == 2        # nothing new: slot 0 came from the cache
    # The very same run (its wall time too, which a second GA run would not repeat) ...
    assert second.history[0] == first.history[0]
    assert alone.history[0]['wall_s'] != first.history[0]['wall_s']
    # ... and the same commands as a cycle without the cache.
    cmds = [[o.dv_kms.tolist() for o in outs if isinstance(o, Command)]
            for outs in (out_second, out_alone)]
    assert cmds[0] == cmds[1] and len(cmds[0]) == 2


# --------------------------------------------------------------------------- run-time changes

def test_retarget_takes_the_new_goal_at_the_next_slot_and_plans_afresh():
    r, v = DEFAULT_SPACECRAFT[1].state_km()
    cyc = small_cycle()
    list(cyc.handle_slot(0, r, v))
    sma = goal_from_name('sma_circular')
    cyc.retarget(sma, replace(SMALL_GA, generations=17))
    assert cyc.goal == GOAL                      # pending until the next slot
    r1, v1 = cyc.predict(r, v, cyc.commanded[0])
    outs = list(cyc.handle_slot(1, r1, v1))
    assert cyc.goal == sma
    first = outs[0]
    assert isinstance(first, Report) and first.message.startswith('new goal sma_circular')
    # Slot 1 was commanded before (one slot ahead) and stays as sent; the plan from slot 2
    # is fresh for the new goal: the full (new) generations, not replan_generations (6).
    assert [o.slot for o in outs if isinstance(o, Command)] == [2]
    assert cyc.history[-1]['slot'] == 2 and cyc.history[-1]['generations'] == 17
    # Its fitness is the new goal's on the plan's own final orbit (a fuel-free paper
    # objective: fitness = goal fitness).
    plan = next(o for o in outs if isinstance(o, PlanOut))
    rr, vv = propagate_kepler(r1, v1 + cyc.commanded[1], GRID.slot_s)
    for k in range(plan.dv_kms.shape[0]):
        vv = vv + plan.dv_kms[k]
        if k < plan.dv_kms.shape[0] - 1:
            rr, vv = propagate_kepler(rr, vv, GRID.slot_s)
    from orbit_sim.dynamics import elements_from_state
    f_new = float(fitness(sma, elements_from_state(rr, vv)))
    assert cyc.history[-1]['fitness'] == pytest.approx(f_new, rel=1e-6)
    # Retargeting to the same goal changes nothing (a warm-started replan follows).
    cyc.retarget(sma)
    r2, v2 = cyc.predict(r1, v1, cyc.commanded[1])
    outs = list(cyc.handle_slot(2, r2, v2))
    assert not any(isinstance(o, Report) and o.message.startswith('new goal') for o in outs)
    assert cyc.history[-1]['generations'] <= 6


def test_replan_now_plans_after_the_last_command_from_a_state_between_slots():
    r, v = DEFAULT_SPACECRAFT[1].state_km()
    cyc = small_cycle()
    list(cyc.handle_slot(0, r, v))           # commands 0 and 1
    # A state measured 300 s after slot 0 (after its burn): carried to slot 1, burnt with
    # command 1, carried to slot 2, where the new plan starts.
    r_a, v_a = propagate_kepler(r, v + cyc.commanded[0], 300.0)
    outs = list(cyc.replan_now(300.0, r_a, v_a))
    assert not any(isinstance(o, Command) for o in outs)
    plan = next(o for o in outs if isinstance(o, PlanOut))
    assert plan.first_slot == 2 and cyc.plan_start == 2
    r1, v1 = propagate_kepler(r_a, v_a, 900.0)
    r2, _ = propagate_kepler(r1, v1 + cyc.commanded[1], GRID.slot_s)
    # Measured: equal to 1e-9 km (two Kepler steps of 900 + 1200 s against 300 + 900 + 1200).
    np.testing.assert_allclose(plan.positions_km[0], r2, atol=1e-6)
    assert cyc.history[-1]['generations'] == SMALL_GA.generations
    # After the last slot's command nothing is left to plan.
    cyc.commanded.update({k: np.zeros(3) for k in range(30)})
    outs = list(cyc.replan_now(300.0, r_a, v_a))
    assert len(outs) == 1 and outs[0].level == Level.WARN


def test_discard_command_forgets_an_unsent_command():
    r, v = DEFAULT_SPACECRAFT[1].state_km()
    cyc = small_cycle()
    list(cyc.handle_slot(0, r, v))
    cyc.discard_command(1)
    assert sorted(cyc.commanded) == [0]
    # Slot 1's state then plans and commands slot 1 itself (as after reactivation).
    r1, v1 = cyc.predict(r, v, cyc.commanded[0])
    outs = list(cyc.handle_slot(1, r1, v1))
    assert [o.slot for o in outs if isinstance(o, Command)] == [1, 2]


def test_replan_now_at_a_slot_time_plans_that_slot_from_the_state_itself():
    # No command sent yet and the state measured exactly at slot 0's time: slot 0 is the
    # first slot not commanded, so the plan starts there, at the measured position (no
    # propagation), and slot 0 is not skipped.
    r, v = DEFAULT_SPACECRAFT[1].state_km()
    cyc = small_cycle()
    outs = list(cyc.replan_now(GRID.time_s(0), r, v))
    plan = next(o for o in outs if isinstance(o, PlanOut))
    assert plan.first_slot == 0 and cyc.plan_start == 0 and plan.dv_kms.shape == (30, 3)
    np.testing.assert_array_equal(plan.positions_km[0], r)


def test_a_plan_stopped_early_is_not_cached():
    # A GA cut short by its deadline depends on the wall clock: a campaign's other mode must
    # not reuse it (the cache holds only runs that finished, which are deterministic).
    r, v = DEFAULT_SPACECRAFT[1].state_km()
    cache = {}
    ga = GAConfig(pop_size=24, elite=5, generations=100000, polish_rounds=0)
    cyc = small_cycle(ga=ga, config=CycleConfig(plan_deadline_s=0.2, replan=False),
                      plan_cache=cache)
    list(cyc.handle_slot(0, r, v))
    assert cyc.history[0]['stopped_early'] and cache == {}


#: No orbit the GA can reach has a perigee above 60 000 km: every plan is infeasible.
NO_FEASIBLE_GA = GAConfig(pop_size=12, elite=2, generations=4, polish_rounds=1,
                          min_perigee_alt_km=60000.0)


def test_an_infeasible_plan_is_not_published():
    r, v = DEFAULT_SPACECRAFT[1].state_km()
    cyc = small_cycle(ga=NO_FEASIBLE_GA, config=CycleConfig(replan=False))
    outs = list(cyc.handle_slot(0, r, v))
    assert not any(isinstance(o, PlanOut) for o in outs)
    assert [o.level for o in outs if isinstance(o, Report)] == [Level.ERROR, Level.ERROR]
    assert all(np.all(o.dv_kms == 0) for o in outs if isinstance(o, Command))


def test_a_lost_spacecraft_is_no_longer_planned_nor_commanded():
    # Perigee at 50 km from apoapsis (test_spacecraft's DOOMED): idle (every plan
    # infeasible), it reaches 100 km at 2554 s, between slots 2 and 3, and is lost.
    doomed = Spacecraft('doomed', a_km=7000.0, e=1.0 - 6428.0 / 7000.0, i_deg=51.6,
                        raan_deg=10.0, argp_deg=30.0, nu_deg=180.0)
    sim = MissionSim([doomed])
    cyc = OnboardCycle(GOAL, NO_FEASIBLE_GA, GRID, CycleConfig(replan=False))
    res = fly_closed_loop(sim, {'doomed': cyc}, state_period_s=GRID.slot_s)
    sc = sim.craft['doomed']
    assert sc.lost and 2400.0 < sc.lost_time_s < 3600.0
    # Slots 0..3 were commanded (slot 3 one slot ahead, at slot 2, before the loss); no
    # state reaches the cycle after the loss, so nothing more is planned or sent.
    assert sorted(res.commands['doomed']) == [0, 1, 2, 3]
    assert sorted({h['slot'] for h in cyc.history}) == [0, 1, 2, 3]
    assert res.rejected['doomed'] == [] and sc.rejected == 0


def test_retarget_keeps_the_dv_budget():
    # "The Δv budget and the slot grid stay": new settings without a budget do not give the
    # planner more than the 0.6 km/s tank (less what slot 0 was commanded).
    r, v = DEFAULT_SPACECRAFT[1].state_km()
    cyc = small_cycle(ga=replace(SMALL_GA, dv_budget_kms=0.6))
    list(cyc.handle_slot(0, r, v))
    cyc.retarget(ga_config=replace(SMALL_GA, generations=17))
    list(cyc.handle_slot(1, *cyc.predict(r, v, cyc.commanded[0])))
    assert cyc.ga_config.dv_budget_kms == 0.6 and cyc.ga_config.generations == 17
    spent = sum(float(np.linalg.norm(cyc.commanded[k])) for k in (0, 1))
    assert cyc.history[-1]['dv_budget_kms'] == pytest.approx(0.6 - spent, abs=1e-12)


def test_a_slot_before_the_current_plan_is_flown_idle():
    # Slots 0 and 1 commanded; a replan from a state at 5000 s starts at slot 5 (the first
    # at or after it: 6000 s). When slot 1's state then arrives (replanning off), slot 2 has
    # no Δv in that plan: it is commanded idle, not some other slot's impulse.
    r, v = DEFAULT_SPACECRAFT[1].state_km()
    cyc = small_cycle(config=CycleConfig(replan=False))
    list(cyc.handle_slot(0, r, v))
    r1, v1 = cyc.predict(r, v, cyc.commanded[0])
    r_late, v_late = propagate_kepler(r1, v1 + cyc.commanded[1], 5000.0 - GRID.time_s(1))
    list(cyc.replan_now(5000.0, r_late, v_late))
    assert cyc.plan_start == 5 and cyc.plan_feasible
    outs = list(cyc.handle_slot(1, r1, v1))
    (cmd,) = [o for o in outs if isinstance(o, Command)]
    assert cmd.slot == 2 and np.all(cmd.dv_kms == 0.0)


# --------------------------------------------------------------------------- issue #21

def test_a_measured_tank_replaces_the_commands_in_the_budget():
    """measure_used(n, u): the budget for slot k >= n is the start less u and the commands
    n..k-1; before n (or without a report) the start less every command."""
    cyc = small_cycle(ga=replace(SMALL_GA, dv_budget_kms=1.0))
    cyc.commanded.update({0: np.array([0.1, 0.0, 0.0]), 1: np.array([0.0, 0.2, 0.0]),
                          2: np.array([0.0, 0.0, 0.05])})
    assert cyc.dv_budget_kms(3) == pytest.approx(1.0 - 0.35, abs=1e-15)
    cyc.measure_used(2, 0.1)                   # slot 1's burn was refused: 0.1 used, not 0.3
    assert cyc.dv_budget_kms(3) == pytest.approx(1.0 - 0.1 - 0.05, abs=1e-15)
    assert cyc.dv_budget_kms(2) == pytest.approx(0.9, abs=1e-15)
    assert cyc.dv_budget_kms(1) == pytest.approx(0.9, abs=1e-15)   # before it: the commands
    cyc.measure_used(1, 0.5)                   # an older report does not replace a newer one
    assert cyc.measured == (2, 0.1)
    with pytest.raises(ValueError, match='must be finite'):
        cyc.measure_used(3, math.nan)


def test_the_closed_loop_budget_is_what_the_simulator_reports_the_tank_gave():
    """A simulator that accepts at most 0.1 km/s per command rejects every 0.2 km/s
    command: the tank gives nothing, and the budget stays the start's (5 km/s) instead of
    falling by every command sent (measured 5.8 km/s commanded, 29 rejected)."""
    from orbit_planner.onboard.closed_loop import reported_dv_used_kms
    ga = replace(SMALL_GA, dv_budget_kms=5.0)
    crafts = [replace(s, propulsion=Propulsion(s.propulsion.dry_mass_kg, 2000.0,
                                               s.propulsion.isp_s))
              for s in DEFAULT_SPACECRAFT if s.name == 'sat2']
    sim = MissionSim(crafts, max_dv_kms=0.1, rng=np.random.default_rng(3))
    cyc = OnboardCycle(GOAL, ga, GRID, CycleConfig(replan_generations=6))
    res = fly_closed_loop(sim, {'sat2': cyc}, state_period_s=GRID.slot_s)
    sc = sim.craft['sat2']
    commanded = sum(float(np.linalg.norm(dv)) for dv in res.commands['sat2'].values())
    print(f'budget after the mission {cyc.dv_budget_kms(30):.4f} km/s; commanded '
          f'{commanded:.4f}, rejected {sc.rejected}')
    assert sc.rejected == len(res.rejected['sat2']) > 10 and sc.dv_total_kms == 0.0
    assert cyc.measured == (30, reported_dv_used_kms(sc)) and cyc.measured[1] == 0.0
    assert cyc.dv_budget_kms(30) == 5.0 and commanded > 1.0
    # Each plan for slot k >= 1, made at slot k-1's state after slot k-2's report, had the
    # whole tank less slot k-1's command (sent, not yet flown): 4.8 or 5.0 km/s, where
    # "start less every command" falls to 0 by slot 25.
    late = [h for h in cyc.history if h['slot'] >= 1]
    assert len(late) == 29 and all(h['dv_budget_kms'] == pytest.approx(
        5.0 - np.linalg.norm(res.commands['sat2'][h['slot'] - 1]), abs=1e-12) for h in late)
