"""Onboard navigation, ROS-free: the rotating Earth, the GNSS receiver, the orbit filter and
the planner flying on its estimate (issue #32).

The filter is checked against the truth it never sees: errors, NEES (the normalised
estimation error squared, χ²(6) when the covariance is honest), the χ² gate on outliers,
the covariance growth of an outage, the resets, and the engine calibration in the closed
loop. Margins are stated next to the measured values they guard.
"""
from __future__ import annotations

import math
from dataclasses import replace
from datetime import datetime, timezone

import numpy as np
import pytest

from orbit_nav.filter import FilterConfig, OrbitFilter, chi2_gate
from orbit_nav.navigator import navigators_for
from orbit_planner.node.params import planner_specs, settings_from
from orbit_planner.onboard.closed_loop import cycles_for, fly_closed_loop
from orbit_planner.types import SlotGrid
from orbit_sim.dynamics import state_from_elements
from orbit_sim.earth import (ecef_to_eci, ecef_to_geodetic, eci_to_ecef, geodetic_to_ecef,
                             gmst_rad, parse_epoch)
from orbit_sim.gnss import GnssConfig, GnssReceiver, fix_to_eci
from orbit_sim.goals import fitness
from orbit_sim.execution import ExecutionError, execution_streams
from orbit_sim.mission import MissionSim
from orbit_sim.propagators import propagate
from orbit_sim.scenario import DEFAULT_SPACECRAFT

NAMES = [s.name for s in DEFAULT_SPACECRAFT]
LO6, HI6 = 1.2373442, 14.4493759          # the two-sided 95 % band of χ²(6)


# ---------------------------------------------------------------------- the Earth
def test_gmst_matches_vallado_example_3_5():
    # Vallado (4th ed.) example 3-5: 1992 Aug 20 12:14 UT1 -> GMST 152.578787810°.
    when = datetime(1992, 8, 20, 12, 14, tzinfo=timezone.utc)
    assert math.degrees(gmst_rad(when)) == pytest.approx(152.578787810, abs=1e-6)


def test_geodetic_round_trip_and_a_known_point():
    # The WGS-84 ellipsoid's equator and pole, and a LEO point, back and forth.
    lat, lon, h = ecef_to_geodetic(np.array([[6378.137, 0, 0], [0, 0, 6356.7523142],
                                             [4000.0, -3000.0, 4500.0]]))
    assert lat[:2] == pytest.approx([0.0, math.pi / 2], abs=1e-12)
    assert h[:2] == pytest.approx([0.0, 0.0], abs=1e-6)             # km: 1 mm
    back = geodetic_to_ecef(lat, lon, h)
    assert np.abs(back[2] - [4000.0, -3000.0, 4500.0]).max() < 1e-9   # km


def test_ecef_rotation_keeps_the_earth_fixed_velocity():
    r, v = np.array([7000.0, 100.0, 50.0]), np.array([0.1, 7.5, 0.2])
    r_e, v_e = eci_to_ecef(r, v, 1.234)
    # |v_ecef| = |v − ω × r|: slower prograde by ω r ≈ 0.51 km/s at 7000 km.
    assert np.linalg.norm(v) - np.linalg.norm(v_e) == pytest.approx(0.51, abs=0.01)
    r2, v2 = ecef_to_eci(r_e, v_e, 1.234)
    assert np.abs(np.concatenate([r2 - r, v2 - v])).max() < 1e-12


def test_a_bad_epoch_is_one_sentence():
    with pytest.raises(ValueError, match=r"^epoch_utc='noon' is not an ISO 8601 UTC time"):
        parse_epoch('noon')


# ---------------------------------------------------------------------- the receiver
def _orbit():
    return state_from_elements(7000.0, 0.01, math.radians(45.0), 0.3, 0.2, 0.1)


