"""Continuous refinement of a plan: free Δv vectors at its burn slots, least Σ|Δv| (SLSQP).

The GA's plans are discrete (a few sizes along a few directions). Its commands are
free Δv vectors in ECI, so the last step of planning can be continuous: take the
GA's best plan, make each burn a free 3-vector (ECI, km/s) at its slot, and solve::

    minimise  Σ_b sqrt(|Δv_b|² + ε²)               (Σ|Δv| made smooth at zero)
    subject to  fitness(final orbit) ≤ goal_tolerance,
                perigee after every burn ≥ R_E + min_perigee_alt_km,
                Σ|Δv| ≤ the propellant's Δv budget,
                |Δv_b| ≤ max_dv_kms[slot_b]   (the engine's thrust window; inf = none)

with scipy's SLSQP. The fitness is a weighted sum of |term|: each term gets a slack
s_k ≥ ±t_k with Σ w_k s_k ≤ tolerance (the usual smooth form of an L1 bound). Orbits
are predicted with the GA's model (two-body Kepler steps: ``orbit_planner.refine_problem``).
Gradients are central differences, every perturbation of one iterate flown as ONE
batch ``(1 + 6·n_burns, ...)`` through the batched Kepler step.

After a solve, burns below ``drop_kms`` are dropped (the rest re-solved if that
broke the goal), and each burn is tried one slot earlier and later. Every candidate
is verified with the same flight and the exact fitness: a refined plan is returned
only if it is feasible, within the tolerance and cheaper than its start (or reaches
the tolerance where its start did not); otherwise the start is kept. A solve that
hits its iteration or time limit keeps the best feasible iterate seen and says so
(``RefineResult.limited``). ROS-free: numpy and scipy.
"""
from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize

try:
    from threadpoolctl import threadpool_limits
except ImportError:  # pragma: no cover - depends on the install
    threadpool_limits = None

from orbit_planner.evaluator import REFINE_MODES
from orbit_planner.refine_problem import RefineProblem, plan_positions_km, plan_states
from orbit_sim.frames import vnb_basis

__all__ = ['REFINE_MODES', 'RefineSettings', 'RefineResult', 'RefineProblem', 'refine_plan',
           'refine_evaluated_plan', 'check_refined_tail', 'refine_values', 'solve_slots', 'plan_states', 'plan_positions_km', 'one_blas_thread']

_BAD = -10.0        # constraint value standing in for a non-finite one (escape, NaN)
#: The solve aims this far (relative) inside the perigee, budget and burn bounds: SLSQP meets
#: its constraints to ~1e-7, and the final check takes them exactly (a 1 km/s burn solved to
#: 1.0000001 km/s failed it).
_INSIDE = 1e-6


def one_blas_thread():
    """SLSQP's QPs are tiny: BLAS threads only cost (100x per iteration measured on a busy
    two-core machine), so the solve runs with one."""
    if threadpool_limits is None:
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api='blas')


@dataclass(frozen=True)
class RefineSettings:
    """How hard the refinement tries (per SLSQP solve) and its numerical choices."""

    max_iter: int = 100            # SLSQP iterations per solve
    time_limit_s: float = 2.0      # wall seconds for the whole refinement
    eps_kms: float = 1e-4          # smoothing of |Δv| at zero (km/s)
    drop_kms: float = 1e-3         # burns smaller than this are dropped (km/s)
    fd_step_kms: float = 1e-6      # central-difference step (km/s)
    tol_margin: float = 1e-4       # solve to tolerance·(1 − margin): verified plans sit inside
    neighbour_moves: bool = True   # try each burn one slot earlier and later
    ftol: float = 1e-6             # SLSQP stopping tolerance on Σ|Δv| (km/s): 1 mm/s

    def __post_init__(self) -> None:
        if self.max_iter < 1:
            raise ValueError(f'max_iter must be >= 1, not {self.max_iter}')
        if not self.time_limit_s > 0:
            raise ValueError(f'time_limit_s must be > 0, not {self.time_limit_s}')


