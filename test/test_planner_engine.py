"""The planner's engine (orbit_planner/flight/thrust.py, onboard/weak_engine.py, search/primer.py,
flight/reference.py): level caps, the finite-burn prediction against the truth, the
weak-engine WARN, and the parameters."""
import math
from dataclasses import replace

import numpy as np
import pytest

from orbit_planner.flight.reference import predict_plan
from orbit_planner.flight.thrust import (ARC_EFFICIENCY, engine_of, one_slot_dv_kms,
                                         useful_dv_kms, useful_slots_needed)
from orbit_planner.node.decisions import engine_mismatch
from orbit_planner.onboard.weak_engine import engine_shortfall
from orbit_planner.search.primer import primer_plan
from orbit_planner.types import Level, SlotGrid
from orbit_planner.onboard.closed_loop import cycles_for, fly_closed_loop
from orbit_planner.node.params import PLANNER_PARAMS, planner_specs, settings_from
from orbit_sim.mission import MissionSim
from orbit_sim.parameters import check
from orbit_sim.scenario import DEFAULT_SPACECRAFT
from orbit_sim.spacecraft import G0_MPS2, burn_duration_s

SAT1 = DEFAULT_SPACECRAFT[0]


def _values(**over):
    v = {s.name: s.default for s in planner_specs('sat1')}
    v.update(over)
    return v


def test_levels_are_capped_to_what_one_slot_delivers_at_the_start_mass():
    """100 N from 440 kg burns 39.5 kg in a 1200 s window: 285.7 m/s; the 400 m/s level
    becomes 0.98 of that, and every gene's burn then fits its window at any later mass."""
    assert one_slot_dv_kms(440.0, 100.0, 310.0, 1200.0) == pytest.approx(
        310 * G0_MPS2 / 1000 * math.log(440 / (440 - 100 * 1200 / (310 * G0_MPS2))), rel=1e-14)
    cfg = settings_from(_values(thrust_n=100.0)).ga_config
    assert cfg.engine == (100.0, 310.0, 440.0)
    levels = cfg.encoding.levels_kms
    assert levels[:3] == (0.05, 0.1, 0.2) and levels[3] == pytest.approx(0.98 * 0.285745, abs=1e-5)
    mags = cfg.encoding.magnitudes_kms
    for mass in (440.0, 300.0, 160.0):
        assert np.all(burn_duration_s(mass, mags, 310.0, 100.0) <= 1200.0)
    # 22 N: the levels above 59 m/s merge into one full-window level.
    assert len(settings_from(_values(thrust_n=22.0)).ga_config.encoding.levels_kms) == 2
    # Impulses (inf, or burn_model impulsive): the profile's levels.
    for over in (dict(thrust_n=math.inf), dict(thrust_n=100.0, burn_model='impulsive')):
        cfg = settings_from(_values(**over)).ga_config
        assert cfg.engine is None and cfg.encoding.levels_kms == (0.05, 0.1, 0.2, 0.4)


@pytest.mark.parametrize('steering', ['inertial', 'vnb'])
@pytest.mark.parametrize('model', ['two_body', 'j2'])
def test_the_finite_burn_prediction_of_a_plan_is_the_truths(model, steering):
    """Six slots of commands at 100 N (a 1015 s burn among them), no execution errors, each
    sent at its command deadline: the planner's predict_plan with the simulator's steering
    and the truth agree to 1e-6 km (measured ~1e-10)."""
    spec = replace(SAT1, propulsion=replace(SAT1.propulsion, thrust_n=100.0,
                                            steering=steering))
    dv = np.array([[0, 0, 0], [0.0, 0.24, 0.0], [0.1, -0.1, 0.05], [0, 0, 0.2],
                   [0, 0, 0], [-0.05, 0.0, 0.0]])
    sim = MissionSim([spec], n_slots=6, truth_model=model)
    sc = sim.craft['sat1']
    r0, v0 = sc.r_km.copy(), sc.v_kms.copy()
    for k in range(6):
        sim.advance_to(sim.command_deadline_s(k))
        sim.submit_command('sat1', dv[k], sim.slot_time(k), 'eci')
        sim.advance_to(sim.slot_time(k))
        sim.apply_slot()
    sim.advance_to(sim.end_time_s)
    assert sc.refused_burns == 0 and sc.burn_s_max == pytest.approx(1015.4, abs=0.1)
    r, v, m = predict_plan(r0, v0, dv, mass_kg=440.0, thrust_n=100.0, isp_s=310.0,
                                  slot_s=1200.0, model=model, steering=steering)
    assert np.linalg.norm(r[-1] - sc.r_km) < 1e-6
    assert np.linalg.norm(v[-1] - sc.v_kms) < 1e-9
    assert m[-1] == pytest.approx(sc.mass_kg, abs=1e-6)