def test_fixes_have_the_configured_noise_and_round_trip_to_eci():
    r, v = (np.asarray(x, float) for x in _orbit())
    rx = GnssReceiver(GnssConfig(), np.random.default_rng(3), theta0_rad=0.7, t0_s=0.0)
    errs = []
    for t in range(0, 2000 * 30, 30):
        fix = rx.fix(float(t), r, v)
        rf, vf, cov = fix_to_eci(fix, rx.theta_rad(t))
        errs.append(np.concatenate([rf - r, vf - v]))
    errs = np.array(errs)
    # 1σ per axis 10 m and 0.05 m/s; 2000 draws give the sample σ to ~1.6 %: 5 % margin.
    assert errs[:, :3].std(0) * 1000 == pytest.approx([10.0] * 3, rel=0.05)
    assert errs[:, 3:].std(0) * 1000 == pytest.approx([0.05] * 3, rel=0.05)
    assert cov[0, 0] == pytest.approx(1e-4) and cov[3, 3] == pytest.approx(2.5e-9)
    noiseless = GnssReceiver(GnssConfig(position_sigma_m=0, velocity_sigma_mps=0),
                             np.random.default_rng(0), theta0_rad=0.7, t0_s=0.0)
    rf, vf, _ = fix_to_eci(noiseless.fix(900.0, r, v), noiseless.theta_rad(900.0))
    assert np.abs(rf - r).max() < 1e-9 and np.abs(vf - v).max() < 1e-12


def test_outages_and_outliers():
    r, v = (np.asarray(x, float) for x in _orbit())
    cfg = GnssConfig(position_sigma_m=0, outages_s=((600.0, 1200.0),), outlier_prob=0.5)
    rx = GnssReceiver(cfg, np.random.default_rng(1), theta0_rad=0.0, t0_s=0.0)
    assert rx.fix(600.0, r, v) is None and rx.fix(1199.0, r, v) is None
    fixes = [rx.fix(float(t), r, v) for t in range(1200, 1200 + 60 * 30, 30)]
    bad = [f for f in fixes if f.outlier]
    assert 15 <= len(bad) <= 45                       # 60 fair coins: 30 ± 15
    off = [np.linalg.norm(fix_to_eci(f, rx.theta_rad(f.t_s))[0] - r) for f in bad]
    assert off == pytest.approx([1.0] * len(bad), abs=1e-9)   # km: outlier_m 1000 m


@pytest.mark.parametrize('kwargs, message', [
    (dict(position_sigma_m=-1.0), r'^gnss_position_sigma_m=-1.0 must be a finite number >= 0'),
    (dict(period_s=0.0), r'^gnss_period_s=0.0 must be a positive number of seconds'),
    (dict(outages_s=((500.0, 100.0),)), r'^the GNSS outage \[500, 100\] s must end after'),
    (dict(outlier_prob=1.5), r'^gnss_outlier_prob=1.5 must be in \[0, 1\)'),
])
def test_bad_receiver_settings_are_one_sentence(kwargs, message):
    with pytest.raises(ValueError, match=message):
        GnssConfig(**kwargs)


# ---------------------------------------------------------------------- the filter
def _coast_run(config: GnssConfig, hours: float = 3.0, seed: int = 5, model='j2'):
    """A coasting orbit's fixes through one filter: (times, errors (N, 6), covariances,
    the filter)."""
    r0, v0 = (np.asarray(x, float) for x in _orbit())
    rx = GnssReceiver(config, np.random.default_rng(seed), theta0_rad=0.4, t0_s=0.0)
    f = OrbitFilter(FilterConfig(truth_model=model))
    times, errs, covs = [], [], []
    for t in np.arange(0.0, hours * 3600.0, config.period_s):
        r, v = (x[0] for x in propagate(r0[None], v0[None], float(t), model=model))
        fix = rx.fix(float(t), r, v)
        if fix is None:
            f.predict(float(t))
        else:
            rf, vf, cov = fix_to_eci(fix, rx.theta_rad(fix.t_s))
            if not f.started:
                f.start(t, rf, vf, cov)
            else:
                f.update(t, rf, vf, cov)
        times.append(t)
        errs.append(f.x[:6] - np.concatenate([r, v]))
        covs.append(f.P[:6, :6].copy())
    return np.array(times), np.array(errs), np.array(covs), f


def _nees(errs, covs):
    return np.array([e @ np.linalg.solve(c, e) for e, c in zip(errs, covs)])


def test_filter_meets_the_accuracy_goals_on_a_coast():
    t, e, c, f = _coast_run(GnssConfig())
    after = t >= 1800.0
    pos = math.sqrt(np.mean(np.sum(e[after, :3] ** 2, 1))) * 1000
    vel = math.sqrt(np.mean(np.sum(e[after, 3:] ** 2, 1))) * 1e6
    inside = np.mean((_nees(e[after], c[after]) > LO6) & (_nees(e[after], c[after]) < HI6))
    # Measured 1.6 m, 1.1 mm/s, 0.96 here; the goals are 5 m, 10 mm/s, 0.90.
    assert pos < 5.0 and vel < 10.0 and inside >= 0.90
    assert pos > 0.3                 # a filter that reads the truth would be ~0 (can fail)
    assert f.rejected == 0 and f.resets == 0


