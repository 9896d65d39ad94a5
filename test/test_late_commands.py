"""A finite burn never ignites before its command arrived (issue #33).

The simulator stamps each command with the sim time it arrives and refuses, at the slot, a
burn whose ignition (t_k − t_b/2) came before that; a lockstep simulator holds its clock at
the slot's command deadline (t_k − slot_s/2) instead of at t_k; a tank that runs dry ends
the burn early from the commanded ignition; and the planner never commands a burn whose
ignition has passed (its first slot with a finite engine flies idle).
"""
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import integrate

from orbit_planner.onboard.cycle import OnboardCycle
from orbit_planner.types import Command, CycleConfig, Level, Report, SlotGrid
from orbit_planner.onboard.closed_loop import cycles_for, fly_closed_loop
from orbit_planner.node.params import planner_specs, settings_from
from orbit_sim import burns
from orbit_sim import dynamics as dyn
from orbit_sim.mission import MissionSim
from orbit_sim.scenario import DEFAULT_SPACECRAFT
from orbit_sim.spacecraft import G0_MPS2, Propulsion, burn_duration_s

SAT1 = DEFAULT_SPACECRAFT[0]
MU = dyn.MU_EARTH_KM3_S2


def _sim(thrust_n=100.0, propellant_kg=290.0, **kw):
    p = Propulsion(150.0, propellant_kg, 310.0, thrust_n)
    return MissionSim([replace(SAT1, propulsion=p)], n_slots=4, **kw)


def _slot(sim, k, dv, at_s):
    """Slot k's command sent at sim time ``at_s``, then the slot flown."""
    sim.advance_to(at_s)
    sim.submit_command('sat1', dv, sim.slot_time(k), 'eci')
    sim.advance_to(sim.slot_time(k))
    sim.apply_slot()


def test_a_command_that_arrives_after_its_ignition_is_refused_and_counted():
    """250 m/s at 100 N from 440 kg burn 1056.0 s, so slot 1's burn ignites at
    t = 1200 − 528.0 s: a command sent at 1190 s (the case the issue measured) is refused
    with one sentence, counted, and the slot flies idle; sent at 672.0 s it flies."""
    t_b = float(burn_duration_s(440.0, 0.25, 310.0, 100.0))
    assert t_b == pytest.approx(1055.985, abs=1e-3)
    ignition = 1200.0 - t_b / 2
    sim = _sim()
    sim.advance_to(0.0)
    sim.apply_slot()
    _slot(sim, 1, [0.25, 0.0, 0.0], 1190.0)
    sc = sim.craft['sat1']
    assert sc.refused_burns == 1 and sc.late_commands == 1 and sc.dv_total_kms == 0.0
    assert sc.last_burn is None and sc.propellant_left_kg == 290.0
    assert [e.text for e in sim.pop_events()] == [
        f'sat1: burn of 250.0 m/s at slot 1 refused: its command arrived at t = 1190.0 s, '
        f'after the burn would have started at t = {ignition:.1f} s (1056 s centred on the '
        'slot time 1200 s); flying idle.']
    on_time = _sim()
    on_time.advance_to(0.0)
    on_time.apply_slot()
    _slot(on_time, 1, [0.25, 0.0, 0.0], math.floor(ignition * 10) / 10)
    sc = on_time.craft['sat1']
    assert sc.refused_burns == sc.late_commands == 0
    assert sc.last_burn.start_s == pytest.approx(ignition, abs=1e-9)
    assert sc.dv_total_kms == pytest.approx(0.25, rel=1e-12)


def test_a_slot_0_burn_of_a_mission_that_starts_at_0_is_refused():
    """Its ignition would be at t = −t_b/2 (100 N and 250 m/s: −528.0 s): no command can
    arrive before the mission starts. Impulses at slot 0 still fly (t_b = 0)."""
    sim = _sim()
    _slot(sim, 0, [0.25, 0.0, 0.0], 0.0)
    assert sim.craft['sat1'].late_commands == 1
    assert 'after the burn would have started at t = -528.0 s' in sim.pop_events()[0].text
    impulses = _sim(thrust_n=math.inf)
    _slot(impulses, 0, [0.25, 0.0, 0.0], 0.0)
    assert impulses.craft['sat1'].late_commands == 0
    assert impulses.craft['sat1'].dv_total_kms == pytest.approx(0.25, rel=1e-12)


