"""Propellant (rocket equation, refused burns) and the safety of the truth (loss at r_min)."""
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from orbit_sim.dynamics import MU_EARTH_KM3_S2 as MU
from orbit_sim.dynamics import R_EARTH_KM, propagate_kepler, state_from_elements
from orbit_sim.propagators import j2_acceleration
from orbit_sim.goals import PRESETS, dv_reference_kms
from orbit_sim.execution import ExecutionError
from orbit_sim.mission import CommandRejected, MissionSim
from orbit_sim.safety import first_descent_time_s
from orbit_sim.scenario import DEFAULT_SPACECRAFT, Spacecraft
from orbit_sim.spacecraft import (BUNDLED_PROPULSION, G0_MPS2, Propulsion, dv_capacity_kms,
                                  propellant_for_dv_kg)

R_MIN = R_EARTH_KM + 100.0
# 7000 km, perigee at 50 km altitude, starting at apoapsis (1194 km): it descends through
# 100 km at t = 2554 s, between the 1200 s slots at 2400 and 3600 s, and is above 100 km
# again at 3600 s (the dip lasts from 2554 to ~3276 s).
DOOMED = Spacecraft('doomed', a_km=7000.0, e=1.0 - 6428.0 / 7000.0, i_deg=51.6, raan_deg=10.0,
                    argp_deg=30.0, nu_deg=180.0)


def ivp_descent_time_s(r, v, t_max, *, j2=False, r_min=R_MIN):
    """Independent oracle: DOP853 with a terminal event at |r| = r_min, descending."""
    def rhs(_t, y):
        acc = -MU * y[:3] / np.linalg.norm(y[:3]) ** 3
        if j2:
            acc = acc + j2_acceleration(y[None, :3])[0]
        return np.concatenate([y[3:], acc])

    def event(_t, y):
        return np.linalg.norm(y[:3]) - r_min
    event.terminal, event.direction = True, -1
    sol = solve_ivp(rhs, (0.0, t_max), np.concatenate([r, v]), method='DOP853', rtol=1e-12,
                    atol=1e-10, events=event)
    return sol.t_events[0][0] if len(sol.t_events[0]) else math.nan


# --------------------------------------------------------------------------- rocket equation

def test_rocket_equation_exact_arithmetic():
    # Δv = Isp g0 ln 2 halves the mass: 1000 kg burns exactly 500 kg.
    isp = 300.0
    dv = isp * G0_MPS2 * math.log(2.0) / 1000.0          # 2.0393 km/s
    assert propellant_for_dv_kg(1000.0, dv, isp) == pytest.approx(500.0, rel=1e-13)
    # m0 = e² m_dry: the capacity is exactly two exhaust speeds (2 · 300 · 9.80665 m/s).
    assert dv_capacity_kms(100.0 * math.e ** 2, 100.0, isp) == pytest.approx(
        2 * 2.941995, rel=1e-12)
    # Hand value: 1 km/s from 1000 kg at Isp 300 s: 1/2.941995 = 0.339905, e^-0.34 = 0.711770,
    # times e^0.000095 = 0.711838, so 288.16 kg.
    assert propellant_for_dv_kg(1000.0, 1.0, isp) == pytest.approx(288.16, abs=0.01)
    # Batched, and a sign on Δv does not matter (a magnitude).
    out = propellant_for_dv_kg(np.array([1000.0, 2000.0]), np.array([[dv, 0.0], [-dv, 1.0]]),
                               isp)
    assert out.shape == (2, 2)
    np.testing.assert_allclose(out[:, 0], [500.0, 1000.0], rtol=1e-13)
    assert out[0, 1] == 0.0
    # Isp per row: at 600 s, twice the Δv (2 · 300 g0 ln 2 = 600 g0 ln 2) also halves the mass.
    out = propellant_for_dv_kg(np.array([1000.0, 1000.0]), np.array([[dv, 0.0], [2 * dv, 0.0]]),
                               np.array([300.0, 600.0]))
    np.testing.assert_allclose(out, [[500.0, 0.0], [500.0, 0.0]], rtol=1e-13)
    # The tank's own method flies from the wet mass: 500 + 500 kg, the same halving burn.
    assert Propulsion(500.0, 500.0, isp).propellant_for_dv_kg(dv) == pytest.approx(500.0,
                                                                                  rel=1e-13)


