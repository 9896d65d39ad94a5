"""The simulator's ROS-free core (orbit_sim/mission.py), driven directly: no rclpy.init."""
import math
from dataclasses import replace

import numpy as np
import pytest

from orbit_sim import dynamics as dyn
from orbit_sim.execution import ExecutionError
from orbit_sim.mission import SLOT_TIME_TOL_S, CommandRejected, MissionSim, slot_index_at
from orbit_sim.scenario import DEFAULT_SPACECRAFT, Spacecraft

# Impulsive copies of the bundled sat1, sat2: these tests check the slot grid and the
# impulse bookkeeping; finite burns (the bundled 400 N) are test_burns.py's.
SAT1, SAT2 = (replace(s, propulsion=replace(s.propulsion, thrust_n=math.inf))
              for s in DEFAULT_SPACECRAFT[:2])


def _sim(**kw):
    kw.setdefault('max_dv_kms', 0.5)
    return MissionSim([SAT1, SAT2], **kw)


# ------------------------------------------------------------------ slot grid
def test_slot_grid_times_and_lookup_with_a_start_offset():
    sim = _sim(slot_s=600.0, n_slots=4, start_time_s=100.0)
    assert [sim.slot_time(k) for k in range(4)] == [100.0, 700.0, 1300.0, 1900.0]
    assert sim.end_time_s == 2500.0 and sim.next_slot_time == 100.0
    assert sim.t_s == 100.0 and not sim.complete
    assert sim.slot_index(1300.0) == 2
    assert sim.slot_index(1300.0 + 0.9 * SLOT_TIME_TOL_S) == 2      # within the tolerance
    assert sim.slot_index(1300.0 + 2 * SLOT_TIME_TOL_S) is None     # just outside it
    assert sim.slot_index(1000.0) is None                           # between slots
    assert slot_index_at(-500.0, 100.0, 600.0) == -1                # before the grid: k < 0


# ------------------------------------------------------------------ command checks
@pytest.mark.parametrize('dv, stamp, frame, reason', [
    ([0.1, 0, 0], 0.0, 'base_link', "frame 'base_link' is not 'eci'"),
    ([math.nan, 0, 0], 0.0, 'eci', 'the Δv is not a finite 3-vector'),
    ([0.1, 0], 0.0, 'eci', 'the Δv is not a finite 3-vector'),
    ([0.1, 0, 0], math.inf, 'eci', 'the stamp is not a finite time'),
    ([0.4, 0.4, 0], 0.0, 'eci', '|Δv| = 565.7 m/s exceeds the limit of 500.0 m/s'),
    ([0.1, 0, 0], 10.5, 'eci', 'stamp 10.500 s is not a slot time (slots every 1200 s from 0 s)'),
    ([0.1, 0, 0], 36000.0, 'eci', 'slot 30 is beyond the last slot 29'),
    ([0.1, 0, 0], -1200.0, 'eci', 'slot -1 is in the past (next slot is 0)'),
])
def test_bad_commands_are_rejected_with_one_sentence_and_counted(dv, stamp, frame, reason):
    sim = _sim()
    with pytest.raises(CommandRejected) as info:
        sim.submit_command('sat1', dv, stamp, frame)
    assert str(info.value) == reason
    assert sim.craft['sat1'].rejected == 1 and sim.craft['sat2'].rejected == 0
    assert sim.craft['sat1'].commands == {}


def test_command_for_an_unknown_spacecraft_and_a_past_slot():
    sim = _sim()
    with pytest.raises(CommandRejected, match="unknown spacecraft 'sat9'"):
        sim.submit_command('sat9', [0, 0, 0], 0.0, 'eci')
    sim.apply_slot()
    with pytest.raises(CommandRejected, match=r'slot 0 is in the past \(next slot is 1\)'):
        sim.submit_command('sat1', [0.1, 0, 0], 0.0, 'eci')
    assert sim.craft['sat1'].rejected == 1