@dataclass(frozen=True)
class RefineResult:
    """A refinement's outcome: the plan to fly and how it was found.

    ``dv_kms`` ``(n_slots, 3)`` ECI km/s is the refined plan, or the start when
    nothing better was verified (``improved`` False). ``limited``: some solve hit
    its iteration or time limit (the best feasible iterate was kept).
    """

    dv_kms: NDArray[np.float64]
    fitness: float
    feasible: bool
    dv_total_kms: float
    start_dv_kms: float
    improved: bool
    iterations: int
    limited: bool
    message: str
    wall_s: float


def accept_tolerance(problem: RefineProblem, settings: RefineSettings) -> float:
    """The fitness a refined plan must verify at: the solve's target tolerance·(1 − margin),
    plus 0.1 % of the tolerance for SLSQP's constraint accuracy, never above the tolerance."""
    return min(problem.tol, problem.tol * (1.0 - settings.tol_margin + 1e-3))


# ---------------------------------------------------------------------- one SLSQP solve
class _Stop(Exception):
    """Raised from the SLSQP callback when the deadline or the stop flag is reached."""


class _Objective:
    """Values and central-difference Jacobians of one slot set's constraints, cached by x.

    x = [Δv of each burn (n_burns·3, km/s), slacks of the goal terms (n_terms)].
    """

    def __init__(self, problem: RefineProblem, slots: NDArray[np.int64],
                 settings: RefineSettings) -> None:
        self.p, self.slots, self.s = problem, np.asarray(slots, dtype=np.int64), settings
        self.nb, self.nt = len(slots), problem.n_terms
        self.nx = 3 * self.nb
        self._key: bytes | None = None
        self._jac_key: bytes | None = None
        self.accept_tol = accept_tolerance(problem, settings)
        self.best: tuple[float, NDArray] | None = None     # best verified-feasible iterate

    def _flown(self, dv_rows: NDArray) -> NDArray[np.float64]:
        """[signed goal terms, perigee / minimum − 1] of ``(M, n_burns·3)`` burns."""
        dv = dv_rows.reshape(-1, self.nb, 3)
        r, v, rp = self.p.fly(self.slots, dv)
        return np.concatenate([self.p.timeline_terms(self.slots, dv, r, v),
                               rp / self.p.rp_min_km - 1.0], axis=1)

    def _eval(self, x: NDArray) -> None:
        """Constraint values at x (one flight; line searches need no more)."""
        key = x.tobytes()
        if key != self._key:
            self._vals, self._key = self._flown(x[None, :self.nx])[0], key

    def _eval_jac(self, x: NDArray) -> None:
        """Central differences: x and its 2·n_burns·3 perturbations flown as one batch."""
        key = x.tobytes()
        if key == self._jac_key:
            return
        h, nx = self.s.fd_step_kms, self.nx
        rows = np.repeat(x[None, :nx], 1 + 2 * nx, axis=0)
        idx = np.arange(nx)
        rows[1 + idx, idx] += h
        rows[1 + nx + idx, idx] -= h
        vals = self._flown(rows)
        self._vals, self._key = vals[0], key
        with np.errstate(invalid='ignore'):      # NaN rows (an escape): zeroed in cons_jac
            self._jac = (vals[1:1 + nx] - vals[1 + nx:]).T / (2 * h)      # (n_out, nx)
        self._jac_key = key

    def cost(self, x: NDArray) -> float:
        b = x[:self.nx].reshape(-1, 3)
        return float(np.sum(np.sqrt(np.sum(b * b, axis=1) + self.s.eps_kms ** 2)))

    def cost_grad(self, x: NDArray) -> NDArray:
        b = x[:self.nx].reshape(-1, 3)
        g = b / np.sqrt(np.sum(b * b, axis=1, keepdims=True) + self.s.eps_kms ** 2)
        return np.concatenate([g.reshape(-1), np.zeros(self.nt)])

    def cons(self, x: NDArray) -> NDArray:
        """Inequalities ≥ 0: tolerance − Σ w s, s ∓ t, perigee, budget, slot bounds."""
        self._eval(x)
        t, rp = self._vals[:self.nt], self._vals[self.nt:]
        s = x[self.nx:]
        tol = self.p.tol * (1.0 - self.s.tol_margin)
        mags2 = np.sum(x[:self.nx].reshape(-1, 3) ** 2, axis=1)
        out = np.concatenate([[(tol - float(np.dot(w, s[g]))) / self.p.tol
                               for g, w in self.p.groups], s - t, s + t,
                              rp - _INSIDE, self._budget(x), self._bounds(mags2)])
        return np.where(np.isfinite(out), out, _BAD)

    def _budget(self, x: NDArray) -> NDArray:
        if not math.isfinite(self.p.budget):
            return np.empty(0)
        # The smooth cost is above Σ|Δv|: a solve within it is within the budget.
        return np.array([self.p.budget * (1.0 - _INSIDE) - self.cost(x)])

    def _bounds(self, mags2: NDArray) -> NDArray:
        cap = self.p.max_dv_kms[self.slots]
        fin = np.isfinite(cap)
        return (cap[fin] ** 2 * (1.0 - 2 * _INSIDE) - mags2[fin]) / np.maximum(cap[fin] ** 2,
                                                                              1e-12)

    def cons_jac(self, x: NDArray) -> NDArray:
        self._eval_jac(x)
        nx, nt = self.nx, self.nt
        jt = np.nan_to_num(self._jac[:nt], nan=0.0, posinf=0.0, neginf=0.0)
        jrp = np.nan_to_num(self._jac[nt:], nan=0.0, posinf=0.0, neginf=0.0)
        eye, zt = np.eye(nt), np.zeros((jrp.shape[0], nt))
        rows = [self._fitness_jac(), np.hstack([-jt, eye]), np.hstack([jt, eye]),
                np.hstack([jrp, zt])]
        if math.isfinite(self.p.budget):
            rows.append(-self.cost_grad(x)[None])
        cap = self.p.max_dv_kms[self.slots]
        for b in np.flatnonzero(np.isfinite(cap)):
            row = np.zeros(nx + nt)
            row[3 * b:3 * b + 3] = -2.0 * x[3 * b:3 * b + 3] / max(cap[b] ** 2, 1e-12)
            rows.append(row[None])
        return np.vstack(rows)

    def _fitness_jac(self) -> NDArray:
        """The rows of the fitness bounds (one per phase): −w/tol on their slacks."""
        rows = np.zeros((len(self.p.groups), self.nx + self.nt))
        for j, (g, w) in enumerate(self.p.groups):
            rows[j, self.nx + g.start:self.nx + g.stop] = -w / self.p.tol
        return rows

    def full_plan(self, x: NDArray) -> NDArray:
        dv = np.zeros((self.p.n_slots, 3))
        dv[self.slots] = x[:self.nx].reshape(-1, 3)
        return dv

    def watch(self, x: NDArray) -> None:
        """Keep the cheapest iterate that verifies (the limit path returns it)."""
        self._eval(x)
        b = x[:self.nx].reshape(-1, 3)
        total = float(np.sum(np.linalg.norm(b, axis=1)))
        t, rp = self._vals[:self.nt], self._vals[self.nt:]
        likely = all(np.dot(w, np.abs(t[g])) <= self.accept_tol for g, w in self.p.groups) \
            and np.all(rp >= 0)
        if not likely or (self.best is not None and total >= self.best[0]):
            return                     # a cheap pre-check; the exact one follows
        plan = self.full_plan(x)
        ok, _, total = self.p.meets(plan, self.accept_tol)
        if ok and (self.best is None or total < self.best[0]):
            self.best = (total, plan)


