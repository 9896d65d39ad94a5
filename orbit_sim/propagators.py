"""Numerical propagation: Cowell's method (Dormand–Prince 5(4)) with point mass + J2.

Units: km, km/s, s. Batch-first ``(N, 3)`` arrays, as in ``orbit_sim.dynamics``.
``propagate`` chooses the model: ``two_body`` (Kepler, exact) or ``j2`` (integrated).
Reference: Curtis, *Orbital Mechanics for Engineering Students*, 3rd ed., eq. 12.30;
Hairer, Nørsett & Wanner, *Solving ODEs I*, II.4 (step-size control).
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from orbit_sim.constants import DP_A, DP_B4, DP_B5, J2_EARTH, MU_EARTH_KM3_S2, R_EARTH_KM, TWO_PI
from orbit_sim.dynamics import _as_batch, _norm, propagate_kepler
from orbit_sim.frames import vnb_basis

__all__ = ['propagate', 'propagate_j2', 'integrate_cowell', 'integrate_burn',
           'two_body_acceleration', 'j2_acceleration']

FloatArray = NDArray[np.float64]


def two_body_acceleration(r_km: FloatArray, mu: float = MU_EARTH_KM3_S2) -> FloatArray:
    """Point-mass gravity −μ r/|r|³ in km/s², ``(N, 3)``."""
    rn = _norm(r_km)
    return -mu * r_km / rn[:, None] ** 3


def j2_acceleration(r_km: FloatArray, mu: float = MU_EARTH_KM3_S2,
                    j2: float = J2_EARTH, r_eq_km: float = R_EARTH_KM) -> FloatArray:
    """J2 zonal perturbing acceleration in km/s², ``(N, 3)`` (Curtis eq. 12.30)."""
    x, y, z = r_km[:, 0], r_km[:, 1], r_km[:, 2]
    r2 = x * x + y * y + z * z
    rn = np.sqrt(r2)
    k = 1.5 * j2 * mu * r_eq_km**2 / (r2 * r2 * rn)
    zz = 5.0 * z * z / r2
    return np.stack([k * x * (zz - 1.0), k * y * (zz - 1.0), k * z * (zz - 3.0)], axis=1)


def _deriv(y: FloatArray, mu: float, with_j2: bool) -> FloatArray:
    r = y[:, :3]
    acc = two_body_acceleration(r, mu)
    if with_j2:
        acc = acc + j2_acceleration(r, mu)
    return np.concatenate([y[:, 3:], acc], axis=1)


def _cowell_numpy(yf: FloatArray, t_end: float, h: float, mu: float, j2: bool, rtol: float,
                  atol_km: float, max_steps: int, deriv=None) -> FloatArray:
    """The Dormand–Prince loop of ``integrate_cowell`` on finite ``(N, 6)`` states.

    ``deriv(y)`` replaces the gravity field (``integrate_burn``: thrust and a mass column).
    """
    if deriv is None:
        def deriv(y):
            return _deriv(y, mu, j2)
    direction = 1.0 if t_end >= 0 else -1.0
    t = 0.0
    steps = 0
    with np.errstate(all='ignore'):
        while direction * (t_end - t) > 1e-12 * max(1.0, abs(t_end)):
            if direction * (t + h - t_end) > 0:
                h = t_end - t
            k = [deriv(yf)]
            for stage in range(1, 7):
                yi = yf + h * sum(a * kk for a, kk in zip(DP_A[stage], k) if a != 0.0)
                k.append(deriv(yi))
            y5 = yf + h * sum(b * kk for b, kk in zip(DP_B5, k) if b != 0.0)
            err = h * sum((b5 - b4) * kk for b5, b4, kk in zip(DP_B5, DP_B4, k))
            scale = atol_km + rtol * np.maximum(np.abs(yf), np.abs(y5))
            row_ms = np.mean((err / scale) ** 2, axis=1)
            # A row whose estimate is not finite is NaN from here on and steers nothing:
            # accepting its step and shrinking h would stall the whole batch.
            bad = ~np.isfinite(row_ms)
            if np.any(bad):
                yf = np.where(bad[:, None], np.nan, yf)
                y5 = np.where(bad[:, None], np.nan, y5)
                row_ms = row_ms[~bad]
            err_norm = float(np.sqrt(np.max(row_ms))) if row_ms.size else 0.0
            if err_norm <= 1.0:
                t += h
                yf = y5
            factor = 0.9 * err_norm ** -0.2 if err_norm > 0 else 5.0
            h *= float(np.clip(factor, 0.2, 5.0))
            steps += 1
            if steps > max_steps:
                raise RuntimeError('integrate_cowell exceeded max_steps')
    return yf


def integrate_cowell(r_km: ArrayLike, v_kms: ArrayLike, dt_s: float, *,
                     j2: bool = True, mu: float = MU_EARTH_KM3_S2,
                     rtol: float = 1e-11, atol_km: float = 1e-7,
                     max_steps: int = 1_000_000,
                     backend: str = 'auto') -> tuple[FloatArray, FloatArray]:
    """Cowell integration (Dormand–Prince 5(4), adaptive) of two-body (+ J2) motion.

    The whole batch shares one step size, controlled by the worst row; rows
    that are not finite are carried as NaN without steering the step.
    ``backend`` ``'numpy'`` runs the loop below (the reference); ``'auto'`` runs
    the same loop compiled (``orbit_sim._jit``, ~50x faster) when numba is there.
    """
    if backend not in ('auto', 'numpy'):
        raise ValueError(f"backend must be 'auto' or 'numpy', not {backend!r}")
    r, single = _as_batch(r_km)
    v, _ = _as_batch(v_kms)
    y = np.concatenate([r, v], axis=1)
    finite = np.all(np.isfinite(y), axis=1)
    y = np.where(finite[:, None], y, np.nan)
    t_end = float(dt_s)
    direction = 1.0 if t_end >= 0 else -1.0
    if np.any(finite):
        rn = _norm(r[finite])
        period_guess = TWO_PI * np.sqrt(np.min(rn) ** 3 / mu)
        h = direction * min(abs(t_end), period_guess / 200.0) if t_end else 0.0
    else:
        h = t_end
    yf = y[finite]
    if yf.size:
        jit = None
        if backend == 'auto':
            from orbit_sim import _jit as jit      # numba loads only when a batch needs it
        if jit is not None and jit.AVAILABLE:
            yf = np.ascontiguousarray(yf)
            jit.integrate_cowell(yf, t_end, h, mu, j2, rtol, atol_km, max_steps)
        else:
            yf = _cowell_numpy(yf, t_end, h, mu, j2, rtol, atol_km, max_steps)
    y[finite] = yf
    if single:
        return y[0, :3], y[0, 3:]
    return y[:, :3], y[:, 3:]


def _burn_deriv(y: FloatArray, mu: float, with_j2: bool, thr: FloatArray,
                vnb: bool) -> FloatArray:
    """d/dτ of ``(N, 7)`` states r, v, m over a burn in normalised time τ = t / duration.

    ``thr`` rows: duration (s), thrust (N), mass flow (kg/s), direction (3, unit): inertial,
    or VNB components when ``vnb`` (the direction turns with the local frame).
    """
    r, v, m = y[:, :3], y[:, 3:6], y[:, 6]
    acc = two_body_acceleration(r, mu)
    if with_j2:
        acc = acc + j2_acceleration(r, mu)
    u = thr[:, 3:6]
    if vnb:
        u = np.einsum('nij,ni->nj', vnb_basis(r, v), u)
    acc = acc + (thr[:, 1] / (m * 1000.0))[:, None] * u       # N / kg = m/s² -> km/s²
    dur = thr[:, :1]
    return np.concatenate([dur * v, dur * acc, -dur * thr[:, 2:3]], axis=1)


def integrate_burn(r_km: ArrayLike, v_kms: ArrayLike, m_kg: ArrayLike, duration_s: ArrayLike,
                   u: ArrayLike, *, thrust_n: ArrayLike, isp_s: ArrayLike,
                   steering: str = 'inertial', j2: bool = False, mu: float = MU_EARTH_KM3_S2,
                   rtol: float = 1e-11, atol_km: float = 1e-7, max_steps: int = 1_000_000,
                   backend: str = 'auto') -> tuple[FloatArray, FloatArray, FloatArray]:
    """Constant-thrust arcs of ``(N,)`` durations (s; negative: backwards) under two-body (+ J2).

    ``u`` ``(N, 3)``: unit thrust direction, inertial (``steering='inertial'``) or VNB
    components (``'vnb'``, ``orbit_sim.frames``); thrust (N) and Isp (s) per row or scalar;
    mass flows at F / (Isp g0). Thrust 0 is a coast of per-row length. The Dormand–Prince
    loop of ``integrate_cowell`` (the same controller and backends) in τ = t / duration,
    so one batch holds burns of different lengths. Returns r (km), v (km/s), m (kg).
    """
    from orbit_sim.spacecraft import G0_MPS2
    if steering not in ('inertial', 'vnb'):
        raise ValueError(f"steering must be 'inertial' or 'vnb', not {steering!r}")
    if backend not in ('auto', 'numpy'):
        raise ValueError(f"backend must be 'auto' or 'numpy', not {backend!r}")
    r = np.atleast_2d(np.asarray(r_km, dtype=np.float64))
    v = np.atleast_2d(np.asarray(v_kms, dtype=np.float64))
    n = r.shape[0]
    m = np.broadcast_to(np.asarray(m_kg, dtype=np.float64), (n,))
    thr = np.empty((n, 6))
    thr[:, 0] = np.broadcast_to(np.asarray(duration_s, dtype=np.float64), (n,))
    thr[:, 1] = np.broadcast_to(np.asarray(thrust_n, dtype=np.float64), (n,))
    thr[:, 2] = thr[:, 1] / (np.asarray(isp_s, dtype=np.float64) * G0_MPS2)
    thr[:, 3:] = np.broadcast_to(np.asarray(u, dtype=np.float64), (n, 3))
    y = np.concatenate([r, v, m[:, None]], axis=1)
    finite = np.all(np.isfinite(y), axis=1) & np.all(np.isfinite(thr), axis=1)
    y = np.where(finite[:, None], y, np.nan)
    dur_max = float(np.max(np.abs(thr[finite, 0]))) if np.any(finite) else 0.0
    if dur_max > 0.0:
        period = TWO_PI * np.sqrt(np.min(_norm(r[finite])) ** 3 / mu)
        h = min(1.0, period / 200.0 / dur_max)
        yf, tf = np.ascontiguousarray(y[finite]), np.ascontiguousarray(thr[finite])
        jit = None
        if backend == 'auto':
            from orbit_sim import _jit as jit
        if jit is not None and jit.AVAILABLE:
            jit.integrate_burn(yf, tf, steering == 'vnb', h, mu, j2, rtol, atol_km, max_steps)
        else:
            yf = _cowell_numpy(yf, 1.0, h, mu, j2, rtol, atol_km, max_steps,
                               deriv=lambda yy: _burn_deriv(yy, mu, j2, tf, steering == 'vnb'))
        y[finite] = yf
    return y[:, :3], y[:, 3:6], y[:, 6]


def propagate_j2(r_km: ArrayLike, v_kms: ArrayLike, dt_s: float,
                 mu: float = MU_EARTH_KM3_S2) -> tuple[FloatArray, FloatArray]:
    """Propagate with Earth J2 by numerical integration; same interface as Kepler."""
    return integrate_cowell(r_km, v_kms, dt_s, j2=True, mu=mu)


def propagate(r_km: ArrayLike, v_kms: ArrayLike, dt_s: ArrayLike, *,
              model: str = 'two_body', mu: float = MU_EARTH_KM3_S2
              ) -> tuple[FloatArray, FloatArray]:
    """Propagate a batch of states by ``dt_s`` seconds.

    ``model='two_body'`` solves Kepler's equation (exact for point-mass gravity);
    ``model='j2'`` integrates point mass + J2 numerically (a scalar ``dt_s``).
    """
    if model == 'two_body':
        return propagate_kepler(r_km, v_kms, dt_s, mu)
    if model == 'j2':
        if np.ndim(dt_s) != 0:
            raise ValueError("model='j2' takes one scalar dt_s for the whole batch")
        return propagate_j2(r_km, v_kms, float(dt_s), mu)
    raise ValueError(f"unknown model {model!r}; expected 'two_body' or 'j2'")
