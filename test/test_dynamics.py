"""Two-body and J2 core against textbook examples, an independent integrator and invariants."""
import numpy as np
import pytest

from orbit_sim import dynamics as dyn
from orbit_sim import propagators as prop

MU = dyn.MU_EARTH_KM3_S2
DEG = np.pi / 180.0


def _two_body_rhs(_t, y):
    """Point-mass gravity for scipy's integrator (km, km/s): the independent oracle."""
    rr = y[:3]
    return np.concatenate([y[3:], -MU * rr / np.linalg.norm(rr) ** 3])


def test_vallado_example_2_4_kepler():
    r0 = np.array([1131.340, -2282.343, 6672.423])
    v0 = np.array([-5.64305, 4.30333, 2.42879])
    r, v = prop.propagate(r0, v0, 40 * 60.0)
    np.testing.assert_allclose(r, [-4219.7527, 4363.0292, -3958.7666], atol=1e-4)
    np.testing.assert_allclose(v, [3.689866, -1.916735, -6.112511], atol=1e-6)


def test_vallado_example_2_5_elements():
    r = np.array([6524.834, 6862.875, 6448.296])
    v = np.array([4.901327, 5.533756, -1.976341])
    el = dyn.elements_from_state(r, v)
    p = el.a_km * (1 - el.e**2)
    assert p == pytest.approx(11067.790, abs=1e-2)
    assert el.a_km == pytest.approx(36127.343, abs=1e-2)
    assert el.e == pytest.approx(0.832853, abs=1e-6)
    assert el.i_rad / DEG == pytest.approx(87.870, abs=1e-3)
    assert el.raan_rad / DEG == pytest.approx(227.89, abs=1e-2)
    assert el.argp_rad / DEG == pytest.approx(53.38, abs=1e-2)
    assert el.nu_rad / DEG == pytest.approx(92.335, abs=1e-3)


def test_vallado_example_2_6_state_from_elements():
    # Vallado's printed answer to the printed digits; it is also the 2-5 state to
    # within what the elements' printed digits carry (0.01° on Ω, ω ≈ 1.6 km).
    p, e = 11067.790, 0.83285
    r, v = dyn.state_from_elements(p / (1 - e**2), e, 87.87 * DEG, 227.89 * DEG,
                                   53.38 * DEG, 92.335 * DEG)
    np.testing.assert_allclose(r, [6525.368, 6861.532, 6449.119], atol=1e-3)
    np.testing.assert_allclose(v, [4.902279, 5.533140, -1.975710], atol=1e-6)
    np.testing.assert_allclose(r, [6524.834, 6862.875, 6448.296], atol=2.0)


def test_curtis_example_3_5_hyperbolic():
    mu = 398600.0
    rp = 6378.0 + 300.0
    r0, v0 = np.array([rp, 0.0, 0.0]), np.array([0.0, 15.0, 0.0])
    el0 = dyn.elements_from_state(r0, v0, mu)
    assert el0.e == pytest.approx(2.7696, abs=1e-4)
    r1, v1 = dyn.propagate_kepler(r0, v0, 4141.0, mu)
    assert dyn.elements_from_state(r1, v1, mu).nu_rad / DEG == pytest.approx(100.0, abs=0.01)
    r2, v2 = dyn.propagate_kepler(r0, v0, 4141.0 + 3 * 3600.0, mu)
    assert np.linalg.norm(r2) == pytest.approx(163180.0, abs=5.0)
    assert np.linalg.norm(v2) == pytest.approx(10.51, abs=0.005)
    assert dyn.elements_from_state(r2, v2, mu).nu_rad / DEG == pytest.approx(107.78, abs=0.005)


def _random_orbits(rng, n, e_max=0.9):
    rp = rng.uniform(6578.0, 45000.0, n)
    e = rng.uniform(0.0, e_max, n)
    a = rp / (1 - e)
    i = rng.uniform(0.0, np.pi, n)
    return a, e, i, rng.uniform(0, 2 * np.pi, n), rng.uniform(0, 2 * np.pi, n), \
        rng.uniform(0, 2 * np.pi, n)


