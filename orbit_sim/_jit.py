"""Optional compiled kernels (numba) for Kepler steps; the GA's plan kernel builds on them.

The numpy kernels in ``orbit_sim.dynamics`` are the reference. At the GA's
batch size (~200 plans) a numpy Kepler step is bound by per-call overhead
(~45 ufunc calls of ~1 µs each), so evaluating a whole population costs
~30 such calls per plan. This module compiles the same Kepler step
(eccentric-anomaly f and g functions, Markley's solver) for scalars; the
GA's fused plan kernel (``orbit_planner._kernel``) inlines it. Tests check
both against the numpy path.

Numba is used when it imports and ``ORBIT_AUTONOMY_NO_JIT`` is unset or "0";
otherwise ``AVAILABLE`` is False and callers use numpy. No rclpy here.
"""
from __future__ import annotations

import math
import os

import numpy as np

from orbit_sim.dynamics import ANGLE_TOL, ECC_TOL, Elements, solve_kepler_markley

__all__ = ['AVAILABLE', 'kepler_step_batch', 'elements_from_state']

AVAILABLE = False
if os.environ.get('ORBIT_AUTONOMY_NO_JIT', '0') in ('', '0'):
    try:
        import numba
        # Planners run in threads of one process (the demo): a parallel kernel
        # launched from two threads at once needs a thread-safe layer (OpenMP
        # or TBB), not numba's default-fallback workqueue.
        numba.config.THREADING_LAYER = 'threadsafe'
        AVAILABLE = True
    except ImportError:  # pragma: no cover - depends on the install
        numba = None

