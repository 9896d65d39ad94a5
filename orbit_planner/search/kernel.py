"""The GA's fused plan-evaluation kernel (numba), beside the GA that owns it.

``PlanEvaluator``'s numpy path is the reference; this module fuses "impulse
(in the plan's frame), Kepler step, perigee check" over all slots and plans
into one compiled loop, built on the flight model's compiled formulas
(``orbit_planner.flight.compiled``: the Kepler step, the impulse, the goal fitness, the Δv
still to go). Tests check it against
numpy to 1e-10. ``score_plans`` compiles the step after it, ``PlanEvaluator._finish``
(elements, goal fitness, Δv still to go, feasibility, the two scores), with the
equations of ``orbit_sim.goals`` in their order and numpy's order of adding
(tests: feasibility, fitness and Δv equal to the bit; the scores too, except
with a node target, where numpy's SIMD arccos differs from libm's by an ulp).
``AVAILABLE`` is ``orbit_sim._jit.AVAILABLE``. No rclpy here.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from orbit_planner.flight import compiled
from orbit_planner.flight.compiled import GoalArrays
from orbit_sim import _jit

__all__ = ['AVAILABLE', 'evaluate_plans', 'elements_from_state', 'score_plans']

AVAILABLE = compiled.AVAILABLE
#: The compiled twin of ``orbit_sim.dynamics.elements_from_state`` (the final orbits' elements).
elements_from_state = _jit.elements_from_state

if AVAILABLE:
    import numba

    kepler, impulse = compiled.kepler, compiled.impulse
    nan_min, fitness, dv_to_go = compiled.nan_min, compiled.fitness, compiled.dv_to_go

    @numba.njit(cache=True, nogil=True)
    def _dv_rows(mags, genes, out):
        """Σ mags[genes[j]] per row added as numpy's ``sum`` adds a row of at most 128
        (eight accumulators, pairwise), so the compiled Δv equals numpy's to the bit."""
        n = genes.shape[1]
        for j in range(genes.shape[0]):
            if n < 8:
                res = -0.0
                for i in range(n):
                    res += mags[genes[j, i]]
                out[j] = res
                continue
            r0, r1, r2, r3 = (mags[genes[j, 0]], mags[genes[j, 1]], mags[genes[j, 2]],
                              mags[genes[j, 3]])
            r4, r5, r6, r7 = (mags[genes[j, 4]], mags[genes[j, 5]], mags[genes[j, 6]],
                              mags[genes[j, 7]])
            i = 8
            while i < n - n % 8:
                r0 += mags[genes[j, i]]
                r1 += mags[genes[j, i + 1]]
                r2 += mags[genes[j, i + 2]]
                r3 += mags[genes[j, i + 3]]
                r4 += mags[genes[j, i + 4]]
                r5 += mags[genes[j, i + 5]]
                r6 += mags[genes[j, i + 6]]
                r7 += mags[genes[j, i + 7]]
                i += 8
            res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
            while i < n:
                res += mags[genes[j, i]]
                i += 1
            out[j] = res

    @numba.njit(cache=True, nogil=True, error_model='numpy')
    def _score_plans(r, v, ok_in, dv_used, mu, rp_min, budget, budget_cap, has, target,
                     weight, fuel, tol, fuel_weight, dv_scale, infeasible, cap, lex_offset,
                     out_el, out_fit, out_ok, out_score, out_lex):
        _jit._elements(r, v, mu, out_el)
        for j in range(dv_used.shape[0]):
            dv = dv_used[j]
            a, e, inc, raan, argp, nu = (out_el[j, 0], out_el[j, 1], out_el[j, 2],
                                         out_el[j, 3], out_el[j, 4], out_el[j, 5])
            ok = ok_in[j] and e < 1.0 and a * (1.0 - e) >= rp_min and dv <= budget_cap
            fit = nan_min(fitness(a, e, inc, raan, argp, nu, has, target, weight), cap)
            ok = ok and math.isfinite(fit)
            if ok:
                if fuel:
                    to_go = dv_to_go(a, e, inc, raan, argp, nu, has, target, mu)
                    if not math.isfinite(to_go):          # np.nan_to_num(nan=0, posinf=0)
                        to_go = 0.0 if (to_go != to_go or to_go > 0) else -1.7976931348623157e308
                    score = max(fit, tol) + fuel_weight * (dv + to_go) / dv_scale
                    lex = dv if fit <= tol else lex_offset + fit
                else:
                    score = lex = fit
            else:
                fit = infeasible
                # Over the budget: ranked among the infeasible by the excess.
                score = lex = infeasible + max(dv - budget, 0.0)
            out_fit[j], out_ok[j] = fit, ok
            out_score[j], out_lex[j] = score, lex

    @numba.njit(cache=True, parallel=True, nogil=True)
    def _evaluate_plans(r0, v0, start, dv_table, vnb, genes, slot_s, mu, rp_min, end_coast_s,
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
                        x, y, z, vx, vy, vz, a, ecc = kepler(x, y, z, vx, vy, vz, coast_s, mu)
                        coast_s = 0.0
                        if not a * (1.0 - ecc) >= rp_min:
                            ok = False
                            break
                    dx, dy, dz = impulse(x, y, z, vx, vy, vz, dv_table[g, 0], dv_table[g, 1],
                                          dv_table[g, 2], vnb)
                    vx += dx
                    vy += dy
                    vz += dz
                if k < n_slots - 1:
                    coast_s += slot_s
            coast_s += end_coast_s
            if ok and coast_s > 0.0:
                x, y, z, vx, vy, vz, a, ecc = kepler(x, y, z, vx, vy, vz, coast_s, mu)
                ok = a * (1.0 - ecc) >= rp_min
            if not ok:
                x = y = z = vx = vy = vz = math.nan
            out_r[j, 0], out_r[j, 1], out_r[j, 2] = x, y, z
            out_v[j, 0], out_v[j, 1], out_v[j, 2] = vx, vy, vz
            out_ok[j] = ok


def evaluate_plans(r0, v0, dv_table, genes, slot_s: float, mu: float, rp_min_km: float, *,
                   vnb: bool = False, start=None, end_coast_s: float = 0.0):
    """States right after each plan's last impulse, ``(M, 3)`` each, and a feasibility mask.

    ``end_coast_s`` (s) flies each plan that much further after its last slot's
    impulse: ``slot_s`` gives the state at the end of the horizon, where a
    time-dependent goal (``Goal.time_dependent``) is scored.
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
                    genes, float(slot_s), float(mu), float(rp_min_km), float(end_coast_s),
                    out_r, out_v, out_ok)
    return out_r, out_v, out_ok


def score_plans(r_km: NDArray[np.float64], v_kms: NDArray[np.float64], ok: NDArray[np.bool_],
                genes: NDArray[np.int8], mags_kms: NDArray[np.float64], mu: float,
                rp_min_km: float, budget_kms: float, goal: GoalArrays, *, fuel: bool,
                tol: float, fuel_weight: float, dv_scale_kms: float, infeasible: float,
                cap: float, lex_offset: float):
    """Compiled ``PlanEvaluator._finish``: (elements ``(M, 6)`` as a, e, i, Ω, ω, ν in km
    and rad, fitness, feasible, Δv used (km/s), evolution score, lexicographic score) of
    plans whose final states are ``r_km``, ``v_kms`` ``(M, 3)`` (NaN when the flight was
    infeasible) and whose flight was ``ok``. ``mags_kms`` is the Δv of each gene value;
    the other arguments are the evaluator's settings."""
    m = genes.shape[0]
    el = np.empty((m, 6))
    out = [np.empty(m), np.empty(m, dtype=np.bool_), np.empty(m), np.empty(m)]
    has, target, weight = goal
    genes = np.ascontiguousarray(genes, dtype=np.int8)
    if genes.shape[1] <= 128:
        dv = np.empty(m)
        _dv_rows(np.ascontiguousarray(mags_kms, dtype=np.float64), genes, dv)
    else:                    # numpy's sum recurses above 128: let it add those rows
        dv = np.asarray(mags_kms)[genes].sum(axis=-1)
    _score_plans(np.ascontiguousarray(r_km, dtype=np.float64),
                 np.ascontiguousarray(v_kms, dtype=np.float64),
                 np.ascontiguousarray(ok, np.bool_),
                 dv, float(mu), float(rp_min_km), float(budget_kms),
                 float(budget_kms) * (1 + 1e-12), has, target, weight, bool(fuel), float(tol),
                 float(fuel_weight), float(dv_scale_kms), float(infeasible), float(cap),
                 float(lex_offset), el, *out)
    fit, ok, score, lex = out
    return el, fit, ok, dv, score, lex
