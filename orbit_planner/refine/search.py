"""Continuous refinement of a plan: free Δv vectors at its burn slots, least Σ|Δv| (SLSQP).

The GA's plans are discrete (a few sizes along a few directions). Its commands are
free Δv vectors in ECI, so the last step of planning can be continuous: take the
GA's best plan, make each burn a free 3-vector (ECI, km/s) at its slot, and solve::

    minimise  Σ_b sqrt(|Δv_b|² + ε²)               (Σ|Δv| made smooth at zero)
    subject to  fitness(final orbit) ≤ goal_tolerance,
                perigee after every burn ≥ R_E + min_perigee_alt_km,
                Σ|Δv| ≤ the propellant's Δv budget,
                |Δv_b| ≤ max_dv_kms[slot_b]   (the engine's thrust window; inf = none)

with scipy's SLSQP (one solve: ``orbit_planner.refine.solve``; this module is the search
around it). The fitness is a weighted sum of |term|: each term gets a slack
s_k ≥ ±t_k with Σ w_k s_k ≤ tolerance (the usual smooth form of an L1 bound). Orbits
are predicted with the GA's model (two-body Kepler steps: ``orbit_planner.refine.problem``).
Gradients are central differences, all of one iterate's in ONE compiled call
(``orbit_planner.refine.kernel``; a numpy batch without numba); the solver's variables
are scaled (Δv in ``dv_unit_kms``, slacks in tolerances).

After a solve, burns below ``drop_kms`` are dropped (the rest re-solved if that
broke the goal); then burns are added where the plan's primer vector exceeds 1
(``primer_kms``), and the plan is solved again from its burns spread over their
neighbouring slots (``neighbour_moves``). Every candidate
is verified with the same flight and the exact fitness: a refined plan is returned
only if it is feasible, within the tolerance and cheaper than its start (or reaches
the tolerance where its start did not); otherwise the start is kept. A solve that
hits its iteration or time limit keeps the best feasible iterate seen and says so
(``RefineResult.limited``). With the engine's execution errors, the last slots' burns are
sized for them (``orbit_planner.refine.uncorrected_burns``). A GA plan without burns that misses
the goal starts from one burn where the fitness falls fastest (``steepest_burn``), every
slot free if that does not verify. ROS-free: numpy and scipy.
"""
from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from orbit_planner.refine.problem import (RefineProblem, plan_positions_km, plan_states,
                                          primer_kms)
from orbit_planner.refine.solve import (RefineSettings, accept_tolerance, modes_note,
                                        one_blas_thread, solve_slots)
from orbit_planner.refine.uncorrected_burns import (FINAL_BURN_SIGMAS, exec_error_sigma,
                                             uncorrected_burn_caps_kms, within_caps)
from orbit_sim.frames import vnb_basis

__all__ = ['RefineResult', 'refine_plan', 'refine_evaluated_plan', 'check_refined_tail',
           'refine_values', 'steepest_burn']


#: With finite burns, the solves a ``_Search.solve`` may take, each from the last one's end
#: with the defects there (measured: a second one verifies where the first misses).
DEFECT_ROUNDS = 3
#: What a message says of a refinement that stopped at a limit.
_LIMITED = ' (stopped at the iteration or time limit: best feasible plan so far)'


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
    #: Every SLSQP solve's exit mode, in order (``slsqp_loop.EXIT_MODES``; None: stopped by
    #: the deadline). A failing mode is no failed plan (every plan is verified exactly)
    #: but is named in ``message``.
    modes: tuple = ()