def test_the_command_deadline_is_half_a_slot_before_the_slot_with_finite_thrust():
    sim = _sim()
    assert [sim.command_deadline_s(k) for k in range(4)] == [0.0, 600.0, 1800.0, 3000.0]
    impulses = _sim(thrust_n=math.inf)
    assert [impulses.command_deadline_s(k) for k in range(4)] == [0.0, 1200.0, 2400.0, 3600.0]


def test_back_to_back_full_window_burns_both_fly_and_never_overlap():
    """The longest burns a window holds, at slots 1 and 2 (1200 s each minus a hair): both
    fly; the first ends no later than the second ignites (the overlap refusal could never
    fire, so there is none)."""
    sim = _sim()
    sim.advance_to(0.0)
    sim.apply_slot()
    m = sim.craft['sat1'].mass_kg
    flow = 100.0 / (310.0 * G0_MPS2)
    dv1 = 310.0 * G0_MPS2 / 1000 * math.log(m / (m - 1199.999 * flow))
    _slot(sim, 1, [dv1, 0.0, 0.0], 600.0)
    first = sim.craft['sat1'].last_burn
    m = sim.craft['sat1'].mass_kg
    dv2 = 310.0 * G0_MPS2 / 1000 * math.log(m / (m - 1199.999 * flow))
    _slot(sim, 2, [0.0, dv2, 0.0], 1800.0)
    second = sim.craft['sat1'].last_burn
    assert sim.craft['sat1'].refused_burns == 0
    assert first.duration_s == pytest.approx(1199.999, abs=1e-6)
    assert second.duration_s == pytest.approx(1199.999, abs=1e-6)
    assert first.end_s <= second.start_s
    assert second.start_s - first.end_s == pytest.approx(0.001, abs=1e-6)


def test_a_burn_the_tank_cuts_short_ignites_at_the_commanded_time_and_ends_early():
    """A 10 kg tank and a +32 % magnitude error (seed 0 at σ 0.5): the 190 m/s command's
    burn ignites at t_k − t_b/2 of the commanded t_b, as any other, and stops when the tank
    is empty; the state agrees with scipy's DOP853 flown from that ignition (to 1 mm)."""
    from orbit_sim.execution import ExecutionError
    sim = _sim(propellant_kg=10.0, execution_error=ExecutionError(0.5, 0.0),
               rng=np.random.default_rng(0))
    sim.advance_to(0.0)
    sim.apply_slot()
    sc = sim.craft['sat1']
    m0 = sc.mass_kg
    t_cmd = float(burn_duration_s(m0, 0.19, 310.0, 100.0))
    r_slot, v_slot = dyn.propagate_kepler(sc.r_km, sc.v_kms, 1200.0)
    _slot(sim, 1, [0.0, 0.19, 0.0], 600.0)
    b = sc.last_burn
    assert sc.propellant_left_kg == 0.0
    assert b.start_s == pytest.approx(1200.0 - t_cmd / 2, abs=1e-9)
    assert b.end_s < 1200.0 + t_cmd / 2 - 1.0 and b.end_s == pytest.approx(b.start_s
                                                                          + b.duration_s)
    # The oracle: the coast state at ignition, thrust along +y at the scaled thrust.
    thrust = 100.0 * 10.0 / b.duration_s / (100.0 / (310.0 * G0_MPS2))
    r_ign, v_ign = dyn.propagate_kepler(r_slot, v_slot, b.start_s - 1200.0)

    def rhs(_t, y):
        r, m = y[:3], y[6]
        acc = -MU * r / np.linalg.norm(r) ** 3 + thrust / m / 1000.0 * np.array([0, 1.0, 0])
        return np.concatenate([y[3:6], acc, [-thrust / (310.0 * G0_MPS2)]])
    sol = integrate.solve_ivp(rhs, (0.0, b.duration_s), np.concatenate([r_ign, v_ign, [m0]]),
                              method='DOP853', rtol=1e-13, atol=1e-12)
    r_end, _ = dyn.propagate_kepler(sol.y[:3, -1], sol.y[3:6, -1], 1200.0 - b.end_s)
    assert sol.y[6, -1] == pytest.approx(150.0, abs=1e-6)
    assert np.linalg.norm(sc.r_km - r_end) < 1e-6
    # The old centred flight of the same burn puts the ignition elsewhere: 1 km off here.
    r_c, _, _, _ = burns.fly_centred(r_slot, v_slot, m0, b.dv_kms * np.array([0, 1.0, 0]),
                                     thrust_n=thrust, isp_s=310.0, duration_s=b.duration_s)
    assert np.linalg.norm(r_c[0] - sc.r_km) > 0.1