def test_bundled_tanks_cover_1_6x_the_costliest_textbook_goal():
    for sc in DEFAULT_SPACECRAFT:
        r, v = sc.state_km()
        worst = max(dv_reference_kms(g, r, v) for g in PRESETS.values())
        ratio = sc.propulsion.dv_capacity_kms() / worst
        assert 1.59 < ratio < 1.65, (sc.name, ratio)     # measured 1.60-1.62
        assert sc.propulsion is BUNDLED_PROPULSION[sc.name]


@pytest.mark.parametrize('kwargs, message', [
    (dict(dry_mass_kg=0.0, propellant_kg=10.0, isp_s=300.0), 'dry_mass_kg=0.0 must be'),
    (dict(dry_mass_kg=100.0, propellant_kg=math.nan, isp_s=300.0), 'propellant_kg=nan must be'),
    (dict(dry_mass_kg=100.0, propellant_kg=-1.0, isp_s=300.0), 'propellant_kg=-1.0 must be'),
    (dict(dry_mass_kg=100.0, propellant_kg=10.0, isp_s=-3.0), 'isp_s=-3.0 must be'),
    (dict(dry_mass_kg=100.0, propellant_kg=10.0, isp_s=math.inf), 'isp_s=inf must be'),
    (dict(dry_mass_kg='heavy', propellant_kg=10.0, isp_s=300.0), "dry_mass_kg='heavy' must be"),
])
def test_bad_propulsion_is_one_sentence_naming_the_value(kwargs, message):
    with pytest.raises(ValueError) as info:
        Propulsion(**kwargs)
    assert message in str(info.value) and '\n' not in str(info.value)


def _one(propulsion, **kw):
    craft = Spacecraft('sat2', a_km=12000.0, e=0.2, i_deg=75.0, raan_deg=340.0, argp_deg=120.0,
                       nu_deg=90.0, propulsion=propulsion)
    return MissionSim([craft], **kw)


def _fly_commands(sim, name, dvs_kms):
    """Command and apply one Δv per slot, advancing between slots."""
    out = []
    for k, dv in enumerate(dvs_kms):
        sim.advance_to(sim.slot_time(k))
        sim.submit_command(name, dv, sim.slot_time(k), 'eci')
        out.append(sim.apply_slot()[name])
    return out


def test_propellant_over_several_burns_equals_one_burn_of_the_summed_dv():
    prop = Propulsion(150.0, 230.0, 310.0)
    sim = _one(prop)
    dvs = [[0.2, 0, 0], [0, -0.05, 0.1], [0, 0, 0], [0.3, 0.3, -0.1], [0.0, 0.0, 0.4]]
    _fly_commands(sim, 'sat2', dvs)
    sc = sim.craft['sat2']
    total = sum(float(np.linalg.norm(d)) for d in dvs)        # 1.279 km/s
    assert sc.dv_total_kms == pytest.approx(total, rel=1e-14)
    expected = float(propellant_for_dv_kg(prop.wet_mass_kg, total, prop.isp_s))   # 129.6 kg
    assert sc.propellant_used_kg == pytest.approx(expected, rel=1e-12)
    assert sc.mass_kg == pytest.approx(prop.wet_mass_kg - expected, rel=1e-13)
    assert sc.dv_left_kms == pytest.approx(prop.dv_capacity_kms() - total, rel=1e-12)
    assert sc.refused_burns == 0


