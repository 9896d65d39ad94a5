"""When does a trajectory reach a minimum radius (the entry interface, or the surface)?

Pure numpy, no rclpy. The simulator's truth asks this between every two times
it propagates to, so a spacecraft that dips into the atmosphere between two
slot (or state) times is caught at the instant it crosses, not at the next
sample.

* Two-body: exact. If the osculating periapsis radius rp is below the
  threshold r_min, the orbit is below r_min for true anomalies |ν| < ν_c with
  cos ν_c = (p / r_min − 1) / e (the conic equation r = p / (1 + e cos ν)).
  The spacecraft descends through r_min at ν = −ν_c; the time of flight from
  the current ν₀ to it comes from Kepler's equation (elliptic, hyperbolic, or
  Barker's for a parabola; Vallado §2.2-2.3, Curtis §3.4-3.5).
* J2 (``refine_crossing_j2``): the two-body time from the state at the start
  of a short step is the first guess; Newton's method on r(t) − r_min along
  the J2 trajectory (ṙ = r·v/|r|, each evaluation a Dormand-Prince
  integration from the step's start) makes it exact to the integrator's
  tolerance. See ``orbit_sim.mission`` for the step length and what it can miss.

Units: km, km/s, s.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from orbit_sim.dynamics import MU_EARTH_KM3_S2
from orbit_sim.propagators import integrate_cowell

__all__ = ['time_since_periapsis_s', 'first_descent_time_s', 'refine_crossing_j2']

FloatArray = NDArray[np.float64]
_PARABOLIC_TOL = 1e-9


def time_since_periapsis_s(nu_rad: FloatArray, e: FloatArray, p_km: FloatArray,
                           mu: float = MU_EARTH_KM3_S2) -> FloatArray:
    """Signed time (s) from periapsis to true anomaly ``nu_rad`` in (−π, π), any conic."""
    nu, e, p = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in (nu_rad, e, p_km)))
    out = np.full(nu.shape, np.nan)
    with np.errstate(all='ignore'):
        ell = e < 1.0 - _PARABOLIC_TOL
        hyp = e > 1.0 + _PARABOLIC_TOL
        par = ~(ell | hyp)
        a = p / (1.0 - e * e)
        # Elliptic: E from the half-angle form, then M = E − e sin E, t = M / n.
        big_e = 2.0 * np.arctan2(np.sqrt(1.0 - e) * np.sin(nu / 2),
                                 np.sqrt(1.0 + e) * np.cos(nu / 2))
        out = np.where(ell, (big_e - e * np.sin(big_e)) / np.sqrt(mu / np.abs(a) ** 3), out)
        # Hyperbolic: F from tanh(F/2) = sqrt((e−1)/(e+1)) tan(ν/2), M = e sinh F − F.
        big_f = 2.0 * np.arctanh(np.sqrt((e - 1.0) / (e + 1.0)) * np.tan(nu / 2))
        out = np.where(hyp, (e * np.sinh(big_f) - big_f) / np.sqrt(mu / np.abs(a) ** 3), out)
        # Parabolic: Barker's equation.
        d = np.tan(nu / 2)
        out = np.where(par, 0.5 * np.sqrt(p ** 3 / mu) * (d + d ** 3 / 3.0), out)
    return out


def first_descent_time_s(r_km: ArrayLike, v_kms: ArrayLike, dt_s: ArrayLike, r_min_km: float,
                         mu: float = MU_EARTH_KM3_S2) -> FloatArray:
    """Two-body time (s from now) at which each orbit first descends to ``r_min_km``.

    Batched: ``r_km``, ``v_kms`` are ``(N, 3)``; returns ``(N,)``, NaN where the
    orbit stays above ``r_min_km`` during [0, ``dt_s``] (``dt_s`` ≥ 0, scalar or
    ``(N,)``), 0 where it is at or below it already.
    """
    r = np.atleast_2d(np.asarray(r_km, dtype=np.float64))
    v = np.atleast_2d(np.asarray(v_kms, dtype=np.float64))
    dt = np.broadcast_to(np.asarray(dt_s, dtype=np.float64), r.shape[:1])
    with np.errstate(all='ignore'):
        r0 = np.linalg.norm(r, axis=1)
        rv = np.einsum('ij,ij->i', r, v)
        h_vec = np.cross(r, v)
        h = np.linalg.norm(h_vec, axis=1)
        p = h * h / mu
        e_cos = p / r0 - 1.0                      # e cos ν₀
        e_sin = h * rv / (mu * r0)                # e sin ν₀
        e = np.hypot(e_cos, e_sin)
        rp = p / (1.0 + e)
        nu0 = np.arctan2(e_sin, e_cos)
        cos_nuc = np.clip((p / r_min_km - 1.0) / e, -1.0, 1.0)
        nu_c = np.arccos(cos_nuc)
        t0 = time_since_periapsis_s(nu0, e, p, mu)
        tc = time_since_periapsis_s(-nu_c, e, p, mu)
        tof = tc - t0
        ell = e < 1.0 - _PARABOLIC_TOL
        period = 2.0 * np.pi * np.sqrt((p / (1.0 - e * e)) ** 3 / mu)
        # Elliptic: the next inbound crossing, one period on if this one has passed.
        tof = np.where(ell, np.mod(tof, period), tof)
        below = r0 <= r_min_km
        hit = (rp < r_min_km) & (tof >= 0.0) & (tof <= dt)
    out = np.where(hit, tof, np.nan)
    return np.where(below, 0.0, out)


def refine_crossing_j2(r_km: ArrayLike, v_kms: ArrayLike, t_guess_s: float, r_min_km: float,
                       *, mu: float = MU_EARTH_KM3_S2, tol_km: float = 1e-6,
                       max_iter: int = 12) -> tuple[float, FloatArray, FloatArray]:
    """Newton's method for the time (s from this state) where the J2 trajectory has r = r_min.

    Starts from ``t_guess_s`` (the two-body crossing time); each iterate
    integrates point mass + J2 from the given state. Returns the time and the
    state there; if Newton does not converge (a grazing pass, ṙ ≈ 0) it
    returns the last iterate, which is then within the graze's depth.
    """
    r0 = np.asarray(r_km, dtype=np.float64)
    v0 = np.asarray(v_kms, dtype=np.float64)
    t = float(t_guess_s)
    r, v = (r0, v0) if t == 0.0 else integrate_cowell(r0, v0, t, j2=True, mu=mu)
    for _ in range(max_iter):
        rn = float(np.linalg.norm(r))
        f = rn - r_min_km
        if abs(f) <= tol_km:
            break
        rdot = float(np.dot(r, v)) / rn
        if rdot >= -1e-9:
            break                       # not descending: a graze, keep this iterate
        t -= f / rdot
        r, v = integrate_cowell(r0, v0, t, j2=True, mu=mu)
    return t, r, v
