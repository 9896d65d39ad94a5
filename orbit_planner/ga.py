"""The paper's genetic algorithm for impulse strings, batched in pure numpy.

A plan is ``n_slots`` genes (int8). With the paper's encoding a gene is 0 idle
or 1..6, an impulse of 0.2 km/s along +x, +y, +z, −x, −y, −z of the inertial
frame; ``orbit_planner.encoding`` generalises that to several impulse levels
and to the local VNB frame. Slot k's impulse is applied at t0 + k·slot_s, then
the state is propagated one slot.

Two objectives: ``paper`` minimises the goal fitness alone; ``fuel`` reaches
``goal_tolerance`` with the least Δv. For ``fuel`` the evolution minimises
max(fitness, tolerance) + ``fuel_weight``·Δv/Δv_ref (a penalty that keeps the
search on the goal while it trades Δv), and the final local search is
lexicographic: first the fitness down to the tolerance, then Δv down while the
fitness stays within it (Deb's feasibility rule with the tolerance as the
constraint).

The loop reads as the paper describes it (section "Basic Algorithm"):
select (linear ranking) → mate (agreeing genes kept, others drawn at random)
→ mutate → evaluate, with elitism, two populations that interbreed every
``interbreed_every`` generations, and a seeded immigrant population on
stagnation. Every random draw comes from the ``numpy.random.Generator`` passed
in: the same seed gives the same plan, bit for bit (unless a deadline or stop
flag ends the run early).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, NamedTuple, Sequence

import numpy as np
from numpy.typing import NDArray

from orbit_planner import _kernel
from orbit_planner.encoding import PlanEncoding, validate_genes
from orbit_planner.goals import (Goal, dv_reference_from_elements, dv_reference_kms, fitness,
                                 goal_terms)
from orbit_sim.dynamics import (MU_EARTH_KM3_S2, R_EARTH_KM, Elements, elements_from_state,
                                kepler_step_soa)
from orbit_sim.frames import vnb_basis

__all__ = ['N_GENE_VALUES', 'DIRECTIONS', 'INFEASIBLE', 'OBJECTIVES', 'GAConfig',
           'PlanEvaluator', 'Evaluation', 'GAResult', 'Generation', 'rank_probabilities',
           'select_parents', 'mate', 'immigrants', 'random_genes', 'random_population', 'run_ga', 'plan_report',
           'window_neighbours', 'transfer_neighbours', 'transfer_count', 'polish']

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
_LEX_TIE = 1.0
#: A local-search move must gain at least this much score (fitness or km/s): smaller gains
#: are noise-level and cost a whole neighbourhood evaluation each.
_MIN_GAIN = 1e-4
OBJECTIVES = ('paper', 'fuel')

Genes = NDArray[np.int8]


@dataclass(frozen=True)
class GAConfig:
    """GA and plan settings; defaults are the paper's values or documented choices."""

    n_slots: int = 30                 # the paper: thirty impulses
    slot_s: float = 1200.0            # the paper: one every 20 minutes
    frame: str = 'eci'                # 'eci' (the paper) or 'vnb' (local orbital frame)
    dv_levels_kms: tuple[float, ...] = (0.2,)   # impulse sizes (the paper: one, see README)
    directions: str = 'axes'          # 'axes' (±1, ±2, ±3: the paper) or 'diagonal' (+12)
    objective: str = 'paper'          # 'paper' (goal fitness) or 'fuel' (tolerance, least Δv)
    goal_tolerance: float = 0.01      # fuel: the fitness a plan must reach
    fuel_weight: float = 0.01         # fuel: evolution penalty per Δv_ref of Δv
    idle_prob: float | None = None    # P(idle) of a random gene; None: uniform (the paper)
    dv_budget_kms: float = math.inf   # Δv the propellant on board can give (rocket equation)
    pop_size: int = 100               # per population (two populations)
    generations: int = 200            # the paper: 200 generations
    elite: int = 20                   # best plans kept unchanged per population (see README)
    mutation_rate: float = 0.02       # per gene, even where the parents agree
    interbreed_every: int = 5         # the paper: every five generations
    stagnation_generations: int = 12  # no improvement this long in both → immigrants
    stagnation_tol: float = 1e-6      # an improvement smaller than this is none
    immigrant_keep_prob: float = 0.8  # immigrant genes copied from the best plan
    polish_rounds: int = 20           # final window local search (0 = the paper's GA)
    polish_width: int = 0             # widest window of the local search (0: ~700 plans)
    restarts: int = 1                 # independent evolutions + polish; the best one wins
    transfer_tries: int = 4           # fuel polish: samples of transfer moves in a row that
                                      # may bring nothing before it stops
    min_perigee_alt_km: float = 200.0
    mu: float = MU_EARTH_KM3_S2

    def __post_init__(self) -> None:
        object.__setattr__(self, 'dv_levels_kms', tuple(float(x) for x in self.dv_levels_kms))
        checks = [
            (self.n_slots >= 1, 'n_slots must be >= 1'),
            (self.slot_s > 0, 'slot_s must be > 0'),
            (self.objective in OBJECTIVES,
             f'objective must be one of {", ".join(OBJECTIVES)}, not {self.objective!r}'),
            (np.isfinite(self.goal_tolerance) and self.goal_tolerance > 0,
             f'goal_tolerance must be finite and > 0, got {self.goal_tolerance}'),
            (np.isfinite(self.fuel_weight) and self.fuel_weight >= 0,
             f'fuel_weight must be finite and >= 0, got {self.fuel_weight}'),
            (not np.isnan(self.dv_budget_kms) and self.dv_budget_kms >= 0,
             f'dv_budget_kms must be >= 0, got {self.dv_budget_kms}'),
            (self.idle_prob is None or 0.0 <= self.idle_prob < 1.0,
             f'idle_prob must be in [0, 1) or None, got {self.idle_prob}'),
            (self.pop_size >= 4, 'pop_size must be >= 4'),
            (self.generations >= 0, 'generations must be >= 0'),
            (0 <= self.elite < self.pop_size, 'elite must be in [0, pop_size)'),
            (0.0 <= self.mutation_rate <= 1.0, 'mutation_rate must be in [0, 1]'),
            (self.interbreed_every >= 1, 'interbreed_every must be >= 1'),
            (self.stagnation_generations >= 1, 'stagnation_generations must be >= 1'),
            (0.0 <= self.immigrant_keep_prob <= 1.0, 'immigrant_keep_prob must be in [0, 1]'),
            (self.polish_rounds >= 0, 'polish_rounds must be >= 0'),
            (self.polish_width >= 0, 'polish_width must be >= 0'),
            (self.restarts >= 1, 'restarts must be >= 1'),
            (self.transfer_tries >= 1, 'transfer_tries must be >= 1'),
            (self.min_perigee_alt_km > -R_EARTH_KM, 'min_perigee_alt_km is below the centre'),
        ]
        for ok, msg in checks:
            if not ok:
                raise ValueError(msg)
        self.encoding  # validates frame and levels  # noqa: B018

    @property
    def encoding(self) -> PlanEncoding:
        return PlanEncoding(self.frame, self.dv_levels_kms, self.directions)

    @property
    def n_values(self) -> int:
        return self.encoding.n_values


