"""The GA's fused plan-evaluation kernel (numba), beside the GA that owns it.

``PlanEvaluator``'s numpy path is the reference; this module fuses "impulse
(in the plan's frame), Kepler step, perigee check" over all slots and plans
into one compiled loop with the same equations (``orbit_sim._jit._kepler``:
eccentric-anomaly f and g with Markley's solver). Tests check it against
numpy to 1e-10. ``AVAILABLE`` is ``orbit_sim._jit.AVAILABLE``. No rclpy here.
"""
from __future__ import annotations

import math

import numpy as np

from orbit_sim import _jit

__all__ = ['AVAILABLE', 'evaluate_plans', 'fly_plan', 'elements_from_state']

AVAILABLE = _jit.AVAILABLE
#: The compiled twin of ``orbit_sim.dynamics.elements_from_state`` (the final orbits' elements).
elements_from_state = _jit.elements_from_state

if AVAILABLE:
    import numba

    _kepler = _jit._kepler

    @numba.njit(cache=True, inline='always')
    def _impulse(x, y, z, vx, vy, vz, a1, a2, a3, vnb):
        """The inertial Δv of table entry (a1, a2, a3) at this state."""
        if not vnb:
            return a1, a2, a3
        # V = v/|v|, N = (r × v)/|r × v|, B = V × N (orbit_sim.frames).
        vn = math.sqrt(vx * vx + vy * vy + vz * vz)
        ux, uy, uz = vx / vn, vy / vn, vz / vn
        hx, hy, hz = y * vz - z * vy, z * vx - x * vz, x * vy - y * vx
        hn = math.sqrt(hx * hx + hy * hy + hz * hz)
        nx, ny, nz = hx / hn, hy / hn, hz / hn
        bx, by, bz = uy * nz - uz * ny, uz * nx - ux * nz, ux * ny - uy * nx
        return (a1 * ux + a2 * nx + a3 * bx, a1 * uy + a2 * ny + a3 * by,
                a1 * uz + a2 * nz + a3 * bz)

    @numba.njit(cache=True, nogil=True)
    def _fly_plan(r0, v0, dv_table, vnb, genes, slot_s, mu, out_r, out_v, out_dv):
        x, y, z = r0[0], r0[1], r0[2]
        vx, vy, vz = v0[0], v0[1], v0[2]
        for k in range(genes.shape[0]):
            out_r[k, 0], out_r[k, 1], out_r[k, 2] = x, y, z
            out_v[k, 0], out_v[k, 1], out_v[k, 2] = vx, vy, vz
            g = genes[k]
            dx, dy, dz = 0.0, 0.0, 0.0
            if g != 0:
                dx, dy, dz = _impulse(x, y, z, vx, vy, vz, dv_table[g, 0], dv_table[g, 1],
                                      dv_table[g, 2], vnb)
            out_dv[k, 0], out_dv[k, 1], out_dv[k, 2] = dx, dy, dz
            x, y, z, vx, vy, vz, _, _ = _kepler(x, y, z, vx + dx, vy + dy, vz + dz, slot_s, mu)
        n = genes.shape[0]
        out_r[n, 0], out_r[n, 1], out_r[n, 2] = x, y, z
        out_v[n, 0], out_v[n, 1], out_v[n, 2] = vx, vy, vz

    @numba.njit(cache=True, parallel=True, nogil=True)
    def _evaluate_plans(r0, v0, start, dv_table, vnb, genes, slot_s, mu, rp_min,
                        out_r, out_v, out_ok):
        m, n_slots = genes.shape
        for j in numba.prange(m):
            x, y, z = r0[j, 0], r0[j, 1], r0[j, 2]
            vx, vy, vz = v0[j, 0], v0[j, 1], v0[j, 2]
            ok = True
            # Two-body motion between impulses: a run of idle slots is one Kepler step of
            # their summed length (sparse fuel plans take ~6 steps, not 30). The orbit, so
            # its perigee, only changes at an impulse: one check per coast is the same test.
            coast_s = 0.0
            for k in range(start[j], n_slots):
                g = genes[j, k]
                if g != 0:
                    if coast_s > 0.0:
                        x, y, z, vx, vy, vz, a, ecc = _kepler(x, y, z, vx, vy, vz, coast_s, mu)
                        coast_s = 0.0
                        if not a * (1.0 - ecc) >= rp_min:
                            ok = False
                            break
                    dx, dy, dz = _impulse(x, y, z, vx, vy, vz, dv_table[g, 0], dv_table[g, 1],
                                          dv_table[g, 2], vnb)
                    vx += dx
                    vy += dy
                    vz += dz
                if k < n_slots - 1:
                    coast_s += slot_s
            if ok and coast_s > 0.0:
                x, y, z, vx, vy, vz, a, ecc = _kepler(x, y, z, vx, vy, vz, coast_s, mu)
                ok = a * (1.0 - ecc) >= rp_min
            if not ok:
                x = y = z = vx = vy = vz = math.nan
            out_r[j, 0], out_r[j, 1], out_r[j, 2] = x, y, z
            out_v[j, 0], out_v[j, 1], out_v[j, 2] = vx, vy, vz
            out_ok[j] = ok


def evaluate_plans(r0, v0, dv_table, genes, slot_s: float, mu: float, rp_min_km: float, *,
                   vnb: bool = False, start=None):
    """States right after each plan's last impulse, ``(M, 3)`` each, and a feasibility mask.

    ``dv_table`` is the Δv per gene value in the plan's frame (inertial, or
    VNB at each slot's state when ``vnb``). ``r0``/``v0`` are one state
    ``(3,)`` for every plan, or ``(M, 3)``: row j's state at slot ``start[j]``
    (default 0), from where its genes are flown. A plan whose orbit after
    some impulse is not elliptic or has its perigee below ``rp_min_km`` is
    marked infeasible (its state is NaN). Genes must already be validated.
    """
    genes = np.ascontiguousarray(genes, dtype=np.int8)
    m = genes.shape[0]
    r0 = np.ascontiguousarray(np.broadcast_to(r0, (m, 3)), dtype=np.float64)
    v0 = np.ascontiguousarray(np.broadcast_to(v0, (m, 3)), dtype=np.float64)
    start = np.zeros(m, dtype=np.int64) if start is None else \
        np.ascontiguousarray(start, dtype=np.int64)
    out_r = np.empty((m, 3))
    out_v = np.empty((m, 3))
    out_ok = np.empty(m, dtype=np.bool_)
    _evaluate_plans(r0, v0, start, np.ascontiguousarray(dv_table, dtype=np.float64), bool(vnb),
                    genes, float(slot_s), float(mu), float(rp_min_km), out_r, out_v, out_ok)
    return out_r, out_v, out_ok


def fly_plan(r0, v0, dv_table, genes, slot_s: float, mu: float, *, vnb: bool = False):
    """One plan flown with the compiled Kepler step: states at every slot boundary
    ``(n + 1, 3)`` (row k before slot k's impulse) and the inertial Δv per slot ``(n, 3)``."""
    genes = np.ascontiguousarray(genes, dtype=np.int8).reshape(-1)
    n = genes.size
    out_r, out_v, out_dv = np.empty((n + 1, 3)), np.empty((n + 1, 3)), np.empty((n, 3))
    _fly_plan(np.ascontiguousarray(r0, dtype=np.float64).reshape(3),
              np.ascontiguousarray(v0, dtype=np.float64).reshape(3),
              np.ascontiguousarray(dv_table, dtype=np.float64), bool(vnb), genes,
              float(slot_s), float(mu), out_r, out_v, out_dv)
    return out_r, out_v, out_dv
