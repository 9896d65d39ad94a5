"""The final local search of a plan: window and transfer neighbourhoods, greedy polish.

A neighbourhood is built as one batch ``(n_neighbours, n_slots)`` and evaluated at
once by the ``PlanEvaluator``; ``polish`` moves to the best neighbour while the
lexicographic score improves.
"""
from __future__ import annotations

from typing import Callable, NamedTuple

import numpy as np
from numpy.typing import NDArray

from orbit_planner.flight.encoding import PlanEncoding
from orbit_planner.search.evaluator import (
    _MIN_GAIN,
    N_GENE_VALUES,
    Genes,
    PlanEvaluator,
    lex_best,
    lex_better,
)

__all__ = ['window_neighbours', 'transfer_neighbours', 'transfer_count', 'polish', 'Polished']


class Polished(NamedTuple):
    """What ``polish`` returns: the plan, its lexicographic score and fitness, and the
    number of improving rounds."""

    plan: Genes
    lex: float
    fitness: float
    improvements: int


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


def _polish_steps(cfg, max_width: int | None) -> list[tuple[str, int]]:
    """``polish``'s neighbourhoods, narrowest first: (kind, window width) for each window
    width up to ``max_width`` (default ``cfg.polish_width``, else ~700 plans a window), then
    ``('transfer', 0)`` for the ``fuel`` objective."""
    width_max = max_width or cfg.polish_width or _max_window(cfg.n_values)
    steps = [('window', w) for w in range(1, width_max + 1)]
    if cfg.objective == 'fuel':
        steps.append(('transfer', 0))
    return steps


def _neighbourhood(evaluator: PlanEvaluator, best: Genes, kind: str, width: int,
                   rng: np.random.Generator | None, transfer_sample: int):
    """(rows, first changed slot of each) of one ``polish`` round's neighbourhood of
    ``best``: a window of ``width`` slots, or a sample of ``transfer_sample`` transfer moves
    drawn from ``rng`` (all of them when there are no more)."""
    if kind == 'window':
        return window_neighbours(best, width, n_values=evaluator.config.n_values,
                                 with_start=True)
    n_all, pick = transfer_count(best, evaluator.encoding), None
    if n_all > transfer_sample:
        pick = np.sort(rng.choice(n_all, transfer_sample, replace=False))
    return transfer_neighbours(best, evaluator.encoding, with_start=True, pick=pick)


def _best_neighbour(evaluator: PlanEvaluator, best: Genes, neigh: Genes,
                    start: NDArray[np.int64]):
    """(index, evaluation) of the lexicographically best of ``neigh``, each flown from
    ``best``'s state at its first changed slot; (-1, None) for an empty neighbourhood."""
    if not neigh.shape[0]:
        return -1, None
    r_traj, v_traj, ok_traj = evaluator.prefix_states(best)
    out = evaluator.evaluate_from(neigh, start, r_traj[start], v_traj[start], ok_traj[start])
    return lex_best(out.lex, out.fitness), out


def polish(evaluator: PlanEvaluator, plan: Genes, plan_score: float, rounds: int, *,
           max_width: int | None = None, should_stop: Callable[[], bool] | None = None,
           rng: np.random.Generator | None = None, transfer_sample: int = 3000,
           transfer_tries: int | None = None, plan_fitness: float | None = None) -> Polished:
    """Greedy best-improvement local search on the lexicographic score.

    A round evaluates a neighbourhood as one batch and moves to its best plan
    if that is better. It starts with single-gene changes and widens the
    window (up to ``max_width``, by default as wide as ~700 plans per window
    allow) only when the narrower one is exhausted, returning to width 1 after
    every improvement. With the ``fuel`` objective the last neighbourhood is
    ``transfer_neighbours``, too large to evaluate whole: each round takes a
    random ``transfer_sample`` of it (from ``rng``), and the search ends after
    ``transfer_tries`` (default ``config.transfer_tries``) samples in a row bring nothing,
    or ``config.polish_past_goal`` rounds (when set) after the plan is within
    ``goal_tolerance`` (where a continuous refinement follows, which trims the Δv better
    than more discrete moves; the rounds that reach the goal are never cut). For ``paper`` the score
    is the goal fitness; for ``fuel`` it is lexicographic (tolerance first,
    then Δv, then the fitness as the tie-break: ``lex_better``, exact, so nearing
    the goal never buys Δv). ``plan_fitness`` is the start plan's fitness (evaluated
    here when not given). Deterministic for a given ``rng``.
    """
    cfg = evaluator.config
    transfer_tries = transfer_tries or cfg.transfer_tries
    best, best_score = np.asarray(plan, dtype=np.int8).copy(), float(plan_score)
    best_fit = float(evaluator.evaluate(best[None]).fitness[0]) if plan_fitness is None \
        else float(plan_fitness)
    steps = _polish_steps(cfg, max_width)
    if cfg.objective == 'fuel':
        rng = rng if rng is not None else np.random.default_rng(0)
    past_goal = cfg.polish_past_goal if cfg.objective == 'fuel' else None
    improved, step, failed_samples, rounds_past_goal = 0, 0, 0, 0
    for _ in range(rounds):
        if should_stop is not None and should_stop():
            break
        if past_goal is not None and best_fit <= cfg.goal_tolerance:
            if rounds_past_goal >= past_goal:
                break
            rounds_past_goal += 1
        kind, width = steps[step]
        neigh, start = _neighbourhood(evaluator, best, kind, width, rng, transfer_sample)
        j, out = _best_neighbour(evaluator, best, neigh, start)
        if j >= 0 and lex_better(float(out.lex[j]), float(out.fitness[j]), best_score, best_fit,
                                 min_gain=_MIN_GAIN):
            best, best_score, best_fit = neigh[j].copy(), float(out.lex[j]), float(out.fitness[j])
            improved += 1
            step, failed_samples = 0, 0
        elif step < len(steps) - 1:
            step += 1
        elif kind == 'transfer' and failed_samples + 1 < transfer_tries:
            failed_samples += 1
        else:
            break
    return Polished(best, best_score, best_fit, improved)