def test_a_burn_the_tank_cannot_deliver_is_refused_and_the_spacecraft_flies_idle():
    # 150 kg dry + 1 kg: 200 m/s needs 151 (1 - exp(-0.2/3.040)) = 9.6 kg; 10 m/s needs 0.5 kg.
    sim = _one(Propulsion(150.0, 1.0, 310.0))
    sc = sim.craft['sat2']
    v0 = sc.v_kms.copy()
    sim.submit_command('sat2', [0.2, 0.0, 0.0], 0.0, 'eci')
    delivered = sim.apply_slot()['sat2']
    assert np.all(delivered == 0) and np.all(sc.v_kms == v0) and np.all(sc.last_dv_kms == 0)
    assert sc.refused_burns == 1 and sc.propellant_left_kg == 1.0 and sc.dv_total_kms == 0.0
    (ev,) = [e for e in sim.pop_events() if e.level == 'warn' and 'refused' in e.text]
    assert 'burn of 200.0 m/s at slot 0 refused' in ev.text and '1.00 kg are left' in ev.text
    # A burn that fits is flown.
    sim.advance_to(1200.0)
    v1 = sc.v_kms.copy()
    sim.submit_command('sat2', [0.0, 0.01, 0.0], 1200.0, 'eci')
    sim.apply_slot()
    np.testing.assert_allclose(sc.v_kms - v1, [0, 0.01, 0], atol=1e-15)
    assert sc.refused_burns == 1
    assert sc.propellant_used_kg == pytest.approx(151.0 * -math.expm1(-0.01 / 3.040), rel=1e-3)


def test_execution_error_beyond_the_tank_burns_to_depletion():
    prop = Propulsion(150.0, 10.0, 310.0)
    cap = prop.dv_capacity_kms()                            # 0.1962 km/s
    # Seed 0 draws a magnitude factor of 1.32 at sigma 0.5: the 0.19 km/s command would
    # become 0.25 km/s, more than the tank holds, so exactly the capacity is delivered.
    sim = _one(prop, execution_error=ExecutionError(0.5, 0.0), rng=np.random.default_rng(0))
    sim.submit_command('sat2', [0.0, 0.19, 0.0], 0.0, 'eci')
    dv = sim.apply_slot()['sat2']
    assert float(np.linalg.norm(dv)) == pytest.approx(cap, rel=1e-12)
    assert sim.craft['sat2'].propellant_left_kg == 0.0
    assert any('ran dry' in e.text for e in sim.pop_events())


# --------------------------------------------------------------------------- safety

@pytest.mark.parametrize('case', ['elliptic', 'next_revolution', 'near_parabolic',
                                  'parabolic', 'hyperbolic'])
def test_two_body_descent_time_matches_an_integrator_event(case):
    if case == 'elliptic':
        r, v = DOOMED.state_km()
    elif case == 'next_revolution':
        # Just after the dip (outbound at 120 km): the next descent is almost a period later.
        r, v = DOOMED.state_km()
        r, v = propagate_kepler(r, v, 3300.0)
        assert np.linalg.norm(r) > R_MIN and np.dot(r, v) > 0
    elif case == 'parabolic':
        # e = 1 exactly (Barker's branch): perifocal state at ν = −125°, periapsis at 40 km.
        # Barker: the periapsis passage is 0.5·sqrt(p³/μ)·(D + D³/3), D = tan(ν/2), ≈ 4.9e3 s
        # away, so the descent through 100 km falls inside the 7000 s window.
        p = 2.0 * (R_EARTH_KM + 40.0)
        nu = math.radians(-125.0)
        r = p / (1.0 + math.cos(nu)) * np.array([math.cos(nu), math.sin(nu), 0.0])
        v = math.sqrt(MU / p) * np.array([-math.sin(nu), 1.0 + math.cos(nu), 0.0])
    else:
        e = 0.999 if case == 'near_parabolic' else 1.6
        rp = R_EARTH_KM + 40.0
        p = rp * (1 + e)
        # Inbound at 30 000 km: cos ν = (p/r - 1)/e with ν < 0.
        nu = -math.acos((p / 30000.0 - 1) / e)
        r, v = state_from_elements(p / (1 - e * e), e, 0.3, 0.2, 0.1, nu)
    t_max = 7000.0
    t_ours = float(first_descent_time_s(r[None], v[None], t_max, R_MIN)[0])
    t_ivp = ivp_descent_time_s(r, v, t_max)
    assert math.isfinite(t_ivp)
    # Measured differences 1e-8 .. 1e-6 s; 1 ms is a safe margin for the oracle's tolerance.
    assert t_ours == pytest.approx(t_ivp, abs=1e-3), (t_ours, t_ivp)
    # Asking for an interval that ends just before the crossing finds nothing.
    assert math.isnan(first_descent_time_s(r[None], v[None], t_ivp - 1.0, R_MIN)[0])