def test_gate_rejects_every_kilometre_outlier_and_only_them():
    cfg = GnssConfig(outlier_prob=0.05, outlier_m=1000.0)
    r0, v0 = (np.asarray(x, float) for x in _orbit())
    rx = GnssReceiver(cfg, np.random.default_rng(11), theta0_rad=0.0, t0_s=0.0)
    f = OrbitFilter(FilterConfig(truth_model='j2'))
    verdicts = []
    for t in np.arange(0.0, 4 * 3600.0, 30.0):
        r, v = (x[0] for x in propagate(r0[None], v0[None], float(t), model='j2'))
        fix = rx.fix(float(t), r, v)
        rf, vf, cov = fix_to_eci(fix, rx.theta_rad(t))
        if not f.started:
            if fix.outlier:
                continue
            f.start(t, rf, vf, cov)
            continue
        verdicts.append((fix.outlier, f.update(t, rf, vf, cov).accepted))
    outliers = [acc for bad, acc in verdicts if bad]
    clean = [acc for bad, acc in verdicts if not bad]
    assert len(outliers) >= 10 and not any(outliers)        # every 1 km fix rejected
    # The gate's false-alarm rate is 1e-4 per fix: none of ~450 clean fixes expected.
    assert all(clean)
    assert f.rejected == len(outliers)


def test_outage_grows_the_covariance_then_the_first_fix_is_taken():
    cfg = GnssConfig(outages_s=((3600.0, 3600.0 + 7200.0),))
    t, e, c, f = _coast_run(cfg, hours=4.0)
    sig = np.sqrt(np.trace(c[:, :3, :3], axis1=1, axis2=2)) * 1000      # m
    during = (t >= 3600.0) & (t < 10800.0)
    # Predicting only: the along-track uncertainty grows (the radial part breathes over
    # an orbit, so the trace is compared an orbit, ~98 min, apart).
    at = {h: sig[np.searchsorted(t, 3600.0 + h * 3600.0)] for h in (0.0, 1.6, 1.99)}
    assert sig[t == 3570.0][0] < at[0.0] < at[1.6] < at[1.99]
    assert at[1.99] > 3 * sig[t == 3570.0][0]         # measured 6x (3.0 -> 18 m)
    assert f.rejected == 0                            # the fix after the outage passes
    assert sig[-1] < 0.5 * sig[during][-1]            # and the fixes pull it back


def test_a_broken_covariance_resets_to_the_last_fix_without_nan():
    _, _, _, f = _coast_run(GnssConfig(), hours=0.5)
    t_fix, r_fix, _, _ = f.last_fix
    f.P[0, 0] = -1.0                                  # no longer positive definite
    why = f.predict(f.t_s + 60.0)
    assert why == (f'its covariance is not positive definite: the filter restarted from the '
                   f'fix at t = {t_fix:.1f} s')
    assert np.all(np.isfinite(f.x)) and np.all(np.isfinite(f.P))
    assert np.array_equal(f.x[:3], r_fix) and f.resets == 1
    assert np.all(np.linalg.eigvalsh(f.P) > 0)


def test_a_lost_filter_restarts_from_the_fixes():
    _, _, _, f = _coast_run(GnssConfig(), hours=0.5)
    f.x[:3] += 50.0                                   # 50 km off: every fix fails the gate
    r0, v0 = (np.asarray(x, float) for x in _orbit())
    rx = GnssReceiver(GnssConfig(), np.random.default_rng(2), theta0_rad=0.4, t0_s=0.0)
    results = []
    for t in np.arange(1800.0, 1800.0 + 12 * 30.0, 30.0):
        r, v = (x[0] for x in propagate(r0[None], v0[None], float(t), model='j2'))
        rf, vf, cov = fix_to_eci(rx.fix(float(t), r, v), rx.theta_rad(t))
        results.append(f.update(t, rf, vf, cov))
    assert [u.accepted for u in results[:9]] == [False] * 9
    assert results[9].accepted and results[9].reset.startswith('10 fixes in a row failed')
    assert results[10].accepted and results[11].accepted
    assert np.linalg.norm(f.x[:3] - r) < 0.05         # km: back on the orbit