def test_kepler_matches_independent_integration_over_10_hours():
    integrate = pytest.importorskip('scipy.integrate', reason='scipy is the independent oracle')
    rng = np.random.default_rng(7)
    a, e, i, raan, argp, nu = _random_orbits(rng, 12)
    e[:3] = [0.0, 0.5, 0.9]
    i[:3] = [0.0, np.pi / 2, np.pi]
    r0, v0 = dyn.state_from_elements(a, e, i, raan, argp, nu)
    dt = 10 * 3600.0
    r_k, v_k = prop.propagate(r0, v0, dt)

    for n in range(len(a)):
        sol = integrate.solve_ivp(_two_body_rhs, (0, dt), np.concatenate([r0[n], v0[n]]),
                                  method='DOP853', rtol=1e-13, atol=1e-10)
        err_m = np.linalg.norm(sol.y[:3, -1] - r_k[n]) * 1000.0
        assert err_m < 1.0, f'orbit {n}: a={a[n]:.0f} e={e[n]:.2f}, error {err_m:.3f} m'


def test_own_cowell_integrator_agrees_with_kepler():
    rng = np.random.default_rng(11)
    r0, v0 = dyn.state_from_elements(*_random_orbits(rng, 8, e_max=0.7))
    r_k, _ = prop.propagate(r0, v0, 4 * 3600.0)
    r_i, _ = prop.integrate_cowell(r0, v0, 4 * 3600.0, j2=False, rtol=1e-12, atol_km=1e-9)
    assert np.max(np.linalg.norm(r_k - r_i, axis=1)) * 1000 < 1.0


def test_high_eccentricity_and_backwards():
    r0, v0 = dyn.state_from_elements(np.array([60000.0, 30000.0]), np.array([0.99, 0.995]),
                                     0.3, 1.0, 2.0, np.array([0.0, 3.0]))
    for dt in (5000.0, 86400.0, -12345.0):
        r1, v1 = prop.propagate(r0, v0, dt)
        r2, v2 = prop.propagate(r1, v1, -dt)
        np.testing.assert_allclose(r2, r0, rtol=1e-8, atol=1e-6)
        np.testing.assert_allclose(v2, v0, rtol=1e-8, atol=1e-9)


def test_invariants_conserved():
    rng = np.random.default_rng(3)
    r0, v0 = dyn.state_from_elements(*_random_orbits(rng, 200))
    r1, v1 = prop.propagate(r0, v0, rng.uniform(-5e4, 5e4, 200))
    e0, e1 = dyn.orbit_energy(r0, v0), dyn.orbit_energy(r1, v1)
    np.testing.assert_allclose(e1, e0, rtol=1e-11)
    np.testing.assert_allclose(dyn.angular_momentum(r1, v1), dyn.angular_momentum(r0, v0),
                               rtol=1e-10, atol=1e-6)


def _angdiff(a, b):
    return np.abs(np.angle(np.exp(1j * (np.asarray(a) - np.asarray(b)))))


def test_elements_round_trip_random_circular_equatorial():
    rng = np.random.default_rng(5)
    a, e, i, raan, argp, nu = _random_orbits(rng, 300)
    # Singular cases, written in the documented convention.
    e[:40] = 0.0
    argp[:40] = 0.0
    i[20:60] = np.where(np.arange(20, 60) % 2 == 0, 0.0, np.pi)
    raan[20:60] = 0.0
    r, v = dyn.state_from_elements(a, e, i, raan, argp, nu)
    el = dyn.elements_from_state(r, v)
    for arr in el:
        assert np.all(np.isfinite(arr))
    for ang in (el.i_rad, el.raan_rad, el.argp_rad, el.nu_rad):
        assert np.all((ang >= 0) & (ang < 2 * np.pi))
    np.testing.assert_allclose(el.a_km, a, rtol=1e-9)
    np.testing.assert_allclose(el.e, e, atol=1e-9)
    np.testing.assert_allclose(el.i_rad, i, atol=1e-9)
    for got, want in ((el.raan_rad, raan), (el.argp_rad, argp), (el.nu_rad, nu)):
        assert np.max(_angdiff(got, want)) < 1e-9
    r2, v2 = dyn.state_from_elements(*el)
    np.testing.assert_allclose(r2, r, rtol=1e-10, atol=1e-7)
    np.testing.assert_allclose(v2, v, rtol=1e-10, atol=1e-10)


def test_non_finite_row_gives_nan_row_only():
    r0, v0 = dyn.state_from_elements(np.full(3, 8000.0), 0.1, 0.5, 0.1, 0.2, 0.3)
    r0[1, 0] = np.nan
    v0[2, 2] = np.inf
    r1, v1 = prop.propagate(r0, v0, 600.0)
    assert np.all(np.isfinite(r1[0])) and np.all(np.isfinite(v1[0]))
    assert np.all(np.isnan(r1[1])) and np.all(np.isnan(r1[2]))
    r_zero, _ = prop.propagate(np.zeros((1, 3)), np.ones((1, 3)), 10.0)
    assert np.all(np.isnan(r_zero))