if AVAILABLE:
    _TWO_PI = 2.0 * math.pi

    # The numpy solver compiled as is for scalars: one set of equations for both paths.
    _markley = numba.njit(cache=True, inline='always')(solve_kepler_markley)

    @numba.njit(cache=True, inline='always')
    def _kepler(x, y, z, vx, vy, vz, dt, mu):
        """One elliptic Kepler step; returns the new state, a (km) and e (NaN if not elliptic)."""
        r0 = math.sqrt(x * x + y * y + z * z)
        rv = x * vx + y * vy + z * vz
        alpha = 2.0 / r0 - (vx * vx + vy * vy + vz * vz) / mu
        if not alpha > 0.0:
            nan = math.nan
            return nan, nan, nan, nan, nan, nan, nan, nan
        a = 1.0 / alpha
        sqrt_mu_a = math.sqrt(mu * a)
        ecos0 = 1.0 - r0 * alpha
        esin0 = rv / sqrt_mu_a
        ecc = math.hypot(ecos0, esin0)
        big_e0 = math.atan2(esin0, ecos0)
        n = sqrt_mu_a * alpha * alpha
        mean1 = big_e0 - esin0 + n * dt
        turns = math.floor(mean1 / _TWO_PI + 0.5) * _TWO_PI
        d_e = _markley(mean1 - turns, ecc) + (turns - big_e0)
        s = math.sin(d_e)
        c = math.cos(d_e)
        omc = 1.0 - c
        f = 1.0 - (a / r0) * omc
        g = dt - (d_e - s) / n
        r1 = a * (1.0 - ecos0 * c + esin0 * s)
        fdot = (-sqrt_mu_a / (r1 * r0)) * s
        gdot = 1.0 - (a / r1) * omc
        return (f * x + g * vx, f * y + g * vy, f * z + g * vz,
                fdot * x + gdot * vx, fdot * y + gdot * vy, fdot * z + gdot * vz, a, ecc)

    @numba.njit(cache=True, inline='always')
    def _mod_2pi(x):
        m = x % _TWO_PI
        return 0.0 if m >= _TWO_PI else m

    @numba.njit(cache=True, nogil=True, error_model='numpy')
    def _elements(r, v, mu, out):
        """``orbit_sim.dynamics.elements_from_state`` for scalars, the same equations and
        conventions (equatorial, circular); row j of ``out`` is a, e, i, Ω, ω, ν."""
        for j in range(r.shape[0]):
            x, y, z = r[j, 0], r[j, 1], r[j, 2]
            vx, vy, vz = v[j, 0], v[j, 1], v[j, 2]
            rn = math.sqrt(x * x + y * y + z * z)
            vn2 = vx * vx + vy * vy + vz * vz
            rv = x * vx + y * vy + z * vz
            hx, hy, hz = y * vz - z * vy, z * vx - x * vz, x * vy - y * vx
            hn = math.sqrt(hx * hx + hy * hy + hz * hz)
            c1 = vn2 - mu / rn
            ex, ey, ez = (c1 * x - rv * vx) / mu, (c1 * y - rv * vy) / mu, (c1 * z - rv * vz) / mu
            e = math.sqrt(ex * ex + ey * ey + ez * ez)
            energy = 0.5 * vn2 - mu / rn
            a = -mu / (2.0 * energy) if abs(energy) > 0 else math.inf
            inc = math.atan2(math.hypot(hx, hy), hz)
            nx, ny = -hy, hx                                  # node vector (nz = 0)
            equatorial = inc < ANGLE_TOL or math.pi - inc < ANGLE_TOL
            circular = e < ECC_TOL
            sense = 1.0 if hz >= 0 else -1.0
            raan = 0.0 if equatorial else math.atan2(ny, nx)
            if circular:
                argp = 0.0
            elif equatorial:
                argp = math.atan2(sense * ey, ex)
            else:                                          # (n × e) · h / |h|, n · e
                argp = math.atan2((ny * ez * hx - nx * ez * hy + (nx * ey - ny * ex) * hz) / hn,
                                  nx * ex + ny * ey)
            if not circular:                               # (e × r) · h / |h|, e · r
                cx, cy, cz = ey * z - ez * y, ez * x - ex * z, ex * y - ey * x
                nu = math.atan2((cx * hx + cy * hy + cz * hz) / hn, ex * x + ey * y + ez * z)
            elif equatorial:
                nu = math.atan2(sense * y, x)
            else:                                          # (n × r) · h / |h|, n · r
                nu = math.atan2((ny * z * hx - nx * z * hy + (nx * y - ny * x) * hz) / hn,
                                nx * x + ny * y)
            out[j, 0], out[j, 1], out[j, 2] = a, e, inc
            out[j, 3], out[j, 4], out[j, 5] = _mod_2pi(raan), _mod_2pi(argp), _mod_2pi(nu)

    @numba.njit(cache=True, parallel=True, nogil=True)
    def _kepler_step_batch(r, v, dt, mu, out_r, out_v):
        for j in numba.prange(r.shape[0]):
            x, y, z, vx, vy, vz, _, _ = _kepler(r[j, 0], r[j, 1], r[j, 2],
                                                v[j, 0], v[j, 1], v[j, 2], dt, mu)
            out_r[j, 0], out_r[j, 1], out_r[j, 2] = x, y, z
            out_v[j, 0], out_v[j, 1], out_v[j, 2] = vx, vy, vz


def kepler_step_batch(r_km, v_kms, dt_s: float, mu: float):
    """One elliptic Kepler step for ``(N, 3)`` states (compiled); NaN rows if not elliptic."""
    r = np.ascontiguousarray(r_km, dtype=np.float64)
    v = np.ascontiguousarray(v_kms, dtype=np.float64)
    out_r = np.empty_like(r)
    out_v = np.empty_like(v)
    _kepler_step_batch(r, v, float(dt_s), float(mu), out_r, out_v)
    return out_r, out_v


def elements_from_state(r_km, v_kms, mu: float) -> Elements:
    """Compiled ``orbit_sim.dynamics.elements_from_state`` for ``(N, 3)`` states: ``(N,)``
    arrays in an ``Elements``. The numpy function is the reference (tests: 1e-12 rad)."""
    r = np.ascontiguousarray(r_km, dtype=np.float64).reshape(-1, 3)
    v = np.ascontiguousarray(v_kms, dtype=np.float64).reshape(-1, 3)
    out = np.empty((r.shape[0], 6))
    _elements(r, v, float(mu), out)
    return Elements(*out.T)