def test_a_weak_engine_is_one_warn_with_needed_deliverable_and_slots():
    """22 N from 440 kg: the largest level is 0.98 of one 1200 s burn, 59.4 m/s, of which 1/2
    is useful; over 10 slots 297 m/s; 2040 m/s need 69 such slots, 4098 m/s of burns."""
    level = 0.98 * one_slot_dv_kms(440.0, 22.0, 310.0, 1200.0)
    assert level * 1000 == pytest.approx(59.39, abs=0.005)
    assert useful_dv_kms(440.0, 22.0, 310.0, 1200.0, 10) == pytest.approx(
        0.5 * level * 10, rel=1e-12)
    text, values = engine_shortfall(2.04, 440.0, 22.0, 310.0, 1200.0, 10, 3.272)
    assert text == ('the engine is too weak for the goal: its textbook 2040 m/s need 69 slots '
                    'of 59 m/s burns (22 N from 440 kg, of which 1/2 turns the plane and '
                    'circularises when spread over the orbit), and those burns take 4098 m/s, '
                    'more than the 3272 m/s the tank holds, but the 10 remaining slots deliver '
                    'at most 297 m/s of it; flying the best partial plan')
    assert values['slots_needed'] == 69 and values['dv_deliverable_mps'] == pytest.approx(
        0.5 * level * 10 * 1000) and values['dv_burnt_mps'] == pytest.approx(69 * level * 1000)
    # 69 is the first count whose useful Δv reaches 2040 m/s.
    assert useful_dv_kms(440.0, 22.0, 310.0, 1200.0, 68) < 2.04 <= \
        useful_dv_kms(440.0, 22.0, 310.0, 1200.0, 69)
    assert engine_shortfall(2.04, 440.0, 22.0, 310.0, 1200.0, 69) is None
    text, _ = engine_shortfall(2.04, 440.0, 22.0, 310.0, 1200.0, 10, 5.0)
    assert 'the tank holds' not in text                      # a tank large enough: not said
    assert engine_shortfall(2.04, 440.0, 400.0, 310.0, 1200.0, 10) is None
    assert engine_shortfall(2.04, 440.0, math.inf, 310.0, 1200.0, 1) is None


@pytest.mark.parametrize('thrust_n, warned', [
    (22.0, {'sat1': 69, 'sat2': 42, 'sat3': 53, 'sat4': 34}), (100.0, {}), (400.0, {})])
def test_the_rule_warns_for_the_22_n_demo_and_not_for_100_or_400_n(thrust_n, warned):
    """The bundled four's polar_circular goal over the demo's 30 slots of 1200 s: at 22 N
    every spacecraft is warned (measured: the four end at 0.195, 0.077, 0.197, 0.0095), at
    100 N and 400 N, whose demos reach the goal, none is."""
    from orbit_sim.goals import dv_reference_kms, goal_from_name
    goal = goal_from_name('polar_circular')
    got = {}
    for sc in DEFAULT_SPACECRAFT:
        need = dv_reference_kms(goal, *sc.state_km())
        p = sc.propulsion
        short = engine_shortfall(need, p.wet_mass_kg, thrust_n, p.isp_s, 1200.0, 30)
        if short is not None:
            got[sc.name] = short[1]['slots_needed']
    assert got == warned