def test_a_fix_after_a_blind_burn_restarts_a_lost_prediction_at_once():
    """Measured in a campaign: after a 987 m/s burn flown in an outage, the prediction was
    414 km off with a 246 km sigma (NIS 49 > 27.9): ten fixes were rejected before the
    restart. A prediction 100x less certain than the fix (lost_ratio) takes the fix at once;
    a converged filter still rejects a 1 km outlier."""
    _, _, _, f = _coast_run(GnssConfig(), hours=0.5, model='two_body')
    cov = np.diag([1e-4] * 3 + [2.5e-9] * 3)

    def fix_at(t):                           # where the filter's own mean is then
        r, v = propagate(f.x[None, :3], f.x[None, 3:6], t - f.t_s)
        return r[0], v[0]
    t = f.t_s + 30.0
    r, v = fix_at(t)
    outlier = f.update(t, r + [1.0, 0, 0], v, cov)
    assert not outlier.accepted and f.resets == 0            # converged: an outlier
    t += 30.0
    r, v = fix_at(t)
    f.P[:6, :6] = np.diag([246.0 ** 2 / 3] * 3 + [0.155 ** 2 / 3] * 3)
    f.x[:3] += [450.0, 450.0, 450.0]                   # 780 km off, 3.2 sigma per axis: NIS 30
    up = f.update(t, r, v, cov)
    assert up.accepted and f.resets == 1 and up.reset.startswith('a fix failed the χ² gate')
    assert np.array_equal(f.x[:3], r)


def test_chi2_gate_is_the_quantile():
    assert chi2_gate(0.975) == pytest.approx(HI6, rel=1e-6)
    assert chi2_gate(0.9999) == pytest.approx(27.8563, rel=1e-5)   # tables: 27.856


def test_bad_filter_settings_are_one_sentence():
    with pytest.raises(ValueError, match=r'^accel_sigma_kms2=-1.0 must be a finite number'):
        FilterConfig(accel_sigma_kms2=-1.0)
    with pytest.raises(ValueError, match=r"^truth_model must be 'two_body' or 'j2'"):
        FilterConfig(truth_model='sgp4')


# ---------------------------------------------------------------------- the closed loop
def _mission(*, scale=1.0, model='two_body', err=0.0, calibrate=True, seed=0):
    """The bundled four spacecraft flown by their planners on GNSS navigation."""
    ee = ExecutionError(err, 50 * err) if err else ExecutionError()
    sim = MissionSim(DEFAULT_SPACECRAFT, truth_model=model, execution_error=ee,
                     rng=execution_streams(seed, NAMES), gnss={n: GnssConfig() for n in NAMES},
                     gnss_seed=seed, thrust_scale={n: scale for n in NAMES})
    cycles = {}
    for sc in DEFAULT_SPACECRAFT:
        values = {s.name: s.default for s in planner_specs(sc.name)}
        st = settings_from(values)
        cfg = replace(st.ga_config, dv_budget_kms=sc.propulsion.dv_capacity_kms())
        cycles.update(cycles_for([sc.name], st.goal, cfg, SlotGrid(0, 1200, 30),
                                 st.cycle_config))
    navs = navigators_for(sim, magnitude_sigma=err, pointing_sigma_deg=50 * err)
    out = fly_closed_loop(sim, cycles, navigators=navs, calibrate=calibrate)
    return sim, cycles, navs, out


@pytest.fixture(scope='module')
def weak_engine():
    return _mission(scale=0.95)


def test_calibration_finds_a_weak_engine_within_three_burns(weak_engine):
    sim, cycles, navs, out = weak_engine
    for name in NAMES:
        burns = sorted(k for k, dv in out.commands[name].items() if np.any(dv))
        assert len(burns) >= 3
        # The estimate at the slot after the third burn (nothing else changes the scale).
        est = navs[name].slot_estimates[burns[2] + 1]
        # Measured 0.9500 to 1e-4 here (no execution errors); the goal is 0.5 %.
        assert est.thrust_scale == pytest.approx(0.95, rel=0.005)
        assert abs(est.thrust_scale - 0.95) < 5 * est.thrust_scale_sigma + 1e-4
        assert cycles[name].thrust_scale == pytest.approx(0.95, rel=0.005)
        assert out.rejected[name] == []              # calibrated commands fit max_dv


