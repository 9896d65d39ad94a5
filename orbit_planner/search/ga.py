"""The paper's genetic algorithm for impulse strings, batched in pure numpy: the loop.

The evaluator (``orbit_planner.search.evaluator``), the operators (``orbit_planner.search.operators``)
and the local search (``orbit_planner.search.local_search``) are re-exported here.

A plan is ``n_slots`` genes (int8). With the paper's encoding a gene is 0 idle
or 1..6, an impulse of 0.2 km/s along +x, +y, +z, −x, −y, −z of the inertial
frame; ``orbit_planner.flight.encoding`` generalises that to several impulse levels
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
from dataclasses import dataclass, field, replace
from typing import Callable, NamedTuple, Sequence

import numpy as np

from orbit_planner.search.evaluator import Genes, PlanEvaluator, lex_best, lex_better
from orbit_planner.search.local_search import polish
from orbit_planner.search.operators import (immigrants, mate, random_population,
                                            rank_probabilities, select_parents)
from orbit_planner.types import GAConfig
from orbit_sim.goals import goal_terms

__all__ = ['GAResult', 'Generation', 'run_ga', 'plan_report']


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
    #: With ``refine: continuous``: the plan to fly, ECI Δv per slot ``(n_slots, 3)`` km/s
    #: (``plan`` stays the GA's genes, the warm start of the next replan), and how the
    #: refinement went (``orbit_planner.refine.search.RefineResult``). ``fitness``, ``dv_kms``
    #: and ``score`` are the refined plan's.
    dv_eci_kms: np.ndarray | None = None
    refined: object | None = None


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
    fitness: float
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
    # The final choice uses the lexicographic order (= the fitness for the paper).
    final = np.concatenate(state.pops)
    lex, fit = np.concatenate(state.cols['lex']), np.concatenate(state.cols['fitness'])
    best = lex_best(lex, fit)
    return _Evolution(final[best].copy(), float(lex[best]), float(fit[best]), gen, stopped,
                      n_immigrant, n_interbred)


def run_ga(evaluator: PlanEvaluator, rng: np.random.Generator, *,
           seeds: Sequence[Sequence[int]] = (),
           callback: Callable[[Generation], None] | None = None,
           should_stop: Callable[[], bool] | None = None,
           deadline: float | None = None,
           max_dv_kms: np.ndarray | None = None) -> GAResult:
    """Evolve plans for ``evaluator``'s start and goal, polish the best; returns it.

    The settings are ``evaluator.config`` (one source). ``seeds``: warm-start
    plans (length n_slots), each placed in both populations. ``callback`` is
    called after every generation. With ``restarts`` > 1 the evolution and its
    polish run that many times from fresh random populations (the seeds in
    each) and the best plan by the lexicographic score wins. The run ends after
    the generations or earlier when ``should_stop()`` is true or
    ``time.monotonic()`` passes ``deadline``: it is anytime, always returning
    the best plan so far. With ``refine: continuous`` the best plan's burns are then
    refined as free ECI vectors (``orbit_planner.refine.search``; ``max_dv_kms``: optional
    per-slot bound on |Δv|, km/s, the engine's thrust window).
    """
    cfg = evaluator.config
    t_start = time.perf_counter()
    logbook: list[Generation] = []

    def stop() -> bool:
        return _should_stop(should_stop, deadline)

    best: tuple[float, float, Genes] | None = None   # (lex, fitness, plan)
    gens = improvements = n_immigrant = n_interbred = 0
    stopped = False
    for _ in range(cfg.restarts):
        evo = _evolve(evaluator, rng, seeds, logbook, callback, stop, gens)
        gens += evo.generations
        n_immigrant += evo.immigrant_generations
        n_interbred += evo.interbreed_generations
        plan, lex, fit = evo.plan, evo.lex, evo.fitness
        if cfg.polish_rounds:
            plan, lex, fit, k = polish(evaluator, plan, lex, cfg.polish_rounds,
                                       should_stop=stop, rng=rng, plan_fitness=fit)
            improvements += k
        if best is None or lex_better(lex, fit, best[0], best[1]):
            best = (lex, fit, plan)
        stopped = evo.stopped or stop()
        if stopped:
            break
    best_plan = best[2]
    out = evaluator.evaluate(best_plan[None])
    result = GAResult(best_plan, float(out.fitness[0]), bool(out.feasible[0]), gens,
                      evaluator.evaluations, time.perf_counter() - t_start, stopped, logbook,
                      float(out.dv_kms[0]), float(out.lex[0]), improvements, n_immigrant,
                      n_interbred)
    if cfg.refine == 'continuous' and not stop():
        result = _refine(evaluator, result, stop, max_dv_kms, t_start)
    return result


def _refine(evaluator: PlanEvaluator, result: GAResult, stop: Callable[[], bool],
            max_dv_kms, t_start: float) -> GAResult:
    """``result`` with its plan refined as continuous burns (kept when none verifies)."""
    from orbit_planner.refine.search import refine_evaluated_plan
    ref = refine_evaluated_plan(evaluator, result.plan, should_stop=stop, max_dv_kms=max_dv_kms)
    fields = dict(refined=ref, wall_s=time.perf_counter() - t_start)
    if ref.improved:
        lex = evaluator.scores(np.array([ref.fitness]), np.array([ref.dv_total_kms]))[1]
        fields.update(dv_eci_kms=ref.dv_kms, fitness=ref.fitness, feasible=ref.feasible,
                      dv_kms=ref.dv_total_kms, score=float(lex[0]))
    return replace(result, **fields)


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
        'dv_ref_kms': evaluator.dv_ref_kms,     # a timeline's: its changes in sequence
        'final_elements': {k: float(np.asarray(v)[0]) for k, v in ev.elements._asdict().items()},
    }
