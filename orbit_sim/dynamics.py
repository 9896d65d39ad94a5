"""Batched two-body orbital dynamics in pure numpy: elements, Kepler, impulses.

Numerical integration (J2, Cowell) and the model dispatcher ``propagate`` are in
``orbit_sim.propagators``; the constants in ``orbit_sim.constants``.

Units: km, km/s, s, radians. Arrays are batch-first: positions and velocities
are ``(N, 3)``; scalars per orbit are ``(N,)``. A single state may be passed as
``(3,)`` and comes back with the same shape.

References: Vallado, *Fundamentals of Astrodynamics and Applications*, 4th ed.
(Alg. 8 KEPLER, Alg. 9 RV2COE, Alg. 10 COE2RV); Curtis, *Orbital Mechanics for
Engineering Students*, 3rd ed. (ch. 3 universal variables, ch. 12 J2).

Element conventions for the singular cases (no NaN, angles in [0, 2π)):

* equatorial (i < ``ANGLE_TOL`` or π − i < ``ANGLE_TOL``): ``raan = 0`` and the
  argument of periapsis is the longitude of periapsis, measured from +x in the
  orbit's own sense of motion;
* circular (e < ``ECC_TOL``): ``argp = 0`` and ``nu`` is the argument of latitude
  (from the ascending node);
* circular and equatorial: ``raan = argp = 0`` and ``nu`` is the true longitude.

``state_from_elements`` uses the same rotation for every case, so these
conventions round-trip.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from orbit_sim._moved import moved_names
from orbit_sim.constants import ANGLE_TOL, ECC_TOL, J2_EARTH, MU_EARTH_KM3_S2, R_EARTH_KM, TWO_PI

__all__ = [
    'MU_EARTH_KM3_S2', 'R_EARTH_KM', 'J2_EARTH', 'ECC_TOL', 'ANGLE_TOL',
    'Elements', 'elements_from_state', 'state_from_elements', 'propagate_kepler',
    'kepler_step_soa', 'solve_kepler_markley', 'apply_impulse', 'perigee_radius_km',
    'orbit_energy', 'angular_momentum',
]

# 0.1.0's names of the integrators and the dispatcher, which 0.2.0 moved out (the import
# circle with _jit): deprecated aliases until 0.4.0, importing the module when read.
__getattr__ = moved_names(__name__, dict.fromkeys(
    ['propagate', 'propagate_j2', 'integrate_cowell', 'two_body_acceleration',
     'j2_acceleration'], 'orbit_sim.propagators'), moved_in='0.2.0', removed_in='0.4.0')


FloatArray = NDArray[np.float64]


class Elements(NamedTuple):
    """Classical orbital elements, each an ``(N,)`` array (or scalar)."""

    a_km: FloatArray
    e: FloatArray
    i_rad: FloatArray
    raan_rad: FloatArray
    argp_rad: FloatArray
    nu_rad: FloatArray


def _as_batch(x: ArrayLike) -> tuple[FloatArray, bool]:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 1:
        return arr[None, :], True
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f'expected a (3,) or (N, 3) array, got shape {arr.shape}')
    return arr, False


def _dot(a: FloatArray, b: FloatArray) -> FloatArray:
    return np.einsum('ij,ij->i', a, b)


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise cross product of ``(N, 3)`` arrays (np.cross costs ~20 µs of set-up a call)."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=1)


def _norm(a: FloatArray) -> FloatArray:
    return np.sqrt(_dot(a, a))


def apply_impulse(v_kms: ArrayLike, dv_kms: ArrayLike) -> FloatArray:
    """Add an impulsive Δv (inertial frame, km/s) to velocities; returns a new array."""
    return np.asarray(v_kms, dtype=np.float64) + np.asarray(dv_kms, dtype=np.float64)


def orbit_energy(r_km: ArrayLike, v_kms: ArrayLike, mu: float = MU_EARTH_KM3_S2) -> FloatArray:
    """Specific orbital energy v²/2 − μ/r in km²/s², shape ``(N,)``."""
    r, _ = _as_batch(r_km)
    v, _ = _as_batch(v_kms)
    return 0.5 * _dot(v, v) - mu / _norm(r)


def angular_momentum(r_km: ArrayLike, v_kms: ArrayLike) -> FloatArray:
    """Specific angular momentum vector r × v in km²/s, shape ``(N, 3)``."""
    r, _ = _as_batch(r_km)
    v, _ = _as_batch(v_kms)
    return np.cross(r, v)


def perigee_radius_km(r_km: ArrayLike, v_kms: ArrayLike,
                      mu: float = MU_EARTH_KM3_S2) -> FloatArray:
    """Periapsis radius h²/μ/(1+e) in km, shape ``(N,)`` (valid for any conic)."""
    r, _ = _as_batch(r_km)
    v, _ = _as_batch(v_kms)
    h = np.cross(r, v)
    h2 = _dot(h, h)
    energy = 0.5 * _dot(v, v) - mu / _norm(r)
    e = np.sqrt(np.maximum(0.0, 1.0 + 2.0 * energy * h2 / mu**2))
    return h2 / mu / (1.0 + e)


def _mod_2pi(x: FloatArray) -> FloatArray:
    """x mod 2π in [0, 2π): np.mod rounds a tiny negative angle up to exactly 2π."""
    m = np.mod(x, TWO_PI)
    return np.where(m >= TWO_PI, 0.0, m)


def elements_from_state(r_km: ArrayLike, v_kms: ArrayLike,
                        mu: float = MU_EARTH_KM3_S2) -> Elements:
    """Classical elements from inertial state (Vallado Alg. 9), batched.

    ``a_km`` is negative for hyperbolic orbits and ``inf`` for a parabola.
    """
    r, single = _as_batch(r_km)
    v, _ = _as_batch(v_kms)
    with np.errstate(all='ignore'):
        rn = _norm(r)
        vn2 = _dot(v, v)
        rv = _dot(r, v)
        h = _cross(r, v)
        hn = _norm(h)
        e_vec = ((vn2 - mu / rn)[:, None] * r - rv[:, None] * v) / mu
        e = _norm(e_vec)
        energy = 0.5 * vn2 - mu / rn
        a = np.where(np.abs(energy) > 0, -mu / (2.0 * energy), np.inf)
        # atan2 rather than arccos(h_z/|h|): arccos loses half the digits near i = 0 and π
        # (at i = 1e-7 it was off by 1%; found by the property tests).
        inc = np.arctan2(np.hypot(h[:, 0], h[:, 1]), h[:, 2])
        n_vec = np.stack([-h[:, 1], h[:, 0], np.zeros_like(hn)], axis=1)

        equatorial = (inc < ANGLE_TOL) | (np.pi - inc < ANGLE_TOL)
        circular = e < ECC_TOL
        # Sense of motion: +1 prograde, −1 retrograde (for the equatorial longitudes).
        sense = np.where(h[:, 2] >= 0, 1.0, -1.0)

        raan = np.where(equatorial, 0.0, np.arctan2(n_vec[:, 1], n_vec[:, 0]))

        # Argument of periapsis: from the node (inclined) or from +x (equatorial).
        argp_incl = np.arctan2(_dot(_cross(n_vec, e_vec), h) / hn, _dot(n_vec, e_vec))
        argp_eq = np.arctan2(sense * e_vec[:, 1], e_vec[:, 0])
        argp = np.where(equatorial, argp_eq, argp_incl)
        argp = np.where(circular, 0.0, argp)

        # True anomaly, signed by the direction of motion about h.
        nu_ell = np.arctan2(_dot(_cross(e_vec, r), h) / hn, _dot(e_vec, r))
        # Circular: argument of latitude (inclined) or true longitude (equatorial).
        u_incl = np.arctan2(_dot(_cross(n_vec, r), h) / hn, _dot(n_vec, r))
        u_eq = np.arctan2(sense * r[:, 1], r[:, 0])
        nu_circ = np.where(equatorial, u_eq, u_incl)
        nu = np.where(circular, nu_circ, nu_ell)

        out = Elements(a, e, inc, _mod_2pi(raan), _mod_2pi(argp), _mod_2pi(nu))
    if single:
        return Elements(*(float(x[0]) for x in out))
    return out


def state_from_elements(a_km: ArrayLike, e: ArrayLike, i_rad: ArrayLike, raan_rad: ArrayLike,
                        argp_rad: ArrayLike, nu_rad: ArrayLike,
                        mu: float = MU_EARTH_KM3_S2) -> tuple[FloatArray, FloatArray]:
    """Inertial state (km, km/s) from classical elements (Vallado Alg. 10), batched.

    Scalars give ``(3,)`` vectors; ``(N,)`` arrays give ``(N, 3)``.
    """
    args = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64)
                                 for x in (a_km, e, i_rad, raan_rad, argp_rad, nu_rad)))
    single = args[0].ndim == 0
    a, ecc, inc, raan, argp, nu = (np.atleast_1d(x) for x in args)
    p = a * (1.0 - ecc**2)
    cnu, snu = np.cos(nu), np.sin(nu)
    rr = p / (1.0 + ecc * cnu)
    r_pqw = np.stack([rr * cnu, rr * snu, np.zeros_like(rr)], axis=1)
    sq = np.sqrt(mu / p)
    v_pqw = np.stack([-sq * snu, sq * (ecc + cnu), np.zeros_like(rr)], axis=1)
    co, so = np.cos(raan), np.sin(raan)
    cw, sw = np.cos(argp), np.sin(argp)
    ci, si = np.cos(inc), np.sin(inc)
    # Rows of R3(−Ω) R1(−i) R3(−ω).
    rot = np.empty((a.shape[0], 3, 3))
    rot[:, 0, 0] = co * cw - so * sw * ci
    rot[:, 0, 1] = -co * sw - so * cw * ci
    rot[:, 0, 2] = so * si
    rot[:, 1, 0] = so * cw + co * sw * ci
    rot[:, 1, 1] = -so * sw + co * cw * ci
    rot[:, 1, 2] = -co * si
    rot[:, 2, 0] = sw * si
    rot[:, 2, 1] = cw * si
    rot[:, 2, 2] = ci
    r = np.einsum('nij,nj->ni', rot, r_pqw)
    v = np.einsum('nij,nj->ni', rot, v_pqw)
    if single:
        return r[0], v[0]
    return r, v


# --------------------------------------------------------------------------- Kepler

def solve_kepler_markley(mean_anom: FloatArray, ecc: FloatArray | float) -> FloatArray:
    """Eccentric anomaly E from E − e sin E = M for e < 1, M in [−π, π].

    Markley (1995), "Kepler equation solver", Celest. Mech. 63: a cubic starter
    and one fifth-order correction; no iteration, so a batch costs a fixed,
    small number of numpy calls. Residual ≤ 2e-15 rad for e ≤ 0.99 (checked in
    the tests against Newton iteration).
    """
    m = mean_anom
    alpha = (3.0 * np.pi**2 + 1.6 * np.pi * (np.pi - np.abs(m)) / (1.0 + ecc)) / (np.pi**2 - 6.0)
    d = 3.0 * (1.0 - ecc) + alpha * ecc
    m2 = m * m
    q = 2.0 * alpha * d * (1.0 - ecc) - m2
    r = (3.0 * alpha * d * (d - 1.0 + ecc) + m2) * m
    w = (np.abs(r) + np.sqrt(q * q * q + r * r)) ** (2.0 / 3.0)
    big_e = (2.0 * r * w / (w * w + w * q + q * q) + m) / d
    es = ecc * np.sin(big_e)
    ec = ecc * np.cos(big_e)
    f0 = big_e - es - m
    f1 = 1.0 - ec
    d3 = -f0 / (f1 - 0.5 * f0 * es / f1)
    d4 = -f0 / (f1 + d3 * (0.5 * es + d3 * ec / 6.0))
    d5 = -f0 / (f1 + d4 * (0.5 * es + d4 * (ec / 6.0 - d4 * es / 24.0)))
    return big_e + d5


def kepler_step_soa(r3: FloatArray, v3: FloatArray, dt: FloatArray | float, mu: float
                    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Propagate elliptic orbits with the eccentric-anomaly f and g functions (hot path).

    Structure-of-arrays layout: ``r3`` and ``v3`` are ``(3, N)`` (km, km/s), so
    each component is a contiguous row and every step costs few numpy calls.
    Every row must be elliptic with e < 1 (callers route the rest elsewhere).
    Returns the new ``r3``, ``v3`` and each orbit's semi-major axis (km) and
    eccentricity, so a caller gets the perigee without recomputing elements.
    Call inside ``np.errstate(all='ignore')`` if rows may be degenerate.
    """
    x, y, z = r3
    vx, vy, vz = v3
    r0 = np.sqrt(x * x + y * y + z * z)
    rv = x * vx + y * vy + z * vz
    alpha = 2.0 / r0 - (vx * vx + vy * vy + vz * vz) / mu   # 1/a, 1/km
    a = 1.0 / alpha
    sqrt_mu_a = np.sqrt(mu * a)
    ecos0 = 1.0 - r0 * alpha                                 # e cos E0
    esin0 = rv / sqrt_mu_a                                   # e sin E0
    ecc = np.hypot(ecos0, esin0)
    big_e0 = np.arctan2(esin0, ecos0)
    n = sqrt_mu_a * alpha * alpha                            # sqrt(μ/a³), rad/s
    mean1 = big_e0 - esin0 + n * dt
    turns = np.floor(mean1 * (1.0 / TWO_PI) + 0.5) * TWO_PI    # M − turns in [−π, π)
    d_e = solve_kepler_markley(mean1 - turns, ecc) + (turns - big_e0)
    s, c = np.sin(d_e), np.cos(d_e)
    one_minus_c = 1.0 - c
    f = 1.0 - (a / r0) * one_minus_c
    g = dt - (d_e - s) / n
    r1 = a * (1.0 - ecos0 * c + esin0 * s)
    fdot = (-sqrt_mu_a / (r1 * r0)) * s
    gdot = 1.0 - (a / r1) * one_minus_c
    return f * r3 + g * v3, fdot * r3 + gdot * v3, a, ecc