def solve_slots(problem: RefineProblem, slots, x0_kms: NDArray[np.float64],
                settings: RefineSettings, *, deadline: float = math.inf,
                should_stop: Callable[[], bool] | None = None):
    """One SLSQP solve with free burns at ``slots`` from ``x0_kms`` ``(n_burns, 3)``.

    Returns (the best verified plan ``(n_slots, 3)`` or None, iterations, hit a limit).
    """
    obj = _Objective(problem, slots, settings)
    x0b = np.asarray(x0_kms, dtype=np.float64).reshape(-1)
    r, v, _ = problem.fly(obj.slots, x0b.reshape(1, -1, 3))
    s0 = np.abs(np.nan_to_num(problem.timeline_terms(obj.slots, x0b.reshape(1, -1, 3), r, v)[0],
                              nan=1.0))
    x0 = np.concatenate([x0b, s0])
    obj.watch(x0)
    iters = [0]

    def callback(xk: NDArray) -> None:
        iters[0] += 1
        obj.watch(xk)
        if time.monotonic() > deadline or (should_stop is not None and should_stop()):
            raise _Stop

    bounds = [(None, None)] * obj.nx + [(0.0, None)] * obj.nt
    limited = False
    try:
        res = minimize(obj.cost, x0, jac=obj.cost_grad, method='SLSQP', bounds=bounds,
                       constraints=[{'type': 'ineq', 'fun': obj.cons, 'jac': obj.cons_jac}],
                       callback=callback,
                       options={'maxiter': settings.max_iter, 'ftol': settings.ftol})
        obj.watch(res.x)
        limited = res.status == 9                      # iteration limit
        iters[0] = max(iters[0], int(res.nit))
    except _Stop:
        limited = True
    best = None if obj.best is None else obj.best[1]
    return best, iters[0], limited


