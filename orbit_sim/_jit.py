"""Optional compiled kernels (numba) for Kepler steps; the GA's plan kernel builds on them.

The numpy kernels in ``orbit_sim.dynamics`` are the reference. At the GA's
batch size (~200 plans) a numpy Kepler step is bound by per-call overhead
(~45 ufunc calls of ~1 µs each), so evaluating a whole population costs
~30 such calls per plan. This module compiles the same Kepler step
(eccentric-anomaly f and g functions, Markley's solver) for scalars; the
GA's fused plan kernel (``orbit_planner.search.kernel``) inlines it. Tests check
both against the numpy path.

Numba is used when it imports and ``ORBIT_AUTONOMY_NO_JIT`` is unset or "0";
otherwise ``AVAILABLE`` is False and callers use numpy. No rclpy here.
"""
from __future__ import annotations

import math
import os

import numpy as np

from orbit_sim.constants import ANGLE_TOL, DP_A, DP_B4, DP_B5, ECC_TOL, J2_EARTH, R_EARTH_KM
from orbit_sim.dynamics import Elements, solve_kepler_markley

__all__ = ['AVAILABLE', 'kepler_step_batch', 'elements_from_state', 'integrate_cowell',
           'integrate_burn']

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

    @numba.njit(cache=True, inline='always', error_model='numpy')
    def _deriv(y, mu, with_j2, out):
        """dy/dt of (N, 6) states: point mass (+ J2, Curtis eq. 12.30), as dynamics._deriv."""
        kj2 = 1.5 * J2_EARTH * mu * R_EARTH_KM ** 2
        for j in range(y.shape[0]):
            x, yy, z = y[j, 0], y[j, 1], y[j, 2]
            r2 = x * x + yy * yy + z * z
            rn = math.sqrt(r2)
            rn3 = rn ** 3
            ax, ay, az = -mu * x / rn3, -mu * yy / rn3, -mu * z / rn3
            if with_j2:
                k = kj2 / (r2 * r2 * rn)
                zz = 5.0 * z * z / r2
                ax += k * x * (zz - 1.0)
                ay += k * yy * (zz - 1.0)
                az += k * z * (zz - 3.0)
            out[j, 0], out[j, 1], out[j, 2] = y[j, 3], y[j, 4], y[j, 5]
            out[j, 3], out[j, 4], out[j, 5] = ax, ay, az

    @numba.njit(cache=True, inline='always', error_model='numpy')
    def _deriv_burn(y, mu, with_j2, thr, vnb, out):
        """d/dτ of (N, 7) states r, v, m over a burn, as propagators._burn_deriv: thr rows
        duration (s), thrust (N), mass flow (kg/s), direction (inertial, or VNB if vnb)."""
        _deriv(y, mu, with_j2, out)
        for j in range(y.shape[0]):
            ux, uy, uz = thr[j, 3], thr[j, 4], thr[j, 5]
            if vnb:
                x, yy, z = y[j, 0], y[j, 1], y[j, 2]
                vx, vy, vz = y[j, 3], y[j, 4], y[j, 5]
                vn = math.sqrt(vx * vx + vy * vy + vz * vz)
                hx, hy, hz = yy * vz - z * vy, z * vx - x * vz, x * vy - yy * vx
                hn = math.sqrt(hx * hx + hy * hy + hz * hz)
                vx, vy, vz = vx / vn, vy / vn, vz / vn
                hx, hy, hz = hx / hn, hy / hn, hz / hn
                bx, by, bz = vy * hz - vz * hy, vz * hx - vx * hz, vx * hy - vy * hx
                ux, uy, uz = (thr[j, 3] * vx + thr[j, 4] * hx + thr[j, 5] * bx,
                              thr[j, 3] * vy + thr[j, 4] * hy + thr[j, 5] * by,
                              thr[j, 3] * vz + thr[j, 4] * hz + thr[j, 5] * bz)
            a = thr[j, 1] / (y[j, 6] * 1000.0)         # N / kg = m/s² -> km/s²
            dur = thr[j, 0]
            out[j, 0], out[j, 1], out[j, 2] = dur * out[j, 0], dur * out[j, 1], dur * out[j, 2]
            out[j, 3] = dur * (out[j, 3] + a * ux)
            out[j, 4] = dur * (out[j, 4] + a * uy)
            out[j, 5] = dur * (out[j, 5] + a * uz)
            out[j, 6] = -dur * thr[j, 2]

    @numba.njit(cache=True, nogil=True, error_model='numpy')
    def _cowell(y, t_end, h, mu, with_j2, rtol, atol, max_steps, a_tab, b5, b4, thr, vnb):
        """propagators.integrate_cowell's loop (Dormand–Prince 5(4), one step size for the
        batch, the same controller); returns the steps taken, or -1 past max_steps. With
        ``thr`` rows (N, 7) states fly burns (``_deriv_burn``), else (N, 6) states coast."""
        n, nc = y.shape[0], y.shape[1]
        burn = thr.shape[0] > 0
        k = np.empty((7, n, nc))
        yi = np.empty((n, nc))
        y5 = np.empty((n, nc))
        direction = 1.0 if t_end >= 0 else -1.0
        t = 0.0
        steps = 0
        while direction * (t_end - t) > 1e-12 * max(1.0, abs(t_end)):
            if direction * (t + h - t_end) > 0:
                h = t_end - t
            if burn:
                _deriv_burn(y, mu, with_j2, thr, vnb, k[0])
            else:
                _deriv(y, mu, with_j2, k[0])
            for stage in range(1, 7):
                for j in range(n):
                    for c in range(nc):
                        acc = 0.0
                        for q in range(stage):
                            if a_tab[stage, q] != 0.0:
                                acc += a_tab[stage, q] * k[q, j, c]
                        yi[j, c] = y[j, c] + h * acc
                if burn:
                    _deriv_burn(yi, mu, with_j2, thr, vnb, k[stage])
                else:
                    _deriv(yi, mu, with_j2, k[stage])
            worst = 0.0
            for j in range(n):
                ms = 0.0
                for c in range(nc):
                    acc5 = 0.0
                    acc_err = 0.0
                    for q in range(7):
                        if b5[q] != 0.0:
                            acc5 += b5[q] * k[q, j, c]
                        acc_err += (b5[q] - b4[q]) * k[q, j, c]
                    y5[j, c] = y[j, c] + h * acc5
                    scale = atol + rtol * max(abs(y[j, c]), abs(y5[j, c]))
                    ratio = h * acc_err / scale
                    ms += ratio * ratio
                ms /= nc
                if not math.isfinite(ms):     # NaN from here on; it steers nothing
                    for c in range(nc):
                        y[j, c] = math.nan
                        y5[j, c] = math.nan
                elif ms > worst:
                    worst = ms
            err_norm = math.sqrt(worst)
            if err_norm <= 1.0:
                t += h
                y[:, :] = y5
            factor = 0.9 * err_norm ** -0.2 if err_norm > 0 else 5.0
            h *= min(max(factor, 0.2), 5.0)
            steps += 1
            if steps > max_steps:
                return -1
        return steps

    _A_TAB = np.zeros((7, 6))
    for _i, _row in enumerate(DP_A):
        _A_TAB[_i, :len(_row)] = _row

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