def test_the_weak_engine_mission_meets_the_goal_on_its_estimate(weak_engine):
    sim, cycles, navs, out = weak_engine
    for name in NAMES:
        # Measured 0.0025-0.0066 (a nominal engine: 0.0024); the goal tolerance is 0.01.
        assert float(fitness(cycles[name].goal, sim.elements(name))) < 0.01
        recs = [r for r in out.navigation[name] if r.t_s >= 1800.0 and r.slot is None]
        pos = math.sqrt(np.mean([np.sum(r.error[:3] ** 2) for r in recs])) * 1000
        assert 0.3 < pos < 5.0                       # measured 1.4-2.3 m
        # 1200 clean fixes each at a false-alarm rate of 1e-4, the first after a burn the
        # least Gaussian: measured 0-1 rejected; a filter that lost a burn rejects them all.
        assert navs[name].filter.rejected <= 2 and navs[name].filter.resets == 0


def test_without_calibration_the_engine_is_flown_as_its_datasheet(weak_engine):
    # The planner told nothing: its cycles keep scale 1 and replan more (measured 3-4
    # plans against 2-3), the filter still sees the weak engine.
    sim, cycles, navs, out = _mission(scale=0.95, calibrate=False)
    _, cal_cycles, _, _ = weak_engine
    assert all(cycles[n].thrust_scale == 1.0 for n in NAMES)
    assert all(navs[n].filter.thrust_scale == pytest.approx(0.95, rel=0.005) for n in NAMES)
    assert sum(len(cycles[n].history) for n in NAMES) > \
        sum(len(cal_cycles[n].history) for n in NAMES)


def test_a_slot_without_any_fix_flies_idle_with_a_warning():
    sim = MissionSim(DEFAULT_SPACECRAFT[:1], truth_model='two_body',
                     gnss={NAMES[0]: GnssConfig(outages_s=((0.0, 2500.0),))}, gnss_seed=1)
    st = settings_from({s.name: s.default for s in planner_specs(NAMES[0])})
    cycles = cycles_for(NAMES[:1], st.goal, st.ga_config, SlotGrid(0, 1200, 30),
                        st.cycle_config)
    sim.n_slots = 30
    navs = navigators_for(sim)
    out = fly_closed_loop(sim, cycles, navigators=navs)
    texts = [r.message for r in out.reports[NAMES[0]] if 'no navigation estimate' in r.message]
    assert texts[:2] == ['slot 0: no navigation estimate yet (no GNSS fix): flying it idle',
                         'slot 1: no navigation estimate yet (no GNSS fix): flying it idle']
    assert not any(np.any(out.commands[NAMES[0]].get(k, np.zeros(3))) for k in (0, 1, 2))
    assert navs[NAMES[0]].slot_estimates[3].t_s == 3600.0


def test_a_calibrated_command_never_asks_for_more_than_the_simulator_takes():
    """Planned at one thrust-scale estimate, sent at the next: a burn at the cap over a
    lower scale would ask for more than max_dv (the simulator refused such a 1000.0 m/s
    command of a fleet demo); it is cut to the cap instead."""
    from orbit_planner.onboard.calibration import EngineCalibration
    from orbit_planner.search.profiles import ga_config
    from orbit_planner.types import Command
    cal = EngineCalibration(replace(ga_config('fuel'), max_burn_kms=1.0))
    planned = cal.calibrated(ga_config('fuel'), 0.97).max_burn_kms      # 0.97 km/s
    cal.calibrated(ga_config('fuel'), 0.95)                             # a later estimate
    sent = cal.command(Command(3, 3600.0, np.array([planned, 0.0, 0.0])))
    assert float(np.linalg.norm(sent.dv_kms)) == pytest.approx(1.0, abs=1e-15)
    small = cal.command(Command(3, 3600.0, np.array([0.0, 0.19, 0.0])))
    assert small.dv_kms[1] == pytest.approx(0.2)                       # 0.19 / 0.95
    with pytest.raises(ValueError, match=r'^a thrust scale must be in \(0.1, 10\), not 0.0'):
        cal.calibrated(ga_config('fuel'), 0.0)
