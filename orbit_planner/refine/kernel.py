"""The refinement's constraint values and their Jacobian in one compiled call.

``orbit_planner.refine.search`` solves for burns ``(n_burns, 3)`` ECI km/s at fixed slots.
Each SLSQP iteration needs the goal's signed terms of the final orbit and the perigee
after every burn (the constraints' raw values), and their derivatives. Flown as a
numpy batch that is ~20 array calls of a few µs each per iterate, which outweighs the
orbits flown; here the same flights (the GA's Kepler step, ``orbit_sim._jit._kepler``,
and the compiled ``elements_from_state``) run in one serial loop, and the Jacobian is a
central difference in which a perturbed burn b starts from the nominal state at its
slot (the arcs before it are not flown again). A time-dependent goal (``u_deg``) is
scored after a coast from the last burn to the end of the horizon (``tail_s``), as
``RefineProblem.fly`` scores it. ``TERM_CODES`` names the goal terms.

``SlsqpRows`` goes one step further for the solve (``orbit_planner.refine.solve``): the
flight, SLSQP's inequality rows and their Jacobian, the cost and its gradient, and the
check that an iterate likely verifies, each one compiled call per iterate. Assembled in
numpy those cost ~0.3 ms an iteration against the flight's ~0.05 ms (measured on the
reproduce pairs: 0.75 → 0.37 ms an iteration, the median plan 0.38 → 0.25 s).
Pure numpy and numba; ``AVAILABLE`` is False without numba (callers fly numpy batches).
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from orbit_planner.flight import compiled
from orbit_planner.flight.compiled import TERM_CODES

__all__ = ['AVAILABLE', 'TERM_CODES', 'arcs_s', 'flight_values', 'SlsqpRows']

AVAILABLE = compiled.AVAILABLE

if AVAILABLE:
    import numba

    _kepler, _elements = compiled.kepler, compiled.elements
    _perigee_ratio, _signed_term = compiled.perigee_ratio, compiled.signed_term

    @numba.njit(cache=True, nogil=True, error_model='numpy')
    def _terms(x, y, z, vx, vy, vz, mu, codes, targets, e_smooth, rbuf, vbuf, ebuf, out):
        """Signed goal terms of one state into ``out[:n_terms]`` (``flight.compiled.
        signed_term``: relative a, e, angles in rad, nodes wrapped), but a target e of 0
        scores sqrt(e² + e_smooth²), smooth at 0 and never below e."""
        rbuf[0, 0], rbuf[0, 1], rbuf[0, 2] = x, y, z
        vbuf[0, 0], vbuf[0, 1], vbuf[0, 2] = vx, vy, vz
        _elements(rbuf, vbuf, mu, ebuf)
        for k in range(codes.shape[0]):
            c, t = codes[k], targets[k]
            if c == 1 and t == 0.0:
                e = ebuf[0, 1]
                out[k] = math.sqrt(e * e + e_smooth * e_smooth)
            else:
                out[k] = _signed_term(c, ebuf[0, 0], ebuf[0, 1], ebuf[0, 2], ebuf[0, 3],
                                      ebuf[0, 4], ebuf[0, 5], t)

    @numba.njit(cache=True, inline='always')
    def _after_burn(x, y, z, vx, vy, vz, d0, d1, d2, off, b):
        """The state after burn b: the impulse (d0, d1, d2), then its finite-burn defect
        ``off[b]`` (position and velocity at the slot time; none when ``off`` is empty)."""
        vx, vy, vz = vx + d0, vy + d1, vz + d2
        if off.shape[0]:
            x, y, z = x + off[b, 0], y + off[b, 1], z + off[b, 2]
            vx, vy, vz = vx + off[b, 3], vy + off[b, 4], vz + off[b, 5]
        return x, y, z, vx, vy, vz

    @numba.njit(cache=True, nogil=True, error_model='numpy')
    def _fly_from(b0, s, dv, d0, off, gaps_s, tail_s, mu, codes, targets, e_smooth, rp_min_km,
                  bufs, out):
        """Burns b0.. of ``dv`` from state ``s`` (before burn b0; burn b0 is ``d0``):
        the terms ``tail_s`` after the last burn into ``out[:n_terms]``, perigee ratios
        after burns b0.. behind them."""
        nt = codes.shape[0]
        x, y, z, vx, vy, vz = _after_burn(s[0], s[1], s[2], s[3], s[4], s[5], d0[0], d0[1],
                                          d0[2], off, b0)
        out[nt + b0] = _perigee_ratio(x, y, z, vx, vy, vz, mu, rp_min_km)
        for b in range(b0 + 1, dv.shape[0]):
            if gaps_s[b] > 0.0:
                x, y, z, vx, vy, vz, _, _ = _kepler(x, y, z, vx, vy, vz, gaps_s[b], mu)
            x, y, z, vx, vy, vz = _after_burn(x, y, z, vx, vy, vz, dv[b, 0], dv[b, 1],
                                              dv[b, 2], off, b)
            out[nt + b] = _perigee_ratio(x, y, z, vx, vy, vz, mu, rp_min_km)
        if tail_s > 0.0:
            x, y, z, vx, vy, vz, _, _ = _kepler(x, y, z, vx, vy, vz, tail_s, mu)
        _terms(x, y, z, vx, vy, vz, mu, codes, targets, e_smooth, bufs[0], bufs[1], bufs[2], out)

    @numba.njit(cache=True, nogil=True, error_model='numpy')
    def _flight(r0, v0, gaps_s, tail_s, dv, off, mu, codes, targets, e_smooth, rp_min_km, h,
                with_jac, out_vals, out_jac):
        """Values (terms, then perigee ratios) of burns ``dv`` ``(n_burns, 3)`` with their
        defects ``off`` (``(n_burns, 6)``, or empty for impulses), and with ``with_jac``
        their central differences ``out_jac`` ``(n_values, 3·n_burns)`` (the defects held
        fixed)."""
        nb, nt = dv.shape[0], codes.shape[0]
        bufs = (np.empty((1, 3)), np.empty((1, 3)), np.empty((1, 6)))
        pre = np.empty((nb, 6))                      # the state before each burn
        x, y, z, vx, vy, vz = r0[0], r0[1], r0[2], v0[0], v0[1], v0[2]
        for b in range(nb):
            if gaps_s[b] > 0.0:
                x, y, z, vx, vy, vz, _, _ = _kepler(x, y, z, vx, vy, vz, gaps_s[b], mu)
            pre[b, 0], pre[b, 1], pre[b, 2], pre[b, 3], pre[b, 4], pre[b, 5] = \
                x, y, z, vx, vy, vz
            x, y, z, vx, vy, vz = _after_burn(x, y, z, vx, vy, vz, dv[b, 0], dv[b, 1],
                                              dv[b, 2], off, b)
        if nb:
            _fly_from(0, pre[0], dv, dv[0], off, gaps_s, tail_s, mu, codes, targets, e_smooth,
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
                _fly_from(b, pre[b], dv, d, off, gaps_s, tail_s, mu, codes, targets,
                          e_smooth, rp_min_km, bufs, plus)
                d[c] -= 2.0 * h
                _fly_from(b, pre[b], dv, d, off, gaps_s, tail_s, mu, codes, targets,
                          e_smooth, rp_min_km, bufs, minus)
                col = 3 * b + c
                for k in range(nt):
                    out_jac[k, col] = (plus[k] - minus[k]) / (2.0 * h)
                for k in range(nt + b, nt + nb):
                    out_jac[k, col] = (plus[k] - minus[k]) / (2.0 * h)


def arcs_s(problem, slots: NDArray[np.int64]) -> tuple[NDArray[np.float64], float]:
    """The coasts of a flight with burns at ``slots`` on ``problem``: before each burn
    ``(n_burns,)`` s, and after the last one to where the goal is scored (the end of the
    horizon for a time-dependent goal, else 0)."""
    slots = np.asarray(slots, dtype=np.int64)
    gaps = np.diff(np.concatenate([[0], slots])).astype(np.float64) * problem.slot_s
    tail_s = 0.0
    if problem.goal.time_dependent:               # scored at the end of the horizon
        tail_s = (problem.n_slots - (int(slots[-1]) if slots.size else 0)) * problem.slot_s
    return gaps, float(tail_s)


_NO_DEFECTS = np.zeros((0, 6))


def defects_at(problem, slots: NDArray[np.int64]) -> NDArray[np.float64]:
    """The finite-burn defects of the burns at ``slots`` ``(n_burns, 6)`` (the problem's,
    ``RefineProblem.set_defects``), or an empty array for impulses."""
    if not problem.finite:
        return _NO_DEFECTS
    return np.ascontiguousarray(problem.defects[np.asarray(slots, dtype=np.int64)])


def flight_values(problem, slots: NDArray[np.int64], dv_kms: NDArray[np.float64],
                  fd_step_kms: float | None = None, e_smooth: float = 0.0):
    """[signed goal terms, perigee / minimum − 1 after each burn] ``(n_terms + n_burns,)``
    of burns ``dv_kms`` ``(n_burns, 3)`` at ``slots`` on ``problem`` (a ``RefineProblem``),
    and with ``fd_step_kms`` their central-difference Jacobian ``(n_values, 3·n_burns)``
    (else None); ``e_smooth``: see ``_terms``. Needs numba (``AVAILABLE``)."""
    dv = np.ascontiguousarray(dv_kms, dtype=np.float64).reshape(-1, 3)
    nb, nt = dv.shape[0], len(problem.terms)
    gaps, tail_s = arcs_s(problem, slots)
    vals = np.empty(nt + nb)
    with_jac = fd_step_kms is not None
    jac = np.empty((nt + nb, 3 * nb) if with_jac else (0, 0))
    _flight(problem.r0, problem.v0, gaps, float(tail_s), dv, defects_at(problem, slots),
            float(problem.mu), problem.term_codes,
            problem.term_targets, float(e_smooth), float(problem.rp_min_km),
            float(fd_step_kms) if with_jac else 0.0, with_jac, vals, jac)
    return vals, (jac if with_jac else None)


if AVAILABLE:
    @numba.njit(cache=True, nogil=True, error_model='numpy')
    def _goal_rows(x, nt, nx, unit, vals, jac, tol, margin, term_group, term_weight, n_groups,
                   with_jac, out_c, out_j):
        """``_slsqp_rows``' first n_groups + 2·n_terms rows: one bound per phase
        1 − margin − Σ w s, then s − t/tol, then s + t/tol (and their Jacobian)."""
        for j in range(n_groups):
            out_c[j] = 1.0 - margin
        for k in range(nt):
            out_c[term_group[k]] -= term_weight[k] * x[nx + k]
            t = vals[k] / tol
            out_c[n_groups + k] = x[nx + k] - t
            out_c[n_groups + nt + k] = x[nx + k] + t
            if with_jac:
                out_j[term_group[k], nx + k] = -term_weight[k]
                out_j[n_groups + k, nx + k] = 1.0
                out_j[n_groups + nt + k, nx + k] = 1.0
                for col in range(nx):
                    g = jac[k, col]
                    g = g * unit / tol if math.isfinite(g) else 0.0
                    out_j[n_groups + k, col] = -g
                    out_j[n_groups + nt + k, col] = g

    @numba.njit(cache=True, nogil=True, error_model='numpy')
    def _perigee_rows(row, nt, nb, nx, unit, vals, jac, inside, with_jac, out_c, out_j):
        """``_slsqp_rows``' rows ``row``.. (one per burn): perigee ratio − inside."""
        for b in range(nb):
            out_c[row + b] = vals[nt + b] - inside
            if with_jac:
                for col in range(nx):
                    g = jac[nt + b, col]
                    out_j[row + b, col] = g * unit if math.isfinite(g) else 0.0

    @numba.njit(cache=True, nogil=True, error_model='numpy')
    def _budget_row(row, dv, unit, budget, inside, eps_kms, with_jac, out_c, out_j):
        """``_slsqp_rows``' budget row ``row``: (budget·(1 − inside) − Σ sqrt(|Δv|² + ε²))
        in ``unit``."""
        nb = dv.shape[0]
        smooth = 0.0
        for b in range(nb):
            smooth += math.sqrt(dv[b, 0] ** 2 + dv[b, 1] ** 2 + dv[b, 2] ** 2
                                + eps_kms * eps_kms)
        out_c[row] = (budget * (1.0 - inside) - smooth) / unit
        if with_jac:
            for b in range(nb):
                sq = math.sqrt(dv[b, 0] ** 2 + dv[b, 1] ** 2 + dv[b, 2] ** 2
                               + eps_kms * eps_kms)
                for c in range(3):
                    out_j[row, 3 * b + c] = -dv[b, c] / sq

    @numba.njit(cache=True, nogil=True, error_model='numpy')
    def _cap_rows(row, dv, unit, inside, capped, cap2, with_jac, out_c, out_j):
        """``_slsqp_rows``' rows ``row``.. (one per capped burn): ((1 − 2·inside)·cap² −
        |Δv|²) / cap²."""
        for q in range(capped.shape[0]):
            b = capped[q]
            m2 = dv[b, 0] ** 2 + dv[b, 1] ** 2 + dv[b, 2] ** 2
            out_c[row + q] = ((1.0 - 2.0 * inside) * cap2[q] - m2) / cap2[q]
            if with_jac:
                for c in range(3):
                    out_j[row + q, 3 * b + c] = -2.0 * unit * dv[b, c] / cap2[q]

    @numba.njit(cache=True, nogil=True, error_model='numpy')
    def _slsqp_rows(x, unit, r0, v0, gaps_s, tail_s, off, mu, codes, targets, e_smooth,
                    rp_min_km, h, tol, margin, inside, bad, term_group, term_weight, n_groups,
                    budget, eps_kms, capped, cap2, with_jac, vals, jac, out_c, out_j):
        """SLSQP's inequality rows (≥ 0) at x, and with ``with_jac`` their Jacobian, as
        ``orbit_planner.refine.solve._Objective`` lays them out: one bound per phase
        1 − margin − Σ w s, then s − t/tol, s + t/tol (``_goal_rows``), perigee ratio −
        inside (``_perigee_rows``), the budget row (when ``budget`` is finite,
        ``_budget_row``) and one row per capped burn (``_cap_rows``); a non-finite row is
        ``bad``. x = [burns in ``unit`` km/s, slacks in tolerances]; ``vals``/``jac`` are
        the flight's buffers."""
        nt = codes.shape[0]
        nb = gaps_s.shape[0]
        nx = 3 * nb
        dv = np.empty((nb, 3))
        for b in range(nb):
            for c in range(3):
                dv[b, c] = x[3 * b + c] * unit
        _flight(r0, v0, gaps_s, tail_s, dv, off, mu, codes, targets, e_smooth, rp_min_km, h,
                with_jac, vals, jac)
        if with_jac:
            out_j[:, :] = 0.0
        _goal_rows(x, nt, nx, unit, vals, jac, tol, margin, term_group, term_weight, n_groups,
                   with_jac, out_c, out_j)
        row = n_groups + 2 * nt
        _perigee_rows(row, nt, nb, nx, unit, vals, jac, inside, with_jac, out_c, out_j)
        row += nb
        if math.isfinite(budget):
            _budget_row(row, dv, unit, budget, inside, eps_kms, with_jac, out_c, out_j)
            row += 1
        _cap_rows(row, dv, unit, inside, capped, cap2, with_jac, out_c, out_j)
        for r in range(out_c.shape[0]):
            if not math.isfinite(out_c[r]):
                out_c[r] = bad

    @numba.njit(cache=True, nogil=True)
    def _smooth_cost(x, nx, unit, eps_kms, with_grad, grad):
        """Σ sqrt(|Δv|² + ε²) / unit of the burns in x (``unit`` km/s), and with
        ``with_grad`` its gradient into ``grad`` (zero on the slacks)."""
        total = 0.0
        for b in range(nx // 3):
            d0, d1, d2 = x[3 * b] * unit, x[3 * b + 1] * unit, x[3 * b + 2] * unit
            sq = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2 + eps_kms * eps_kms)
            total += sq
            if with_grad:
                grad[3 * b], grad[3 * b + 1], grad[3 * b + 2] = d0 / sq, d1 / sq, d2 / sq
        if with_grad:
            grad[nx:] = 0.0
        return total / unit

    @numba.njit(cache=True, nogil=True)
    def _likely_total(x, unit, vals, term_group, term_weight, n_groups, accept_tol, budget,
                      max_dv_kms):
        """Σ|Δv| km/s of the burns in x if the flight's ``vals`` are within ``accept_tol``
        (every phase), every perigee ratio ≥ 0, within the budget and every burn within
        ``max_dv_kms``; else −1."""
        nb = max_dv_kms.shape[0]
        nt = term_group.shape[0]
        fit = np.zeros(n_groups)
        for k in range(nt):
            fit[term_group[k]] += term_weight[k] * abs(vals[k])
        for j in range(n_groups):
            if not fit[j] <= accept_tol:
                return -1.0
        total = 0.0
        for b in range(nb):
            if not vals[nt + b] >= 0.0:
                return -1.0
            m = unit * math.sqrt(x[3 * b] ** 2 + x[3 * b + 1] ** 2 + x[3 * b + 2] ** 2)
            if not m <= max_dv_kms[b]:
                return -1.0
            total += m
        return total if total <= budget else -1.0


