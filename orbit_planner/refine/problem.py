"""The continuous problem of ``orbit_planner.refine.search``: Δv plans flown with the flight model.

``RefineProblem`` flies batches of burns ``(M, n_burns, 3)`` (ECI, km/s) at given slots
from one state with the flight model (``orbit_planner.flight``: two-body Kepler steps,
compiled when numba is there) and checks one plan ``(n_slots, 3)`` as the GA scores plans:
fitness of the final orbit, perigee after every burn, the Δv budget and per-slot |Δv|
bounds.

**Finite burns.** With an engine (``engine``: thrust, Isp and the mass at the first slot;
``steering``) the truth flies each burn as a constant-thrust arc centred on its slot. The
solves fly impulses plus each burn's *defect* (``flight.reference.finite_defects``: what
the finite arc changes of the impulse, in position and velocity at the slot time), held
fixed during a solve at the plan it starts from (``set_defects``) and taken again at the
plan it ends on; ``check`` and ``meets`` fly the finite burns themselves (the defects of
the plan checked), so a verified plan is the finite flight's, the one the truth flies.
Pure numpy (and numba); no rclpy, no scipy.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from orbit_planner.flight import compiled
from orbit_planner.flight.compiled import TERM_CODES
from orbit_planner.flight.reference import (coast, finite_defects, fly_burns, predict_plan,
                                            slot_states)
from orbit_planner.flight.thrust import slot_cap_kms
from orbit_planner.refine import kernel as refine_kernel
from orbit_sim import _jit
from orbit_sim.dynamics import elements_from_state
from orbit_sim.goals import TERM_KEYS, Goal, fitness, signed_goal_terms

__all__ = ['RefineProblem', 'plan_states', 'plan_positions_km', 'primer_kms']

class RefineProblem:
    """The continuous problem from one state: flights of Δv plans and their checks.

    ``max_dv_kms``: optional per-slot bound on |Δv| ``(n_slots,)`` km/s (the engine's
    thrust window; inf where there is none). ``engine`` (thrust N, Isp s, mass kg at the
    first slot) and ``steering``: burns are finite (the module docstring); None: impulses.
    """

    def __init__(self, r0_km, v0_kms, goal: Goal, *, n_slots: int, slot_s: float, mu: float,
                 goal_tolerance: float, rp_min_km: float, dv_budget_kms: float = math.inf,
                 max_dv_kms: NDArray[np.float64] | None = None,
                 phases: tuple = (), engine: tuple[float, float, float] | None = None,
                 steering: str = 'inertial') -> None:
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
        self.engine, self.steering = engine, steering
        #: Each slot's finite-burn defect ``(n_slots, 6)`` km, km/s, added after its impulse
        #: in the solves' flights (``set_defects``); zero for impulses.
        self.defects = np.zeros((self.n_slots, 6))

    @property
    def finite(self) -> bool:
        """Burns are finite arcs (an engine with a finite thrust)."""
        return self.engine is not None

    def defects_of(self, dv_kms: NDArray[np.float64]) -> NDArray[np.float64]:
        """The finite-burn defects ``(n_slots, 6)`` of plan ``dv_kms`` ``(n_slots, 3)`` flown
        from this problem's start (zeros for impulses)."""
        if not self.finite:
            return np.zeros((self.n_slots, 6))
        thrust_n, isp_s, mass_kg = self.engine
        return finite_defects(self.r0, self.v0, np.asarray(dv_kms, float).reshape(-1, 3),
                              mass_kg=mass_kg, thrust_n=thrust_n, isp_s=isp_s,
                              slot_s=self.slot_s, steering=self.steering, mu=self.mu)

    def set_defects(self, dv_kms: NDArray[np.float64]) -> None:
        """Fly the solves with the finite-burn defects of plan ``dv_kms`` (no-op for
        impulses)."""
        if self.finite:
            self.defects = self.defects_of(dv_kms)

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
        engine = None
        if cfg.engine is not None:
            thrust_n, isp_s, m0 = cfg.engine
            engine = (thrust_n, isp_s, m0 if cfg.mass_kg is None else cfg.mass_kg)
        return cls(ev.r0, ev.v0, ev.goal, n_slots=cfg.n_slots, slot_s=cfg.slot_s, mu=cfg.mu,
                   goal_tolerance=cfg.goal_tolerance, rp_min_km=ev.rp_min_km,
                   dv_budget_kms=cfg.dv_budget_kms, max_dv_kms=bound, engine=engine,
                   steering=cfg.steering,
                   phases=getattr(ev, 'phases', ()))

    # ------------------------------------------------------------------ flights
    def _coast(self, r: NDArray, v: NDArray, dt_s: float):
        """``(M, 3)`` states after ``dt_s`` of two-body motion (``flight.reference.coast``)."""
        return coast(r, v, dt_s, self.mu)

    def _elements(self, r: NDArray, v: NDArray):
        if _jit.AVAILABLE:
            return _jit.elements_from_state(r, v, self.mu)
        return elements_from_state(r, v, self.mu)

    def fly(self, slots: NDArray[np.int64], dv: NDArray[np.float64], defects=None):
        """States where the goal is scored ``(M, 3)`` and the perigee radius after each
        burn ``(M, n_burns)`` km, for burns ``dv`` ``(M, n_burns, 3)`` at ``slots``: right
        after the last burn, or at the end of the horizon for a time-dependent goal (as
        ``PlanEvaluator`` scores plans). ``defects`` ``(n_slots, 6)``: the finite-burn
        defects to fly with (default the problem's, ``set_defects``)."""
        r, v, rp = self._fly_burns(slots, dv, defects)
        if self.goal.time_dependent:
            last = int(slots[-1]) if len(slots) else 0
            with np.errstate(all='ignore'):
                r, v = self._coast(r, v, (self.n_slots - last) * self.slot_s)
        return r, v, rp

    def _fly_burns(self, slots: NDArray[np.int64], dv: NDArray[np.float64], defects=None):
        """States right after the last burn, and the perigee radius after each burn."""
        slots = np.asarray(slots, dtype=np.int64)
        gaps = np.diff(np.concatenate([[0], slots])).astype(np.float64) * self.slot_s
        off = (self.defects if defects is None else defects)[slots] if self.finite else None
        if compiled.AVAILABLE:
            return compiled.fly_burns(self.r0, self.v0, gaps, dv, self.mu, off)
        return fly_burns(self.r0, self.v0, gaps, dv, self.mu, off)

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
                     deadline: int, defects=None):
        """Where a phase is scored ``(M, 3)``: after the burns of slots < ``deadline``, at
        the deadline for a time-dependent goal (as ``PlanEvaluator`` scores its phases)."""
        before = slots < deadline
        r, v, _ = self._fly_burns(slots[before], np.ascontiguousarray(dv[:, before]), defects)
        if goal.time_dependent:
            last = int(slots[before][-1]) if np.any(before) else 0
            with np.errstate(all='ignore'):
                r, v = self._coast(r, v, (deadline - last) * self.slot_s)
        return r, v

    def signed_terms(self, r: NDArray, v: NDArray) -> NDArray[np.float64]:
        """The goal's terms before their absolute value, ``(M, n_terms)``."""
        return self._signed(self.goal, r, v)

    def _signed(self, goal: Goal, r: NDArray, v: NDArray) -> NDArray[np.float64]:
        """``goal``'s terms before their absolute value at states ``r``, ``v``, in the order
        of its targets (``orbit_sim.goals.signed_goal_terms``)."""
        with np.errstate(all='ignore'):
            terms = signed_goal_terms(goal, self._elements(r, v))
        return np.stack([terms[TERM_KEYS[k]] for k in goal.targets], axis=1)

    def check(self, dv_kms: NDArray[np.float64]) -> tuple[float, bool, float]:
        """(fitness, feasible, Σ|Δv| km/s) of one plan ``(n_slots, 3)``, as the GA scores it:
        infeasible if some orbit's perigee is low or not elliptic, over the budget or a
        slot bound, or not finite. Finite burns are flown as such: with the plan's own
        defects (``defects_of``), not the solves'."""
        dv_kms = np.asarray(dv_kms, dtype=np.float64).reshape(self.n_slots, 3)
        mags = np.linalg.norm(dv_kms, axis=1)
        slots = np.flatnonzero(mags > 0)
        total = float(mags.sum())
        own = self.defects_of(dv_kms) if self.finite else None
        rp0 = self.fly(np.array([0]), np.zeros((1, 1, 3)), own)[2][0, 0]
        r, v, rp = self.fly(slots, dv_kms[slots][None], own)
        with np.errstate(all='ignore'):
            el = elements_from_state(r, v, self.mu)
            fit = float(fitness(self.goal, el)[0])
            for goal, deadline in self.phases:          # a timeline: its worst phase
                rb, vb = self.phase_states(slots, dv_kms[slots][None], goal, deadline, own)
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
    before slot k's burn), of a Δv plan ``(n_slots, 3)`` ECI km/s: impulses, or the finite
    burns themselves (``flight.reference.predict_plan``)."""
    dv = np.asarray(dv_kms, dtype=np.float64).reshape(problem.n_slots, 3)
    if problem.finite:
        thrust_n, isp_s, mass_kg = problem.engine
        r, v, _ = predict_plan(problem.r0, problem.v0, dv, mass_kg=mass_kg, thrust_n=thrust_n,
                               isp_s=isp_s, slot_s=problem.slot_s, steering=problem.steering,
                               mu=problem.mu)
        return r, v
    return slot_states(problem.r0, problem.v0, dv, problem.slot_s, problem.mu)


def plan_positions_km(problem: RefineProblem, dv_kms: NDArray[np.float64]) -> NDArray:
    """Predicted positions at every slot boundary ``(n_slots + 1, 3)`` km of a Δv plan (the
    published prediction of a kept plan, every slot: an impulse plan's compiled when numba
    is there, where the numpy loop of one-state Kepler steps took 40 % of a
    twelve-spacecraft mission)."""
    if problem.finite or not compiled.AVAILABLE:
        return plan_states(problem, dv_kms)[0]
    return compiled.fly_eci(problem.r0, problem.v0, dv_kms, problem.slot_s, problem.mu)[0]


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
    problem.set_defects(dv_kms)            # finite burns: the sensitivities at this plan's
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
