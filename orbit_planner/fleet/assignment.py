"""The fleet's assignment: who flies to which target, the same for every member.

``solve_assignment`` is the least-total-cost assignment of members (rows) to targets
(columns), lexicographically after the number of reachable pairs (an unreachable target
costs inf), by the Hungarian algorithm: deterministic, so members that share the same
matrix (``proposal_hash``: design, members and rows) get the same answer. Checked against
``scipy.optimize.linear_sum_assignment``. Pure Python and numpy, no rclpy.
"""
from __future__ import annotations

import hashlib
import math
from typing import Sequence

import numpy as np

__all__ = ['UNASSIGNED', 'solve_assignment', 'proposal_hash']

#: The target of a member that has none (unreachable, a spare, or a late joiner).
UNASSIGNED = -1


def solve_assignment(costs_kms) -> tuple[tuple[int, ...], float]:
    """Optimal assignment of rows (spacecraft) to columns (targets); deterministic.

    ``costs_kms`` is ``(M, N)``, inf for an unreachable pair. Returns the target
    of each row (``UNASSIGNED`` for none) and the total cost of the assigned
    pairs. First the number of reachable pairs is maximised, then the total
    cost minimised: an infinite entry is replaced by a cost larger than the sum
    of every finite entry, and a pair that still lands on one is unassigned.
    Rectangular matrices are padded with zero-cost dummy columns or rows.
    The Hungarian method with potentials (Kuhn–Munkres, O(n³)) in plain Python:
    the fleet's matrices are at most a few dozen wide.
    """
    c = np.asarray(costs_kms, dtype=np.float64)
    if c.ndim != 2 or c.shape[0] == 0 or c.shape[1] == 0:
        raise ValueError(f'the cost matrix must be (spacecraft, targets), not {c.shape}')
    if np.any(np.isnan(c)) or np.any(c < 0):
        raise ValueError('costs must be >= 0 (inf for unreachable), not NaN or negative')
    m, n = c.shape
    finite = np.isfinite(c)
    big = 1.0 + float(c[finite].sum()) if finite.any() else 1.0
    size = max(m, n)
    a = np.zeros((size, size))
    a[:m, :n] = np.where(finite, c, big)
    col_of_row = _hungarian(a.tolist())
    plan = tuple(int(col_of_row[i]) if col_of_row[i] < n and finite[i, col_of_row[i]]
                 else UNASSIGNED for i in range(m))
    total = float(sum(c[i, k] for i, k in enumerate(plan) if k != UNASSIGNED))
    return plan, total


def _hungarian(a: list[list[float]]) -> list[int]:
    """Column of each row in a minimum-cost perfect matching of the square matrix ``a``."""
    n = len(a)
    inf = math.inf
    u, v = [0.0] * (n + 1), [0.0] * (n + 1)
    p, way = [0] * (n + 1), [0] * (n + 1)      # p[j]: row matched to column j (1-based)
    for i in range(1, n + 1):
        p[0], j0 = i, 0
        minv, used = [inf] * (n + 1), [False] * (n + 1)
        while True:
            used[j0] = True
            i0, delta, j1 = p[j0], inf, 0
            for j in range(1, n + 1):
                if not used[j]:
                    cur = a[i0 - 1][j - 1] - u[i0] - v[j]
                    if cur < minv[j]:
                        minv[j], way[j] = cur, j0
                    if minv[j] < delta:
                        delta, j1 = minv[j], j
            for j in range(n + 1):
                if used[j]:
                    u[p[j]] += delta
                    v[j] -= delta
                else:
                    minv[j] -= delta
            j0 = j1
            if p[j0] == 0:
                break
        while j0:
            j1 = way[j0]
            p[j0] = p[j1]
            j0 = j1
    out = [0] * n
    for j in range(1, n + 1):
        out[p[j] - 1] = j - 1
    return out


def proposal_hash(config: str, members: Sequence[str], rows: Sequence[Sequence[float]]) -> str:
    """Hash of what an assignment is computed from: design, sorted members, exact rows."""
    text = config + ';' + ';'.join(
        f'{name}:' + ','.join(float(x).hex() for x in row) for name, row in zip(members, rows))
    return hashlib.sha256(text.encode()).hexdigest()[:16]

