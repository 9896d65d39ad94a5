"""One SLSQP solve of the refinement: free burns at fixed slots, least Σ|Δv| (scipy's SLSQP,
driven by ``orbit_planner.refine.slsqp_loop``).

``solve_slots`` solves the problem of ``orbit_planner.refine.search`` for the burns at a given
set of slots from a start: the cost Σ sqrt(|Δv|² + ε²), one L1 fitness bound per phase
(slacks s_k ≥ ±t_k, Σ w_k s_k ≤ tolerance·(1 − margin)), the perigee after every burn, the
Δv budget and per-slot |Δv| bounds. ``_Objective`` gives SLSQP the constraints and their
Jacobian per iterate: one compiled call of flight and assembly where the problem is
compiled (``refine_kernel.SlsqpRows``), else one call of ``RefineProblem.values`` and a
numpy assembly. The solve keeps the cheapest iterate that verifies exactly.
``RefineSettings`` are its knobs and the refinement's.
"""
from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np
from numpy.typing import NDArray

try:
    from threadpoolctl import threadpool_limits
except ImportError:  # pragma: no cover - depends on the install
    threadpool_limits = None

from orbit_planner.refine import kernel as refine_kernel
from orbit_planner.refine.problem import RefineProblem
from orbit_planner.refine.slsqp_loop import EXIT_MODES, slsqp

__all__ = ['RefineSettings', 'accept_tolerance', 'solve_slots', 'Solve', 'modes_note',
           'one_blas_thread', 'one_blas_thread_for_process']

_BAD = -10.0        # constraint value standing in for a non-finite one (escape, NaN)
#: With finite burns: the cheapest iterates a solve checks exactly (each check flies them).
FINITE_CHECKS = 3
#: The solve aims this far (relative) inside the perigee, budget and burn bounds: SLSQP meets
#: its constraints to ~1e-7, and the final check takes them exactly (a 1 km/s burn solved to
#: 1.0000001 km/s failed it).
_INSIDE = 1e-6


def one_blas_thread():
    """SLSQP's QPs are tiny: BLAS threads only cost (100x per iteration measured on a busy
    two-core machine), so the solve runs with one. For a process that refines in several
    threads at once, see ``one_blas_thread_for_process``."""
    if threadpool_limits is None:
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api='blas')


def one_blas_thread_for_process() -> None:
    """BLAS on one thread for the rest of the process, for a process that refines in
    several threads at once (the demo's four planners); call it from the main thread.

    OpenBLAS's pool is process-wide, and threadpoolctl lets one thread at a time set it:
    with two refinements overlapping, the first one out gave BLAS its threads back under
    the other, whose iterates then changed in their last bits from run to run (the demo's
    sat2: its first refinement 452-472 iterations in five runs), and the other's restore
    left one thread. Set once here, every later limit and restore is one thread."""
    if threadpool_limits is not None:
        threadpool_limits(limits=1, user_api='blas')


@dataclass(frozen=True)
class RefineSettings:
    """How hard the refinement tries (per SLSQP solve) and its numerical choices."""

    #: SLSQP iterations per solve: 100 stopped 48 % of the first solves on the reproduce
    #: table (2 % with 200; the median first solve takes 99) and left a campaign plan whose
    #: capped solve (``uncorrected_burns``) had not converged flying uncapped (fitness
    #: 0.020); with 200 both converge, at the same median plan wall.
    max_iter: int = 200
    #: Wall seconds for the whole refinement; inf by default: the iteration limits bound
    #: it, and the plan's own deadline (``should_stop``: the planner's ``plan_deadline_s``
    #: and the sim clock) stops it, so a campaign's plans do not depend on the CPU load.
    time_limit_s: float = math.inf
    eps_kms: float = 1e-4          # smoothing of |Δv| at zero (km/s)
    drop_kms: float = 1e-3         # burns smaller than this are dropped (km/s)
    fd_step_kms: float = 1e-6      # central-difference step (km/s)
    tol_margin: float = 1e-4       # solve to tolerance·(1 − margin): verified plans sit inside
    #: After the first solve: burns added where the primer exceeds 1, then one solve from
    #: the burns spread over their neighbouring slots and the primer again.
    neighbour_moves: bool = True
    primer_rounds: int = 3         # rounds of burns added where the primer exceeds 1
    primer_tol: float = 0.005      # |primer| above 1 + this is worth a burn
    primer_burns: int = 3          # at most this many burns added per round
    spread_slots: int = 1          # the spread solve: this many slots each side of a burn
    ftol: float = 1e-6             # SLSQP stopping tolerance on Σ|Δv| (km/s): 1 mm/s
    e_smooth: float = 0.01         # the e term's smoothing at e = 0, in units of the tolerance
    dv_unit_kms: float = 0.01      # the solver's unit of Δv (km/s)

    def __post_init__(self) -> None:
        if self.max_iter < 1:
            raise ValueError(f'max_iter must be >= 1, not {self.max_iter}')
        if not self.time_limit_s > 0:
            raise ValueError(f'time_limit_s must be > 0, not {self.time_limit_s}')