def test_a_later_command_for_the_same_slot_replaces_the_earlier_one():
    sim = _sim()
    assert sim.submit_command('sat1', [0.1, 0, 0], 1200.0, 'eci') == 1
    assert sim.submit_command('sat1', [0, 0.2, 0], 1200.0 + 1e-4, 'eci') == 1
    assert list(sim.craft['sat1'].commands) == [1]
    np.testing.assert_array_equal(sim.craft['sat1'].commands[1], [0, 0.2, 0])


def test_lockstep_bookkeeping_of_who_has_commanded_the_next_slot():
    sim = _sim()
    assert not sim.has_commands_for_next_slot() and sim.missing_commands() == ['sat1', 'sat2']
    sim.submit_command('sat2', [0, 0, 0], 0.0, 'eci')
    sim.submit_command('sat1', [0, 0, 0], 1200.0, 'eci')     # for a later slot: not this one
    assert sim.missing_commands() == ['sat1']
    sim.submit_command('sat1', [0, 0, 0], 0.0, 'eci')
    assert sim.has_commands_for_next_slot() and sim.missing_commands() == []


# ------------------------------------------------------------------ time
def test_advance_to_never_skips_an_impulse_nor_runs_backwards():
    sim = _sim()
    with pytest.raises(ValueError, match='would skip a slot impulse'):
        sim.advance_to(1.0)                  # slot 0 at t = 0 is not applied yet
    sim.apply_slot()
    sim.advance_to(600.0)
    with pytest.raises(ValueError, match='does not run backwards'):
        sim.advance_to(599.0)
    with pytest.raises(ValueError, match='would skip a slot impulse'):
        sim.advance_to(1200.0 + 1e-6)
    with pytest.raises(ValueError, match='away from a slot time'):
        sim.apply_slot()


def test_truth_returns_after_one_period_and_conserves_energy():
    """Two-body truth: after one orbital period a spacecraft is back where it was."""
    for spec in DEFAULT_SPACECRAFT:
        sim = MissionSim([spec], slot_s=40000.0, n_slots=1)
        sc = sim.craft[spec.name]
        r0 = sc.r_km.copy()
        sim.apply_slot()                                  # slot 0, idle
        assert sc.missed_slots == 1
        e0 = 0.5 * sc.v_kms @ sc.v_kms - dyn.MU_EARTH_KM3_S2 / np.linalg.norm(sc.r_km)
        period_s = 2 * math.pi * math.sqrt(spec.a_km ** 3 / dyn.MU_EARTH_KM3_S2)
        sim.advance_to(period_s / 3)
        sim.advance_to(period_s)
        np.testing.assert_allclose(sc.r_km, r0, atol=1e-6)          # km
        e1 = 0.5 * sc.v_kms @ sc.v_kms - dyn.MU_EARTH_KM3_S2 / np.linalg.norm(sc.r_km)
        assert e1 == pytest.approx(e0, rel=1e-12)


def test_apply_slot_delivers_commands_counts_missed_slots_and_completes():
    sim = _sim(slot_s=600.0, n_slots=3)
    v0 = sim.craft['sat1'].v_kms.copy()
    sim.submit_command('sat1', [0.1, 0.0, -0.2], 0.0, 'eci')
    delivered = sim.apply_slot()
    np.testing.assert_array_equal(delivered['sat1'], [0.1, 0.0, -0.2])
    np.testing.assert_allclose(sim.craft['sat1'].v_kms - v0, [0.1, 0.0, -0.2], atol=1e-15)
    np.testing.assert_array_equal(delivered['sat2'], [0, 0, 0])
    assert sim.craft['sat1'].missed_slots == 0 and sim.craft['sat2'].missed_slots == 1
    assert sim.next_slot == 1 and sim.next_slot_time == 600.0
    sim.submit_command('sat2', [0, 0.3, 0], 600.0, 'eci')
    sim.advance_to(600.0)
    sim.apply_slot()
    sim.advance_to(1200.0)
    sim.apply_slot()
    assert sim.craft['sat1'].missed_slots == 2 and sim.craft['sat2'].missed_slots == 2
    assert sim.craft['sat1'].dv_total_kms == pytest.approx(math.hypot(0.1, 0.2), rel=1e-12)
    assert sim.craft['sat2'].dv_total_kms == pytest.approx(0.3, rel=1e-12)
    assert not sim.complete and sim.next_slot_time == math.inf
    sim.advance_to(1800.0)
    assert sim.complete
    with pytest.raises(ValueError, match='away from a slot time'):
        sim.apply_slot()