def test_impulse_is_inertial_addition():
    v = np.array([[1.0, 2.0, 3.0]])
    np.testing.assert_array_equal(dyn.apply_impulse(v, [[0.0, -0.5, 0.25]]), [[1.0, 1.5, 3.25]])


def test_j2_secular_rates_curtis():
    """Curtis ex. (ch. 12): zp 300 km, za 3062 km, i 28°: dΩ/dt ≈ −0.172°/h, dω/dt ≈ +0.282°/h."""
    mu, req = 398600.0, 6378.0
    rp, ra = req + 300.0, req + 3062.0
    a, e = 0.5 * (rp + ra), (ra - rp) / (ra + rp)
    r, v = dyn.state_from_elements(a, e, 28 * DEG, 45 * DEG, 30 * DEG, 40 * DEG, mu)
    n = np.sqrt(mu / a**3)
    p = a * (1 - e**2)
    k = n * dyn.J2_EARTH * (req / p) ** 2
    raan_rate_pred = -1.5 * k * np.cos(28 * DEG) / DEG * 3600
    argp_rate_pred = 0.75 * k * (5 * np.cos(28 * DEG) ** 2 - 1) / DEG * 3600
    assert raan_rate_pred == pytest.approx(-0.172, abs=0.001)
    assert argp_rate_pred == pytest.approx(0.282, abs=0.001)
    # Integrate 2 days with the simulator's J2 model, sampling every 10 minutes.
    times = np.arange(0, 2 * 86400 + 1, 600.0)
    rs, vs = [r], [v]
    for _ in times[1:]:
        r, v = prop.integrate_cowell(r, v, 600.0, j2=True, mu=mu)
        rs.append(r)
        vs.append(v)
    el = dyn.elements_from_state(np.array(rs), np.array(vs), mu)
    raan_rate = np.polyfit(times / 3600, np.unwrap(el.raan_rad) / DEG, 1)[0]
    argp_rate = np.polyfit(times / 3600, np.unwrap(el.argp_rad) / DEG, 1)[0]
    assert raan_rate == pytest.approx(raan_rate_pred, rel=0.02)
    assert argp_rate == pytest.approx(argp_rate_pred, rel=0.02)


def test_propagate_model_selection_and_errors():
    r, v = dyn.state_from_elements(7000.0, 0.01, 0.9, 0.0, 0.0, 0.0)
    r2, _ = prop.propagate(r, v, 600.0, model='j2')
    r1, _ = prop.propagate(r, v, 600.0)
    # J2 moves it 1.97118 km from the two-body orbit in 10 min (measured; an independent
    # DOP853 integration of point mass + J2 at rtol 1e-12 gives the same to 2e-7 km): 0.1%.
    assert np.linalg.norm(r2 - r1) == pytest.approx(1.97118, rel=1e-3)
    with pytest.raises(ValueError, match='unknown model'):
        prop.propagate(r, v, 1.0, model='sgp4')
    with pytest.raises(ValueError, match=r'\(N, 3\)'):
        prop.propagate(np.zeros((2, 4)), np.zeros((2, 4)), 1.0)


def test_markley_solver_matches_newton_to_machine_precision():
    rng = np.random.default_rng(2)
    m = rng.uniform(-np.pi, np.pi, 100_000)
    e = rng.uniform(0.0, 0.99, 100_000)
    big_e = dyn.solve_kepler_markley(m, e)
    assert np.max(np.abs(big_e - e * np.sin(big_e) - m)) < 5e-15
    newton = m + 0.85 * e * np.sign(m)  # Danby's starter keeps Newton convergent
    for _ in range(60):
        newton -= (newton - e * np.sin(newton) - m) / (1 - e * np.cos(newton))
    assert np.max(np.abs(big_e - newton)) < 1e-12


