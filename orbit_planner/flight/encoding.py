"""Plan encodings: what a gene means (pure numpy, no rclpy).

A gene is an int8: 0 is idle; 1 + n_dir·l + d is an impulse of level ``l``
(km/s, ``levels_kms[l]``) along direction ``d`` of the plan's frame. The six
``axes`` come first, in the paper's order +1, +2, +3, −1, −2, −3; ``diagonal``
adds the twelve unit vectors halfway between two axes ((±1, ±1, 0)/√2 and so
on), so one burn can combine, say, a velocity change with a plane change, as
the textbook combined maneuver does. In ``eci`` the axes are x, y, z (the
paper: axes, one level of 0.2 km/s, genes 0..6); in ``vnb`` they are V, N, B at
each slot's state (``orbit_sim.frames``). The command on the wire is always
an inertial Δv: the planner converts with the state at the slot.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from orbit_sim.frames import FRAMES

__all__ = ['AXES', 'DIAGONALS', 'DIRECTION_SETS', 'PlanEncoding', 'validate_genes']

#: Unit direction per non-idle gene within a level, (6, 3): +1, +2, +3, −1, −2, −3.
AXES = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1],
                 [-1, 0, 0], [0, -1, 0], [0, 0, -1]], dtype=np.float64)
#: The twelve directions halfway between two axes, (12, 3), unit length.
DIAGONALS = np.array([[s1, s2, 0] for s1 in (1, -1) for s2 in (1, -1)]
                     + [[s1, 0, s2] for s1 in (1, -1) for s2 in (1, -1)]
                     + [[0, s1, s2] for s1 in (1, -1) for s2 in (1, -1)],
                     dtype=np.float64) / np.sqrt(2.0)
DIRECTION_SETS = {'axes': AXES, 'diagonal': np.concatenate([AXES, DIAGONALS])}


@dataclass(frozen=True)
class PlanEncoding:
    """The frame and impulse levels (km/s) that give genes their meaning.

    The levels are kept sorted, smallest first, in whatever order they are given:
    level index l is the l-th smallest impulse.
    """

    frame: str = 'eci'
    levels_kms: tuple[float, ...] = (0.2,)
    directions: str = 'axes'

    def __post_init__(self) -> None:
        if self.directions not in DIRECTION_SETS:
            raise ValueError(f'directions must be one of {", ".join(DIRECTION_SETS)}, '
                             f'not {self.directions!r}')
        if self.frame not in FRAMES:
            raise ValueError(f'frame must be one of {", ".join(FRAMES)}, not {self.frame!r}')
        levels = tuple(float(x) for x in self.levels_kms)
        if not levels:
            raise ValueError('at least one impulse level is needed')
        if not all(np.isfinite(x) and x > 0 for x in levels):
            raise ValueError(f'impulse levels must be finite and > 0, got {list(levels)}')
        if len(set(levels)) != len(levels):
            raise ValueError(f'impulse levels must be distinct, got {list(levels)}')
        # Increasing: a lower level index is a smaller burn (the transfer moves rely on it).
        object.__setattr__(self, 'levels_kms', tuple(sorted(levels)))
        if self.n_values > 127:
            raise ValueError(f'{len(levels)} levels of {self.n_dir} directions do not fit an '
                             'int8 gene (at most 126 impulses)')

    @property
    def n_dir(self) -> int:
        """Directions per level."""
        return DIRECTION_SETS[self.directions].shape[0]

    @property
    def n_values(self) -> int:
        """Number of gene values: idle plus ``n_dir`` directions per level."""
        return 1 + self.n_dir * len(self.levels_kms)

    @property
    def table(self) -> NDArray[np.float64]:
        """Δv per gene value in the plan's frame, ``(n_values, 3)`` km/s."""
        levels = np.asarray(self.levels_kms)
        units = DIRECTION_SETS[self.directions]
        return np.concatenate([np.zeros((1, 3)),
                               (levels[:, None, None] * units[None]).reshape(-1, 3)])

    @property
    def magnitudes_kms(self) -> NDArray[np.float64]:
        """|Δv| per gene value, ``(n_values,)`` km/s."""
        return np.concatenate([[0.0], np.repeat(np.asarray(self.levels_kms), self.n_dir)])

    def direction(self, genes: NDArray) -> NDArray[np.int64]:
        """Direction index 0..n_dir-1 of each gene (−1 for idle)."""
        g = np.asarray(genes, dtype=np.int64)
        return np.where(g > 0, (g - 1) % self.n_dir, -1)

    def gene(self, level: int, direction: int) -> int:
        """The gene of one level and direction index."""
        return 1 + self.n_dir * level + direction

    def level(self, genes: NDArray) -> NDArray[np.int64]:
        """Level index of each gene (−1 for idle)."""
        g = np.asarray(genes, dtype=np.int64)
        return np.where(g > 0, (g - 1) // self.n_dir, -1)


def validate_genes(genes, n_slots: int, n_values: int, what: str = 'plan') -> NDArray[np.int8]:
    """A plan array checked at an API boundary: ``(M, n_slots)`` ints in 0..n_values-1."""
    arr = np.asarray(genes)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != n_slots:
        raise ValueError(f'{what} must have {n_slots} genes per plan, got shape {arr.shape}')
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        if not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)):
            raise ValueError(f'{what} genes must be integers')
    if arr.size and (arr.min() < 0 or arr.max() >= n_values):
        raise ValueError(f'{what} genes must be in 0..{n_values - 1}, got values from '
                         f'{int(arr.min())} to {int(arr.max())}')
    return arr.astype(np.int8)