def _stumpff(z: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Stumpff functions C(z), S(z) for any real z (series near zero)."""
    c = np.empty_like(z)
    s = np.empty_like(z)
    pos, neg = z > 1e-6, z < -1e-6
    mid = ~(pos | neg)
    sz = np.sqrt(z[pos])
    c[pos] = (1.0 - np.cos(sz)) / z[pos]
    s[pos] = (sz - np.sin(sz)) / sz**3
    sz = np.sqrt(-z[neg])
    c[neg] = (np.cosh(sz) - 1.0) / (-z[neg])
    s[neg] = (np.sinh(sz) - sz) / sz**3
    zm = z[mid]
    c[mid] = 0.5 - zm / 24.0 + zm**2 / 720.0
    s[mid] = 1.0 / 6.0 - zm / 120.0 + zm**2 / 5040.0
    return c, s


def _kepler_universal(r: FloatArray, v: FloatArray, dt: FloatArray, mu: float,
                      max_iter: int = 200, tol: float = 1e-12) -> tuple[FloatArray, FloatArray]:
    """Universal-variable Kepler (Vallado Alg. 8) for any conic; used off the fast path."""
    sqrt_mu = np.sqrt(mu)
    r0 = _norm(r)
    rv = _dot(r, v)
    alpha = 2.0 / r0 - _dot(v, v) / mu
    # Starting guesses per conic type (Vallado Alg. 8).
    chi = np.empty_like(r0)
    ell = alpha > 1e-12
    hyp = alpha < -1e-12
    par = ~(ell | hyp)
    chi[ell] = sqrt_mu * dt[ell] * alpha[ell]
    if np.any(hyp):
        a = 1.0 / alpha[hyp]
        sgn = np.sign(dt[hyp])
        arg = (-2.0 * mu * alpha[hyp] * dt[hyp]) / (
            rv[hyp] + sgn * np.sqrt(-mu * a) * (1.0 - r0[hyp] * alpha[hyp]))
        chi[hyp] = sgn * np.sqrt(-a) * np.log(np.maximum(arg, 1e-300))
    if np.any(par):
        h = _norm(np.cross(r[par], v[par]))
        p = h**2 / mu
        s_ang = 0.5 * np.arctan2(1.0, 3.0 * np.sqrt(mu / p**3) * dt[par])
        w = np.arctan(np.cbrt(np.tan(s_ang)))
        chi[par] = np.sqrt(p) * 2.0 / np.tan(2.0 * w)
    for _ in range(max_iter):
        z = alpha * chi**2
        c, s = _stumpff(z)
        chi2 = chi**2
        rr = chi2 * c + rv / sqrt_mu * chi * (1.0 - z * s) + r0 * (1.0 - z * c)
        fval = (chi**3 * s + rv / sqrt_mu * chi2 * c + r0 * chi * (1.0 - z * s)
                - sqrt_mu * dt)
        delta = fval / rr
        chi = chi - delta
        if not np.nanmax(np.abs(delta) / np.maximum(1.0, np.abs(chi)), initial=0.0) > tol:
            break
    z = alpha * chi**2
    c, s = _stumpff(z)
    chi2 = chi**2
    f = 1.0 - chi2 / r0 * c
    g = dt - chi**3 / sqrt_mu * s
    r_new = f[:, None] * r + g[:, None] * v
    r1 = _norm(r_new)
    fdot = sqrt_mu / (r1 * r0) * chi * (z * s - 1.0)
    gdot = 1.0 - chi2 / r1 * c
    v_new = fdot[:, None] * r + gdot[:, None] * v
    return r_new, v_new


def propagate_kepler(r_km: ArrayLike, v_kms: ArrayLike, dt_s: ArrayLike,
                     mu: float = MU_EARTH_KM3_S2) -> tuple[FloatArray, FloatArray]:
    """Two-body propagation by Kepler's equation, batched, any conic.

    Elliptic rows take a fast eccentric-anomaly path; parabolic and hyperbolic
    rows take universal variables. ``dt_s`` is a scalar or ``(N,)``, and may be
    negative. A row with a non-finite input, or a degenerate one (r = 0),
    comes back as NaN; the other rows are unaffected.
    """
    r, single = _as_batch(r_km)
    v, _ = _as_batch(v_kms)
    dt = np.broadcast_to(np.asarray(dt_s, dtype=np.float64), r.shape[:1]).copy()
    r_out = np.full_like(r, np.nan)
    v_out = np.full_like(v, np.nan)
    with np.errstate(all='ignore'):
        r0 = _norm(r)
        alpha = 2.0 / r0 - _dot(v, v) / mu
        ok = np.isfinite(r0) & np.isfinite(_dot(v, v)) & np.isfinite(dt) & (r0 > 0)
        # The eccentric-anomaly form loses accuracy as e → 1; route those to universal.
        ecc2 = (1.0 - r0 * alpha) ** 2 + _dot(r, v) ** 2 * np.abs(alpha) / mu
        fast = ok & (alpha > 0) & (ecc2 < 0.999**2)
        slow = ok & ~fast
        if np.all(fast):
            r3, v3, _, _ = kepler_step_soa(r.T.copy(), v.T.copy(), dt, mu)
            r_out, v_out = r3.T.copy(), v3.T.copy()
        else:
            if np.any(fast):
                r3, v3, _, _ = kepler_step_soa(r[fast].T.copy(), v[fast].T.copy(),
                                               dt[fast], mu)
                r_out[fast], v_out[fast] = r3.T, v3.T
            if np.any(slow):
                rs, vs = _kepler_universal(r[slow], v[slow], dt[slow], mu)
                r_out[slow], v_out[slow] = rs, vs
    if single:
        return r_out[0], v_out[0]
    return r_out, v_out