def test_an_outbound_hyperbola_past_its_dip_never_descends_again():
    # e = 1.6, periapsis at 40 km, at 30 000 km outbound (ν > 0): r grows monotonically from
    # here on (ṙ = μ e sin ν / h > 0 for 0 < ν < ν_∞), so there is no descent at any time.
    e, rp = 1.6, R_EARTH_KM + 40.0
    p = rp * (1 + e)
    nu = math.acos((p / 30000.0 - 1) / e)
    r, v = state_from_elements(p / (1 - e * e), e, 0.3, 0.2, 0.1, nu)
    assert np.dot(r, v) > 0
    assert math.isnan(ivp_descent_time_s(r, v, 7000.0))          # the oracle agrees
    assert math.isnan(first_descent_time_s(r[None], v[None], 7000.0, R_MIN)[0])


def test_descent_time_batched_with_safe_and_already_below_rows():
    r1, v1 = DOOMED.state_km()
    r2, v2 = DEFAULT_SPACECRAFT[0].state_km()        # perigee 2422 km altitude: never
    r3 = np.array([R_MIN - 1.0, 0, 0])               # already below
    v3 = np.array([0, 7.9, 0])
    t = first_descent_time_s(np.stack([r1, r2, r3]), np.stack([v1, v2, v3]), 1e5, R_MIN)
    assert t[0] == pytest.approx(2554.0, abs=0.01) and math.isnan(t[1]) and t[2] == 0.0


@pytest.mark.parametrize('model, tol_s', [('two_body', 1e-6), ('j2', 1e-3)])
def test_reentry_between_slot_times_is_found_at_the_crossing(model, tol_s):
    other = DEFAULT_SPACECRAFT[0]
    sim = MissionSim([DOOMED, other], truth_model=model)
    for k in range(4):                     # slots 0..3, idle, advancing 1200 s at a time
        sim.advance_to(sim.slot_time(k))
        sim.apply_slot()
    sim.advance_to(4800.0)
    sc = sim.craft['doomed']
    r0, v0 = DOOMED.state_km()
    t_ivp = ivp_descent_time_s(r0, v0, 6000.0, j2=model == 'j2')
    # Two-body measured 6e-9 s from the oracle, J2 4e-7 s.
    assert sc.lost and sc.lost_time_s == pytest.approx(t_ivp, abs=tol_s)
    assert 2400.0 < sc.lost_time_s < 3600.0            # between two slot times
    # Sampling only the slot times would have missed it: above 100 km at 2400 and 3600 s.
    for t in (2400.0, 3600.0):
        r_t, _ = propagate_kepler(r0, v0, t)
        assert np.linalg.norm(r_t) - R_EARTH_KM > 100.0
    # The frozen state is the crossing point.
    assert np.linalg.norm(sc.r_km) == pytest.approx(R_MIN, abs=1e-5)
    assert 'minimum altitude of 100 km' in sc.lost_reason
    assert not sim.craft[other.name].lost