# --------------------------------------------------------------------------- the planner

def _values(**over):
    v = {s.name: s.default for s in planner_specs('sat1')}
    v.update(over)
    return v


def test_the_first_plan_with_a_finite_engine_flies_its_slot_idle_and_plans_the_next():
    """At slot 0 a 400 N burn centred on t = 0 would ignite before the state was measured:
    the cycle sends a zero command for slot 0 at once, says why, and commands slot 1; the
    closed loop then flies without a late or refused burn."""
    st = settings_from(_values(generations=6, pop_size=16, elite=4, polish_rounds=1,
                               refine='none'))
    cfg = replace(st.ga_config, dv_budget_kms=st.propulsion.dv_capacity_kms())
    cyc = OnboardCycle(st.goal, cfg, SlotGrid(0.0, 1200.0, 6), st.cycle_config)
    out = list(cyc.handle_slot(0, *SAT1.state_km()))
    cmds = [o for o in out if isinstance(o, Command)]
    assert [c.slot for c in cmds] == [0, 1]
    assert not np.any(cmds[0].dv_kms) and cyc.plan_start == 1
    np.testing.assert_array_equal(cmds[1].dv_kms, cyc.plan_dv_kms[0])
    note = next(o for o in out if isinstance(o, Report) and o.slot == 0)
    assert note.level == Level.OK and 'flying it idle and planning from slot 1' in note.message
    assert cyc.history[0]['slot'] == 1
    sim = MissionSim([SAT1], n_slots=6)
    fly_closed_loop(sim, cycles_for(['sat1'], st.goal, cfg, SlotGrid(0.0, 1200.0, 6),
                                    st.cycle_config))
    assert sim.craft['sat1'].late_commands == sim.craft['sat1'].refused_burns == 0
    assert sim.craft['sat1'].dv_total_kms > 0.1


def test_the_planner_never_commands_a_burn_whose_ignition_has_passed():
    """Free-running: when the sim clock is past slot 1's ignition (t_1 − t_b/2) as the plan
    is ready, the cycle sends zero for it, with a WARN naming both times."""
    st = settings_from(_values(generations=6, pop_size=16, elite=4, polish_rounds=1,
                               refine='none'))
    cfg = replace(st.ga_config, dv_budget_kms=st.propulsion.dv_capacity_kms())
    now = {'t': 0.0}
    cyc = OnboardCycle(st.goal, cfg, SlotGrid(0.0, 1200.0, 6), st.cycle_config,
                       sim_now=lambda: now['t'], clock_holds=lambda: False)
    cyc.plan_from(1, *SAT1.state_km(), 6, seeds=[])
    planned = np.array([0.0, 0.2, 0.0])                  # a burn at slot 1, 200 m/s
    cyc.plan_dv_kms[0], cyc.plan_feasible = planned, True
    lead = cyc.burn_lead_s(1, planned)
    assert lead == pytest.approx(0.5 * float(burn_duration_s(440.0, np.linalg.norm(planned),
                                                             310.0, 400.0)), rel=1e-12)
    now['t'] = 1200.0 - lead + 1.0
    out = list(cyc.send_command(1))
    assert isinstance(out[0], Command) and not np.any(out[0].dv_kms)
    assert not np.any(cyc.commanded[1])
    assert out[1].level == Level.WARN and 'before now' in out[1].message
    now['t'] = 1200.0 - lead - 1.0
    out = list(cyc.send_command(1))
    assert len(out) == 1 and np.allclose(out[0].dv_kms, planned)


