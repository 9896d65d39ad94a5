"""Finite burns (orbit_sim.burns): an independent integrator, the impulse limit, the rocket
equation, refusals, and with thrust_n = inf the impulse (to the bit in one process, to
1e-12 of the impulsive truth of f7bd8e8 written on another machine)."""
import ast
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy import integrate

from orbit_sim import burns
from orbit_sim import dynamics as dyn
from orbit_sim import propagators as prop
from orbit_sim.frames import vnb_basis
from orbit_sim.execution import ExecutionError
from orbit_sim.mission import MissionSim
from orbit_sim.scenario import DEFAULT_SPACECRAFT
from orbit_sim.spacecraft import G0_MPS2, Propulsion, burn_duration_s, propellant_for_dv_kg

MU = dyn.MU_EARTH_KM3_S2


def _rhs(thrust_n, isp_s, u, steering, j2):
    """scipy's right-hand side: gravity (+ J2), thrust F/m along u, mass flow F/(Isp g0)."""
    def f(_t, y):
        r, v, m = y[:3], y[3:6], y[6]
        acc = -MU * r / np.linalg.norm(r) ** 3
        if j2:
            acc = acc + prop.j2_acceleration(r[None, :])[0]
        d = u if steering == 'inertial' else vnb_basis(r, v).T @ u
        acc = acc + thrust_n / m / 1000.0 * d
        return np.concatenate([v, acc, [-thrust_n / (isp_s * G0_MPS2)]])
    return f


@pytest.mark.parametrize('steering', ['inertial', 'vnb'])
@pytest.mark.parametrize('j2', [False, True])
def test_a_20_minute_burn_agrees_with_scipy_dop853(steering, j2):
    """A 1200 s burn at 100 N from 440 kg (262 m/s) against solve_ivp DOP853 at rtol 1e-13:
    the end positions agree to 1 mm (measured: 0.30-0.32 mm), the velocities to 1e-9 km/s
    (measured: 2.5-2.7e-10), the masses to 1 µg (measured: below 3e-13 kg)."""
    r0, v0 = dyn.state_from_elements(9000.0, 0.1, 1.2, 0.3, 0.7, 0.4)
    u = np.array([0.6, -0.48, 0.64])
    thrust, isp, m0, t_b = 100.0, 310.0, 440.0, 1200.0
    sol = integrate.solve_ivp(_rhs(thrust, isp, u, steering, j2), (0, t_b),
                              np.concatenate([r0, v0, [m0]]), method='DOP853',
                              rtol=1e-13, atol=1e-12)
    for backend in ('numpy', 'auto'):
        r, v, m = prop.integrate_burn(r0, v0, m0, t_b, u, thrust_n=thrust, isp_s=isp,
                                      steering=steering, j2=j2, backend=backend)
        assert np.linalg.norm(r[0] - sol.y[:3, -1]) < 1e-6, backend     # km; 0.32 mm
        assert np.linalg.norm(v[0] - sol.y[3:6, -1]) < 1e-9, backend
        assert abs(m[0] - sol.y[6, -1]) < 1e-9, backend


