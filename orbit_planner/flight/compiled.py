"""The compiled twin of the planner's flight model (numba): one home per formula.

``orbit_planner.flight.reference`` and ``orbit_sim`` (``dynamics``: Kepler, elements, the
perigee; ``goals``: the goal terms and their angle wrapping, the Δv reference) are the numpy
reference; these are the same equations for scalars, in the same order, and every compiled
kernel of the planner builds on them: the GA's (``orbit_planner.search.kernel``), the
refinement's (``orbit_planner.refine.kernel``) and the flights of a plan here. Tests
compare the two backends at this seam (``test/test_flight.py``).

* ``kepler``, ``elements``: ``orbit_sim._jit``'s compiled Kepler step and elements.
* ``impulse``: a table entry's inertial Δv at a state (in ECI, or in VNB at that state).
* ``perigee_radius``, ``perigee_ratio``: h²/μ/(1 + e), NaN unless elliptic.
* ``wrap_signed``, ``wrapped``: an angle in [−π, π), its distance from 0 in [0, π].
* ``signed_term``, ``fitness``: a goal term before its absolute value (``TERM_CODES``), and
  the weighted sum of their absolute values in ``orbit_sim.goals.TERM_NAMES`` order.
* ``dv_to_go``: ``orbit_sim.goals.dv_reference_from_elements`` for one element set.
* ``fly_slots``, ``fly_burns``: a plan flown slot by slot (states at every slot boundary),
  and burns at given slots (the state after the last burn, the perigee after each).

``AVAILABLE`` is ``orbit_sim._jit.AVAILABLE``: without numba, callers fly the numpy
reference. Units: km, km/s, s. No rclpy here.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from orbit_sim import _jit
from orbit_sim.goals import RAD_PER_DEG, TERM_NAMES, Goal

__all__ = ['AVAILABLE', 'TERM_CODES', 'GoalArrays', 'goal_arrays', 'fly_slots', 'fly_eci',
           'fly_burns']

AVAILABLE = _jit.AVAILABLE
#: The code of each goal target in the compiled terms: its place in ``TERM_NAMES``, the
#: order in which ``orbit_sim.goals.fitness`` adds them (a new term must be added here too).
TERM_CODES = {k: TERM_NAMES.index(k) for k in TERM_NAMES}
_A, _E, _I, _RAAN, _ARGP, _U = (TERM_CODES[k] for k in
                                ('a_km', 'e', 'i_deg', 'raan_deg', 'argp_deg', 'u_deg'))
assert len(TERM_NAMES) == 6, 'the compiled terms know six goal terms'

if AVAILABLE:
    import numba

    kepler = _jit._kepler
    elements = _jit._elements

    @numba.njit(cache=True, inline='always')
    def impulse(x, y, z, vx, vy, vz, a1, a2, a3, vnb):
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
    def perigee_radius(x, y, z, vx, vy, vz, mu):
        """Perigee radius h²/(μ(1 + e)) of one state (km); NaN unless elliptic."""
        hx, hy, hz = y * vz - z * vy, z * vx - x * vz, x * vy - y * vx
        h2 = hx * hx + hy * hy + hz * hz
        energy = 0.5 * (vx * vx + vy * vy + vz * vz) - mu / math.sqrt(x * x + y * y + z * z)
        if not energy < 0.0:
            return math.nan
        e = math.sqrt(max(1.0 + 2.0 * energy * h2 / (mu * mu), 0.0))
        return h2 / mu / (1.0 + e)

    @numba.njit(cache=True, inline='always')
    def perigee_ratio(x, y, z, vx, vy, vz, mu, rp_min_km):
        """Perigee radius / minimum − 1 of one state (NaN unless elliptic)."""
        return perigee_radius(x, y, z, vx, vy, vz, mu) / rp_min_km - 1.0

    @numba.njit(cache=True, inline='always')
    def wrap_signed(x):
        """orbit_sim.goals.wrap_signed: an angle wrapped to [−π, π)."""
        return (x + math.pi) % (2.0 * math.pi) - math.pi

    @numba.njit(cache=True, inline='always')
    def wrapped(x):
        """orbit_sim.goals._wrapped: distance of an angle from 0 in [0, π]."""
        return abs(wrap_signed(x))

    @numba.njit(cache=True, inline='always')
    def nan_min(a, b):
        """np.minimum: NaN if either is NaN."""
        if a != a or b != b:
            return math.nan
        return a if a <= b else b

    @numba.njit(cache=True, inline='always')
    def sqrt_nan(x):
        """np.sqrt: NaN for a negative argument (math.sqrt would raise)."""
        return math.sqrt(x) if x >= 0.0 else math.nan

    @numba.njit(cache=True, inline='always', error_model='numpy')
    def signed_term(code, a, e, inc, raan, argp, nu, target):
        """orbit_sim.goals.signed_goal_terms' term ``code`` (``TERM_CODES``) for one element
        set: (a − a*)/a*, e − e*, i − i*, the node, periapsis or u = ω + ν from its target
        wrapped to [−π, π) (targets in km and rad)."""
        if code == _A:
            return (a - target) / target
        if code == _E:
            return e - target
        if code == _I:
            return inc - target
        if code == _RAAN:
            return wrap_signed(raan - target)
        if code == _ARGP:
            return wrap_signed(argp - target)
        return wrap_signed((argp + nu) - target)

    @numba.njit(cache=True, inline='always', error_model='numpy')
    def fitness(a, e, inc, raan, argp, nu, has, target, weight):
        """orbit_sim.goals.fitness for one element set: Σ w |term| over the terms ``has``
        names, added in ``TERM_NAMES`` order (``target`` and ``weight`` in that order)."""
        fit = 0.0
        for code in range(6):
            if has[code]:
                fit += weight[code] * abs(signed_term(code, a, e, inc, raan, argp, nu,
                                                      target[code]))
        return fit

    @numba.njit(cache=True, inline='always', error_model='numpy')
    def dv_to_go(a, e, inc, raan, argp, nu, has, target, mu):
        """orbit_sim.goals.dv_reference_from_elements for one element set (NaN if not
        elliptic): plane angle, then the cheaper of burning at periapsis or apoapsis; with
        a u target, plus the phasing Δv with no time left (the state is the deadline's)."""
        theta = 0.0
        if has[_I]:
            theta = abs(inc - target[_I])
        if has[_RAAN]:
            dn = wrapped(raan - target[_RAAN])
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
                v_slow = sqrt_nan(mu * (2.0 / ra - 1.0 / a))
                best = nan_min(best, 2.0 * v_slow * math.sin(theta / 2.0))
                continue
            v_now = sqrt_nan(mu * (2.0 / r_burn - 1.0 / a))
            v_c = sqrt_nan(mu / r_target)
            if abs(r_target - r_burn) <= 1e-9 * abs(r_burn):
                cand = sqrt_nan((v_now - v_c) * (v_now - v_c) + 4.0 * v_now * v_c * sin_half2)
            else:
                a_t = 0.5 * (r_burn + r_target)
                v_dep = sqrt_nan(mu * (2.0 / r_burn - 1.0 / a_t))
                v_arr = sqrt_nan(mu * (2.0 / r_target - 1.0 / a_t))
                cand = abs(v_dep - v_now) + sqrt_nan((v_arr - v_c) * (v_arr - v_c)
                                                     + 4.0 * v_arr * v_c * sin_half2)
            best = nan_min(best, cand)
        if has[_U]:
            # orbit_sim.goals.phasing_dv_kms at time_s = 0: one revolution, no drift.
            r_phase = target[_A] if has[_A] else a
            du = wrapped(target[_U] - (argp + nu))
            best = best + sqrt_nan(mu / r_phase) * du / (3.0 * math.pi)
        return best if (a > 0.0 and e < 1.0) else math.nan

    @numba.njit(cache=True, nogil=True)
    def _fly_slots(r0, v0, dv_table, vnb, genes, slot_s, mu, out_r, out_v, out_dv):
        x, y, z = r0[0], r0[1], r0[2]
        vx, vy, vz = v0[0], v0[1], v0[2]
        for k in range(genes.shape[0]):
            out_r[k, 0], out_r[k, 1], out_r[k, 2] = x, y, z
            out_v[k, 0], out_v[k, 1], out_v[k, 2] = vx, vy, vz
            g = genes[k]
            dx, dy, dz = 0.0, 0.0, 0.0
            if g != 0:
                dx, dy, dz = impulse(x, y, z, vx, vy, vz, dv_table[g, 0], dv_table[g, 1],
                                     dv_table[g, 2], vnb)
            out_dv[k, 0], out_dv[k, 1], out_dv[k, 2] = dx, dy, dz
            x, y, z, vx, vy, vz, _, _ = kepler(x, y, z, vx + dx, vy + dy, vz + dz, slot_s, mu)
        n = genes.shape[0]
        out_r[n, 0], out_r[n, 1], out_r[n, 2] = x, y, z
        out_v[n, 0], out_v[n, 1], out_v[n, 2] = vx, vy, vz

    @numba.njit(cache=True, nogil=True)
    def _fly_burns(r0, v0, gaps_s, dv, offsets, mu, out_r, out_v, out_rp):
        """Batches of burns ``dv`` ``(M, n_burns, 3)`` after coasts ``gaps_s``, each burn's
        state offset by ``offsets`` ``(n_burns, 6)`` (a finite burn's defect, zero for an
        impulse): the state after the last burn and the perigee after each."""
        for j in range(dv.shape[0]):
            x, y, z, vx, vy, vz = r0[0], r0[1], r0[2], v0[0], v0[1], v0[2]
            for b in range(dv.shape[1]):
                if gaps_s[b] > 0.0:
                    x, y, z, vx, vy, vz, _, _ = kepler(x, y, z, vx, vy, vz, gaps_s[b], mu)
                vx += dv[j, b, 0]
                vy += dv[j, b, 1]
                vz += dv[j, b, 2]
                if offsets.shape[0]:
                    x, y, z = x + offsets[b, 0], y + offsets[b, 1], z + offsets[b, 2]
                    vx, vy, vz = vx + offsets[b, 3], vy + offsets[b, 4], vz + offsets[b, 5]
                out_rp[j, b] = perigee_radius(x, y, z, vx, vy, vz, mu)
            out_r[j, 0], out_r[j, 1], out_r[j, 2] = x, y, z
            out_v[j, 0], out_v[j, 1], out_v[j, 2] = vx, vy, vz


_NO_OFFSETS = np.zeros((0, 6))


def fly_slots(r0, v0, dv_table, genes, slot_s: float, mu: float, *, vnb: bool = False):
    """One plan flown with the compiled Kepler step: states at every slot boundary
    ``(n + 1, 3)`` (row k before slot k's impulse) and the inertial Δv per slot ``(n, 3)``.
    ``dv_table`` is the Δv of each gene value in the plan's frame (row 0 idle), ``genes``
    int8 (a GA plan) or int64; an ECI plan ``(n, 3)`` flies as the table [0, dv] with genes
    1..n (``fly_eci``)."""
    genes = np.ascontiguousarray(genes).reshape(-1)
    if genes.dtype not in (np.int8, np.int64):
        genes = genes.astype(np.int64)
    n = genes.size
    out_r, out_v, out_dv = np.empty((n + 1, 3)), np.empty((n + 1, 3)), np.empty((n, 3))
    _fly_slots(np.ascontiguousarray(r0, dtype=np.float64).reshape(3),
               np.ascontiguousarray(v0, dtype=np.float64).reshape(3),
               np.ascontiguousarray(dv_table, dtype=np.float64), bool(vnb), genes,
               float(slot_s), float(mu), out_r, out_v, out_dv)
    return out_r, out_v, out_dv


def fly_eci(r0, v0, dv_kms, slot_s: float, mu: float):
    """An ECI impulse plan ``(n, 3)`` km/s flown slot by slot: the states at every slot
    boundary ``(n + 1, 3)`` km and km/s (``fly_slots`` of the table [0, dv])."""
    dv = np.asarray(dv_kms, dtype=np.float64).reshape(-1, 3)
    table = np.concatenate([np.zeros((1, 3)), dv])
    r, v, _ = fly_slots(r0, v0, table, np.arange(1, dv.shape[0] + 1, dtype=np.int64), slot_s,
                        mu)
    return r, v


def fly_burns(r0, v0, gaps_s, dv, mu: float, offsets=None):
    """Burns ``dv`` ``(M, n_burns, 3)`` km/s after coasts ``gaps_s`` ``(n_burns,)`` s from one
    state: the states right after the last burn ``(M, 3)`` each, and the perigee radius
    after each burn ``(M, n_burns)`` km (NaN unless elliptic); ``offsets`` ``(n_burns, 6)``
    km and km/s shift each burn's state (finite burns' defects)."""
    dv = np.ascontiguousarray(dv, dtype=np.float64)
    m, nb = dv.shape[0], dv.shape[1]
    out = np.empty((m, 3)), np.empty((m, 3)), np.empty((m, nb))
    off = _NO_OFFSETS if offsets is None else np.ascontiguousarray(offsets, dtype=np.float64)
    _fly_burns(np.ascontiguousarray(r0, dtype=np.float64).reshape(3),
               np.ascontiguousarray(v0, dtype=np.float64).reshape(3),
               np.ascontiguousarray(gaps_s, dtype=np.float64), dv, off, float(mu), *out)
    return out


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