def integrate_cowell(yf, t_end: float, h: float, mu: float, j2: bool, rtol: float,
                     atol_km: float, max_steps: int) -> None:
    """Compiled loop of ``orbit_sim.propagators.integrate_cowell`` on finite ``(N, 6)`` states,
    in place. The numpy loop is the reference (tests: 1e-9 km over a slot)."""
    steps = _cowell(yf, float(t_end), float(h), float(mu), bool(j2), float(rtol),
                    float(atol_km), int(max_steps), _A_TAB, DP_B5, DP_B4, _NO_THRUST, False)
    if steps < 0:
        raise RuntimeError('integrate_cowell exceeded max_steps')


_NO_THRUST = np.empty((0, 6))


def integrate_burn(yf, thr, vnb: bool, h: float, mu: float, j2: bool, rtol: float,
                   atol_km: float, max_steps: int) -> None:
    """Compiled loop of ``orbit_sim.propagators.integrate_burn`` on finite ``(N, 7)`` states
    (r, v, m) over τ in [0, 1], in place; ``thr`` as there. The numpy loop is the reference."""
    steps = _cowell(yf, 1.0, float(h), float(mu), bool(j2), float(rtol), float(atol_km),
                    int(max_steps), _A_TAB, DP_B5, DP_B4, thr, bool(vnb))
    if steps < 0:
        raise RuntimeError('integrate_burn exceeded max_steps')