def test_the_plan_deadline_counts_half_the_longest_burn():
    """Free-running, a fresh plan for slot 1 stops at t_1 − lead − margin on the sim clock,
    where lead is half the longest capped level's burn (400 m/s from 440 kg at 400 N:
    206.1 s), not at t_1 − margin."""
    st = settings_from(_values(generations=200, pop_size=16, elite=4, polish_rounds=1,
                               refine='none'))
    cfg = replace(st.ga_config, dv_budget_kms=st.propulsion.dv_capacity_kms())
    margin = CycleConfig().command_margin_s
    for t_now, stopped in ((1200.0 - margin - 206.0, True), (1200.0 - margin - 206.3, False)):
        cyc = OnboardCycle(st.goal, cfg, SlotGrid(0.0, 1200.0, 6), st.cycle_config,
                           sim_now=lambda t=t_now: t, clock_holds=lambda: False)
        assert cyc.burn_lead_s() == pytest.approx(206.14, abs=0.005)
        res, _ = cyc.plan_from(1, *SAT1.state_km(), 3, seeds=[])
        assert res.stopped_early == stopped, t_now


# --------------------------------------------------------------------------- the node

def test_a_lockstep_simulator_holds_at_the_command_deadline_and_flies_the_command():
    """sat1 at 100 N, lockstep: the clock stops at t_1 − slot_s/2 = 600 s (where slot 1's
    longest burn could ignite), not at 1200 s, until slot 1's command is in; the burn then
    flies from its ignition (1200 − 426.3 s for 200 m/s) and ``late_commands`` stays 0."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock as ClockMsg

    from orbit_sim.ros import conversions as conv
    from orbit_sim.ros.sim_node import CLOCK_QOS, COMMAND_QOS, STATE_QOS, SimNode
    from rosutil import executor_with, ros_context, spin_until

    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=[
            Parameter('spacecraft', value=['sat1']), Parameter('sat1.thrust_n', value=100.0),
            Parameter('n_slots', value=3), Parameter('lockstep', value=True),
            Parameter('lockstep_timeout_s', value=60.0)])
        probe = __import__('rclpy').create_node('probe', context=ctx)
        pub = probe.create_publisher(Vector3Stamped, '/sat1/dv_command', COMMAND_QOS)
        diags, clocks = [], []
        probe.create_subscription(DiagnosticArray, '/diagnostics', diags.append, STATE_QOS)
        probe.create_subscription(ClockMsg, '/clock', clocks.append, CLOCK_QOS)
        with executor_with(ctx, sim, probe) as ex:
            assert spin_until(ex, lambda: pub.get_subscription_count(), 20)
            pub.publish(conv.dv_to_command([0.0, 0.0, 0.0], 0.0))
            assert spin_until(ex, lambda: sim.sim.next_slot == 1 and sim.sim.t_s == 600.0, 20)
            # Holding: the clock goes on being published, stamped 600 s, three times over.
            n0 = len(clocks)
            assert spin_until(ex, lambda: len(clocks) >= n0 + 3, 10)
            assert {c.clock.sec for c in clocks[n0:]} == {600} and sim.sim.next_slot == 1
            pub.publish(conv.dv_to_command([0.0, 0.2, 0.0], 1200.0))
            pub.publish(conv.dv_to_command([0.0, 0.0, 0.0], 2400.0))
            assert spin_until(ex, lambda: sim.finished, 30), 'the mission did not finish'
            sc = sim.sim.craft['sat1']
            assert spin_until(ex, lambda: any(
                kv.key == 'late_commands' for d in diags for s in d.status for kv in s.values),
                10)
    t_b = float(burn_duration_s(440.0, 0.2, 310.0, 100.0))
    assert sc.late_commands == sc.refused_burns == 0
    assert sc.last_burn.slot == 1 and sc.last_burn.start_s == pytest.approx(1200 - t_b / 2)