class SlsqpRows:
    """One slot set's SLSQP rows in one compiled call per iterate (``_slsqp_rows``).

    ``problem`` a ``RefineProblem`` with ``compiled`` set, ``slots`` the burns' slots;
    the numbers are ``_Objective``'s (units, margins, caps). ``rows(x, with_jac)``
    fills ``c`` (and ``j``) and the flight's ``vals``: signed terms, perigee ratios."""

    def __init__(self, problem, slots: NDArray[np.int64], *, unit: float, fd_step_kms: float,
                 e_smooth: float, margin: float, inside: float, bad: float, eps_kms: float,
                 capped: NDArray[np.int64], cap2: NDArray[np.float64]) -> None:
        slots = np.asarray(slots, dtype=np.int64)
        nb, nt = slots.size, problem.n_terms
        self.p, self.slots = problem, slots
        self.gaps, self.tail_s = arcs_s(problem, slots)
        self.term_group = np.empty(nt, dtype=np.int64)
        self.term_weight = np.empty(nt)
        for j, (g, w) in enumerate(problem.groups):
            self.term_group[g] = j
            self.term_weight[g] = w
        self.n_groups = len(problem.groups)
        self.capped = np.asarray(capped, dtype=np.int64)
        self.cap2 = np.asarray(cap2, dtype=np.float64)
        self.numbers = (float(unit), float(fd_step_kms), float(e_smooth), float(margin),
                        float(inside), float(bad), float(eps_kms))
        n_rows = self.n_groups + 2 * nt + nb + int(math.isfinite(problem.budget)) + \
            self.capped.size
        self.vals = np.empty(nt + nb)
        self._jac = np.empty((nt + nb, 3 * nb))
        self.c = np.empty(n_rows)
        self.j = np.empty((n_rows, 3 * nb + nt))
        # The bounds as built: a problem's bounds are not changed in place during its
        # solves (the capped problem of ``uncorrected_burns`` is a copy with its own).
        self.max_dv_kms = np.ascontiguousarray(problem.max_dv_kms[slots], dtype=np.float64)
        self._no_grad = np.empty(0)

    def cost(self, x: NDArray[np.float64], grad: NDArray[np.float64] | None = None) -> float:
        """Σ sqrt(|Δv|² + ε²) in ``unit``, and its gradient into ``grad`` when given."""
        unit, eps = self.numbers[0], self.numbers[6]
        return _smooth_cost(x, 3 * self.gaps.size, unit, eps, grad is not None,
                            self._no_grad if grad is None else grad)

    def likely_total(self, x: NDArray[np.float64], accept_tol: float) -> float:
        """Σ|Δv| km/s at x if its last flight (``rows``) likely verifies, else −1."""
        return _likely_total(x, self.numbers[0], self.vals, self.term_group, self.term_weight,
                             self.n_groups, float(accept_tol), float(self.p.budget),
                             self.max_dv_kms)

    def rows(self, x: NDArray[np.float64], with_jac: bool) -> None:
        """Fly x and fill ``vals`` and the rows ``c``, and with ``with_jac`` their
        Jacobian ``j`` (``n_rows``, 3·n_burns + n_terms)."""
        p = self.p
        unit, h, e_smooth, margin, inside, bad, eps = self.numbers
        _slsqp_rows(np.ascontiguousarray(x, dtype=np.float64), unit, p.r0, p.v0, self.gaps,
                    self.tail_s, defects_at(p, self.slots), float(p.mu), p.term_codes,
                    p.term_targets, e_smooth,
                    float(p.rp_min_km), h, float(p.tol), margin, inside, bad,
                    self.term_group, self.term_weight, self.n_groups, float(p.budget), eps,
                    self.capped, self.cap2, with_jac, self.vals, self._jac, self.c, self.j)