# ---------------------------------------------------------------------- the refinement
class _Search:
    """The refinement's running state: the best verified plan, iterations, limits."""

    def __init__(self, problem: RefineProblem, start: NDArray, settings: RefineSettings,
                 should_stop: Callable[[], bool] | None) -> None:
        self.p, self.s, self.should_stop = problem, settings, should_stop
        # The start's check and one Jacobian first: they compile (or load) the flight
        # kernels, which is not search time (measured: a first refinement in a fresh
        # process spent its 2 s compiling and kept its start).
        ok, self.start_fit, self.start_dv = problem.meets(start)
        problem.set_defects(start)
        problem.values(np.array([0]), np.zeros((1, 3)), settings.fd_step_kms)
        self.deadline = time.monotonic() + settings.time_limit_s
        self.best, self.best_dv = start, (self.start_dv if ok else math.inf)
        self.iterations, self.limited, self.modes = 0, False, []

    def out_of_time(self) -> bool:
        return time.monotonic() > self.deadline or \
            (self.should_stop is not None and self.should_stop())

    def solve(self, slots, x0: NDArray, *, main: bool = False) -> NDArray | None:
        """One solve; the main one's iteration limit and any time limit count as limits
        (a burn-shift try that runs out of iterations is only a try that failed). With
        finite burns the solve flies the defects of the plan it starts from; when none of
        its iterates verifies with its own (the defects moved with the plan), it solves
        again from where it ended, at most ``DEFECT_ROUNDS`` times."""
        slots = np.sort(np.asarray(slots))
        start = np.zeros((self.p.n_slots, 3))
        start[slots] = np.asarray(x0, dtype=np.float64).reshape(-1, 3)
        for _ in range(DEFECT_ROUNDS if self.p.finite else 1):
            self.p.set_defects(start)
            out = solve_slots(self.p, slots, start[slots], self.s, deadline=self.deadline,
                              should_stop=self.should_stop)
            self.iterations += out.iterations
            self.limited |= (out.limited and main) or self.out_of_time()
            self.modes.append(out.mode)
            if out.plan is not None or out.last is None or self.out_of_time():
                break
            start = out.last
        return out.plan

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

    def add_primer_burns(self) -> None:
        """Rounds of: burns added where the best plan's primer exceeds 1 (its peaks over the
        slots, at most ``primer_burns`` of them), re-solved; until a round finds nothing
        cheaper. Moving a burn by a slot is such a round: the primer peaks beside it and the
        solve lets the old burn shrink to nothing."""
        for _ in range(self.s.primer_rounds):
            if self.out_of_time():
                self.limited = True
                return
            primer = primer_kms(self.p, self.best, e_smooth=self.s.e_smooth * self.p.tol)
            used = np.linalg.norm(self.best, axis=1) > 0
            new = _peaks(np.linalg.norm(primer, axis=1), used,
                         1.0 + self.s.primer_tol)[:self.s.primer_burns]
            if new.size == 0:
                return
            start = self.best.copy()
            start[new] = self.s.drop_kms * primer[new] / np.linalg.norm(primer[new], axis=1,
                                                                          keepdims=True)
            slots = np.flatnonzero(np.linalg.norm(start, axis=1) > 0)
            if not self.offer(self.drop_small(self.solve(slots, start[slots]))):
                return

    def spread_burns(self) -> None:
        """One solve from the best plan with each burn spread over its slot and the two
        beside it (a third each, the same VNB vector), another basin of the same plan."""
        if self.out_of_time():
            return
        r, v = plan_states(self.p, self.best)
        start = np.zeros_like(self.best)
        for k in np.flatnonzero(np.linalg.norm(self.best, axis=1) > 0):
            dv_vnb = vnb_basis(r[k], v[k]) @ self.best[k]
            w = self.s.spread_slots
            for j in range(max(k - w, 0), min(k + w + 1, self.p.n_slots)):
                start[j] += vnb_basis(r[j], v[j]).T @ dv_vnb / (2 * w + 1)
        slots = np.flatnonzero(np.linalg.norm(start, axis=1) > 0)
        self.offer(self.drop_small(self.solve(slots, start[slots])))


def steepest_burn(problem: RefineProblem, settings: RefineSettings) -> NDArray[np.float64]:
    """A plan ``(n_slots, 3)`` km/s of one ``drop_kms`` burn at the slot where a burn lowers
    the fitness fastest, along that descent (the central differences of every phase's
    weighted |terms| at no burns, one flight call); no burn where no burn changes it."""
    n = problem.n_slots
    problem.set_defects(np.zeros((n, 3)))          # no burn, no defect
    vals, jac = problem.values(np.arange(n), np.zeros((n, 3)), settings.fd_step_kms,
                               e_smooth=settings.e_smooth * problem.tol)
    weights = np.zeros(problem.n_terms)
    for cols, w in problem.groups:
        weights[cols] = w
    slope = np.nan_to_num((weights * np.sign(vals[:problem.n_terms])) @
                          jac[:problem.n_terms]).reshape(n, 3)
    norms = np.linalg.norm(slope, axis=1)
    plan = np.zeros((n, 3))
    k = int(np.argmax(norms))
    if norms[k] > 0:
        plan[k] = -settings.drop_kms * slope[k] / norms[k]
    return plan


def _peaks(values: NDArray, used: NDArray, floor: float) -> NDArray[np.int64]:
    """Unused slots whose value is above ``floor`` and no lower than either neighbour's,
    largest first."""
    left = np.concatenate([[-np.inf], values[:-1]])
    right = np.concatenate([values[1:], [-np.inf]])
    k = np.flatnonzero(~used & (values > floor) & (values >= left) & (values >= right))
    return k[np.argsort(-values[k])]