# ---------------------------------------------------------------------- the refinement
class _Search:
    """The refinement's running state: the best verified plan, iterations, limits."""

    def __init__(self, problem: RefineProblem, start: NDArray, settings: RefineSettings,
                 should_stop: Callable[[], bool] | None) -> None:
        self.p, self.s, self.should_stop = problem, settings, should_stop
        # The start's check first: it compiles the flight kernel, which is not search time.
        ok, self.start_fit, self.start_dv = problem.meets(start)
        self.deadline = time.monotonic() + settings.time_limit_s
        self.best, self.best_dv = start, (self.start_dv if ok else math.inf)
        self.iterations, self.limited, self.solves = 0, False, 0

    def out_of_time(self) -> bool:
        return time.monotonic() > self.deadline or \
            (self.should_stop is not None and self.should_stop())

    def solve(self, slots, x0: NDArray, *, main: bool = False) -> NDArray | None:
        """One solve; the main one's iteration limit and any time limit count as limits
        (a burn-shift try that runs out of iterations is only a try that failed)."""
        plan, it, lim = solve_slots(self.p, np.sort(np.asarray(slots)), x0, self.s,
                                    deadline=self.deadline, should_stop=self.should_stop)
        self.iterations += it
        self.limited |= (lim and main) or self.out_of_time()
        self.solves += 1
        return plan

    def offer(self, plan: NDArray | None) -> bool:
        """Take ``plan`` if it verifies and is cheaper than the best so far."""
        if plan is None:
            return False
        ok, _, total = self.p.meets(plan, accept_tolerance(self.p, self.s))
        if ok and total < self.best_dv - 1e-9:
            self.best, self.best_dv = plan, total
            return True
        return False

    def drop_small(self, plan: NDArray | None) -> NDArray | None:
        """``plan`` without its burns below ``drop_kms`` (re-solved on the rest if needed)."""
        if plan is None:
            return None
        self.offer(plan)                   # a re-solve below may come out dearer
        mags = np.linalg.norm(plan, axis=1)
        small = (mags > 0) & (mags < self.s.drop_kms)
        if not np.any(small):
            return plan
        dropped = np.where(small[:, None], 0.0, plan)
        if self.p.meets(dropped, accept_tolerance(self.p, self.s))[0]:
            return dropped
        keep = np.flatnonzero(mags >= self.s.drop_kms)
        if keep.size == 0 or self.out_of_time():
            return plan
        again = self.solve(keep, dropped[keep])
        return again if again is not None else plan

    def shift_burns(self) -> None:
        """Try each burn of the best plan one slot earlier and later (one pass)."""
        for slot in np.flatnonzero(np.linalg.norm(self.best, axis=1) > 0):
            for new in (slot - 1, slot + 1):
                occupied = np.linalg.norm(self.best, axis=1) > 0
                if not 0 <= new < self.p.n_slots or occupied[new] or not occupied[slot]:
                    continue
                if self.out_of_time():
                    self.limited = True
                    return
                self.offer(self.drop_small(self._moved(slot, new)))

    def _moved(self, slot: int, new: int) -> NDArray | None:
        """Solve with burn ``slot`` moved to ``new``, started from the same burn in VNB."""
        without = self.best.copy()
        without[slot] = 0.0
        r, v = plan_states(self.p, without)
        dv_vnb = vnb_basis(r[slot], v[slot]) @ self.best[slot]
        start = without.copy()
        start[new] = vnb_basis(r[new], v[new]).T @ dv_vnb
        slots = np.flatnonzero(np.linalg.norm(start, axis=1) > 0)
        return self.solve(slots, start[slots])