def accept_tolerance(problem: RefineProblem, settings: RefineSettings) -> float:
    """The fitness a refined plan must verify at: the solve's target tolerance·(1 − margin),
    plus 0.1 % of the tolerance for SLSQP's constraint accuracy, never above the tolerance."""
    return min(problem.tol, problem.tol * (1.0 - settings.tol_margin + 1e-3))



class _Stop(Exception):
    """Raised from the SLSQP callback when the deadline or the stop flag is reached."""


class _Objective:
    """Values and central-difference Jacobians of one slot set's constraints, cached by x.

    x = [Δv of each burn (n_burns·3) in units of ``dv_unit_kms``, slacks of the goal terms
    (n_terms) in units of the tolerance]; the cost is in units of ``dv_unit_kms`` too.
    SLSQP's first quasi-Newton step takes its Hessian as the identity: in these units
    that step is about one unit, and the constraints' gradients are of order one.
    """

    def __init__(self, problem: RefineProblem, slots: NDArray[np.int64],
                 settings: RefineSettings) -> None:
        self.p, self.slots, self.s = problem, np.asarray(slots, dtype=np.int64), settings
        self.nb, self.nt = len(slots), problem.n_terms
        self.nx = 3 * self.nb
        self._key: bytes | None = None
        self._jac_key: bytes | None = None
        self.accept_tol = accept_tolerance(problem, settings)
        self.noted: list[tuple[float, NDArray]] = []     # (Σ|Δv|, plan) of likely iterates
        cap = problem.max_dv_kms[self.slots]
        self._capped = np.flatnonzero(np.isfinite(cap))
        self._cap2 = np.maximum(cap[self._capped] ** 2, 1e-12)
        self.ng = len(problem.groups)
        self._jac_rows = self._jac_template()
        self.e_smooth = settings.e_smooth * problem.tol
        self.unit = settings.dv_unit_kms
        #: The rows and their Jacobian in one compiled call (None: assembled here in numpy).
        self._rows = refine_kernel.SlsqpRows(
            problem, self.slots, unit=self.unit, fd_step_kms=settings.fd_step_kms,
            e_smooth=self.e_smooth, margin=settings.tol_margin, inside=_INSIDE, bad=_BAD,
            eps_kms=settings.eps_kms, capped=self._capped, cap2=self._cap2) \
            if problem.compiled and refine_kernel.AVAILABLE else None
        assert self._rows is None or self._rows.c.size == self._jac_rows.shape[0]

    def _jac_template(self) -> NDArray:
        """The constraints' Jacobian with its constant parts filled in (slack columns)."""
        nx, nt, nb = self.nx, self.nt, self.nb
        ng = self.ng
        n_rows = ng + 2 * nt + nb + int(math.isfinite(self.p.budget)) + self._capped.size
        jac = np.zeros((n_rows, nx + nt))
        for j, (g, w) in enumerate(self.p.groups):     # one fitness bound per phase
            jac[j, nx + g.start:nx + g.stop] = -w
        jac[ng:ng + nt, nx:] = np.eye(nt)
        jac[ng + nt:ng + 2 * nt, nx:] = np.eye(nt)
        return jac

    def _eval(self, x: NDArray, with_jac: bool = False) -> None:
        """Constraint values at x (one flight; line searches need no more), and with
        ``with_jac`` their central differences (``SlsqpRows.rows``, else
        ``RefineProblem.values``), each cached by x."""
        key = x.tobytes()
        if key == (self._jac_key if with_jac else self._key):
            return
        if self._rows is not None:
            self._rows.rows(x, with_jac)
            self._vals = self._rows.vals
        else:
            self._vals, jac = self.p.values(self.slots, self.dv(x),
                                            self.s.fd_step_kms if with_jac else None,
                                            self.e_smooth)
            if with_jac:
                self._jac = jac * self.unit
        self._key = key
        if with_jac:
            self._jac_key = key

    def dv(self, x: NDArray) -> NDArray:
        """The burns ``(n_burns, 3)`` km/s of x."""
        return x[:self.nx].reshape(-1, 3) * self.unit

    def _mags2(self, x: NDArray) -> NDArray:
        """|Δv|² of each burn, km²/s²."""
        b = self.dv(x)
        return np.einsum('ij,ij->i', b, b)

    def smooth_dv_kms(self, x: NDArray) -> float:
        """Σ sqrt(|Δv|² + ε²), km/s."""
        return float(np.sum(np.sqrt(self._mags2(x) + self.s.eps_kms ** 2)))

    def cost(self, x: NDArray) -> float:
        if self._rows is not None:
            return self._rows.cost(x)
        return self.smooth_dv_kms(x) / self.unit

    def cost_grad(self, x: NDArray) -> NDArray:
        g = np.zeros(self.nx + self.nt)
        if self._rows is not None:
            self._rows.cost(x, g)
            return g
        g[:self.nx] = (self.dv(x) / np.sqrt(self._mags2(x) + self.s.eps_kms ** 2)[:, None]
                       ).reshape(-1)
        return g

    def cons(self, x: NDArray) -> NDArray:
        """Inequalities ≥ 0: 1 − margin − Σ w s, s ∓ t/tol, perigee, budget, bounds."""
        self._eval(x)
        if self._rows is not None:
            return self._rows.c.copy()
        nt = self.nt
        t, rp = self._vals[:nt] / self.p.tol, self._vals[nt:]
        s = x[self.nx:]
        parts = [[1.0 - self.s.tol_margin - float(np.dot(w, s[g])) for g, w in self.p.groups],
                 s - t, s + t, rp - _INSIDE]
        if math.isfinite(self.p.budget):
            # The smooth cost is above Σ|Δv|: a solve within it is within the budget.
            parts.append([(self.p.budget * (1.0 - _INSIDE) - self.smooth_dv_kms(x)) / self.unit])
        if self._capped.size:
            parts.append(((1.0 - 2 * _INSIDE) * self._cap2 - self._mags2(x)[self._capped])
                         / self._cap2)
        out = np.concatenate(parts)
        return np.where(np.isfinite(out), out, _BAD)

    def cons_jac(self, x: NDArray) -> NDArray:
        self._eval(x, with_jac=True)
        if self._rows is not None:
            return self._rows.j.copy()
        nx, nt, nb, ng = self.nx, self.nt, self.nb, self.ng
        jac = np.nan_to_num(self._jac, nan=0.0, posinf=0.0, neginf=0.0)
        out = self._jac_rows.copy()
        out[ng:ng + nt, :nx] = -jac[:nt] / self.p.tol
        out[ng + nt:ng + 2 * nt, :nx] = jac[:nt] / self.p.tol
        out[ng + 2 * nt:ng + 2 * nt + nb, :nx] = jac[nt:]
        row = ng + 2 * nt + nb
        if math.isfinite(self.p.budget):
            out[row] = -self.cost_grad(x)
            row += 1
        for k, b in enumerate(self._capped):
            out[row + k, 3 * b:3 * b + 3] = -2.0 * self.unit * self.dv(x)[b] / self._cap2[k]
        return out

    def full_plan(self, x: NDArray) -> NDArray:
        dv = np.zeros((self.p.n_slots, 3))
        dv[self.slots] = self.dv(x)
        return dv

    def watch(self, x: NDArray) -> None:
        """Note x if it likely verifies: within the tolerance, perigees, budget and slot
        bounds by the solve's own values (the exact checks wait for ``best_verified``)."""
        self._eval(x)
        if self._rows is not None:
            total = self._rows.likely_total(x, self.accept_tol)
            if total >= 0.0:
                self.noted.append((total, self.full_plan(x)))
            return
        mags = np.linalg.norm(self.dv(x), axis=1)
        total = float(np.sum(mags))
        t, rp = self._vals[:self.nt], self._vals[self.nt:]
        likely = (all(np.dot(w, np.abs(t[g])) <= self.accept_tol for g, w in self.p.groups)
                  and np.all(rp >= 0) and total <= self.p.budget
                  and np.all(mags <= self.p.max_dv_kms[self.slots]))
        if likely:
            self.noted.append((total, self.full_plan(x)))

    def best_verified(self) -> NDArray | None:
        """The cheapest noted iterate that verifies exactly (the limit path returns it). With
        finite burns an exact check flies every burn (~1 ms each), so only the
        ``FINITE_CHECKS`` cheapest are tried: one that fails is off by its defects' change,
        which the next solve (from the last iterate, ``refine.search``) takes in."""
        tries = FINITE_CHECKS if self.p.finite else len(self.noted)
        for _, plan in sorted(self.noted, key=lambda item: item[0])[:tries]:
            if self.p.meets(plan, self.accept_tol)[0]:
                return plan
        return None