def test_mixed_batch_elliptic_near_parabolic_and_hyperbolic_rows():
    """One call with every conic: each row matches an independent integration."""
    integrate = pytest.importorskip('scipy.integrate', reason='scipy is the independent oracle')
    rp = 7000.0
    v_circ = np.sqrt(MU / rp)
    speeds = v_circ * np.array([1.0, 1.2, np.sqrt(2) * 0.99975, np.sqrt(2), 1.6, 2.5])
    r0 = np.tile([rp, 0.0, 0.0], (len(speeds), 1))
    v0 = np.stack([np.zeros_like(speeds), speeds * np.cos(0.3), speeds * np.sin(0.3)], axis=1)
    dt = 3 * 3600.0
    r1, v1 = prop.propagate(r0, v0, dt)

    for n in range(len(speeds)):
        sol = integrate.solve_ivp(_two_body_rhs, (0, dt), np.concatenate([r0[n], v0[n]]),
                                  method='DOP853', rtol=1e-13, atol=1e-10)
        assert np.linalg.norm(sol.y[:3, -1] - r1[n]) * 1000 < 1.0, f'row {n}'
        assert np.linalg.norm(sol.y[3:, -1] - v1[n]) * 1e6 < 1.0, f'row {n}'


def test_j2_integration_keeps_bad_rows_to_themselves():
    r, v = dyn.state_from_elements(np.full(3, 8000.0), 0.05, 1.0, 0.2, 0.3, 0.4)
    good_r, good_v = prop.propagate(r[:1], v[:1], 900.0, model='j2')
    r[1, 2] = np.nan
    r1, v1 = prop.propagate(r, v, 900.0, model='j2')
    assert np.all(np.isnan(r1[1])) and np.all(np.isnan(v1[1]))
    np.testing.assert_allclose(r1[0], good_r[0], rtol=1e-9)
    np.testing.assert_allclose(r1[2], good_r[0], rtol=1e-9)


# ------------------------------------------------------------------ property-based
# Over the whole elliptic domain: perigee above the surface, e up to 0.95, every
# inclination including equatorial and retrograde-equatorial, and with the
# singular cases (circular, equatorial) hit exactly and approached.
hyp = pytest.importorskip('hypothesis', reason='hypothesis drives the property tests')
st = hyp.strategies
_SMALL = st.one_of(st.just(0.0), st.floats(1e-14, 1e-9), st.floats(1e-9, 1e-4))
_ECC = st.one_of(_SMALL, st.floats(1e-4, 0.95))
_INC = st.one_of(_SMALL, _SMALL.map(lambda x: np.pi - x), st.just(np.pi / 2),
                 st.floats(0.0, np.pi))
_ANGLE = st.floats(0.0, 2 * np.pi, exclude_max=True)
_PROPS = hyp.settings(max_examples=300, deadline=None, derandomize=True, database=None,
                      suppress_health_check=[hyp.HealthCheck.too_slow])


@st.composite
def _elliptic(draw):
    e = draw(_ECC)
    rp = draw(st.floats(6578.0, 80000.0))           # perigee radius, km
    return (rp / (1 - e), e, draw(_INC), draw(_ANGLE), draw(_ANGLE), draw(_ANGLE))


def _wrap(x):
    """Angle difference folded to (-π, π]."""
    return (np.asarray(x) + np.pi) % (2 * np.pi) - np.pi


@_PROPS
@hyp.given(_elliptic())
def test_property_state_elements_state_round_trip(orbit):
    """state → elements → state returns the state: the singular-case conventions round-trip."""
    r, v = dyn.state_from_elements(*orbit)
    el = dyn.elements_from_state(r, v)
    r2, v2 = dyn.state_from_elements(*el)
    rn, vn = np.linalg.norm(r), np.linalg.norm(v)
    # Measured worst over these 300 examples: 1.4e-11 (r) and 1.0e-11 (v) relative.
    np.testing.assert_allclose(r2, r, rtol=0, atol=1e-10 * rn)
    np.testing.assert_allclose(v2, v, rtol=0, atol=1e-10 * vn)
    assert 0 <= el.e < 1 and 0 <= el.i_rad <= np.pi
    assert all(0 <= x < 2 * np.pi for x in (el.raan_rad, el.argp_rad, el.nu_rad))


