"""The GA's fused plan-evaluation kernel (numba), beside the GA that owns it.

``PlanEvaluator``'s numpy path is the reference; this module fuses "impulse
(in the plan's frame), Kepler step, perigee check" over all slots and plans
into one compiled loop with the same equations (``orbit_sim._jit._kepler``:
eccentric-anomaly f and g with Markley's solver). Tests check it against
numpy to 1e-10. ``score_plans`` compiles the step after it, ``PlanEvaluator._finish``
(elements, goal fitness, Δv still to go, feasibility, the two scores), with the
equations of ``orbit_sim.goals`` in their order and numpy's order of adding
(tests: feasibility, fitness and Δv equal to the bit; the scores too, except
with a node target, where numpy's SIMD arccos differs from libm's by an ulp).
``AVAILABLE`` is ``orbit_sim._jit.AVAILABLE``. No rclpy here.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from orbit_sim import _jit
from orbit_sim.goals import RAD_PER_DEG, TERM_NAMES, Goal

__all__ = ['AVAILABLE', 'evaluate_plans', 'fly_plan', 'elements_from_state', 'GoalArrays',
           'goal_arrays', 'score_plans']

AVAILABLE = _jit.AVAILABLE
#: Positions of the goal terms in ``orbit_sim.goals.TERM_NAMES``, the order in which
#: ``goal_terms`` lists them and ``fitness`` adds them (a new term must be added here too).
_A, _E, _I, _RAAN, _ARGP, _U = (TERM_NAMES.index(k) for k in
                                ('a_km', 'e', 'i_deg', 'raan_deg', 'argp_deg', 'u_deg'))
assert len(TERM_NAMES) == 6, 'score_plans knows six goal terms'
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

    @numba.njit(cache=True, inline='always')
    def _wrapped(x):
        """orbit_sim.goals._wrapped: distance of an angle from 0 in [0, π]."""
        return abs((x + math.pi) % (2.0 * math.pi) - math.pi)

    @numba.njit(cache=True, inline='always')
    def _nan_min(a, b):
        """np.minimum: NaN if either is NaN."""
        if a != a or b != b:
            return math.nan
        return a if a <= b else b

    @numba.njit(cache=True, inline='always', error_model='numpy')
    def _fitness(a, e, inc, raan, argp, nu, has, target, weight):
        """orbit_sim.goals.fitness for one element set (the same terms, summed in order)."""
        fit = 0.0
        if has[_A]:
            fit += weight[_A] * (abs(a - target[_A]) / target[_A])
        if has[_E]:
            fit += weight[_E] * abs(e - target[_E])
        if has[_I]:
            fit += weight[_I] * abs(inc - target[_I])
        if has[_RAAN]:
            fit += weight[_RAAN] * _wrapped(raan - target[_RAAN])
        if has[_ARGP]:
            fit += weight[_ARGP] * _wrapped(argp - target[_ARGP])
        if has[_U]:
            fit += weight[_U] * _wrapped((argp + nu) - target[_U])
        return fit

    @numba.njit(cache=True, inline='always')
    def _sqrt(x):
        """np.sqrt: NaN for a negative argument (math.sqrt would raise)."""
        return math.sqrt(x) if x >= 0.0 else math.nan

    @numba.njit(cache=True, inline='always', error_model='numpy')
    def _dv_to_go(a, e, inc, raan, argp, nu, has, target, mu):
        """orbit_sim.goals.dv_reference_from_elements for one element set (NaN if not
        elliptic): plane angle, then the cheaper of burning at periapsis or apoapsis; with
        a u target, plus the phasing Δv with no time left (the state is the deadline's)."""
        theta = 0.0
        if has[_I]:
            theta = abs(inc - target[_I])
        if has[_RAAN]:
            dn = _wrapped(raan - target[_RAAN])
            i_end = target[_I] if has[_I] else inc
            cos_th = math.cos(inc) * math.cos(i_end) + math.sin(inc) * math.sin(i_end) * math.cos(dn)
            if cos_th == cos_th:
                cos_th = min(max(cos_th, -1.0), 1.0)
            theta = math.acos(cos_th) if cos_th == cos_th else math.nan
        rp, ra = a * (1.0 - e), a * (1.0 + e)
        circularise = has[_E] or has[_A]
        r_target = target[_A] if has[_A] else ra
        best = math.inf
        sin_half = math.sin(theta / 2.0)
        sin_half2 = sin_half * sin_half      # (v − v_c)² + 4 v v_c sin²(θ/2): never negative
        for side in range(2):
            r_burn = rp if side == 0 else ra
            if not circularise:
                # Plane only: turn at the slowest point of the current orbit.
                v_slow = _sqrt(mu * (2.0 / ra - 1.0 / a))
                best = _nan_min(best, 2.0 * v_slow * math.sin(theta / 2.0))
                continue
            v_now = _sqrt(mu * (2.0 / r_burn - 1.0 / a))
            v_c = _sqrt(mu / r_target)
            if abs(r_target - r_burn) <= 1e-9 * abs(r_burn):
                cand = _sqrt((v_now - v_c) * (v_now - v_c) + 4.0 * v_now * v_c * sin_half2)
            else:
                a_t = 0.5 * (r_burn + r_target)
                v_dep = _sqrt(mu * (2.0 / r_burn - 1.0 / a_t))
                v_arr = _sqrt(mu * (2.0 / r_target - 1.0 / a_t))
                cand = abs(v_dep - v_now) + _sqrt((v_arr - v_c) * (v_arr - v_c)
                                                  + 4.0 * v_arr * v_c * sin_half2)
            best = _nan_min(best, cand)
        if has[_U]:
            # orbit_sim.goals.phasing_dv_kms at time_s = 0: one revolution, no drift.
            r_phase = target[_A] if has[_A] else a
            du = _wrapped(target[_U] - (argp + nu))
            best = best + _sqrt(mu / r_phase) * du / (3.0 * math.pi)
        return best if (a > 0.0 and e < 1.0) else math.nan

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
            fit = _nan_min(_fitness(a, e, inc, raan, argp, nu, has, target, weight), cap)
            ok = ok and math.isfinite(fit)
            if ok:
                if fuel:
                    to_go = _dv_to_go(a, e, inc, raan, argp, nu, has, target, mu)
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
            coast_s += end_coast_s
            if ok and coast_s > 0.0:
                x, y, z, vx, vy, vz, a, ecc = _kepler(x, y, z, vx, vy, vz, coast_s, mu)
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


class GoalArrays(NamedTuple):
    """A goal as the scoring kernel takes it, ``(6,)`` each in ``TERM_NAMES`` order: which
    terms count, their targets (km, -, rad: the degrees times π/180, as ``orbit_sim.goals``
    converts them) and their weights."""

    has: NDArray[np.bool_]
    target: NDArray[np.float64]
    weight: NDArray[np.float64]


def goal_arrays(goal: Goal) -> GoalArrays:
    """``goal`` as ``GoalArrays``."""
    t = goal.targets
    return GoalArrays(np.array([k in t for k in TERM_NAMES]),
                      np.array([0.0 if k not in t else
                                float(t[k]) * RAD_PER_DEG if k.endswith('_deg') else
                                float(t[k]) for k in TERM_NAMES]),
                      np.array([goal.weight(k) if k in t else 0.0 for k in TERM_NAMES]))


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