def _truth_fitness(spec, r0, v0, mass_kg, dv_kms, goal):
    """The simulator's truth flying ``dv_kms`` (one row a slot, no errors) from the state
    (r0, v0) at ``mass_kg``: the goal's fitness at the end (two-body: the start time does
    not matter, so the mission starts at 0)."""
    from orbit_sim.dynamics import elements_from_state
    from orbit_sim.goals import fitness
    from orbit_sim.dynamics import propagate_kepler
    # One idle slot first, from the state a slot before: the plan's first burn then ignites
    # after the start, and each command goes in at its deadline.
    el = elements_from_state(*propagate_kepler(r0, v0, -1200.0))
    p = spec.propulsion
    start = replace(spec, a_km=float(el.a_km), e=float(el.e), i_deg=math.degrees(el.i_rad),
                    raan_deg=math.degrees(el.raan_rad), argp_deg=math.degrees(el.argp_rad),
                    nu_deg=math.degrees(el.nu_rad),
                    propulsion=replace(p, propellant_kg=mass_kg - p.dry_mass_kg))
    sim = MissionSim([start], n_slots=len(dv_kms) + 1)
    sim.apply_slot()
    for k, dv in enumerate(dv_kms, start=1):
        sim.advance_to(sim.command_deadline_s(k))
        sim.submit_command(spec.name, dv, sim.slot_time(k), 'eci')
        sim.advance_to(sim.slot_time(k))
        sim.apply_slot()
    sim.advance_to(sim.end_time_s)
    assert sim.craft[spec.name].refused_burns == 0
    return float(fitness(goal, sim.elements(spec.name)))


def test_the_closed_loop_with_a_weak_engine_warns_once_and_flies_its_best_partial_plan(
        monkeypatch):
    """22 N, 8 slots, a small GA: one WARN at the first plan (slot 1: a burn at slot 0
    would ignite before the mission starts), the mission flies to its end without a refused
    burn, and every plan's recorded finite-burn fitness is what the truth gives flying that
    plan from the plan's state and mass. The planner's mass is its measured tank's (the
    simulator reports it to the gram), the oracle's the rocket equation of the commands."""
    from orbit_planner.onboard import reports
    plans = {}
    real = reports.engine_outputs

    def spy(cycle, k, ev, plan_dv_kms, *args):
        plans[k] = (ev.r0.copy(), ev.v0.copy(), np.array(plan_dv_kms, dtype=float))
        return real(cycle, k, ev, plan_dv_kms, *args)
    monkeypatch.setattr(reports, 'engine_outputs', spy)
    v = _values(thrust_n=22.0, generations=8, pop_size=16, elite=4, polish_rounds=1)
    st = settings_from(v)
    spec = replace(SAT1, propulsion=replace(SAT1.propulsion, thrust_n=22.0))
    sim = MissionSim([spec], n_slots=8)
    cfg = replace(st.ga_config, dv_budget_kms=st.propulsion.dv_capacity_kms())
    cycles = cycles_for(['sat1'], st.goal, cfg, SlotGrid(0.0, 1200.0, 8), st.cycle_config)
    out = fly_closed_loop(sim, cycles)
    warns = [r for r in out.reports['sat1'] if r.level == Level.WARN and 'too weak' in r.message]
    assert len(warns) == 1 and warns[0].slot == 1
    assert warns[0].values['slots_needed'] == 69 and warns[0].values['slots_left'] == 7
    assert sim.complete and sim.craft['sat1'].refused_burns == 0
    history = cycles['sat1'].history
    assert [h['slot'] for h in history] == list(range(1, 8)) == sorted(plans)
    sent = out.commands['sat1']
    ve_kms = spec.propulsion.isp_s * G0_MPS2 / 1000.0
    for h in history:
        k = h['slot']
        r0, v0, dv = plans[k]
        assert dv.shape == (8 - k, 3)
        # The mass the commands before slot k leave (rocket equation, no execution errors).
        mass = spec.propulsion.wet_mass_kg * math.exp(
            -sum(float(np.linalg.norm(sent[j])) for j in range(k)) / ve_kms)
        truth = _truth_fitness(spec, r0, v0, mass, dv, st.goal)
        # Measured within 4.8e-10 (the tank is reported to the gram; 1.4e-15 before the
        # first report), against the 3.7e-6 to 1.3e-3 by which each plan's impulsive
        # fitness differs.
        assert h['finite_fitness'] == pytest.approx(truth, abs=2e-9), k


def test_bad_engine_parameters_are_one_sentence():
    spec = {s.name: s for s in PLANNER_PARAMS}['burn_model']
    assert check(spec, 'rocket') == "burn_model must be one of finite, impulsive, not 'rocket'"
    with pytest.raises(ValueError, match=r'^thrust_n=-1.0 must be a positive thrust in N'):
        settings_from(_values(thrust_n=-1.0))