def test_a_lost_spacecraft_is_refused_frozen_and_the_others_fly_on():
    # Impulses: the commands go in at their slot times (a finite burn's must go in before
    # its ignition: test_burns), and what this tests is the loss.
    other = DEFAULT_SPACECRAFT[1]
    other = replace(other, propulsion=replace(other.propulsion, thrust_n=math.inf))
    sim = MissionSim([DOOMED, other])
    alone = MissionSim([other])                     # the same spacecraft without the doomed one
    burns = {0: [0.0, 0.1, 0.0], 3: [0.05, 0.0, 0.0], 4: [0.0, 0.0, -0.1]}
    for k in range(6):
        for s in (sim, alone):
            s.advance_to(s.slot_time(k))
            if k in burns:
                s.submit_command(other.name, burns[k], s.slot_time(k), 'eci')
        if k < 3:
            sim.submit_command('doomed', [0.0, 0.0, 0.001], sim.slot_time(k), 'eci')
            if k == 0:      # a command buffered for after the loss (~2554 s) is dropped then
                sim.submit_command('doomed', [0.0, 0.0, 0.001], sim.slot_time(5), 'eci')
        else:
            assert sim.craft['doomed'].lost and 'doomed' not in sim.missing_commands()
            assert sim.craft['doomed'].commands == {}
            with pytest.raises(CommandRejected, match=r'doomed was lost at t = 2\d{3}\.\d s'):
                sim.submit_command('doomed', [0.0, 0.0, 0.001], sim.slot_time(k), 'eci')
        sim.apply_slot()
        alone.apply_slot()
    frozen_r = sim.craft['doomed'].r_km.copy()
    sim.advance_to(sim.slot_time(6))
    alone.advance_to(alone.slot_time(6))
    d = sim.craft['doomed']
    assert d.rejected == 3 and np.all(d.r_km == frozen_r) and d.missed_slots == 0
    np.testing.assert_allclose(sim.craft[other.name].r_km, alone.craft[other.name].r_km,
                               rtol=0, atol=1e-9)
    assert sim.craft[other.name].dv_total_kms == pytest.approx(0.1 + 0.05 + 0.1)
    assert sim.missing_commands() == [other.name]      # lockstep waits only for the living
    sim.submit_command(other.name, [0.0, 0.0, 0.0], sim.slot_time(6), 'eci')
    assert sim.has_commands_for_next_slot()            # the lost one is not waited for
    errors = [e for e in sim.pop_events() if e.level == 'error']
    assert len(errors) == 1 and errors[0].name == 'doomed'


def test_low_perigee_is_a_warning_and_a_start_below_the_minimum_is_a_loss():
    sim = MissionSim([DOOMED], min_altitude_km=100.0, warn_perigee_alt_km=200.0)
    (ev,) = sim.pop_events()
    assert ev.level == 'warn' and 'perigee altitude 49.9 km is below the planner minimum' in \
        ev.text
    assert sim.craft['doomed'].perigee_low and not sim.craft['doomed'].lost
    # With the threshold above its apoapsis altitude (1194 km, where it starts) it is lost
    # at once.
    sim = MissionSim([DOOMED], min_altitude_km=1300.0)
    sc = sim.craft['doomed']
    assert sc.lost and sc.lost_time_s == 0.0 and 'starts at or below' in sc.lost_reason
    with pytest.raises(ValueError, match='min_altitude_km=-5.0 must be'):
        MissionSim([DOOMED], min_altitude_km=-5.0)


def test_a_burn_that_lowers_the_perigee_warns_once_and_is_a_loss_at_the_crossing():
    # Circular at 500 km. Slot 0: a retrograde burn at what becomes apoapsis, by vis-viva
    # v = sqrt(μ (2/r0 − 1/a)) with a = (r0 + rp)/2, puts the perigee at 150 km: below the
    # planner minimum (200 km, a warning) but above the loss altitude (100 km). Δv = 100.03 m/s.
    r0, rp = R_EARTH_KM + 500.0, R_EARTH_KM + 150.0
    dv1 = math.sqrt(MU / r0) - math.sqrt(MU * (2 / r0 - 2 / (r0 + rp)))
    low = Spacecraft('low', a_km=r0, e=0.0, i_deg=51.6, raan_deg=10.0, argp_deg=0.0,
                     nu_deg=0.0, propulsion=Propulsion(150.0, 290.0, 310.0))   # impulses
    sim = MissionSim([low], min_altitude_km=100.0, warn_perigee_alt_km=200.0)
    sc = sim.craft['low']
    assert sim.pop_events() == []
    sim.submit_command('low', -dv1 * sc.v_kms / np.linalg.norm(sc.v_kms), 0.0, 'eci')
    sim.apply_slot()
    assert sc.perigee_alt_km == pytest.approx(150.0, abs=1e-6)
    (ev,) = sim.pop_events()
    assert ev.level == 'warn' and 'perigee altitude 150.0 km' in ev.text
    # Slot 1 (1200 s, descending): 50 m/s more retrograde takes the perigee to ~31 km.
    sim.advance_to(1200.0)
    sim.submit_command('low', -0.05 * sc.v_kms / np.linalg.norm(sc.v_kms), 1200.0, 'eci')
    sim.apply_slot()
    r1, v1 = sc.r_km.copy(), sc.v_kms.copy()
    assert sc.perigee_alt_km < 100.0 and not sc.lost
    assert [e for e in sim.pop_events() if e.level == 'warn'] == []     # still low: no repeat
    sim.advance_to(2400.0)
    sim.apply_slot()
    sim.advance_to(3600.0)
    t_ivp = 1200.0 + ivp_descent_time_s(r1, v1, 2400.0)                 # independent oracle
    assert 1200.0 < t_ivp < 3600.0
    # The two-body crossing is exact; measured like the other two-body cases (< 1e-6 s).
    assert sc.lost and sc.lost_time_s == pytest.approx(t_ivp, abs=1e-6)
    assert np.linalg.norm(sc.r_km) == pytest.approx(R_MIN, abs=1e-5)