class Solve(NamedTuple):
    """One solve's outcome: the best verified plan ``(n_slots, 3)`` km/s or None, its
    iterations, whether it hit a limit, SLSQP's exit mode (``slsqp_loop.EXIT_MODES``;
    None when the deadline or the stop flag ended it), and the plan it ended on (its last
    iterate, verified or not; None if it stopped before one)."""

    plan: NDArray[np.float64] | None
    iterations: int
    limited: bool
    mode: int | None
    last: NDArray[np.float64] | None = None


def solve_slots(problem: RefineProblem, slots, x0_kms: NDArray[np.float64],
                settings: RefineSettings, *, deadline: float = math.inf,
                should_stop: Callable[[], bool] | None = None) -> Solve:
    """One SLSQP solve with free burns at ``slots`` from ``x0_kms`` ``(n_burns, 3)``."""
    obj = _Objective(problem, slots, settings)
    x0b = np.asarray(x0_kms, dtype=np.float64).reshape(-1)
    vals = problem.values(obj.slots, x0b.reshape(-1, 3), e_smooth=obj.e_smooth)[0]
    s0 = np.abs(np.nan_to_num(vals[:obj.nt], nan=1.0)) / problem.tol
    x0 = np.concatenate([x0b / obj.unit, s0])
    obj.watch(x0)
    iters = [0]

    def callback(xk: NDArray) -> None:
        iters[0] += 1
        obj.watch(xk)
        if time.monotonic() > deadline or (should_stop is not None and should_stop()):
            raise _Stop

    lower = np.concatenate([np.full(obj.nx, -np.inf), np.zeros(obj.nt)])
    limited, mode, last = False, None, None
    try:
        res = slsqp(obj.cost, obj.cost_grad, obj.cons, obj.cons_jac, x0, lower,
                    np.full(lower.size, np.inf), maxiter=settings.max_iter,
                    ftol=settings.ftol / obj.unit, on_iterate=callback)
        obj.watch(res.x)
        mode, last = res.status, obj.full_plan(res.x)
        limited = mode == 9                            # iteration limit
        iters[0] = max(iters[0], res.nit)
    except _Stop:
        limited = True
    return Solve(obj.best_verified(), iters[0], limited, mode, last)


def modes_note(modes) -> str:
    """'' when every solve converged (or stopped at a limit, said elsewhere); else how
    many of the solves ended in which failing SLSQP exit mode, named."""
    failed = [m for m in modes if m is not None and m not in (0, 9)]
    if not failed:
        return ''
    kinds = '; '.join(f'mode {m}, {EXIT_MODES.get(m, "unknown")}' for m in sorted(set(failed)))
    return f' ({len(failed)} of {len(modes)} SLSQP solves failed: {kinds})'