class Evaluation(NamedTuple):
    """A batch of plans, ``(M,)`` each: goal fitness (``INFEASIBLE`` when infeasible),
    feasibility, total Δv (km/s), the score the evolution ranks by, the lexicographic
    score of the final search, and the elements of each final orbit."""

    fitness: NDArray[np.float64]
    feasible: NDArray[np.bool_]
    elements: Elements
    dv_kms: NDArray[np.float64]
    score: NDArray[np.float64]
    lex: NDArray[np.float64]


class PlanEvaluator:
    """Evaluates batches of plans from one initial state with the two-body model.

    The planner's onboard model is ``orbit_sim.dynamics`` (two-body). ``backend``
    is ``'numpy'`` (one batched Kepler call per slot), ``'numba'`` (the same
    equations fused into one compiled loop, ``orbit_planner._kernel``) or
    ``'auto'`` (numba when it is installed and not disabled). The evaluator's
    ``config`` is the one source of the plan and GA settings.
    """

    def __init__(self, r0_km, v0_kms, goal: Goal, config: GAConfig, *,
                 backend: str = 'auto') -> None:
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
        ref = dv_reference_kms(goal, r0, v0, config.mu)
        #: Scale of the fuel penalty: the textbook Δv, or 1 km/s when that is 0 or undefined.
        self.dv_scale_kms = ref if np.isfinite(ref) and ref > 1e-3 else 1.0
        self._goal_arrays = _kernel.goal_arrays(goal)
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
            return _kernel.fly_plan(self.r0, self.v0, self._dv_table, plan, cfg.slot_s, cfg.mu,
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
    def _fly_numpy(self, genes: Genes):
        """Fly plans with numpy: final state after the last impulse, feasibility, Δv per slot."""
        m, n_slots = genes.shape
        cfg = self.config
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
                if k == n_slots - 1:
                    break
                r3, v3, a, e = kepler_step_soa(np.ascontiguousarray(r.T),
                                               np.ascontiguousarray(v.T), cfg.slot_s, cfg.mu)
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
        if self.backend != 'numba':
            return self.evaluate(genes)
        genes = self.check(genes)
        cfg = self.config
        r, v, ok = _kernel.evaluate_plans(r_km, v_kms, self._dv_table, genes, cfg.slot_s, cfg.mu,
                                          self.rp_min_km, vnb=self.vnb, start=start)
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
        cfg = self.config
        if self.backend == 'numba':
            r, v, ok = _kernel.evaluate_plans(self.r0, self.v0, self._dv_table, genes,
                                              cfg.slot_s, cfg.mu, self.rp_min_km, vnb=self.vnb)
        else:
            r, v, _, ok = self._fly_numpy(genes)
        return self._finish(genes, r, v, ok)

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
            cap=_FEASIBLE_CAP, lex_offset=_LEX_OFFSET, lex_tie=_LEX_TIE)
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
                to_go = np.nan_to_num(dv_reference_from_elements(self.goal, el, cfg.mu),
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
        # Within the tolerance: Δv, ties broken towards the goal (km/s per unit of fitness,
        # far below one Δv level, so it never buys Δv).
        lex = np.where(fit <= tol, dv_kms + _LEX_TIE * fit, _LEX_OFFSET + fit)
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


# --------------------------------------------------------------------------- operators

def random_genes(shape, rng: np.random.Generator, n_values: int = N_GENE_VALUES,
                 idle_prob: float | None = None) -> Genes:
    """Random genes: uniform over all values (the paper), or idle with ``idle_prob``
    and otherwise uniform over the impulses (sparse plans for the fuel objective)."""
    if idle_prob is None:
        return rng.integers(0, n_values, size=shape, dtype=np.int8)
    out = np.zeros(shape, dtype=np.int8)
    burn = rng.random(shape) >= idle_prob
    out[burn] = rng.integers(1, n_values, size=int(burn.sum()), dtype=np.int8)
    return out


def _redraw(genes: Genes, where: NDArray[np.bool_], rng: np.random.Generator, n_values: int,
            idle_prob: float | None) -> Genes:
    """``genes`` with the entries under ``where`` replaced by random genes (a new array)."""
    if idle_prob is None:
        return np.where(where, rng.integers(0, n_values, size=genes.shape, dtype=np.int8),
                        genes)
    out = genes.copy()
    out[where] = random_genes(int(where.sum()), rng, n_values, idle_prob)
    return out


def random_population(n: int, n_slots: int, rng: np.random.Generator,
                      n_values: int = N_GENE_VALUES, idle_prob: float | None = None) -> Genes:
    """Random plans, ``(n, n_slots)`` int8 in 0..n_values-1 (see ``random_genes``)."""
    return random_genes((n, n_slots), rng, n_values, idle_prob)


def rank_probabilities(fitness_values: NDArray[np.float64]) -> NDArray[np.float64]:
    """Linear-ranking mating probabilities: the best plan n times as likely as the worst.

    Ranking (not fitness-proportional) because the fitness spans 1e-3 to the
    1e6 infeasibility penalty: proportional weights would be meaningless there.
    Ties keep index order (stable sort), so the result is deterministic.
    """
    n = fitness_values.shape[0]
    order = np.argsort(fitness_values, kind='stable')
    weights = np.empty(n)
    weights[order] = np.arange(n, 0, -1, dtype=np.float64)
    return weights / weights.sum()


def select_parents(prob_mothers: NDArray[np.float64], prob_fathers: NDArray[np.float64],
                   n_children: int, rng: np.random.Generator) -> tuple[NDArray, NDArray]:
    """Indices of mothers and fathers, drawn by their ranking probabilities.

    The probabilities are not checked (non-negative, summing to 1): they come from
    ``rank_probabilities``, valid by construction.
    """
    return _draw(prob_mothers, n_children, rng), _draw(prob_fathers, n_children, rng)


def _draw(prob: NDArray[np.float64], n: int, rng: np.random.Generator) -> NDArray[np.int64]:
    """``rng.choice(prob.size, n, p=prob)`` by the inverse CDF as numpy's ``choice`` draws it
    (the same numbers from the same stream), without its checks of ``p`` (a third of the cost)."""
    cdf = prob.cumsum()
    cdf /= cdf[-1]
    return cdf.searchsorted(rng.random(n), side='right')


def mate(mothers: Genes, fathers: Genes, mutation_rate: float, rng: np.random.Generator,
         n_values: int = N_GENE_VALUES, idle_prob: float | None = None) -> Genes:
    """The paper's mating rule, returning new children ``(M, n_slots)``.

    Where the parents agree the child keeps the gene; where they differ it gets
    a random gene (any of the ``n_values``); then every gene is redrawn at
    random with probability ``mutation_rate``, even where the parents agreed.
    """
    shape = mothers.shape
    child = _redraw(mothers, mothers != fathers, rng, n_values, idle_prob)
    mutate = rng.random(shape) < mutation_rate
    return _redraw(child, mutate, rng, n_values, idle_prob)


def immigrants(parent: Genes, n: int, keep_prob: float, rng: np.random.Generator,
               n_values: int = N_GENE_VALUES, idle_prob: float | None = None) -> Genes:
    """A seeded population around one plan: each gene kept with ``keep_prob``, else random."""
    parent = np.asarray(parent, dtype=np.int8).reshape(1, -1)
    keep = rng.random((n, parent.shape[1])) < keep_prob
    return _redraw(np.repeat(parent, n, axis=0), ~keep, rng, n_values, idle_prob)


def window_neighbours(plan: Genes, width: int, *, n_values: int = N_GENE_VALUES,
                      with_start: bool = False):
    """Every plan equal to ``plan`` outside one window of ``width`` consecutive slots.

    All n_values**width assignments of every window, except the plan itself:
    ``((n_slots − width + 1)·(n_values**width − 1), n_slots)``. Width 1 is the
    single-gene neighbourhood. With ``with_start``, also each row's first changed slot.
    """
    plan = np.asarray(plan, dtype=np.int8).reshape(-1)
    n_slots = plan.size
    width = min(width, n_slots)
    combos = np.indices((n_values,) * width, dtype=np.int8).reshape(width, -1).T
    blocks = []
    for start in range(n_slots - width + 1):
        block = np.repeat(plan[None, :], combos.shape[0], axis=0)
        block[:, start:start + width] = combos
        same = np.all(combos == plan[start:start + width], axis=1)
        blocks.append(block[~same])
    out = np.concatenate(blocks)
    if with_start:
        per = combos.shape[0] - 1
        return out, np.repeat(np.arange(n_slots - width + 1), per)
    return out


def _transfer_blocks(plan: Genes, encoding: PlanEncoding):
    """(slots of the burns, rows per burn) of ``transfer_neighbours``' neighbourhood."""
    burns = np.flatnonzero(plan)
    per_cheaper = (plan.size - 1) * (encoding.n_values - 1)
    return burns, (1 + encoding.level(plan[burns])) * per_cheaper


def transfer_count(plan: Genes, encoding: PlanEncoding) -> int:
    """The number of rows of ``transfer_neighbours(plan, encoding)``."""
    plan = np.asarray(plan, dtype=np.int8).reshape(-1)
    return int(_transfer_blocks(plan, encoding)[1].sum())


def transfer_neighbours(plan: Genes, encoding: PlanEncoding, *, with_start: bool = False,
                        pick: NDArray[np.int64] | None = None):
    """Plans that make one burn cheaper and change one other slot to any value.

    For every burn at slot i, each cheaper gene there (idle, or a lower level in
    the same direction) combined with every value at every other slot j: the
    moves that shift Δv between two slots far apart, which window moves cannot
    make. ``(M, n_slots)``, ordered by burn, cheaper gene, j, then value (the
    value j already has is left out); with ``with_start`` also each row's first
    changed slot. ``pick``: indices into that order (of ``transfer_count``
    rows): only those rows are built (a sample costs what it holds).
    """
    plan = np.asarray(plan, dtype=np.int8).reshape(-1)
    n_slots, n_values = plan.size, encoding.n_values
    burns, sizes = _transfer_blocks(plan, encoding)
    total = int(sizes.sum())
    idx = np.arange(total) if pick is None else np.asarray(pick, dtype=np.int64).reshape(-1)
    if idx.size and (idx.min() < 0 or idx.max() >= total):
        raise ValueError(f'pick must index the {total} transfer moves of this plan, got '
                         f'{int(idx.min())}..{int(idx.max())}')
    # Decode each index: burn b, then (cheaper gene, other slot, value) in row-major order.
    ends = np.cumsum(sizes)
    b = np.searchsorted(ends, idx, side='right')
    local = idx - (ends[b] - sizes[b]) if idx.size else idx
    per_j = n_values - 1
    ci, rem = np.divmod(local, (n_slots - 1) * per_j)
    ji, vi = np.divmod(rem, per_j)
    i = burns[b]
    j = ji + (ji >= i)                                  # the other slots skip i
    val = vi + (vi >= plan[j])                          # the values skip j's own
    cheaper = np.where(ci == 0, 0, 1 + encoding.n_dir * (ci - 1) + encoding.direction(plan[i]))
    rows = np.repeat(plan[None, :], idx.size, axis=0)
    at = np.arange(idx.size)
    rows[at, i] = cheaper
    rows[at, j] = val
    return (rows, np.minimum(i, j)) if with_start else rows


def _max_window(n_values: int, max_batch: int = 700) -> int:
    """The widest window whose neighbourhood (n_values**width) stays within ``max_batch``."""
    width = 1
    while n_values ** (width + 1) <= max_batch:
        width += 1
    return width


def polish(evaluator: PlanEvaluator, plan: Genes, plan_score: float, rounds: int, *,
           max_width: int | None = None, should_stop: Callable[[], bool] | None = None,
           rng: np.random.Generator | None = None, transfer_sample: int = 3000,
           transfer_tries: int | None = None) -> tuple[Genes, float, int]:
    """Greedy best-improvement local search on the lexicographic score.

    A round evaluates a neighbourhood as one batch and moves to its best plan
    if that is better. It starts with single-gene changes and widens the
    window (up to ``max_width``, by default as wide as ~700 plans per window
    allow) only when the narrower one is exhausted, returning to width 1 after
    every improvement. With the ``fuel`` objective the last neighbourhood is
    ``transfer_neighbours``, too large to evaluate whole: each round takes a
    random ``transfer_sample`` of it (from ``rng``), and the search ends after
    ``transfer_tries`` (default ``config.transfer_tries``) samples in a row bring nothing. For ``paper`` the score
    is the goal fitness; for ``fuel`` it is lexicographic (tolerance first,
    then Δv). Deterministic for a given ``rng``. Returns the plan, its score
    and the number of improving rounds.
    """
    cfg = evaluator.config
    transfer_tries = transfer_tries or cfg.transfer_tries
    best, best_score = np.asarray(plan, dtype=np.int8).copy(), float(plan_score)
    width_max = max_width or cfg.polish_width or _max_window(cfg.n_values)
    steps: list = [('window', w) for w in range(1, width_max + 1)]
    if cfg.objective == 'fuel':
        steps.append(('transfer', 0))
        rng = rng if rng is not None else np.random.default_rng(0)
    improved, step, failed_samples = 0, 0, 0
    for _ in range(rounds):
        if should_stop is not None and should_stop():
            break
        kind, width = steps[step]
        if kind == 'window':
            neigh, start = window_neighbours(best, width, n_values=cfg.n_values, with_start=True)
        else:
            n_all, pick = transfer_count(best, evaluator.encoding), None
            if n_all > transfer_sample:
                pick = np.sort(rng.choice(n_all, transfer_sample, replace=False))
            neigh, start = transfer_neighbours(best, evaluator.encoding, with_start=True,
                                               pick=pick)
        if neigh.shape[0] == 0:
            score = np.empty(0)
        else:
            r_traj, v_traj, ok_traj = evaluator.prefix_states(best)
            score = evaluator.evaluate_from(neigh, start, r_traj[start], v_traj[start],
                                            ok_traj[start]).lex
        j = int(np.argmin(score)) if score.size else -1
        if j >= 0 and score[j] < best_score - _MIN_GAIN:
            best, best_score = neigh[j].copy(), float(score[j])
            improved += 1
            step, failed_samples = 0, 0
        elif step < len(steps) - 1:
            step += 1
        elif kind == 'transfer' and failed_samples + 1 < transfer_tries:
            failed_samples += 1
        else:
            break
    return best, best_score, improved


# --------------------------------------------------------------------------- the loop

class Generation(NamedTuple):
    """What the generation callback and the logbook see after each generation.

    ``best_fitness`` is the goal fitness of the best plan by the evolution's
    score (for ``paper`` the two are the same).
    """

    generation: int
    best_fitness: float
    best_plan: Genes
    evaluations: int
    population_best: tuple[float, float]
    immigrants: bool
    interbred: bool
    best_score: float = math.nan
    best_dv_kms: float = math.nan


@dataclass
class GAResult:
    """Outcome of ``run_ga``: the best plan and a logbook of every generation."""

    plan: Genes
    fitness: float
    feasible: bool
    generations: int
    evaluations: int
    wall_s: float
    stopped_early: bool
    logbook: list[Generation] = field(default_factory=list)
    dv_kms: float = math.nan
    score: float = math.nan
    polish_improvements: int = 0
    immigrant_generations: int = 0
    interbreed_generations: int = 0


def _should_stop(should_stop, deadline) -> bool:
    return (should_stop is not None and should_stop()) or \
        (deadline is not None and time.monotonic() > deadline)


class _Populations:
    """The two populations of one evolution and what is known of each plan."""

    def __init__(self, evaluator: PlanEvaluator, pops: list[Genes]) -> None:
        n = pops[0].shape[0]
        ev = evaluator.evaluate(np.concatenate(pops))
        self.pops = pops
        self.cols = {k: [getattr(ev, k)[:n], getattr(ev, k)[n:]]
                     for k in ('score', 'fitness', 'dv_kms', 'lex')}

    def best(self, p: int, key: str = 'score') -> int:
        return int(np.argmin(self.cols[key][p]))

    def best_overall(self) -> tuple[int, int]:
        """(population, index) of the best plan by the evolution score."""
        s = self.cols['score']
        p = 0 if s[0].min() <= s[1].min() else 1
        return p, self.best(p)

    def breed(self, cfg: GAConfig, rng: np.random.Generator, *, interbreed: bool,
              use_immigrants: bool) -> list[Genes]:
        """Select (linear ranking) and mate; population 1 mates immigrants when asked."""
        n, n_values, idle = cfg.pop_size, cfg.n_values, cfg.idle_prob
        probs = [rank_probabilities(self.cols['score'][0]),
                 rank_probabilities(self.cols['score'][1])]
        children = []
        for p in (0, 1):
            other = 1 - p if interbreed else p
            fathers_pop, fathers_prob = self.pops[other], probs[other]
            if use_immigrants and p == 1:
                # Immigrants around population 0's best mate with population 1.
                best0 = self.pops[0][self.best(0)]
                fathers_pop = immigrants(best0, n, cfg.immigrant_keep_prob, rng, n_values, idle)
                fathers_prob = np.full(n, 1.0 / n)
            mi, fi = select_parents(probs[p], fathers_prob, n - cfg.elite, rng)
            children.append(mate(self.pops[p][mi], fathers_pop[fi], cfg.mutation_rate, rng,
                                 n_values, idle))
        return children

    def survive(self, evaluator: PlanEvaluator, children: list[Genes]) -> None:
        """Evaluate the children; each population keeps its elite and its children."""
        n_elite, n_children = evaluator.config.elite, children[0].shape[0]
        ev = evaluator.evaluate(np.concatenate(children))
        for p in (0, 1):
            elite_idx = np.argsort(self.cols['score'][p], kind='stable')[:n_elite]
            part = slice(p * n_children, (p + 1) * n_children)
            self.pops[p] = np.concatenate([self.pops[p][elite_idx], children[p]])
            for key, col in self.cols.items():
                col[p] = np.concatenate([col[p][elite_idx], getattr(ev, key)[part]])


@dataclass
class _Evolution:
    """What one evolution hands to the final search."""

    plan: Genes
    lex: float
    generations: int
    stopped: bool
    immigrant_generations: int
    interbreed_generations: int


def _evolve(evaluator: PlanEvaluator, rng: np.random.Generator, seeds, logbook: list,
            callback, stop: Callable[[], bool], gen_offset: int = 0) -> _Evolution:
    """The paper's loop: select → mate → mutate → evaluate, generation after generation."""
    cfg = evaluator.config
    n, n_slots = cfg.pop_size, cfg.n_slots
    pops = [random_population(n, n_slots, rng, cfg.n_values, cfg.idle_prob),
            random_population(n, n_slots, rng, cfg.n_values, cfg.idle_prob)]
    for j, seed in enumerate(seeds):
        plan = evaluator.check(np.asarray(seed).reshape(1, -1), f'seed plan {j}')[0]
        pops[0][j % n], pops[1][j % n] = plan, plan
    state = _Populations(evaluator, pops)
    best_history = min(c.min() for c in state.cols['score'])
    stagnant = n_immigrant = n_interbred = gen = 0
    stopped = False
    for gen in range(1, cfg.generations + 1):
        if stop():
            stopped, gen = True, gen - 1
            break
        interbreed = gen % cfg.interbreed_every == 0
        use_immigrants = stagnant >= cfg.stagnation_generations
        children = state.breed(cfg, rng, interbreed=interbreed, use_immigrants=use_immigrants)
        n_immigrant += use_immigrants
        n_interbred += interbreed
        if use_immigrants:
            stagnant = 0
        state.survive(evaluator, children)
        best_now = min(c.min() for c in state.cols['score'])
        if best_now < best_history - cfg.stagnation_tol:
            best_history, stagnant = best_now, 0
        else:
            stagnant += 1
        bp, bi = state.best_overall()
        record = Generation(gen_offset + gen, float(state.cols['fitness'][bp][bi]),
                            state.pops[bp][bi].copy(), evaluator.evaluations,
                            (float(state.cols['score'][0].min()),
                             float(state.cols['score'][1].min())),
                            use_immigrants, interbreed, float(state.cols['score'][bp][bi]),
                            float(state.cols['dv_kms'][bp][bi]))
        logbook.append(record)
        if callback is not None:
            callback(record)
    # The final choice uses the lexicographic score (= the fitness for the paper).
    final = np.concatenate(state.pops)
    lex = np.concatenate(state.cols['lex'])
    best = int(np.argmin(lex))
    return _Evolution(final[best].copy(), float(lex[best]), gen, stopped, n_immigrant,
                      n_interbred)


def run_ga(evaluator: PlanEvaluator, rng: np.random.Generator, *,
           seeds: Sequence[Sequence[int]] = (),
           callback: Callable[[Generation], None] | None = None,
           should_stop: Callable[[], bool] | None = None,
           deadline: float | None = None) -> GAResult:
    """Evolve plans for ``evaluator``'s start and goal, polish the best; returns it.

    The settings are ``evaluator.config`` (one source). ``seeds``: warm-start
    plans (length n_slots), each placed in both populations. ``callback`` is
    called after every generation. With ``restarts`` > 1 the evolution and its
    polish run that many times from fresh random populations (the seeds in
    each) and the best plan by the lexicographic score wins. The run ends after
    the generations or earlier when ``should_stop()`` is true or
    ``time.monotonic()`` passes ``deadline``: it is anytime, always returning
    the best plan so far.
    """
    cfg = evaluator.config
    t_start = time.perf_counter()
    logbook: list[Generation] = []

    def stop() -> bool:
        return _should_stop(should_stop, deadline)

    best: tuple[float, Genes] | None = None
    gens = improvements = n_immigrant = n_interbred = 0
    stopped = False
    for _ in range(cfg.restarts):
        evo = _evolve(evaluator, rng, seeds, logbook, callback, stop, gens)
        gens += evo.generations
        n_immigrant += evo.immigrant_generations
        n_interbred += evo.interbreed_generations
        plan, lex = evo.plan, evo.lex
        if cfg.polish_rounds:
            plan, lex, k = polish(evaluator, plan, lex, cfg.polish_rounds, should_stop=stop,
                                  rng=rng)
            improvements += k
        if best is None or lex < best[0]:
            best = (lex, plan)
        stopped = evo.stopped or stop()
        if stopped:
            break
    best_plan = best[1]
    out = evaluator.evaluate(best_plan[None])
    return GAResult(best_plan, float(out.fitness[0]), bool(out.feasible[0]), gens,
                    evaluator.evaluations, time.perf_counter() - t_start, stopped, logbook,
                    float(out.dv_kms[0]), float(out.lex[0]), improvements, n_immigrant,
                    n_interbred)


def plan_report(evaluator: PlanEvaluator, plan: Genes) -> dict:
    """Fitness and its terms, Δv used and the textbook Δv reference for one plan."""
    plan = evaluator.check(plan)
    ev = evaluator.evaluate(plan)
    terms = {k: float(v[0]) for k, v in goal_terms(evaluator.goal, ev.elements).items()}
    cfg = evaluator.config
    return {
        'fitness': float(ev.fitness[0]),
        'feasible': bool(ev.feasible[0]),
        'meets_tolerance': bool(ev.fitness[0] <= cfg.goal_tolerance),
        'terms': terms,
        'n_impulses': int(np.count_nonzero(plan)),
        'dv_used_kms': float(ev.dv_kms[0]),
        'dv_bound_kms': dv_reference_kms(evaluator.goal, evaluator.r0, evaluator.v0, cfg.mu),
        'final_elements': {k: float(np.asarray(v)[0]) for k, v in ev.elements._asdict().items()},
    }