def test_a_burn_is_checked_against_the_propellant_left_at_the_current_mass():
    # 100 kg dry + 50 kg, Isp 300 s: ve = 2.941995 km/s, capacity ve ln(150/100) = 1.192876
    # km/s. Burns add up in Δv (rocket equation), so after 0.8 and 0.39 km/s exactly
    # 1.192876 − 1.19 = 2.876 m/s are left. The 0.39 km/s burn needs 150 e^(−0.8/ve)
    # (1 − e^(−0.39/ve)) = 14.19 kg of the 14.29 kg left: it fits at the current mass (from
    # the wet mass it would need 18.6 kg). A 0.1 km/s burn after it does not fit: refused.
    prop = Propulsion(100.0, 50.0, 300.0)
    ve = 300.0 * G0_MPS2 / 1000.0
    sim = _one(prop)
    delivered = _fly_commands(sim, 'sat2', [[0.8, 0, 0], [0, 0.39, 0], [0, 0, 0.1]])
    sc = sim.craft['sat2']
    np.testing.assert_allclose(delivered[1], [0, 0.39, 0], atol=1e-15)
    assert np.all(delivered[2] == 0) and sc.refused_burns == 1
    assert sc.dv_left_kms == pytest.approx(ve * math.log(1.5) - 1.19, abs=1e-9)
    assert sc.dv_left_kms == pytest.approx(0.002876, abs=1e-6)
    assert sc.propellant_left_kg == pytest.approx(150.0 * math.exp(-1.19 / ve) - 100.0,
                                                  rel=1e-12)


def test_a_j2_dip_the_starting_osculating_orbit_does_not_show_is_found():
    # Osculating perigee 107 km at the start (apoapsis, ω = 0, i = 51.6°): two-body it never
    # reaches 100 km. With J2 it does, at 2840.8 s (the DOP853 oracle), and is back above
    # 100 km (101.0 km, measured) at 3000 s. One advance_to over 3000 s must still find it:
    # the truth checks in steps of at most 60 s and refreshes the perigee at each.
    a, rp = 7000.0, R_EARTH_KM + 107.0
    sc0 = Spacecraft('dip', a_km=a, e=1 - rp / a, i_deg=51.6, raan_deg=10.0, argp_deg=0.0,
                     nu_deg=180.0)
    r0, v0 = sc0.state_km()
    assert math.isnan(ivp_descent_time_s(r0, v0, 3000.0, j2=False))
    t_ivp = ivp_descent_time_s(r0, v0, 3000.0, j2=True)
    assert t_ivp == pytest.approx(2840.8, abs=0.1)
    sim = MissionSim([sc0], truth_model='j2', slot_s=3600.0, n_slots=1)
    sim.apply_slot()                         # the only slot, idle; then one long advance
    sim.advance_to(3000.0)
    sc = sim.craft['dip']
    # Same margin as the J2 case of the re-entry test (measured there 4e-7 s).
    assert sc.lost and sc.lost_time_s == pytest.approx(t_ivp, abs=1e-3)