def test_compiled_burn_loop_matches_numpy_on_a_batch_of_different_burns():
    """Both backends on rows of different lengths, thrusts and directions, one NaN row."""
    rng = np.random.default_rng(5)
    r, v = dyn.state_from_elements(rng.uniform(7000, 20000, 4), rng.uniform(0, 0.3, 4),
                                   rng.uniform(0, 3, 4), 1.0, 2.0, rng.uniform(0, 6, 4))
    r[2] = np.nan
    u = rng.normal(size=(4, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    kw = dict(thrust_n=[22.0, 400.0, 100.0, 1000.0], isp_s=310.0, j2=True)
    for steering in ('inertial', 'vnb'):
        ref = prop.integrate_burn(r, v, [400, 300, 200, 250], [1200, 30, 600, -400], u,
                                  steering=steering, backend='numpy', **kw)
        got = prop.integrate_burn(r, v, [400, 300, 200, 250], [1200, 30, 600, -400], u,
                                  steering=steering, **kw)
        assert np.all(np.isnan(got[0][2])) and np.all(np.isnan(ref[0][2]))
        for a, b in zip(ref, got):
            assert np.nanmax(np.abs(a - b)) < 1e-9, steering


def test_burn_duration_and_end_mass_are_the_rocket_equations():
    """t_b = m Isp g0 (1 - exp(-dv / Isp g0)) / F, and the integrated mass after a centred
    burn equals m0 - Δm of the rocket equation (to 1e-9 kg)."""
    m0, dv, isp, thrust = 440.0, 0.2, 310.0, 400.0
    ve = isp * G0_MPS2
    assert float(burn_duration_s(m0, dv, isp, thrust)) == pytest.approx(
        m0 * ve * (1 - math.exp(-dv * 1000 / ve)) / thrust, rel=1e-14)
    assert float(burn_duration_s(m0, dv, isp, math.inf)) == 0.0
    r0, v0 = dyn.state_from_elements(10000.0, 0.12, 1.2, 0.3, 0.7, 0.0)
    for model in ('two_body', 'j2'):
        _, _, m1, t_b = burns.fly_centred(r0, v0, m0, [0.0, 0.2, 0.0], thrust_n=thrust,
                                          isp_s=isp, model=model)
        assert t_b[0] == pytest.approx(212.919, abs=1e-3)
        assert m1[0] == pytest.approx(m0 - float(propellant_for_dv_kg(m0, dv, isp)), abs=1e-9)


@pytest.mark.parametrize('model', ['two_body', 'j2'])
def test_a_very_large_thrust_is_the_impulse(model):
    """F -> inf: the centred burn's equivalent state tends to the impulse v + Δv. The
    velocity agrees to 1e-10 km/s; the position offset shrinks as 1/F (the mass drops
    during the burn, so its second half pushes harder): measured 7.7e-6 km at 1e7 N
    (8 ms), 7.7e-8 km at 1e9 N. At 400 N (213 s) the orbit 3000 s on differs from the
    impulse's by 0.936 km in its largest component (measured: 0.9357 two-body, 0.9366 J2;
    asserted to 2 %: both models, with room for another machine's last bits). (A
    VNB-steered burn has no such limit: its own Δv turns the frame it is fixed in.)"""
    r0, v0 = dyn.state_from_elements(10000.0, 0.12, 1.2, 0.3, 0.7, 0.0)
    dv = np.array([0.1, 0.15, -0.05])
    for steering in ('inertial',):
        off = {}
        for thrust in (1e7, 1e9):
            r, v, _, _ = burns.fly_centred(r0, v0, 440.0, dv, thrust_n=thrust, isp_s=310.0,
                                           steering=steering, model=model)
            assert np.max(np.abs(v[0] - (v0 + dv))) < 1e-10, (steering, thrust)
            off[thrust] = float(np.linalg.norm(r[0] - r0))
        assert off[1e7] == pytest.approx(7.66e-6, rel=0.05), steering
        assert off[1e9] == pytest.approx(off[1e7] / 100, rel=0.05), steering
    r, v, _, _ = burns.fly_centred(r0, v0, 440.0, dv, thrust_n=400.0, isp_s=310.0, model=model)
    r1, _ = burns.coast(r, v, 3000.0, model)
    r2, _ = burns.coast(r0[None, :], (v0 + dv)[None, :], 3000.0, model)
    assert float(np.max(np.abs(r1 - r2))) == pytest.approx(0.936, rel=0.02)


def _inf_thrust(spacecraft):
    return [replace(s, propulsion=replace(s.propulsion, thrust_n=math.inf)) for s in spacecraft]


def _golden_impulse_truth():
    """test/data's table by (model, spacecraft): [r_km x3, v_kms x3, propellant kg], refused."""
    rows = {}
    golden = Path(__file__).with_name('data').joinpath('impulse_truth_f7bd8e8.txt')
    for line in golden.read_text().splitlines():
        if line.startswith('#'):
            continue
        model, name, rest = line.split(' ', 2)
        values, refused = rest.rsplit(' ', 1)
        rows[model, name] = (np.array(ast.literal_eval(values)), int(refused))
    return rows


# The golden table was written on another machine: its last bits are that machine's libm
# and SIMD rounding. Measured here: two_body sat1 off by 1.8e-15 of |r| (17 nm) and of |v|,
# its propellant and the other seven rows equal to the bit. 1e-12 relative (~10 µm, ~5e-12
# km/s, ~1e-10 kg) is 500 times that, and 2000 times below the 2.4e-9 of |r| (22 mm) the
# mission ends off when its burns fly as 1e9 N arcs instead of impulses (measured).
GOLDEN_REL = 1e-12


def test_infinite_thrust_flies_the_impulses_of_f7bd8e8():
    """A 6-slot mission (execution errors, a refusal) with thrust_n = inf: every final state
    and tank equals what the impulsive truth of f7bd8e8 gave (the table in test/data was
    written by that code on another machine) to 1e-12 relative, the refusals exactly."""
    want = _golden_impulse_truth()
    got = {}
    for model in ('two_body', 'j2'):
        sim = MissionSim(_inf_thrust(DEFAULT_SPACECRAFT), n_slots=6, truth_model=model,
                         max_dv_kms=2.0, execution_error=ExecutionError(0.05, 1.0),
                         rng=np.random.default_rng(7))
        cmds = np.random.default_rng(3).normal(0, 0.15, (6, 4, 3))
        cmds[2, 3] = [1.9, 0.0, 0.0]
        for k in range(6):
            sim.advance_to(sim.slot_time(k))
            for j, name in enumerate(sim.names):
                sim.submit_command(name, cmds[k, j], sim.slot_time(k), 'eci')
            sim.apply_slot()
        sim.advance_to(sim.end_time_s)
        for n, sc in sim.craft.items():
            got[model, n] = (np.array([*sc.r_km, *sc.v_kms, sc.propellant_left_kg]),
                             sc.refused_burns)
    assert sorted(got) == sorted(want)
    for key, (values, refused) in got.items():
        ref, ref_refused = want[key]
        assert refused == ref_refused, key
        for part in (slice(0, 3), slice(3, 6), slice(6, 7)):       # r, v, propellant
            err = np.linalg.norm(values[part] - ref[part])
            assert err <= GOLDEN_REL * np.linalg.norm(ref[part]), (key, part, err)
    assert sum(r for _, r in got.values()) == 2                  # sat4's 1.9 km/s, each model


# fly_centred computes t_b x F = 0 s x inf N for its impulse rows before it overwrites them.
@pytest.mark.filterwarnings('ignore:invalid value encountered in multiply:RuntimeWarning')
@pytest.mark.parametrize('model', ['two_body', 'j2'])
def test_infinite_thrust_is_the_plain_impulse_to_the_bit(model):
    """In one process: ``fly_centred`` at thrust_n = inf (as ``engine.predict_plan`` calls
    it) leaves r as it is and gives v + Δv and m minus the rocket equation's propellant to
    the bit, for either steering, with t_b = 0."""
    rng = np.random.default_rng(11)
    r0, v0 = dyn.state_from_elements(rng.uniform(7000, 20000, 4), rng.uniform(0, 0.3, 4),
                                     rng.uniform(0, 3, 4), 1.0, 2.0, rng.uniform(0, 6, 4))
    dv = rng.normal(0, 0.2, (4, 3))
    m0 = rng.uniform(150, 450, 4)
    want_m = m0 - propellant_for_dv_kg(m0, np.linalg.norm(dv, axis=1), 310.0)
    for steering in ('inertial', 'vnb'):
        r, v, m, t_b = burns.fly_centred(r0, v0, m0, dv, thrust_n=math.inf, isp_s=310.0,
                                         steering=steering, model=model)
        np.testing.assert_array_equal(r, r0)
        np.testing.assert_array_equal(v, v0 + dv)
        np.testing.assert_array_equal(m, want_m)
        np.testing.assert_array_equal(t_b, np.zeros(4))
        assert np.all(m < m0 - 1.0), steering                # every burn used propellant


def _one(thrust_n, propellant_kg=290.0, **kw):
    p = Propulsion(150.0, propellant_kg, 310.0, thrust_n)
    return MissionSim([replace(DEFAULT_SPACECRAFT[0], propulsion=p)], n_slots=4, **kw)


def _fly(sim, dvs):
    """Fly ``dvs`` from slot 1 (slot 0 idle: no finite burn can ignite before the mission
    starts), each command sent at its slot's command deadline, as lockstep does."""
    sim.advance_to(sim.slot_time(0))
    sim.apply_slot()
    for k, dv in enumerate(dvs, start=1):
        sim.advance_to(sim.command_deadline_s(k))
        sim.submit_command('sat1', dv, sim.slot_time(k), 'eci')
        sim.advance_to(sim.slot_time(k))
        sim.apply_slot()
    return sim.craft['sat1'], [e.text for e in sim.pop_events()]


def test_burns_longer_than_their_window_are_refused_and_counted():
    """At 100 N from 440 kg, 285 m/s take 1200 s (a whole slot): 250 m/s fly, 300 m/s are
    refused with one sentence, and that slot is idle."""
    sc, events = _fly(_one(100.0), [[0.3, 0, 0], [0.25, 0, 0], [0, 0, 0]])
    assert sc.refused_burns == 1
    assert sc.dv_total_kms == pytest.approx(0.25, abs=1e-12)
    assert events == ['sat1: burn of 300.0 m/s at slot 1 refused: at 100 N from 440.0 kg it '
                      'lasts 1257 s, longer than its window of 1200 s (half a slot on each '
                      'side); flying idle.']
    assert sc.last_burn.slot == 2 and sc.last_burn.duration_s == pytest.approx(1055.9, abs=0.1)
    assert sc.last_burn.start_s == pytest.approx(2400 - 1055.9 / 2, abs=0.1)
    assert sc.burn_s_max == sc.burn_s_total == sc.last_burn.duration_s


def test_an_execution_error_changes_the_thrust_not_the_burn_time():
    """The engine burns for the commanded t_b: an execution error of the magnitude (+11 %,
    seed 0) is a thrust-level error, so slot 0's 1175 s burn stays 1175 s (it delivers 11 %
    more at 11 % more thrust and mass flow), never outgrows its window, and slot 1's burn
    flies (nothing overlaps). Issue #18: no burn longer than its window."""
    sim = _one(100.0, execution_error=ExecutionError(0.2, 0.0), rng=np.random.default_rng(0))
    m0 = sim.craft['sat1'].mass_kg
    t_cmd = float(burn_duration_s(m0, 0.28, 310.0, 100.0))
    sc, events = _fly(sim, [[0.28, 0, 0]])
    assert events == [] and sc.refused_burns == 0
    assert sc.last_burn.duration_s == pytest.approx(t_cmd, rel=1e-12) and t_cmd < 1200.0
    factor = sc.last_burn.dv_kms / 0.28
    assert factor == pytest.approx(1.11, abs=0.01)
    # The rocket equation at the delivered Δv: the propellant the stronger thrust used.
    assert m0 - sc.mass_kg == pytest.approx(float(propellant_for_dv_kg(m0, 0.28 * factor,
                                                                       310.0)), rel=1e-9)
    sim2 = _one(100.0, execution_error=ExecutionError(0.2, 0.0), rng=np.random.default_rng(0))
    sc2, events2 = _fly(sim2, [[0.28, 0, 0], [0.28, 0, 0]])
    assert events2 == [] and sc2.refused_burns == 0 and sc2.last_burn.slot == 2
    assert sc2.burn_s_max <= 1200.0


@pytest.mark.parametrize('thrust_n', [100.0, math.inf])
def test_a_weak_engine_burns_the_commanded_time_at_its_true_thrust(thrust_n):
    """``thrust_scale`` 0.95 (issue #32): the 280 m/s command burns its commanded t_b at
    95 % of the datasheet thrust and mass flow, so 95 % of the propellant goes and the Δv is
    the rocket equation's for it (265.4 m/s of 280 at 100 N); an impulse is 95 % of its
    size."""
    sim = _one(thrust_n, thrust_scale={'sat1': 0.95})
    m0 = sim.craft['sat1'].mass_kg
    sc, events = _fly(sim, [[0.28, 0, 0]])
    need = float(propellant_for_dv_kg(m0, 0.28, 310.0))
    if math.isinf(thrust_n):
        assert sc.last_burn.dv_kms == pytest.approx(0.266, rel=1e-12)
        return
    assert events == [] and sc.last_burn.duration_s == pytest.approx(
        float(burn_duration_s(m0, 0.28, 310.0, thrust_n)), rel=1e-12)
    assert m0 - sc.mass_kg == pytest.approx(0.95 * need, rel=1e-12)
    dv = 310.0 * G0_MPS2 / 1000.0 * math.log(m0 / (m0 - 0.95 * need))
    assert sc.last_burn.dv_kms == pytest.approx(dv, rel=1e-12)
    assert dv / 0.28 == pytest.approx(0.9478, abs=1e-4)    # not 0.95: the rocket equation


def test_a_burn_that_needs_more_propellant_than_is_left_is_refused():
    sc, events = _fly(_one(400.0, propellant_kg=5.0), [[0.3, 0, 0], [0.01, 0, 0]])
    assert sc.refused_burns == 1 and 'kg of propellant' in events[0]
    assert sc.last_burn.slot == 2 and sc.dv_total_kms == pytest.approx(0.01, abs=1e-12)


@pytest.mark.parametrize('bad', [0.0, -5.0, math.nan, 'x'])
def test_a_bad_thrust_is_one_sentence(bad):
    with pytest.raises(ValueError, match=r'^thrust_n=.* must be a (positive thrust|number)'):
        Propulsion(150.0, 290.0, 310.0, bad)
    with pytest.raises(ValueError, match="steering='body' must be one of inertial, vnb"):
        Propulsion(150.0, 290.0, 310.0, 400.0, 'body')