@_PROPS
@hyp.given(_elliptic())
def test_property_elements_round_trip_where_they_are_defined(orbit):
    """a, e, i always; Ω, ω, ν where defined, and the documented conventions where not.

    An angle whose defining vector is small (|n| ~ sin i, |e|) is good to ~1e-16 over
    that size; between the exact singular case and 1e-6 only the state round trip
    (above) is checked.
    """
    a, e, i, raan, argp, nu = orbit
    el = dyn.elements_from_state(*dyn.state_from_elements(*orbit))
    assert el.a_km == pytest.approx(a, rel=1e-10)
    assert el.e == pytest.approx(e, abs=1e-10)
    assert el.i_rad == pytest.approx(i, abs=1e-7)
    i_eff = min(i, np.pi - i)
    s = 1.0 if i < np.pi / 2 else -1.0                       # sense of motion about +z
    tol_i = 1e-12 / max(i_eff, 1e-300) + 1e-9
    tol_e = 1e-12 / max(e, 1e-300) + 1e-9
    if i_eff >= 1e-6:
        assert abs(_wrap(el.raan_rad - raan)) < tol_i
    elif i_eff == 0.0:
        assert el.raan_rad == 0.0                            # equatorial: Ω = 0
    if e >= 1e-6 and (i_eff >= 1e-6 or i_eff == 0.0):
        # Inclined: ω from the node; equatorial: the longitude of periapsis ω ± Ω.
        expected = argp if i_eff >= 1e-6 else argp + s * raan
        assert abs(_wrap(el.argp_rad - expected)) < tol_e + tol_i
        assert abs(_wrap(el.nu_rad - nu)) < tol_e
    elif e == 0.0:
        assert el.argp_rad == 0.0                            # circular: ω = 0
        if i_eff >= 1e-6:                                    # argument of latitude
            assert abs(_wrap(el.nu_rad - (argp + nu))) < tol_i
        elif i_eff == 0.0:                                   # true longitude
            assert abs(_wrap(el.nu_rad - (argp + nu + s * raan))) < 1e-9


def _mean_anomaly(e, nu):
    big_e = 2 * np.arctan2(np.sqrt(1 - e) * np.sin(nu / 2), np.sqrt(1 + e) * np.cos(nu / 2))
    return big_e - e * np.sin(big_e)


@_PROPS
@hyp.given(_elliptic(), st.floats(-86400.0, 86400.0))
def test_property_kepler_step_keeps_the_orbit_and_advances_mean_anomaly(orbit, dt):
    """Energy and h are conserved; position moves to M0 + n·dt; both propagators agree."""
    r0, v0 = dyn.state_from_elements(*orbit)
    r1, v1 = dyn.propagate_kepler(r0, v0, dt)
    a, e = orbit[0], orbit[1]
    n = np.sqrt(dyn.MU_EARTH_KM3_S2 / a ** 3)
    m1 = _mean_anomaly(e, orbit[5]) + n * dt
    # The expected state from the advanced mean anomaly, solved independently (Newton).
    big_e = m1 + e * np.sin(m1)
    for _ in range(50):
        big_e -= (big_e - e * np.sin(big_e) - m1) / (1 - e * np.cos(big_e))
    nu1 = 2 * np.arctan2(np.sqrt(1 + e) * np.sin(big_e / 2), np.sqrt(1 - e) * np.cos(big_e / 2))
    r_exp, v_exp = dyn.state_from_elements(a, e, orbit[2], orbit[3], orbit[4], nu1)
    # Round-off in M grows with the angle travelled: measured worst 1.9e-15 relative per
    # (1 + n·|dt|) over these examples; the bound is 50x that.
    grow = 1 + abs(n * dt)
    np.testing.assert_allclose(r1, r_exp, rtol=0, atol=1e-13 * np.linalg.norm(r_exp) * grow)
    np.testing.assert_allclose(v1, v_exp, rtol=0, atol=1e-13 * np.linalg.norm(v_exp) * grow)
    assert dyn.orbit_energy(r1, v1) == pytest.approx(dyn.orbit_energy(r0, v0), rel=1e-10)
    np.testing.assert_allclose(dyn.angular_momentum(r1, v1), dyn.angular_momentum(r0, v0),
                               rtol=0, atol=1e-10 * np.linalg.norm(dyn.angular_momentum(r0, v0)))
    # The structure-of-arrays kernel (the GA's hot path) gives the same state.
    rs = dyn.kepler_step_soa(r0.reshape(3, 1), v0.reshape(3, 1), dt, dyn.MU_EARTH_KM3_S2)
    np.testing.assert_allclose(np.ravel(rs[0]), r1, rtol=0, atol=1e-13 * np.linalg.norm(r1) * grow)


