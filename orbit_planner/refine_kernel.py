"""The refinement's constraint values and their Jacobian in one compiled call.

``orbit_planner.refine`` solves for burns ``(n_burns, 3)`` ECI km/s at fixed slots.
Each SLSQP iteration needs the goal's signed terms of the final orbit and the perigee
after every burn (the constraints' raw values), and their derivatives. Flown as a
numpy batch that is ~20 array calls of a few µs each per iterate, which outweighs the
orbits flown; here the same flights (the GA's Kepler step, ``orbit_sim._jit._kepler``,
and the compiled ``elements_from_state``) run in one serial loop, and the Jacobian is a
central difference in which a perturbed burn b starts from the nominal state at its
slot (the arcs before it are not flown again). A time-dependent goal (``u_deg``) is
scored after a coast from the last burn to the end of the horizon (``tail_s``), as
``RefineProblem.fly`` scores it. ``TERM_CODES`` names the goal terms.
Pure numpy and numba; ``AVAILABLE`` is False without numba (callers fly numpy batches).
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from orbit_sim import _jit

__all__ = ['AVAILABLE', 'TERM_CODES', 'flight_values']

#: The code of each goal target in the kernel (``orbit_sim.goals.TERM_NAMES``).
TERM_CODES = {'a_km': 0, 'e': 1, 'i_deg': 2, 'raan_deg': 3, 'argp_deg': 4, 'u_deg': 5}
AVAILABLE = _jit.AVAILABLE

if AVAILABLE:
    import numba

    _kepler, _elements = _jit._kepler, _jit._elements

    @numba.njit(cache=True, inline='always')
    def _perigee_ratio(x, y, z, vx, vy, vz, mu, rp_min_km):
        """Perigee radius / minimum − 1 of one state (NaN unless elliptic)."""
        hx, hy, hz = y * vz - z * vy, z * vx - x * vz, x * vy - y * vx
        h2 = hx * hx + hy * hy + hz * hz
        energy = 0.5 * (vx * vx + vy * vy + vz * vz) - mu / math.sqrt(x * x + y * y + z * z)
        if not energy < 0.0:
            return math.nan
        e = math.sqrt(max(1.0 + 2.0 * energy * h2 / (mu * mu), 0.0))
        return h2 / mu / (1.0 + e) / rp_min_km - 1.0

    @numba.njit(cache=True, nogil=True, error_model='numpy')
    def _terms(x, y, z, vx, vy, vz, mu, codes, targets, e_smooth, rbuf, vbuf, ebuf, out):
        """Signed goal terms of one state into ``out[:n_terms]`` (as
        ``RefineProblem.signed_terms``: relative a, e, angles in rad, nodes wrapped; a
        target e of 0 scores sqrt(e² + e_smooth²), smooth at 0 and never below e)."""
        rbuf[0, 0], rbuf[0, 1], rbuf[0, 2] = x, y, z
        vbuf[0, 0], vbuf[0, 1], vbuf[0, 2] = vx, vy, vz
        _elements(rbuf, vbuf, mu, ebuf)
        for k in range(codes.shape[0]):
            c, t = codes[k], targets[k]
            if c == 0:
                out[k] = (ebuf[0, 0] - t) / t
            elif c == 1:
                e = ebuf[0, 1]
                out[k] = math.sqrt(e * e + e_smooth * e_smooth) if t == 0.0 else e - t
            elif c == 2:
                out[k] = ebuf[0, 2] - t
            elif c == 5:                                # u = ω + ν, wrapped
                out[k] = (ebuf[0, 4] + ebuf[0, 5] - t + math.pi) % (2.0 * math.pi) - math.pi
            else:
                ang = ebuf[0, 3] if c == 3 else ebuf[0, 4]
                out[k] = (ang - t + math.pi) % (2.0 * math.pi) - math.pi

    @numba.njit(cache=True, nogil=True, error_model='numpy')
    def _fly_from(b0, s, dv, d0, gaps_s, tail_s, mu, codes, targets, e_smooth, rp_min_km, bufs,
                  out):
        """Burns b0.. of ``dv`` from state ``s`` (before burn b0; burn b0 is ``d0``):
        the terms ``tail_s`` after the last burn into ``out[:n_terms]``, perigee ratios
        after burns b0.. behind them."""
        nt = codes.shape[0]
        x, y, z, vx, vy, vz = s[0], s[1], s[2], s[3] + d0[0], s[4] + d0[1], s[5] + d0[2]
        out[nt + b0] = _perigee_ratio(x, y, z, vx, vy, vz, mu, rp_min_km)
        for b in range(b0 + 1, dv.shape[0]):
            if gaps_s[b] > 0.0:
                x, y, z, vx, vy, vz, _, _ = _kepler(x, y, z, vx, vy, vz, gaps_s[b], mu)
            vx += dv[b, 0]
            vy += dv[b, 1]
            vz += dv[b, 2]
            out[nt + b] = _perigee_ratio(x, y, z, vx, vy, vz, mu, rp_min_km)
        if tail_s > 0.0:
            x, y, z, vx, vy, vz, _, _ = _kepler(x, y, z, vx, vy, vz, tail_s, mu)
        _terms(x, y, z, vx, vy, vz, mu, codes, targets, e_smooth, bufs[0], bufs[1], bufs[2], out)

    @numba.njit(cache=True, nogil=True, error_model='numpy')
    def _flight(r0, v0, gaps_s, tail_s, dv, mu, codes, targets, e_smooth, rp_min_km, h,
                with_jac, out_vals, out_jac):
        """Values (terms, then perigee ratios) of burns ``dv`` ``(n_burns, 3)``, and with
        ``with_jac`` their central differences ``out_jac`` ``(n_values, 3·n_burns)``."""
        nb, nt = dv.shape[0], codes.shape[0]
        bufs = (np.empty((1, 3)), np.empty((1, 3)), np.empty((1, 6)))
        pre = np.empty((nb, 6))                      # the state before each burn
        x, y, z, vx, vy, vz = r0[0], r0[1], r0[2], v0[0], v0[1], v0[2]
        for b in range(nb):
            if gaps_s[b] > 0.0:
                x, y, z, vx, vy, vz, _, _ = _kepler(x, y, z, vx, vy, vz, gaps_s[b], mu)
            pre[b, 0], pre[b, 1], pre[b, 2], pre[b, 3], pre[b, 4], pre[b, 5] = \
                x, y, z, vx, vy, vz
            vx += dv[b, 0]
            vy += dv[b, 1]
            vz += dv[b, 2]
        if nb:
            _fly_from(0, pre[0], dv, dv[0], gaps_s, tail_s, mu, codes, targets, e_smooth,
                      rp_min_km, bufs, out_vals)
        else:
            if tail_s > 0.0:
                x, y, z, vx, vy, vz, _, _ = _kepler(x, y, z, vx, vy, vz, tail_s, mu)
            _terms(x, y, z, vx, vy, vz, mu, codes, targets, e_smooth, bufs[0], bufs[1],
                   bufs[2], out_vals)
        if not with_jac:
            return
        out_jac[:, :] = 0.0
        plus, minus, d = np.empty(out_vals.shape[0]), np.empty(out_vals.shape[0]), np.empty(3)
        for b in range(nb):
            for c in range(3):
                d[0], d[1], d[2] = dv[b, 0], dv[b, 1], dv[b, 2]
                d[c] += h
                _fly_from(b, pre[b], dv, d, gaps_s, tail_s, mu, codes, targets, e_smooth,
                          rp_min_km, bufs, plus)
                d[c] -= 2.0 * h
                _fly_from(b, pre[b], dv, d, gaps_s, tail_s, mu, codes, targets, e_smooth,
                          rp_min_km, bufs, minus)
                col = 3 * b + c
                for k in range(nt):
                    out_jac[k, col] = (plus[k] - minus[k]) / (2.0 * h)
                for k in range(nt + b, nt + nb):
                    out_jac[k, col] = (plus[k] - minus[k]) / (2.0 * h)


def flight_values(problem, slots: NDArray[np.int64], dv_kms: NDArray[np.float64],
                  fd_step_kms: float | None = None, e_smooth: float = 0.0):
    """[signed goal terms, perigee / minimum − 1 after each burn] ``(n_terms + n_burns,)``
    of burns ``dv_kms`` ``(n_burns, 3)`` at ``slots`` on ``problem`` (a ``RefineProblem``),
    and with ``fd_step_kms`` their central-difference Jacobian ``(n_values, 3·n_burns)``
    (else None); ``e_smooth``: see ``_terms``. Needs numba (``AVAILABLE``)."""
    slots = np.asarray(slots, dtype=np.int64)
    dv = np.ascontiguousarray(dv_kms, dtype=np.float64).reshape(-1, 3)
    nb, nt = dv.shape[0], len(problem.terms)
    gaps = np.diff(np.concatenate([[0], slots])).astype(np.float64) * problem.slot_s
    tail_s = 0.0
    if problem.goal.time_dependent:               # scored at the end of the horizon
        tail_s = (problem.n_slots - (int(slots[-1]) if nb else 0)) * problem.slot_s
    vals = np.empty(nt + nb)
    with_jac = fd_step_kms is not None
    jac = np.empty((nt + nb, 3 * nb) if with_jac else (0, 0))
    _flight(problem.r0, problem.v0, gaps, float(tail_s), dv, float(problem.mu), problem.term_codes,
            problem.term_targets, float(e_smooth), float(problem.rp_min_km),
            float(fd_step_kms) if with_jac else 0.0, with_jac, vals, jac)
    return vals, (jac if with_jac else None)
