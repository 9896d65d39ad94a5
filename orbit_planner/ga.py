"""The paper's genetic algorithm for impulse strings, batched in pure numpy.

A plan is ``n_slots`` genes (int8): 0 idle, 1..6 an impulse of ``dv_kms``
along +x, +y, +z, −x, −y, −z of the inertial frame (the paper's order). Slot
k's impulse is applied at t0 + k·slot_s, then the state is propagated one slot.

The loop reads as the paper describes it (section "Basic Algorithm"):
select (linear ranking) → mate (agreeing genes kept, others drawn at random)
→ mutate → evaluate, with elitism, two populations that interbreed every
``interbreed_every`` generations, and a seeded immigrant population on
stagnation. Every random draw comes from the ``numpy.random.Generator`` passed
in: the same seed gives the same plan, bit for bit (unless a deadline or stop
flag ends the run early).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, NamedTuple, Sequence

import numpy as np
from numpy.typing import NDArray

from orbit_sim import _jit
from orbit_sim.dynamics import (MU_EARTH_KM3_S2, R_EARTH_KM, Elements, elements_from_state,
                                kepler_step_soa)
from orbit_planner.goals import Goal, dv_reference_kms, fitness, goal_terms

__all__ = ['N_GENE_VALUES', 'DIRECTIONS', 'INFEASIBLE', 'GAConfig', 'PlanEvaluator',
           'Evaluation', 'GAResult', 'Generation', 'rank_probabilities', 'select_parents',
           'mate', 'immigrants', 'random_population', 'run_ga', 'plan_report',
           'window_neighbours', 'polish']

N_GENE_VALUES = 7
#: Unit impulse direction per gene value, (7, 3): idle, +x, +y, +z, −x, −y, −z.
DIRECTIONS = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1],
                       [-1, 0, 0], [0, -1, 0], [0, 0, -1]], dtype=np.float64)
#: Fitness of an infeasible plan: finite (sorting works) and above any feasible one.
INFEASIBLE = 1.0e6
_FEASIBLE_CAP = 0.5 * INFEASIBLE

Genes = NDArray[np.int8]


@dataclass(frozen=True)
class GAConfig:
    """GA and plan settings; defaults are the paper's values or documented choices."""

    n_slots: int = 30                 # the paper: thirty impulses
    slot_s: float = 1200.0            # the paper: one every 20 minutes
    dv_kms: float = 0.2               # impulse size, km/s (the paper gives none; see README)
    pop_size: int = 100               # per population (two populations)
    generations: int = 200            # the paper: 200 generations
    elite: int = 20                   # best plans kept unchanged per population (see README)
    mutation_rate: float = 0.02       # per gene, even where the parents agree
    interbreed_every: int = 5         # the paper: every five generations
    stagnation_generations: int = 12  # no improvement this long in both → immigrants
    stagnation_tol: float = 1e-6      # an improvement smaller than this is none
    immigrant_keep_prob: float = 0.8  # immigrant genes copied from the best plan
    polish_rounds: int = 20           # final window local search (0 = the paper's GA)
    min_perigee_alt_km: float = 200.0
    mu: float = MU_EARTH_KM3_S2

    def __post_init__(self) -> None:
        checks = [
            (self.n_slots >= 1, 'n_slots must be >= 1'),
            (self.slot_s > 0, 'slot_s must be > 0'),
            (np.isfinite(self.dv_kms) and self.dv_kms > 0, 'dv_kms must be finite and > 0'),
            (self.pop_size >= 4, 'pop_size must be >= 4'),
            (self.generations >= 0, 'generations must be >= 0'),
            (0 <= self.elite < self.pop_size, 'elite must be in [0, pop_size)'),
            (0.0 <= self.mutation_rate <= 1.0, 'mutation_rate must be in [0, 1]'),
            (self.interbreed_every >= 1, 'interbreed_every must be >= 1'),
            (self.stagnation_generations >= 1, 'stagnation_generations must be >= 1'),
            (0.0 <= self.immigrant_keep_prob <= 1.0, 'immigrant_keep_prob must be in [0, 1]'),
            (self.polish_rounds >= 0, 'polish_rounds must be >= 0'),
            (self.min_perigee_alt_km > -R_EARTH_KM, 'min_perigee_alt_km is below the centre'),
        ]
        for ok, msg in checks:
            if not ok:
                raise ValueError(msg)