def refine_plan(problem: RefineProblem, dv_start_kms: NDArray[np.float64],
                settings: RefineSettings = RefineSettings(), *,
                should_stop: Callable[[], bool] | None = None,
                guess_kms: NDArray[np.float64] | None = None) -> RefineResult:
    """Refine a plan ``(n_slots, 3)`` ECI km/s: least Σ|Δv| within the goal tolerance.

    Never worse than the start: the returned plan is the start unless a cheaper plan
    (or, when the start misses the tolerance or a bound, any plan within them, however
    dear: ``improved`` then means within them) verifies. A feasible start without burns
    that misses the tolerance starts from one burn where the fitness falls fastest
    (``steepest_burn``), with every slot free if that does not verify.
    ``guess_kms``: where the first solve starts (its burns' slots), when not the start.
    """
    t0 = time.monotonic()
    start = np.asarray(dv_start_kms, dtype=np.float64).reshape(problem.n_slots, 3).copy()
    first = start if guess_kms is None else \
        np.asarray(guess_kms, dtype=np.float64).reshape(problem.n_slots, 3)
    search = _Search(problem, start, settings, should_stop)
    # An idle plan that is feasible but misses the goal (late in a mission the GA's smallest
    # level overshoots a correction of a few m/s): one burn where the fitness falls fastest,
    # and every slot free only if that does not verify.
    idle_miss = (not np.any(start) and guess_kms is None and search.best_dv == math.inf
                 and problem.check(start)[1])
    if idle_miss:
        first = steepest_burn(problem, settings)
    slots = np.flatnonzero(np.linalg.norm(first, axis=1) > 0)
    if slots.size:
        with one_blas_thread():
            search.offer(search.drop_small(search.solve(slots, first[slots], main=True)))
            if idle_miss and search.best_dv == math.inf and not search.out_of_time():
                every = np.arange(problem.n_slots)
                search.offer(search.drop_small(search.solve(every, np.zeros((every.size, 3)),
                                                            main=True)))
            if settings.neighbour_moves and search.best_dv < math.inf:
                search.add_primer_burns()
                search.spread_burns()
                search.add_primer_burns()
    improved = search.best is not start
    fit, feasible, total = problem.check(search.best)
    if improved:
        msg = (f'refined: {search.start_dv * 1000:.1f} -> {total * 1000:.1f} m/s in '
               f'{search.iterations} SLSQP iterations')
    else:
        msg = f'kept the start plan ({search.iterations} SLSQP iterations found none cheaper)'
    if search.limited:
        msg += _LIMITED
    msg += modes_note(search.modes)
    return RefineResult(search.best.copy(), fit, feasible, total, search.start_dv, improved,
                        search.iterations, search.limited, msg, time.monotonic() - t0,
                        tuple(search.modes))


def refine_evaluated_plan(evaluator, genes, *, should_stop: Callable[[], bool] | None = None,
                          max_dv_kms: NDArray[np.float64] | None = None,
                          settings: RefineSettings = RefineSettings()) -> RefineResult:
    """Refine a GA plan (genes) on its ``PlanEvaluator``'s problem: the start is its ECI
    impulses (VNB resolved along the way).

    With the config's execution errors and a ``refine_margin`` (the room they may use), the
    least-Δv plan's burns at the last slots are bounded by
    ``orbit_planner.refine.uncorrected_burns.uncorrected_burn_caps_kms``, measured at that
    plan: when it breaks a cap, the problem is solved again with the
    caps, from the plan with those burns cut to them (``within_caps``), and, if nothing
    within the caps verifies from there, again from the GA's plan (cut the same way where it
    breaks a cap, as it is where it does not). The best plan within the caps is flown: a
    solve's, else the GA's plan if it is within them (the caps may make the flown plan
    dearer than the GA's). If no plan within the caps verifies, the least-Δv plan is flown
    and the message says so."""
    cfg = evaluator.config
    problem = RefineProblem.from_evaluator(evaluator, max_dv_kms)
    start = evaluator.impulses_kms(np.asarray(genes, dtype=np.int8).reshape(1, -1))[0]
    settings = replace(settings, tol_margin=max(settings.tol_margin, cfg.refine_margin))
    free = refine_plan(problem, start, settings, should_stop=should_stop)
    sigma = exec_error_sigma(cfg.exec_error_magnitude, cfg.exec_error_pointing_deg)
    if not (sigma > 0 and cfg.refine_margin > 0):
        return free                       # no errors to size for, or no room to size them in
    caps = uncorrected_burn_caps_kms(problem, free.dv_kms, sigma,
                                     cfg.refine_margin * problem.tol)
    mags = np.linalg.norm(free.dv_kms[problem.n_slots - caps.size:], axis=1)
    if np.all(mags <= caps) or (should_stop is not None and should_stop()):
        return free
    capped = _capped_problem(problem, caps)
    out, within, totals, capped_limited = _solve_within_caps(
        problem, capped, free, start, caps, settings, should_stop)
    return _capped_result(free, out, within, totals, capped_limited, caps)


