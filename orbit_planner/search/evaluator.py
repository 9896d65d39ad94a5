"""Plan evaluation: the GA's settings, its fitness/Δv/score of a batch of plans.

``PlanEvaluator`` predicts where a batch of plans ``(N, n_slots)`` leaves the
spacecraft (the onboard two-body model, compiled kernel when numba is there) and
scores them for the objective: ``paper`` (goal fitness alone) or ``fuel`` (reach
``goal_tolerance`` with the least Δv; lexicographic in the local search).
The operators are in ``orbit_planner.search.operators``, the local search in
``orbit_planner.search.local_search`` and the loop in ``orbit_planner.search.ga``.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from orbit_planner.flight import compiled
from orbit_planner.search import kernel as _kernel
from orbit_planner.flight.encoding import validate_genes
from orbit_sim.goals import Goal, dv_reference_from_elements, dv_reference_kms, fitness
from orbit_planner.search.phase_scoring import timeline_scores
from orbit_planner.types import Evaluation, GAConfig
from orbit_sim.goals import dv_reference_timeline_kms
from orbit_sim.dynamics import (
    R_EARTH_KM,
    Elements,
    elements_from_state,
    kepler_step_soa,
)
from orbit_sim.frames import vnb_basis

__all__ = ['N_GENE_VALUES', 'DIRECTIONS', 'INFEASIBLE', 'PlanEvaluator', 'lex_best',
           'lex_better']

#: Gene values of the paper's encoding (idle and six inertial directions).
N_GENE_VALUES = 7
#: Unit impulse direction per gene value of the paper's encoding, (7, 3).
DIRECTIONS = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1],
                       [-1, 0, 0], [0, -1, 0], [0, 0, -1]], dtype=np.float64)
#: Fitness of an infeasible plan: finite (sorting works) and above any feasible one.
INFEASIBLE = 1.0e6
_FEASIBLE_CAP = 0.5 * INFEASIBLE
#: Lexicographic score of a plan above the tolerance: this plus its fitness, so any plan
#: within the tolerance (score = its Δv in km/s, far below this) ranks first.
_LEX_OFFSET = 1.0e3
#: Two lexicographic scores this close (km/s) are the same Δv: sums of the same impulses
#: added in another order differ by rounding only (~1e-15 km/s), never by this much.
_LEX_SAME = 1e-9
#: A local-search move must gain at least this much score (fitness or km/s): smaller gains
#: are noise-level and cost a whole neighbourhood evaluation each.
_MIN_GAIN = 1e-4

Genes = NDArray[np.int8]


class PlanEvaluator:
    """Evaluates batches of plans from one initial state with the two-body model.

    The planner's onboard model is ``orbit_sim.dynamics`` (two-body). ``backend``
    is ``'numpy'`` (one batched Kepler call per slot), ``'numba'`` (the same
    equations fused into one compiled loop, ``orbit_planner.search.kernel``) or
    ``'auto'`` (numba when it is installed and not disabled). The evaluator's
    ``config`` is the one source of the plan and GA settings.
    """

    def __init__(self, r0_km, v0_kms, goal: Goal, config: GAConfig, *,
                 backend: str = 'auto', phases: Sequence[tuple[Goal, int]] = ()) -> None:
        if backend not in ('auto', 'numpy', 'numba'):
            raise ValueError(f"backend must be 'auto', 'numpy' or 'numba', not {backend!r}")
        if backend == 'numba' and not _kernel.AVAILABLE:
            raise ValueError('backend numba requested but numba is not available')
        self.backend = 'numba' if backend == 'auto' and _kernel.AVAILABLE else \
            ('numpy' if backend == 'auto' else backend)
        r0 = np.asarray(r0_km, dtype=np.float64).reshape(3)
        v0 = np.asarray(v0_kms, dtype=np.float64).reshape(3)
        if not (np.all(np.isfinite(r0)) and np.all(np.isfinite(v0))):
            raise ValueError('initial state must be finite')
        self.r0, self.v0 = r0, v0
        self.goal, self.config = goal, config
        self.encoding = config.encoding
        self.vnb = config.frame == 'vnb'
        self.rp_min_km = R_EARTH_KM + config.min_perigee_alt_km
        self._dv_table = self.encoding.table               # (n_values, 3) km/s, plan frame
        self._mags = self.encoding.magnitudes_kms           # (n_values,) km/s
        #: Flown after the last slot's impulse before scoring: a time-dependent goal is
        #: scored at the end of the horizon (its deadline), the others right after it (the
        #: same orbit in two-body motion, so today's results stay to the bit).
        self.end_coast_s = config.slot_s if goal.time_dependent else 0.0
        #: A timeline's phases before the end goal: (goal, deadline slot relative to slot 0,
        #: in 1..n_slots-1), scored at their deadline states (``orbit_planner.search.phase_scoring``).
        self.phases = _checked_phases(phases, config.n_slots)
        if not self.phases:
            ref = dv_reference_kms(goal, r0, v0, config.mu,
                                   time_s=config.n_slots * config.slot_s)
        else:
            ref = dv_reference_timeline_kms(
                [g for g, _ in self.phases] + [goal], r0, v0, config.mu,
                deadlines_s=[d * config.slot_s for _, d in self.phases]
                + [config.n_slots * config.slot_s])
        #: The textbook Δv of the goal (of a timeline: its changes in sequence), km/s.
        self.dv_ref_kms = ref
        #: Scale of the fuel penalty: the textbook Δv, or 1 km/s when that is 0 or undefined.
        self.dv_scale_kms = ref if np.isfinite(ref) and ref > 1e-3 else 1.0
        self._goal_arrays = compiled.goal_arrays(goal)
        self.evaluations = 0

    # ------------------------------------------------------------------ plans → Δv
    def check(self, genes, what: str = 'plan') -> Genes:
        """``genes`` as ``(M, n_slots)`` int8, or one clear ``ValueError``."""
        return validate_genes(genes, self.config.n_slots, self.config.n_values, what)

    def dv_used_kms(self, genes: Genes) -> NDArray[np.float64]:
        """Total |Δv| of each plan, ``(M,)`` km/s."""
        return self._mags[np.asarray(genes)].sum(axis=-1)

    def impulses_kms(self, genes: Genes) -> NDArray[np.float64]:
        """Inertial Δv vectors of plans, ``(M, n_slots, 3)`` km/s (the commands).

        In the VNB frame each impulse depends on the state at its slot, so the
        plan is flown with the onboard model to find it.
        """
        genes = self.check(genes)
        if not self.vnb:
            return self._dv_table[genes]
        if self.backend == 'numba' and genes.shape[0] == 1:
            return self._fly_one(genes[0])[2][None]
        return self._fly_numpy(genes)[2]

    def fly(self, plan: Genes):
        """One plan flown with the onboard model: positions ``(n_slots + 1, 3)`` km and
        velocities (km/s) at every slot boundary (row k before slot k's impulse), and the
        inertial Δv per slot ``(n_slots, 3)`` km/s (VNB impulses resolved on the way)."""
        return self._fly_one(self.check(plan)[0])

    def _fly_one(self, plan: Genes):
        """(states at every slot boundary, velocities, inertial Δv per slot) of one plan."""
        cfg = self.config
        if self.backend == 'numba':
            return compiled.fly_slots(self.r0, self.v0, self._dv_table, plan, cfg.slot_s, cfg.mu,
                                    vnb=self.vnb)
        dv = self.impulses_kms(plan[None])[0]
        r = np.empty((plan.size + 1, 3))
        v = np.empty((plan.size + 1, 3))
        r[0], v[0] = self.r0, self.v0
        for k in range(plan.size):
            r3, v3, _, _ = kepler_step_soa(r[k][:, None], (v[k] + dv[k])[:, None],
                                           cfg.slot_s, cfg.mu)
            r[k + 1], v[k + 1] = r3[:, 0], v3[:, 0]
        return r, v, dv

    # ------------------------------------------------------------------ evaluation
    def _fly_numpy(self, genes: Genes, end_coast_s: float | None = None):
        """Fly plans with numpy: final state after the last impulse, feasibility, Δv per slot."""
        m, n_slots = genes.shape
        cfg = self.config
        coast_s = self.end_coast_s if end_coast_s is None else end_coast_s
        dv = self._dv_table[genes.T]                       # (n_slots, M, 3), plan frame
        r = np.repeat(self.r0[None], m, axis=0)
        v = np.repeat(self.v0[None], m, axis=0)
        ok = np.ones(m, dtype=bool)
        dv_eci = np.empty((m, n_slots, 3))
        with np.errstate(all='ignore'):
            for k in range(n_slots):
                dk = dv[k]
                if self.vnb:
                    dk = np.einsum('mij,mi->mj', vnb_basis(r, v), dk)
                    dk[genes[:, k] == 0] = 0.0
                dv_eci[:, k] = dk
                v = v + dk
                if k == n_slots - 1 and not coast_s:
                    break
                step_s = cfg.slot_s if k < n_slots - 1 else coast_s
                r3, v3, a, e = kepler_step_soa(np.ascontiguousarray(r.T),
                                               np.ascontiguousarray(v.T), step_s, cfg.mu)
                r, v = r3.T, v3.T
                ok &= a * (1.0 - e) >= self.rp_min_km      # NaN (escape) → False
        return r, v, dv_eci, ok

    def evaluate_from(self, genes: Genes, start: NDArray[np.int64], r_km: NDArray[np.float64],
                      v_kms: NDArray[np.float64], prefix_ok: NDArray[np.bool_]) -> Evaluation:
        """Like ``evaluate`` for plans whose first ``start[j]`` genes are already flown.

        Row j continues from state ``r_km[j]``, ``v_kms[j]`` at slot ``start[j]``
        (before its impulse); ``prefix_ok[j]`` says whether the prefix was
        feasible. Used by the local search, where whole neighbourhoods share a
        prefix with the base plan. Falls back to ``evaluate`` on numpy.
        """
        if self.backend != 'numba' or self.phases:   # a timeline's phases fly from the start
            return self.evaluate(genes)
        genes = self.check(genes)
        cfg = self.config
        r, v, ok = _kernel.evaluate_plans(r_km, v_kms, self._dv_table, genes, cfg.slot_s, cfg.mu,
                                          self.rp_min_km, vnb=self.vnb, start=start,
                                          end_coast_s=self.end_coast_s)
        return self._finish(genes, r, v, ok & prefix_ok)

    def evaluate(self, genes: Genes) -> Evaluation:
        """Fitness, Δv and scores of each plan in ``(M, n_slots)``.

        Infeasible (fitness ``INFEASIBLE``): the orbit after some impulse has
        its perigee below ``min_perigee_alt_km`` or is not elliptic (escape),
        the state is not finite, or the plan needs more Δv than
        ``dv_budget_kms``. The final orbit's elements are taken right after
        the last impulse: in two-body motion they do not change over the last
        slot.
        """
        genes = self.check(genes)
        r, v, ok = self.fly_states(genes)
        out = self._finish(genes, r, v, ok)
        if self.phases:
            out = timeline_scores(self, genes, out, INFEASIBLE, _FEASIBLE_CAP, _LEX_OFFSET)
        return out

    def fly_states(self, genes: Genes, end_coast_s: float | None = None):
        """States where the plans are scored ``(M, 3)`` (``end_coast_s`` after the last slot's
        impulse; default the goal's, ``self.end_coast_s``) and the feasibility of the flight
        (perigees), for validated genes of any length (a timeline's phases fly the genes
        before their deadline)."""
        cfg = self.config
        coast_s = self.end_coast_s if end_coast_s is None else float(end_coast_s)
        if self.backend == 'numba':
            return _kernel.evaluate_plans(self.r0, self.v0, self._dv_table, genes,
                                          cfg.slot_s, cfg.mu, self.rp_min_km, vnb=self.vnb,
                                          end_coast_s=coast_s)
        r, v, _, ok = self._fly_numpy(genes, coast_s)
        return r, v, ok

    def _finish(self, genes: Genes, r: NDArray[np.float64], v: NDArray[np.float64],
                ok: NDArray[np.bool_]) -> Evaluation:
        """Scores of plans from their final states: ``_finish_numpy`` (the reference) or its
        compiled twin ``_kernel.score_plans``, by the evaluator's backend."""
        if self.backend != 'numba':
            return self._finish_numpy(genes, r, v, ok)
        cfg = self.config
        el, fit, ok, dv, score, lex = _kernel.score_plans(
            r, v, ok, genes, self._mags, cfg.mu, self.rp_min_km, cfg.dv_budget_kms,
            self._goal_arrays, fuel=cfg.objective == 'fuel', tol=cfg.goal_tolerance,
            fuel_weight=cfg.fuel_weight, dv_scale_kms=self.dv_scale_kms, infeasible=INFEASIBLE,
            cap=_FEASIBLE_CAP, lex_offset=_LEX_OFFSET)
        self.evaluations += r.shape[0]
        return Evaluation(fit, ok, Elements(*el.T), dv, score, lex)

    def _finish_numpy(self, genes: Genes, r: NDArray[np.float64], v: NDArray[np.float64],
                      ok: NDArray[np.bool_]) -> Evaluation:
        cfg = self.config
        dv = self.dv_used_kms(genes)
        with np.errstate(all='ignore'):
            el = self.elements(r, v)
            ok = ok & (el.e < 1.0) & (el.a_km * (1.0 - el.e) >= self.rp_min_km)
            ok &= dv <= cfg.dv_budget_kms * (1 + 1e-12)
            fit = np.minimum(fitness(self.goal, el), _FEASIBLE_CAP)
            ok &= np.isfinite(fit)
        self.evaluations += r.shape[0]
        fit = np.where(ok, fit, INFEASIBLE)
        to_go = None
        if cfg.objective == 'fuel':
            with np.errstate(all='ignore'):
                # The final state is the deadline's for a time-dependent goal: no time left.
                to_go = np.nan_to_num(dv_reference_from_elements(self.goal, el, cfg.mu,
                                                                 time_s=0.0),
                                      nan=0.0, posinf=0.0)
        score, lex = self.scores(fit, dv, to_go)
        # Over the budget: ranked among the infeasible by the excess, so that the search
        # is led back under it (a tank shorter than the paper's random plans need).
        excess = np.maximum(dv - cfg.dv_budget_kms, 0.0)
        score = np.where(ok, score, INFEASIBLE + excess)
        lex = np.where(ok, lex, INFEASIBLE + excess)
        return Evaluation(fit, ok, el, dv, score, lex)

    def elements(self, r_km: NDArray[np.float64], v_kms: NDArray[np.float64]) -> Elements:
        """Elements of ``(M, 3)`` states, with the evaluator's backend (numpy is the reference)."""
        if self.backend == 'numba':
            return _kernel.elements_from_state(r_km, v_kms, self.config.mu)
        return elements_from_state(r_km, v_kms, self.config.mu)

    def scores(self, fit: NDArray[np.float64], dv_kms: NDArray[np.float64],
               dv_to_go_kms: NDArray[np.float64] | None = None):
        """(evolution score, lexicographic score) for goal fitness and Δv arrays.

        Fuel evolution score: max(fitness, tolerance) + ``fuel_weight`` · (Δv used
        + textbook Δv still to go from the final orbit) / Δv_ref.
        """
        cfg = self.config
        if cfg.objective == 'paper':
            return fit, fit
        infeasible = fit >= INFEASIBLE
        tol = cfg.goal_tolerance
        cost = dv_kms if dv_to_go_kms is None else dv_kms + dv_to_go_kms
        score = np.maximum(fit, tol) + cfg.fuel_weight * cost / self.dv_scale_kms
        # Within the tolerance: Δv. Ties (the same Δv) go towards the goal in a second key,
        # the fitness (``lex_best``, ``lex_better``): a sum could let fitness buy Δv.
        lex = np.where(fit <= tol, dv_kms, _LEX_OFFSET + fit)
        return np.where(infeasible, INFEASIBLE, score), np.where(infeasible, INFEASIBLE, lex)

    def trajectory(self, plan: Genes) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Predicted states at every slot boundary, ``(n_slots + 1, 3)`` km and km/s.

        Row k is the state at slot k's time, before its impulse; the last row
        is the state one slot after the last impulse.
        """
        r, v, _ = self._fly_one(self.check(plan)[0])
        return r, v

    def prefix_states(self, plan: Genes):
        """States at each slot (before its impulse) along ``plan``, and prefix feasibility.

        Row k: the state at slot k's time and whether every orbit up to then kept
        its perigee above the minimum.
        """
        r, v = self.trajectory(plan)
        with np.errstate(all='ignore'):
            el = self.elements(r, v)
            good = (el.e < 1.0) & (el.a_km * (1.0 - el.e) >= self.rp_min_km)
        # The orbit in force during slot k-1 → k is the one seen at row k.
        ok = np.concatenate([[True], np.logical_and.accumulate(good[1:])])
        return r, v, ok




def _checked_phases(phases, n_slots: int) -> tuple[tuple[Goal, int], ...]:
    """``phases`` as a tuple of (goal, deadline slot), each deadline in 1..n_slots-1 and
    increasing (ValueError, one sentence)."""
    out = tuple((g, int(d)) for g, d in phases)
    deadlines = [d for _, d in out]
    if any(not 1 <= d < n_slots for d in deadlines) or deadlines != sorted(set(deadlines)):
        raise ValueError(f'phase deadlines must increase within 1..{n_slots - 1}, not '
                         f'{deadlines}')
    return out


def lex_best(lex: NDArray[np.float64], fit: NDArray[np.float64]) -> int:
    """Index of the first plan in the exact lexicographic order: ``lex``, then the fitness.

    ``lex`` is the infeasible excess, the fitness above the tolerance or the Δv
    (``PlanEvaluator.scores``); among plans of the same ``lex`` (within ``_LEX_SAME``,
    rounding) the one nearest the goal wins. The fitness never outweighs any Δv.
    """
    lex, fit = np.asarray(lex), np.asarray(fit)
    tied = lex <= lex.min() + _LEX_SAME
    return int(np.argmin(np.where(tied, fit, np.inf)))


def lex_better(lex: float, fit: float, base_lex: float, base_fit: float, *,
               min_gain: float = 0.0) -> bool:
    """Whether (``lex``, ``fit``) comes before (``base_lex``, ``base_fit``) lexicographically.

    Better: ``lex`` lower by more than ``min_gain``; or ``lex`` not higher (within
    rounding, ``_LEX_SAME``) and the fitness lower by more than ``min_gain``. So a
    plan that needs more Δv is never better, however much nearer the goal it ends.
    """
    if lex < base_lex - max(min_gain, _LEX_SAME):
        return True
    return lex <= base_lex + _LEX_SAME and fit < base_fit - min_gain