def test_bad_mission_configuration_is_refused():
    with pytest.raises(ValueError, match='unique'):
        MissionSim([SAT1, SAT1])
    with pytest.raises(ValueError, match='at least one spacecraft'):
        MissionSim([])
    with pytest.raises(ValueError, match="truth_model must be 'two_body' or 'j2'"):
        MissionSim([SAT1], truth_model='sgp4')
    with pytest.raises(ValueError, match='slot_s must be a positive'):
        MissionSim([SAT1], slot_s=math.nan)


# ------------------------------------------------------------------ execution error
def _angles_and_ratios(err, dv, n, seed):
    rng = np.random.default_rng(seed)
    out = np.array([err.apply(dv, rng) for _ in range(n)])
    norm = np.linalg.norm(dv)
    ratio = np.linalg.norm(out, axis=1) / norm
    cosang = np.clip(out @ dv / (np.linalg.norm(out, axis=1) * norm), -1, 1)
    return out, ratio, np.degrees(np.arccos(cosang))


@pytest.mark.parametrize('mag, point_deg, dv', [(0.02, 1.0, [0.2, 0.0, 0.0]),
                                                (0.3, 5.0, [0.0, 0.0, -0.2]),
                                                (0.1, 3.0, [0.1, -0.1, 0.05])])
def test_execution_error_matches_its_sigmas(mag, point_deg, dv):
    """Seeded: delivered magnitudes have mean 1 and sd σ_m; tilts have RMS σ_p.

    n = 4000, seed 11. Measured: sd within 0.3% of σ_m, RMS tilt within 1.1% of σ_p,
    mean within 0.6 standard errors of 1. The bounds (6%, 5%, 3 standard errors) are
    ~5 sampling sigmas (the sample sd scatters by ~1/sqrt(2n) = 1.1%). A σ of 0, or a
    σ ignored (one fixed value for all three cases), fails.
    """
    err = ExecutionError(mag, point_deg)
    dv = np.array(dv)
    out, ratio, ang = _angles_and_ratios(err, dv, 4000, seed=11)
    assert ratio.mean() == pytest.approx(1.0, abs=3 * mag / math.sqrt(4000) + 1e-12)
    assert ratio.std() == pytest.approx(mag, rel=0.06)
    assert np.sqrt(np.mean(ang ** 2)) == pytest.approx(point_deg, rel=0.05)
    # The tilt axis is uniform around the commanded direction: the perpendicular parts
    # average out (measured 2% of their size), and spread equally in every direction
    # across it (the two large eigenvalues of their second moment agree to 6% here;
    # the third is ~0). An azimuth drawn from half a radian gives a ratio near 0.
    u = dv / np.linalg.norm(dv)
    perp = out - np.outer(out @ u, u)
    assert np.linalg.norm(perp.mean(axis=0)) < 0.1 * np.linalg.norm(perp, axis=1).mean()
    eig = np.linalg.eigvalsh(perp.T @ perp / len(perp))
    assert eig[0] < 1e-9 * eig[2] and eig[1] == pytest.approx(eig[2], rel=0.15)