def _capped_problem(problem: RefineProblem, caps: NDArray[np.float64]) -> RefineProblem:
    """A shallow copy of ``problem`` whose last ``caps.size`` slots' burns are bounded by
    ``caps`` (km/s) too; ``problem`` is unchanged."""
    capped = copy.copy(problem)
    capped.max_dv_kms = problem.max_dv_kms.copy()
    last = slice(problem.n_slots - caps.size, problem.n_slots)
    capped.max_dv_kms[last] = np.minimum(capped.max_dv_kms[last], caps)
    return capped


def _solve_within_caps(problem: RefineProblem, capped: RefineProblem, free: RefineResult,
                       start: NDArray[np.float64], caps: NDArray[np.float64],
                       settings: RefineSettings, should_stop: Callable[[], bool] | None):
    """``refine_evaluated_plan``'s capped solves: (the last solve's result, whether it is
    within the caps, the totals of every solve with the free one's (iterations, wall_s,
    limited, modes), whether a capped solve stopped at a limit)."""
    iterations, wall_s, capped_limited, modes = free.iterations, free.wall_s, False, free.modes
    # From the least-Δv plan with its excess moved (``within_caps``), else from the GA's
    # plan treated the same way: where the first guess failed in the campaign (the
    # least-Δv plan then flew to fitness 0.013), the second verified, at 1-16 % more Δv.
    # A guess of None solves from the GA's plan itself, which is tried once.
    from_start = False
    for plan in (free.dv_kms, start):
        guess = within_caps(problem, plan, caps)
        if guess is None:
            if from_start:                 # a horizon of the capped slots only: tried
                break
            from_start = True
        out = refine_plan(capped, start, settings, should_stop=should_stop, guess_kms=guess)
        iterations, wall_s = iterations + out.iterations, wall_s + out.wall_s
        modes = modes + out.modes
        capped_limited = capped_limited or out.limited
        within = out.improved or capped.meets(out.dv_kms, accept_tolerance(capped, settings))[0]
        if within or (should_stop is not None and should_stop()):
            break
    totals = dict(iterations=iterations, wall_s=wall_s,
                  limited=free.limited or capped_limited, modes=modes)
    return out, within, totals, capped_limited


def _capped_result(free: RefineResult, out: RefineResult, within: bool, totals: dict,
                   capped_limited: bool, caps: NDArray[np.float64]) -> RefineResult:
    """What ``refine_evaluated_plan`` returns after its capped solves: the last one's plan
    when it is within the caps, else the least-Δv plan ``free``; the message says which."""
    note = ('the last slots\' burns at most '
            f'{"/".join("-" if math.isinf(c) else f"{c * 1000:.0f}" for c in caps)} m/s for '
            f'their {FINAL_BURN_SIGMAS:g}-sigma execution errors')
    modes = totals['modes']
    stopped = (_LIMITED if totals['limited'] else '') + modes_note(modes)
    if within:
        what = (f'refined: {out.start_dv_kms * 1000:.1f} -> {out.dv_total_kms * 1000:.1f} m/s'
                if out.improved else f'kept the start plan ({out.dv_total_kms * 1000:.1f} m/s)')
        return replace(out, message=f'{what} in {totals["iterations"]} SLSQP iterations with '
                       f'{note} (least-Δv plan {free.dv_total_kms * 1000:.1f} m/s){stopped}',
                       **totals)
    cut = ' (a capped solve stopped at its limit)' if capped_limited else ''
    return replace(free, message=f'{free.message}; no plan with {note} verified{cut}: flying '
                   f'the least-Δv plan{modes_note(out_modes(modes, free.modes))}', **totals)


def check_refined_tail(evaluator, dv_kms: NDArray[np.float64], tol: float | None = None):
    """A refined plan's burns ``(n, 3)`` ECI km/s flown on ``evaluator``'s problem:
    (within ``tol`` (default the goal tolerance) and feasible, fitness, Σ|Δv| km/s,
    positions at its n slots)."""
    problem = RefineProblem.from_evaluator(evaluator)
    ok, fit, total = problem.meets(dv_kms, tol)
    return ok, fit, total, plan_positions_km(problem, dv_kms)[:-1]


def out_modes(modes: tuple, already: tuple) -> tuple:
    """The modes of ``modes`` after the first ``len(already)`` (those already named)."""
    return tuple(modes[len(already):])


def refine_values(ref: RefineResult | None) -> dict:
    """Diagnostics values of a refinement (empty without one): ``refine_slsqp_modes`` is
    every solve's SLSQP exit mode in order (``-`` for one the deadline stopped)."""
    if ref is None:
        return {}
    return {'refined': bool(ref.improved), 'refine_iterations': int(ref.iterations),
            'refine_limited': bool(ref.limited), 'refine_wall_s': float(ref.wall_s),
            'refine_start_dv_kms': float(ref.start_dv_kms),
            'refine_slsqp_modes': ','.join('-' if m is None else str(m) for m in ref.modes)}