def refine_plan(problem: RefineProblem, dv_start_kms: NDArray[np.float64],
                settings: RefineSettings = RefineSettings(), *,
                should_stop: Callable[[], bool] | None = None) -> RefineResult:
    """Refine a plan ``(n_slots, 3)`` ECI km/s: least Σ|Δv| within the goal tolerance.

    Never worse than the start: the returned plan is the start unless a cheaper plan
    (or, when the start misses the tolerance, any plan within it) verifies.
    """
    t0 = time.monotonic()
    start = np.asarray(dv_start_kms, dtype=np.float64).reshape(problem.n_slots, 3).copy()
    search = _Search(problem, start, settings, should_stop)
    slots = np.flatnonzero(np.linalg.norm(start, axis=1) > 0)
    if slots.size:
        with one_blas_thread():
            search.offer(search.drop_small(search.solve(slots, start[slots], main=True)))
            if settings.neighbour_moves and search.best_dv < math.inf:
                search.shift_burns()
    improved = search.best is not start
    fit, feasible, total = problem.check(search.best)
    if improved:
        msg = (f'refined: {search.start_dv * 1000:.1f} -> {total * 1000:.1f} m/s in '
               f'{search.iterations} SLSQP iterations')
    else:
        msg = f'kept the start plan ({search.iterations} SLSQP iterations found none cheaper)'
    if search.limited:
        msg += ' (stopped at the iteration or time limit: best feasible plan so far)'
    return RefineResult(search.best.copy(), fit, feasible, total, search.start_dv, improved,
                        search.iterations, search.limited, msg, time.monotonic() - t0)


def refine_evaluated_plan(evaluator, genes, *, should_stop: Callable[[], bool] | None = None,
                          max_dv_kms: NDArray[np.float64] | None = None,
                          settings: RefineSettings = RefineSettings()) -> RefineResult:
    """Refine a GA plan (genes) on its ``PlanEvaluator``'s problem: the start is its ECI
    impulses (VNB resolved along the way)."""
    problem = RefineProblem.from_evaluator(evaluator, max_dv_kms)
    start = evaluator.impulses_kms(np.asarray(genes, dtype=np.int8).reshape(1, -1))[0]
    margin = max(settings.tol_margin, evaluator.config.refine_margin)
    return refine_plan(problem, start, replace(settings, tol_margin=margin),
                       should_stop=should_stop)


def check_refined_tail(evaluator, dv_kms: NDArray[np.float64]):
    """A refined plan's burns ``(n, 3)`` ECI km/s flown on ``evaluator``'s problem:
    (within the tolerance and feasible, fitness, Σ|Δv| km/s, positions at its n slots)."""
    problem = RefineProblem.from_evaluator(evaluator)
    ok, fit, total = problem.meets(dv_kms)
    return ok, fit, total, plan_positions_km(problem, dv_kms)[:-1]


def refine_values(ref: RefineResult | None) -> dict:
    """Diagnostics values of a refinement (empty without one)."""
    if ref is None:
        return {}
    return {'refined': bool(ref.improved), 'refine_iterations': int(ref.iterations),
            'refine_limited': bool(ref.limited), 'refine_wall_s': float(ref.wall_s),
            'refine_start_dv_kms': float(ref.start_dv_kms)}