def test_a_planner_and_a_simulator_that_disagree_on_the_engine_get_one_sentence():
    p = settings_from(_values(thrust_n=100.0)).propulsion
    same = (('sat1', 100.0, 310.0, 440.0),)
    assert engine_mismatch(same, 'sat1', p) is None
    assert engine_mismatch((), 'sat1', p) is None                # unknown: no WARN
    assert engine_mismatch((('sat1', math.inf, 310.0, 440.0),), 'sat1',
                                  replace(p, thrust_n=math.inf)) is None
    text = engine_mismatch((('sat1', 400.0, 310.0, 440.0),), 'sat1', p)
    assert text == ('sat1: the simulator flies thrust 400 N, Isp 310 s, 440 kg, but the '
                    'planner assumes 100 N, 310 s, 440 kg: set thrust_n, isp_s, dry_mass_kg '
                    'and propellant_kg to match')


def test_the_22_n_scenario_has_the_slots_and_tanks_its_warn_asks_for():
    """config/mission_22n.yaml: 450 kg tanks at 22 N; the rule asks 94, 66, 82 and 65 slots
    (its n_slots is the largest, 94), and each tank holds the Δv of those burns, twice the
    textbook Δv."""
    from pathlib import Path

    from orbit_autonomy.campaign.args import load_mission_file
    from orbit_sim.goals import dv_reference_kms, goal_from_name
    path = Path(__file__).resolve().parent.parent / 'config' / 'mission_22n.yaml'
    fleet, mission = load_mission_file(str(path))
    goal = goal_from_name('polar_circular')
    slots = {}
    for sc in fleet:
        p, need = sc.propulsion, dv_reference_kms(goal, *sc.state_km())
        slots[sc.name] = useful_slots_needed(need, p.wet_mass_kg, p.thrust_n, p.isp_s,
                                                    mission['slot_s'])
        assert p.dv_capacity_kms() > need / ARC_EFFICIENCY, sc.name
        assert engine_shortfall(need, p.wet_mass_kg, p.thrust_n, p.isp_s,
                                       mission['slot_s'], mission['n_slots'],
                                       p.dv_capacity_kms()) is None
    assert slots == {'sat1': 94, 'sat2': 66, 'sat3': 82, 'sat4': 65}
    assert mission['n_slots'] == max(slots.values())


def test_a_weak_engine_gets_a_greedy_primer_and_a_strong_one_none():
    """sat1 at 22 N over 94 slots with a 450 kg tank: the primer burns its one level in most
    slots and its two-body plan ends far closer to the goal than idling (from 0.469); at
    100 N (the bundled tank) and for impulses the GA plans as before (no primer)."""
    from orbit_planner.search.evaluator import PlanEvaluator
    from orbit_planner.search.profiles import ga_config
    from orbit_sim.goals import goal_from_name
    goal = goal_from_name('polar_circular')
    r0, v0 = SAT1.state_km()
    p = replace(SAT1.propulsion, thrust_n=22.0, propellant_kg=450.0)

    def evaluator(prop, n_slots):
        cfg = replace(ga_config('fuel'), n_slots=n_slots, engine=engine_of(prop),
                      dv_budget_kms=prop.dv_capacity_kms())
        return PlanEvaluator(r0, v0, goal, cfg, backend='numpy')
    ev = evaluator(p, 94)
    genes = primer_plan(ev)
    out = ev.evaluate(np.stack([genes, np.zeros_like(genes)]))
    assert out.feasible[0] and 60 <= np.count_nonzero(genes) <= 94
    assert out.fitness[1] == pytest.approx(0.469, abs=0.001)
    assert out.fitness[0] == pytest.approx(0.0048, abs=0.001)        # measured, 3.74 km/s
    assert out.dv_kms[0] <= p.dv_capacity_kms()
    # The bundled tank at 100 N: 0.5 x 280 m/s x 30 slots, 4200 m/s, above 1.5 x 2040.
    assert primer_plan(evaluator(replace(SAT1.propulsion, thrust_n=100.0), 30)) is None
    assert primer_plan(evaluator(replace(p, thrust_n=math.inf), 30)) is None
