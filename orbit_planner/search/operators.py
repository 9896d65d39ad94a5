"""The paper's variation operators on whole populations ``(n_pop, n_slots)`` of int8 genes.

Pure functions with the ``numpy.random.Generator`` passed in; each returns a new
array. Linear ranking, parent draws, mating (agreeing genes kept, others drawn at
random) with mutation, and the seeded immigrant population.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from orbit_planner.search.evaluator import N_GENE_VALUES, Genes

__all__ = ['random_genes', 'random_population', 'rank_probabilities', 'select_parents',
           'mate', 'immigrants']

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