def test_compiled_elements_match_numpy_on_every_branch():
    """orbit_sim._jit.elements_from_state (the GA's) against the numpy reference, on
    inclined, equatorial (prograde and retrograde), circular and non-finite states."""
    from orbit_sim import _jit
    if not _jit.AVAILABLE:
        pytest.skip('numba kernel unavailable or disabled (ORBIT_AUTONOMY_NO_JIT=1): the '
                    'compiled elements were not checked against numpy')
    rng = np.random.default_rng(4)
    n = 3000
    a, e = rng.uniform(6700.0, 40000.0, n), rng.uniform(0.0, 0.9, n)
    inc = rng.uniform(0.0, np.pi, n)
    e[:300] = 0.0                                   # circular
    inc[300:600], inc[600:700], inc[700:800] = 0.0, np.pi, 1e-13   # equatorial
    r, v = dyn.state_from_elements(a, e, inc, rng.uniform(0, 2 * np.pi, n),
                                   rng.uniform(0, 2 * np.pi, n), rng.uniform(0, 2 * np.pi, n))
    r[5] = np.nan
    ref = dyn.elements_from_state(r, v, MU)
    got = _jit.elements_from_state(r, v, MU)
    for name, x, y in zip(ref._fields, ref, got):
        x, y = np.asarray(x), np.asarray(y)
        assert np.array_equal(np.isfinite(x), np.isfinite(y)), name
        ok = np.isfinite(x)
        diff = np.abs(x[ok] - y[ok])
        if name.endswith('_rad') and name != 'i_rad':
            diff = np.minimum(diff, 2 * np.pi - diff)      # 0 and 2π are the same angle
        scale = np.maximum(1.0, np.abs(x[ok])) if name == 'a_km' else 1.0
        # Measured: 3e-15 relative in a, 7e-14 rad in ω and ν (near-circular rows).
        assert np.max(diff / scale) < 1e-12, name


def test_compiled_cowell_matches_the_numpy_loop():
    """The J2 truth's compiled Dormand–Prince loop against the numpy one (the reference),
    forwards and backwards, with a non-finite row carried as NaN."""
    from orbit_sim import _jit
    if not _jit.AVAILABLE:
        pytest.skip('numba kernel unavailable or disabled (ORBIT_AUTONOMY_NO_JIT=1): the '
                    'compiled J2 integrator was not checked against numpy')
    rng = np.random.default_rng(2)
    r, v = dyn.state_from_elements(rng.uniform(6800, 30000, 5), rng.uniform(0, 0.5, 5),
                                   rng.uniform(0, 3, 5), 1.0, 2.0, rng.uniform(0, 6, 5))
    r[3] = np.nan
    for dt, tol_km in ((1200.0, 1e-10), (-1200.0, 1e-10), (36000.0, 1e-8)):
        for j2 in (True, False):
            ref = prop.integrate_cowell(r, v, dt, j2=j2, backend='numpy')
            got = prop.integrate_cowell(r, v, dt, j2=j2)
            assert np.array_equal(np.isnan(ref[0]), np.isnan(got[0]))
            # Measured: 5e-12 km after a slot, 8e-10 km after 10 h (summation order).
            assert np.nanmax(np.abs(ref[0] - got[0])) < tol_km, (dt, j2)
            assert np.nanmax(np.abs(ref[1] - got[1])) < tol_km * 1e-2, (dt, j2)
    with pytest.raises(ValueError, match="backend must be 'auto' or 'numpy'"):
        prop.integrate_cowell(r, v, 60.0, backend='cuda')


@pytest.mark.parametrize('backend', ['numpy', 'auto'])
def test_a_row_that_turns_non_finite_mid_integration_is_nan_at_once(backend):
    """A row that overflows after a few steps (|v| = 1e306 km/s: its position reaches inf
    within the slot) becomes NaN at once; the finite rows get exactly what they get alone,
    and the batch does not stall (with the defect the step shrinks until max_steps)."""
    from orbit_sim import _jit
    if backend == 'auto' and not _jit.AVAILABLE:
        pytest.skip('numba kernel unavailable or disabled (ORBIT_AUTONOMY_NO_JIT=1)')
    r, v = dyn.state_from_elements(np.array([7000.0, 9000.0]), np.array([0.01, 0.2]),
                                   1.0, 0.5, 0.3, np.array([0.0, 2.0]))
    r_bad = np.vstack([r[:1], [[7000.0, 0.0, 0.0]], r[1:]])
    v_bad = np.vstack([v[:1], [[0.0, 1e306, 0.0]], v[1:]])
    alone = prop.integrate_cowell(r, v, 1200.0, j2=True, max_steps=2000, backend=backend)
    got = prop.integrate_cowell(r_bad, v_bad, 1200.0, j2=True, max_steps=2000, backend=backend)
    assert np.all(np.isnan(got[0][1])) and np.all(np.isnan(got[1][1]))
    np.testing.assert_allclose(got[0][[0, 2]], alone[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(got[1][[0, 2]], alone[1], rtol=0, atol=1e-12)