def test_execution_error_never_reverses_a_burn_and_zero_sigma_is_exact():
    """At σ = 0.9 the old factor 1 + σ·N was negative in ~13% of draws; lognormal never."""
    _, ratio, ang = _angles_and_ratios(ExecutionError(0.9, 0.0), np.array([0.0, 0.2, 0.0]),
                                       4000, seed=5)
    assert ratio.min() > 0 and np.all(ang < 1e-6)     # positive; no tilt without σ_p
    assert ratio.std() == pytest.approx(0.9, rel=0.25)    # heavy tail: the sd converges slowly
    exact = ExecutionError()
    rng = np.random.default_rng(0)
    np.testing.assert_array_equal(exact.apply(np.array([0.1, 0.2, 0.3]), rng), [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(ExecutionError(0.5, 5.0).apply(np.zeros(3), rng), np.zeros(3))


def test_execution_error_in_the_sim_is_seeded():
    def flown(seed):
        sim = MissionSim([SAT1], execution_error=ExecutionError(0.05, 2.0),
                         rng=np.random.default_rng(seed))
        sim.submit_command('sat1', [0.2, 0, 0], 0.0, 'eci')
        return sim.apply_slot()['sat1']
    np.testing.assert_array_equal(flown(1), flown(1))
    assert not np.allclose(flown(1), flown(2))
    assert not np.allclose(flown(1), [0.2, 0, 0])


@pytest.mark.parametrize('mag, point', [(-0.1, 0.0), (1.0, 0.0), (0.0, 90.0), (math.nan, 0.0)])
def test_execution_error_refuses_bad_sigmas(mag, point):
    with pytest.raises(ValueError):
        ExecutionError(mag, point)


def test_spacecraft_state_matches_its_elements():
    sc = Spacecraft('x1', a_km=8000.0, e=0.1, i_deg=30.0, raan_deg=40.0, argp_deg=50.0,
                    nu_deg=60.0)
    sim = MissionSim([sc])
    el = sim.elements('x1')
    assert (el.a_km, el.e) == (pytest.approx(8000.0), pytest.approx(0.1))
    assert np.degrees(el.i_rad) == pytest.approx(30.0)


def test_a_burn_to_an_unbound_orbit_is_a_warning_and_a_burn_back_clears_it():
    """sat1 (a 10000 km, e 0.12) raised by 1 km/s prograde at each slot: by vis-viva the
    orbit is bound after the first two burns (ε = v²/2 − μ/r: measured −12.3 and −4.5
    km²/s² one slot later) and unbound after the third (+2.8). A retrograde 1 km/s at the
    next slot binds it again. It is never lost: an escape is a warning."""
    from dataclasses import replace

    from orbit_sim.spacecraft import Propulsion
    sc = replace(SAT1, propulsion=Propulsion(SAT1.propulsion.dry_mass_kg, 3000.0,
                                             SAT1.propulsion.isp_s))
    sim = MissionSim([sc], max_dv_kms=1.0)
    st = sim.craft['sat1']
    escapes = []
    for k, sign in enumerate((1, 1, 1, -1)):
        sim.submit_command('sat1', sign * 0.999 * st.v_kms / np.linalg.norm(st.v_kms),
                           sim.next_slot_time, 'eci')
        sim.apply_slot()
        el = sim.elements('sat1')
        energy = 0.5 * st.v_kms @ st.v_kms - dyn.MU_EARTH_KM3_S2 / np.linalg.norm(st.r_km)
        assert st.escaping == (el.e > 1.0) == (energy > 0) == (k == 2), (k, el.e, energy)
        escapes += [e for e in sim.pop_events() if 'escape' in e.text]
        sim.advance_to(sim.next_slot_time)
    assert len(escapes) == 1 and escapes[0].level == 'warn' and not st.lost
    assert 'slot 2' in escapes[0].text and 'C3 ' in escapes[0].text
    assert 2.0 < float(escapes[0].text.split('energy ')[1].split(' ')[0]) < 3.5
