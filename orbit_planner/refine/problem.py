"""The continuous problem of ``orbit_planner.refine.search``: Δv plans flown with the GA's model.

``RefineProblem`` flies batches of burns ``(M, n_burns, 3)`` (ECI, km/s) at given
slots from one state with two-body Kepler steps (``orbit_sim._jit._kepler`` in a
serial compiled loop when numba is there, ``orbit_sim.dynamics.kepler_step_soa``
otherwise) and checks one plan ``(n_slots, 3)`` as the GA scores plans: fitness of
the final orbit, perigee after every burn, the Δv budget and per-slot |Δv| bounds.
Pure numpy (and numba); no rclpy, no scipy.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from orbit_planner.flight.thrust import slot_cap_kms
from orbit_planner.refine import kernel as refine_kernel
from orbit_planner.refine.kernel import TERM_CODES
from orbit_sim import _jit
from orbit_sim.dynamics import elements_from_state, kepler_step_soa
from orbit_sim.goals import Goal, fitness

__all__ = ['RefineProblem', 'plan_states', 'plan_positions_km', 'primer_kms']

_TWO_PI = 2.0 * math.pi

if _jit.AVAILABLE:
    import numba

    @numba.njit(cache=True, nogil=True)
    def _fly_burns_jit(r0, v0, gaps_s, dv, mu, out_r, out_v, out_rp):
        """Serial twin of ``RefineProblem.fly`` (the GA's Kepler step, ``_jit._kepler``):
        small batches, where a parallel launch costs more than the work."""
        for j in range(dv.shape[0]):
            x, y, z, vx, vy, vz = r0[0], r0[1], r0[2], v0[0], v0[1], v0[2]
            for b in range(dv.shape[1]):
                if gaps_s[b] > 0.0:
                    x, y, z, vx, vy, vz, _, _ = _jit._kepler(x, y, z, vx, vy, vz, gaps_s[b], mu)
                vx += dv[j, b, 0]
                vy += dv[j, b, 1]
                vz += dv[j, b, 2]
                hx, hy, hz = y * vz - z * vy, z * vx - x * vz, x * vy - y * vx
                h2 = hx * hx + hy * hy + hz * hz
                energy = 0.5 * (vx * vx + vy * vy + vz * vz) - mu / math.sqrt(x * x + y * y
                                                                              + z * z)
                e = math.sqrt(max(1.0 + 2.0 * energy * h2 / (mu * mu), 0.0))
                out_rp[j, b] = h2 / mu / (1.0 + e) if energy < 0.0 else math.nan
            out_r[j, 0], out_r[j, 1], out_r[j, 2] = x, y, z
            out_v[j, 0], out_v[j, 1], out_v[j, 2] = vx, vy, vz


if _jit.AVAILABLE:
    @numba.njit(cache=True, nogil=True)
    def _slot_states_jit(r0, v0, dv, slot_s, mu, out_r, out_v):
        """Compiled twin of ``plan_states``: the state at every slot boundary of one plan."""
        x, y, z, vx, vy, vz = r0[0], r0[1], r0[2], v0[0], v0[1], v0[2]
        for k in range(dv.shape[0]):
            out_r[k, 0], out_r[k, 1], out_r[k, 2] = x, y, z
            out_v[k, 0], out_v[k, 1], out_v[k, 2] = vx, vy, vz
            x, y, z, vx, vy, vz, _, _ = _jit._kepler(x, y, z, vx + dv[k, 0], vy + dv[k, 1],
                                                     vz + dv[k, 2], slot_s, mu)
        n = dv.shape[0]
        out_r[n, 0], out_r[n, 1], out_r[n, 2] = x, y, z
        out_v[n, 0], out_v[n, 1], out_v[n, 2] = vx, vy, vz


def _perigee_km(r: NDArray, v: NDArray, mu: float) -> NDArray[np.float64]:
    """Perigee radius h²/(μ(1 + e)) of ``(M, 3)`` states, km; NaN unless elliptic."""
    h = np.cross(r, v)
    h2 = np.sum(h * h, axis=1)
    rn = np.sqrt(np.sum(r * r, axis=1))
    energy = 0.5 * np.sum(v * v, axis=1) - mu / rn
    e = np.sqrt(np.maximum(1.0 + 2.0 * energy * h2 / (mu * mu), 0.0))
    return np.where(energy < 0, h2 / mu / (1.0 + e), np.nan)


class RefineProblem:
    """The continuous problem from one state: Kepler flights of Δv plans and their checks.

    ``max_dv_kms``: optional per-slot bound on |Δv| ``(n_slots,)`` km/s (the engine's
    thrust window; inf where there is none).
    """

    def __init__(self, r0_km, v0_kms, goal: Goal, *, n_slots: int, slot_s: float, mu: float,
                 goal_tolerance: float, rp_min_km: float, dv_budget_kms: float = math.inf,
                 max_dv_kms: NDArray[np.float64] | None = None,
                 phases: tuple = ()) -> None:
        self.r0 = np.asarray(r0_km, dtype=np.float64).reshape(3)
        self.v0 = np.asarray(v0_kms, dtype=np.float64).reshape(3)
        self.goal, self.n_slots, self.slot_s, self.mu = goal, int(n_slots), float(slot_s), mu
        self.tol, self.rp_min_km, self.budget = float(goal_tolerance), rp_min_km, dv_budget_kms
        bound = np.full(self.n_slots, np.inf) if max_dv_kms is None else \
            np.asarray(max_dv_kms, dtype=np.float64).reshape(-1)
        if bound.shape != (self.n_slots,) or np.any(np.isnan(bound)) or np.any(bound < 0):
            raise ValueError(f'max_dv_kms must be {self.n_slots} values >= 0 (km/s, inf = '
                             'no bound)')
        self.max_dv_kms = bound
        self.terms = tuple(goal.targets)
        self.weights = np.array([goal.weight(k) for k in self.terms])
        #: A timeline's phases before the end goal: (goal, deadline slot), each met at the
        #: state after the burns of slots < deadline (``orbit_planner.search.phase_scoring``).
        self.phases = tuple((g, int(d)) for g, d in phases)
        #: One fitness bound per phase, the end goal's last: (its terms' slice of
        #: ``timeline_terms``, their weights).
        groups, start = [], 0
        for g in [p[0] for p in self.phases] + [goal]:
            w = np.array([g.weight(k) for k in g.targets])
            groups.append((slice(start, start + w.size), w))
            start += w.size
        self.groups, self.n_terms = tuple(groups), start
        # The compiled flights' goal (orbit_planner.refine.kernel): codes, targets in km/rad;
        # a timeline (phases scored at their deadlines) flies the numpy batch.
        self.compiled = refine_kernel.AVAILABLE and not self.phases and \
            all(k in TERM_CODES for k in self.terms)
        self.term_codes = np.array([TERM_CODES.get(k, -1) for k in self.terms], dtype=np.int64)
        self.term_targets = np.array([goal.targets[k] if k in ('a_km', 'e') else
                                      math.radians(goal.targets[k]) for k in self.terms])

    @classmethod
    def from_evaluator(cls, ev, max_dv_kms=None) -> 'RefineProblem':
        """The problem a ``PlanEvaluator`` scores plans on (same start, goal and limits);
        every burn at most ``config.max_burn_kms`` (what one command may ask for), what the
        engine delivers in one slot (``config.engine``) and ``max_dv_kms`` at its slot
        when given."""
        cfg = ev.config
        bound = np.full(cfg.n_slots, float(cfg.max_burn_kms))
        if cfg.engine is not None:
            # The engine's window (orbit_planner.flight.thrust): no burn longer than its slot,
            # the same cap as the GA's levels.
            bound = np.minimum(bound, slot_cap_kms(cfg.engine, cfg.slot_s))
        if max_dv_kms is not None:
            bound = np.minimum(bound, np.asarray(max_dv_kms, dtype=np.float64).reshape(-1))
        return cls(ev.r0, ev.v0, ev.goal, n_slots=cfg.n_slots, slot_s=cfg.slot_s, mu=cfg.mu,
                   goal_tolerance=cfg.goal_tolerance, rp_min_km=ev.rp_min_km,
                   dv_budget_kms=cfg.dv_budget_kms, max_dv_kms=bound,
                   phases=getattr(ev, 'phases', ()))

    # ------------------------------------------------------------------ flights
    def _coast(self, r: NDArray, v: NDArray, dt_s: float):
        """``(M, 3)`` states after ``dt_s`` of two-body motion (NaN if not elliptic): the
        GA's Kepler step in numpy."""
        if dt_s <= 0:
            return r, v
        r3, v3, _, _ = kepler_step_soa(np.ascontiguousarray(r.T), np.ascontiguousarray(v.T),
                                       dt_s, self.mu)
        return r3.T, v3.T

    def _elements(self, r: NDArray, v: NDArray):
        if _jit.AVAILABLE:
            return _jit.elements_from_state(r, v, self.mu)
        return elements_from_state(r, v, self.mu)

    def fly(self, slots: NDArray[np.int64], dv: NDArray[np.float64]):
        """States where the goal is scored ``(M, 3)`` and the perigee radius after each
        burn ``(M, n_burns)`` km, for burns ``dv`` ``(M, n_burns, 3)`` at ``slots``: right
        after the last burn, or at the end of the horizon for a time-dependent goal (as
        ``PlanEvaluator`` scores plans)."""
        r, v, rp = self._fly_burns(slots, dv)
        if self.goal.time_dependent:
            last = int(slots[-1]) if len(slots) else 0
            with np.errstate(all='ignore'):
                r, v = self._coast(r, v, (self.n_slots - last) * self.slot_s)
        return r, v, rp

    def _fly_burns(self, slots: NDArray[np.int64], dv: NDArray[np.float64]):
        """States right after the last burn, and the perigee radius after each burn."""
        m = dv.shape[0]
        if _jit.AVAILABLE:
            gaps = np.diff(np.concatenate([[0], slots])).astype(np.float64) * self.slot_s
            out = np.empty((m, 3)), np.empty((m, 3)), np.empty((m, len(slots)))
            _fly_burns_jit(self.r0, self.v0, gaps, np.ascontiguousarray(dv, np.float64),
                           float(self.mu), *out)
            return out
        r = np.repeat(self.r0[None], m, axis=0)
        v = np.repeat(self.v0[None], m, axis=0)
        rp = np.empty((m, len(slots)))
        prev = 0
        with np.errstate(all='ignore'):
            for b, slot in enumerate(slots):
                r, v = self._coast(r, v, (slot - prev) * self.slot_s)
                v = v + dv[:, b]
                prev = slot
                rp[:, b] = _perigee_km(r, v, self.mu)
        return r, v, rp

    def values(self, slots: NDArray[np.int64], dv_kms: NDArray[np.float64],
               fd_step_kms: float | None = None, e_smooth: float = 0.0):
        """[signed goal terms (``timeline_terms``), perigee / minimum − 1 after each burn] of
        burns ``dv_kms`` ``(n_burns, 3)`` at ``slots``, and with ``fd_step_kms`` their
        central-difference Jacobian ``(n_values, 3·n_burns)`` (else None): one compiled call
        (``orbit_planner.refine.kernel``), or one numpy batch of every perturbation.
        ``e_smooth`` > 0: a goal of e = 0 scores sqrt(e² + e_smooth²) (smooth at e = 0, where
        least-Δv plans tend to end, and never below e)."""
        if self.compiled and refine_kernel.AVAILABLE:
            return refine_kernel.flight_values(self, slots, dv_kms, fd_step_kms, e_smooth)
        x = np.asarray(dv_kms, dtype=np.float64).reshape(-1)
        nx = x.size
        rows = x[None]
        if fd_step_kms is not None:
            idx = np.arange(nx)
            rows = np.repeat(rows, 1 + 2 * nx, axis=0)
            rows[1 + idx, idx] += fd_step_kms
            rows[1 + nx + idx, idx] -= fd_step_kms
        slots = np.asarray(slots, dtype=np.int64)
        dv = rows.reshape(len(rows), -1, 3)
        r, v, rp = self.fly(slots, dv)
        terms = self.timeline_terms(slots, dv, r, v)
        if e_smooth > 0:               # every phase's e = 0 term, the end goal's last
            goals = [g for g, _ in self.phases] + [self.goal]
            for g, (cols, _) in zip(goals, self.groups):
                for k, name in zip(range(cols.start, cols.stop), g.targets):
                    if name == 'e' and g.targets['e'] == 0.0:
                        terms[:, k] = np.hypot(terms[:, k], e_smooth)
        vals = np.concatenate([terms, rp / self.rp_min_km - 1.0], axis=1)
        if fd_step_kms is None:
            return vals[0], None
        with np.errstate(invalid='ignore'):      # NaN rows (an escape): zeroed by the solve
            return vals[0], (vals[1:1 + nx] - vals[1 + nx:]).T / (2 * fd_step_kms)

    def timeline_terms(self, slots: NDArray[np.int64], dv: NDArray[np.float64], r: NDArray,
                       v: NDArray) -> NDArray[np.float64]:
        """Every phase's signed terms, the end goal's last, ``(M, n_terms)``, for burns
        ``dv`` ``(M, n_burns, 3)`` at ``slots`` whose end states are ``r``, ``v``."""
        if not self.phases:
            return self.signed_terms(r, v)
        cols = []
        for goal, deadline in self.phases:
            rp, vp = self.phase_states(slots, dv, goal, deadline)
            cols.append(self._signed(goal, rp, vp))
        return np.concatenate(cols + [self.signed_terms(r, v)], axis=1)

    def phase_states(self, slots: NDArray[np.int64], dv: NDArray[np.float64], goal: Goal,
                     deadline: int):
        """Where a phase is scored ``(M, 3)``: after the burns of slots < ``deadline``, at
        the deadline for a time-dependent goal (as ``PlanEvaluator`` scores its phases)."""
        before = slots < deadline
        r, v, _ = self._fly_burns(slots[before], np.ascontiguousarray(dv[:, before]))
        if goal.time_dependent:
            last = int(slots[before][-1]) if np.any(before) else 0
            with np.errstate(all='ignore'):
                r, v = self._coast(r, v, (deadline - last) * self.slot_s)
        return r, v

    def signed_terms(self, r: NDArray, v: NDArray) -> NDArray[np.float64]:
        """The goal's terms before their absolute value, ``(M, n_terms)``."""
        return self._signed(self.goal, r, v)

    def _signed(self, goal: Goal, r: NDArray, v: NDArray) -> NDArray[np.float64]:
        """``goal``'s terms before their absolute value at states ``r``, ``v``."""
        el = self._elements(r, v)
        t = goal.targets
        cols = []
        with np.errstate(all='ignore'):
            for k in t:
                if k == 'a_km':
                    cols.append((el.a_km - t[k]) / t[k])
                elif k == 'e':
                    cols.append(el.e - t[k])
                elif k == 'i_deg':
                    cols.append(el.i_rad - math.radians(t[k]))
                elif k == 'u_deg':
                    cols.append(np.mod(el.argp_rad + el.nu_rad - math.radians(t[k]) + math.pi,
                                       _TWO_PI) - math.pi)
                else:
                    ang = el.raan_rad if k == 'raan_deg' else el.argp_rad
                    cols.append(np.mod(ang - math.radians(t[k]) + math.pi, _TWO_PI) - math.pi)
        return np.stack(cols, axis=1)

    def check(self, dv_kms: NDArray[np.float64]) -> tuple[float, bool, float]:
        """(fitness, feasible, Σ|Δv| km/s) of one plan ``(n_slots, 3)``, as the GA scores it:
        infeasible if some orbit's perigee is low or not elliptic, over the budget or a
        slot bound, or not finite."""
        dv_kms = np.asarray(dv_kms, dtype=np.float64).reshape(self.n_slots, 3)
        mags = np.linalg.norm(dv_kms, axis=1)
        slots = np.flatnonzero(mags > 0)
        total = float(mags.sum())
        rp0 = self.fly(np.array([0]), np.zeros((1, 1, 3)))[2][0, 0]
        r, v, rp = self.fly(slots, dv_kms[slots][None])
        with np.errstate(all='ignore'):
            el = elements_from_state(r, v, self.mu)
            fit = float(fitness(self.goal, el)[0])
            for goal, deadline in self.phases:          # a timeline: its worst phase
                rb, vb = self.phase_states(slots, dv_kms[slots][None], goal, deadline)
                fit = max(fit, float(fitness(goal, elements_from_state(rb, vb, self.mu))[0]))
        ok = (rp0 >= self.rp_min_km and bool(np.all(rp[0] >= self.rp_min_km))
              and bool(el.e[0] < 1.0) and math.isfinite(fit)
              and total <= self.budget * (1 + 1e-12)
              and bool(np.all(mags <= self.max_dv_kms * (1 + 1e-12))))
        return fit, ok, total

    def meets(self, dv_kms: NDArray[np.float64], tol: float | None = None
              ) -> tuple[bool, float, float]:
        """(feasible and fitness ≤ ``tol`` (default the tolerance), fitness, Σ|Δv|)."""
        fit, ok, total = self.check(dv_kms)
        return ok and fit <= (self.tol if tol is None else tol), fit, total


def plan_states(problem: RefineProblem, dv_kms: NDArray[np.float64]):
    """Predicted states at every slot boundary, ``(n_slots + 1, 3)`` km and km/s (row k
    before slot k's burn), of a Δv plan ``(n_slots, 3)`` ECI km/s."""
    r, v = problem.r0[None].copy(), problem.v0[None].copy()
    out_r, out_v = np.empty((problem.n_slots + 1, 3)), np.empty((problem.n_slots + 1, 3))
    with np.errstate(all='ignore'):
        for k in range(problem.n_slots):
            out_r[k], out_v[k] = r[0], v[0]
            r, v = problem._coast(r, v + dv_kms[k], problem.slot_s)
    out_r[-1], out_v[-1] = r[0], v[0]
    return out_r, out_v


def plan_positions_km(problem: RefineProblem, dv_kms: NDArray[np.float64]) -> NDArray:
    """Predicted positions at every slot boundary ``(n_slots + 1, 3)`` km of a Δv plan (the
    published prediction of a kept plan, every slot: compiled when numba is there, where
    the numpy loop of one-state Kepler steps took 40 % of a twelve-spacecraft mission)."""
    if not _jit.AVAILABLE:
        return plan_states(problem, dv_kms)[0]
    dv = np.ascontiguousarray(dv_kms, dtype=np.float64).reshape(problem.n_slots, 3)
    out_r, out_v = np.empty((problem.n_slots + 1, 3)), np.empty((problem.n_slots + 1, 3))
    _slot_states_jit(problem.r0, problem.v0, dv, problem.slot_s, float(problem.mu), out_r, out_v)
    return out_r


def primer_kms(problem: RefineProblem, dv_kms: NDArray[np.float64], *, e_smooth: float = 0.0,
               fd_step_kms: float = 1e-6) -> NDArray[np.float64]:
    """The primer vector at every slot ``(n_slots, 3)`` of a (locally) least-Δv plan
    ``(n_slots, 3)`` ECI km/s: the goal terms' sensitivity to a burn at that slot, weighted
    by the multipliers that make it the burn direction at the plan's own burns.

    At a least-Σ|Δv| plan every burn points along the primer, of magnitude 1 there; a slot
    where it exceeds 1 is one where a new burn would lower Σ|Δv| (Lawden's condition; Lion
    and Handelsman's test for an added impulse). The multipliers are the least-squares fit
    of the burns' unit vectors by the goal terms' sensitivities; burns at their slot bound
    are left out (that bound's multiplier is not fitted) and the perigee and budget bounds
    are taken as inactive, so this is advice, which the solves and checks confirm or not. No
    free burn: zeros (no advice).
    """
    dv_kms = np.asarray(dv_kms, dtype=np.float64).reshape(problem.n_slots, 3)
    mags = np.linalg.norm(dv_kms, axis=1)
    free = (mags > 0) & (mags < problem.max_dv_kms * (1 - 1e-3))
    nt = problem.n_terms
    vals, jac = problem.values(np.arange(problem.n_slots), dv_kms, fd_step_kms, e_smooth)
    if not np.any(free) or not np.all(np.isfinite(jac[:nt])):
        return np.zeros((problem.n_slots, 3))
    sens = jac[:nt].reshape(nt, problem.n_slots, 3)                  # (terms, slots, xyz)
    a = sens[:, free].reshape(nt, -1).T                              # (3·n_free, terms)
    lam = np.linalg.lstsq(a, (dv_kms[free] / mags[free, None]).reshape(-1), rcond=None)[0]
    return np.einsum('k,kbc->bc', lam, sens)