class Evaluation(NamedTuple):
    """Fitness of a batch of plans, ``(M,)`` each; elements of each final orbit."""

    fitness: NDArray[np.float64]
    feasible: NDArray[np.bool_]
    elements: Elements


class PlanEvaluator:
    """Evaluates batches of plans from one initial state with the two-body model.

    The planner's onboard model is ``orbit_sim.dynamics`` (two-body). ``backend``
    is ``'numpy'`` (one batched Kepler call per slot), ``'numba'`` (the same
    equations fused into one compiled loop, ``orbit_sim._jit``) or ``'auto'``
    (numba when it is installed and not disabled).
    """

    def __init__(self, r0_km, v0_kms, goal: Goal, config: GAConfig, *,
                 backend: str = 'auto') -> None:
        if backend not in ('auto', 'numpy', 'numba'):
            raise ValueError(f"backend must be 'auto', 'numpy' or 'numba', not {backend!r}")
        if backend == 'numba' and not _jit.AVAILABLE:
            raise ValueError('backend numba requested but numba is not available')
        self.backend = 'numba' if backend == 'auto' and _jit.AVAILABLE else \
            ('numpy' if backend == 'auto' else backend)
        r0 = np.asarray(r0_km, dtype=np.float64).reshape(3)
        v0 = np.asarray(v0_kms, dtype=np.float64).reshape(3)
        if not (np.all(np.isfinite(r0)) and np.all(np.isfinite(v0))):
            raise ValueError('initial state must be finite')
        self.r0, self.v0 = r0, v0
        self.goal, self.config = goal, config
        self.rp_min_km = R_EARTH_KM + config.min_perigee_alt_km
        self._dv_table = DIRECTIONS * config.dv_kms       # (7, 3) km/s
        self.evaluations = 0

    def impulses_kms(self, genes: Genes) -> NDArray[np.float64]:
        """Δv vectors for plans, ``(M, n_slots, 3)`` km/s."""
        return self._dv_table[np.asarray(genes)]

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
        cfg = self.config
        r, v, ok = _jit.evaluate_plans(r_km, v_kms, self._dv_table, genes, cfg.slot_s, cfg.mu,
                                       self.rp_min_km, start=start)
        return self._finish(r, v, ok & prefix_ok)

    def evaluate(self, genes: Genes) -> Evaluation:
        """Fitness of each plan in ``(M, n_slots)``; infeasible ones get ``INFEASIBLE``.

        Infeasible: the orbit after some impulse has its perigee below
        ``min_perigee_alt_km`` or is not elliptic (escape), or the state is not
        finite. The final orbit's elements are taken right after the last
        impulse: in two-body motion they do not change over the last slot.
        """
        genes = np.asarray(genes)
        m = genes.shape[0]
        cfg = self.config
        if self.backend == 'numba':
            r, v, ok = _jit.evaluate_plans(self.r0, self.v0, self._dv_table, genes, cfg.slot_s,
                                           cfg.mu, self.rp_min_km)
            return self._finish(r, v, ok)
        dv = self._dv_table[genes.T]                       # (n_slots, M, 3)
        dv3 = np.ascontiguousarray(dv.transpose(0, 2, 1))  # (n_slots, 3, M)
        r3 = np.repeat(self.r0[:, None], m, axis=1)
        v3 = np.repeat(self.v0[:, None], m, axis=1)
        ok = np.ones(m, dtype=bool)
        last = genes.shape[1] - 1
        with np.errstate(all='ignore'):
            for k in range(genes.shape[1]):
                v3 = v3 + dv3[k]
                if k == last:
                    break
                r3, v3, a, e = kepler_step_soa(r3, v3, cfg.slot_s, cfg.mu)
                ok &= a * (1.0 - e) >= self.rp_min_km      # NaN (escape) → False
        return self._finish(r3.T, v3.T, ok)

    def _finish(self, r: NDArray[np.float64], v: NDArray[np.float64],
                ok: NDArray[np.bool_]) -> Evaluation:
        with np.errstate(all='ignore'):
            el = elements_from_state(r, v, self.config.mu)
            ok = ok & (el.e < 1.0) & (el.a_km * (1.0 - el.e) >= self.rp_min_km)
            fit = np.minimum(fitness(self.goal, el), _FEASIBLE_CAP)
            ok &= np.isfinite(fit)
        self.evaluations += r.shape[0]
        return Evaluation(np.where(ok, fit, INFEASIBLE), ok, el)

    def trajectory(self, plan: Genes) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Predicted states at every slot boundary, ``(n_slots + 1, 3)`` km and km/s.

        Row k is the state at slot k's time, before its impulse; the last row
        is the state one slot after the last impulse.
        """
        plan = np.asarray(plan).reshape(-1)
        dv = self._dv_table[plan]
        r = np.empty((plan.size + 1, 3))
        v = np.empty((plan.size + 1, 3))
        r[0], v[0] = self.r0, self.v0
        for k in range(plan.size):
            r3, v3, _, _ = kepler_step_soa(r[k][:, None], (v[k] + dv[k])[:, None],
                                           self.config.slot_s, self.config.mu)
            r[k + 1], v[k + 1] = r3[:, 0], v3[:, 0]
        return r, v

    def prefix_states(self, plan: Genes):
        """States at each slot (before its impulse) along ``plan``, and prefix feasibility.

        Row k: the state at slot k's time and whether every orbit up to then kept
        its perigee above the minimum.
        """
        r, v = self.trajectory(plan)
        with np.errstate(all='ignore'):
            el = elements_from_state(r, v, self.config.mu)
            good = (el.e < 1.0) & (el.a_km * (1.0 - el.e) >= self.rp_min_km)
        # The orbit in force during slot k-1 → k is the one seen at row k.
        ok = np.concatenate([[True], np.logical_and.accumulate(good[1:])])
        return r, v, ok


# --------------------------------------------------------------------------- operators

def random_population(n: int, n_slots: int, rng: np.random.Generator) -> Genes:
    """Uniformly random plans, ``(n, n_slots)`` int8 in 0..6."""
    return rng.integers(0, N_GENE_VALUES, size=(n, n_slots), dtype=np.int8)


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
    """Indices of mothers and fathers, drawn by their ranking probabilities."""
    mothers = rng.choice(prob_mothers.shape[0], size=n_children, p=prob_mothers)
    fathers = rng.choice(prob_fathers.shape[0], size=n_children, p=prob_fathers)
    return mothers, fathers


def mate(mothers: Genes, fathers: Genes, mutation_rate: float,
         rng: np.random.Generator) -> Genes:
    """The paper's mating rule, returning new children ``(M, n_slots)``.

    Where the parents agree the child keeps the gene; where they differ it gets
    a random gene (any of the 7); then every gene is redrawn at random with
    probability ``mutation_rate``, even where the parents agreed.
    """
    shape = mothers.shape
    random_genes = rng.integers(0, N_GENE_VALUES, size=shape, dtype=np.int8)
    child = np.where(mothers == fathers, mothers, random_genes)
    mutate = rng.random(shape) < mutation_rate
    return np.where(mutate, rng.integers(0, N_GENE_VALUES, size=shape, dtype=np.int8), child)


def immigrants(parent: Genes, n: int, keep_prob: float, rng: np.random.Generator) -> Genes:
    """A seeded population around one plan: each gene kept with ``keep_prob``, else random."""
    parent = np.asarray(parent, dtype=np.int8).reshape(1, -1)
    keep = rng.random((n, parent.shape[1])) < keep_prob
    return np.where(keep, parent, rng.integers(0, N_GENE_VALUES, size=(n, parent.shape[1]),
                                               dtype=np.int8))


def window_neighbours(plan: Genes, width: int, *, with_start: bool = False):
    """Every plan equal to ``plan`` outside one window of ``width`` consecutive slots.

    All 7**width assignments of every window, except the plan itself:
    ``((n_slots − width + 1)·(7**width − 1), n_slots)``. Width 1 is the
    single-gene neighbourhood. With ``with_start``, also each row's window start.
    """
    plan = np.asarray(plan, dtype=np.int8).reshape(-1)
    n_slots = plan.size
    width = min(width, n_slots)
    combos = np.indices((N_GENE_VALUES,) * width, dtype=np.int8).reshape(width, -1).T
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


def polish(evaluator: PlanEvaluator, plan: Genes, plan_fitness: float, rounds: int, *,
           max_width: int = 3, should_stop: Callable[[], bool] | None = None
           ) -> tuple[Genes, float, int]:
    """Greedy best-improvement local search over windows of consecutive genes.

    A round evaluates a whole neighbourhood as one batch and moves to its best
    plan if that is better. It starts with single-gene changes and widens the
    window (up to ``max_width``) only when the narrower one is exhausted,
    returning to width 1 after every improvement. Deterministic. Returns the
    plan, its fitness and the number of improving rounds.
    """
    best, best_fit = np.asarray(plan, dtype=np.int8).copy(), float(plan_fitness)
    improved = 0
    width = 1
    for _ in range(rounds):
        if should_stop is not None and should_stop():
            break
        neigh, start = window_neighbours(best, width, with_start=True)
        r_traj, v_traj, ok_traj = evaluator.prefix_states(best)
        fit = evaluator.evaluate_from(neigh, start, r_traj[start], v_traj[start],
                                      ok_traj[start]).fitness
        j = int(np.argmin(fit))
        if fit[j] < best_fit:
            best, best_fit = neigh[j].copy(), float(fit[j])
            improved += 1
            width = 1
        elif width < max_width:
            width += 1
        else:
            break
    return best, best_fit, improved


# --------------------------------------------------------------------------- the loop

class Generation(NamedTuple):
    """What the generation callback and the logbook see after each generation."""

    generation: int
    best_fitness: float
    best_plan: Genes
    evaluations: int
    population_best: tuple[float, float]
    immigrants: bool
    interbred: bool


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


def run_ga(evaluator: PlanEvaluator, rng: np.random.Generator, *,
           seeds: Sequence[Sequence[int]] = (),
           callback: Callable[[Generation], None] | None = None,
           should_stop: Callable[[], bool] | None = None,
           deadline: float | None = None,
           config: GAConfig | None = None) -> GAResult:
    """Evolve plans for ``evaluator``'s start and goal; returns the best found.

    ``seeds``: warm-start plans (length n_slots), each placed in both
    populations. ``callback`` is called after every generation. The run ends
    after ``config.generations`` or earlier when ``should_stop()`` is true or
    ``time.monotonic()`` passes ``deadline``: it is anytime, always returning
    the best plan so far.
    """
    cfg = config or evaluator.config
    t_start = time.perf_counter()
    n, n_slots, n_elite = cfg.pop_size, cfg.n_slots, cfg.elite
    n_children = n - n_elite
    pops = [random_population(n, n_slots, rng), random_population(n, n_slots, rng)]
    for j, seed in enumerate(seeds):
        plan = np.asarray(seed, dtype=np.int8).reshape(-1)
        if plan.size != n_slots or plan.min(initial=0) < 0 or plan.max(initial=0) >= N_GENE_VALUES:
            raise ValueError(f'seed plan {j} must be {n_slots} genes in 0..6')
        pops[0][j % n], pops[1][j % n] = plan, plan
    ev = evaluator.evaluate(np.concatenate(pops))
    fits = [ev.fitness[:n], ev.fitness[n:]]
    logbook: list[Generation] = []
    best_history = min(fits[0].min(), fits[1].min())
    stagnant = 0
    stopped = False
    gen = 0
    for gen in range(1, cfg.generations + 1):
        if (should_stop is not None and should_stop()) or \
                (deadline is not None and time.monotonic() > deadline):
            stopped = True
            gen -= 1
            break
        probs = [rank_probabilities(fits[0]), rank_probabilities(fits[1])]
        interbreed = gen % cfg.interbreed_every == 0
        use_immigrants = stagnant >= cfg.stagnation_generations
        children = []
        for p in (0, 1):
            other = 1 - p if interbreed else p
            fathers_pop, fathers_prob = pops[other], probs[other]
            if use_immigrants and p == 1:
                # Immigrants around population 0's best mate with population 1.
                best0 = pops[0][np.argmin(fits[0])]
                fathers_pop = immigrants(best0, n, cfg.immigrant_keep_prob, rng)
                fathers_prob = np.full(n, 1.0 / n)
            mi, fi = select_parents(probs[p], fathers_prob, n_children, rng)
            children.append(mate(pops[p][mi], fathers_pop[fi], cfg.mutation_rate, rng))
        if use_immigrants:
            stagnant = 0
        ev = evaluator.evaluate(np.concatenate(children))
        for p in (0, 1):
            elite_idx = np.argsort(fits[p], kind='stable')[:n_elite]
            pops[p] = np.concatenate([pops[p][elite_idx], children[p]])
            fits[p] = np.concatenate([fits[p][elite_idx],
                                      ev.fitness[p * n_children:(p + 1) * n_children]])
        best_now = min(fits[0].min(), fits[1].min())
        if best_now < best_history - cfg.stagnation_tol:
            best_history, stagnant = best_now, 0
        else:
            stagnant += 1
        bp = 0 if fits[0].min() <= fits[1].min() else 1
        record = Generation(gen, float(best_now), pops[bp][np.argmin(fits[bp])].copy(),
                            evaluator.evaluations, (float(fits[0].min()), float(fits[1].min())),
                            use_immigrants, interbreed)
        logbook.append(record)
        if callback is not None:
            callback(record)
    bp = 0 if fits[0].min() <= fits[1].min() else 1
    best = int(np.argmin(fits[bp]))
    best_plan, best_fit = pops[bp][best].copy(), float(fits[bp][best])
    if cfg.polish_rounds and best_fit < INFEASIBLE:
        def stop_polish() -> bool:
            return (should_stop is not None and should_stop()) or \
                (deadline is not None and time.monotonic() > deadline)
        best_plan, best_fit, _ = polish(evaluator, best_plan, best_fit, cfg.polish_rounds,
                                        should_stop=stop_polish)
    return GAResult(best_plan, best_fit, best_fit < INFEASIBLE, gen,
                    evaluator.evaluations, time.perf_counter() - t_start, stopped, logbook)


def plan_report(evaluator: PlanEvaluator, plan: Genes) -> dict:
    """Fitness and its terms, Δv used and the textbook Δv reference for one plan."""
    plan = np.asarray(plan, dtype=np.int8).reshape(1, -1)
    ev = evaluator.evaluate(plan)
    terms = {k: float(v[0]) for k, v in goal_terms(evaluator.goal, ev.elements).items()}
    n_burns = int(np.count_nonzero(plan))
    return {
        'fitness': float(ev.fitness[0]),
        'feasible': bool(ev.feasible[0]),
        'terms': terms,
        'n_impulses': n_burns,
        'dv_used_kms': n_burns * evaluator.config.dv_kms,
        'dv_bound_kms': dv_reference_kms(evaluator.goal, evaluator.r0, evaluator.v0,
                                         evaluator.config.mu),
        'final_elements': {k: float(np.asarray(v)[0]) for k, v in ev.elements._asdict().items()},
    }
