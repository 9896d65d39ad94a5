"""The execution errors of a commanded burn: the magnitude and pointing the engine really
delivers (``ExecutionError``), and one seeded stream per spacecraft (``execution_streams``).
Pure numpy."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

__all__ = ['ExecutionError', 'execution_streams']


def execution_streams(seed, names: Sequence[str]) -> dict[str, np.random.Generator]:
    """One execution-error Generator per spacecraft, spawned from ``seed`` in fleet order.

    ``seed`` is an int, a sequence of ints or a ``numpy.random.SeedSequence``. Each
    spacecraft draws from its own stream, so a burn that one spacecraft flies, skips or has
    refused never shifts another's errors (``MissionSim(rng=...)`` takes the dict).
    """
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return {n: np.random.default_rng(child) for n, child in zip(names, ss.spawn(len(names)))}


@dataclass(frozen=True)
class ExecutionError:
    """Δv execution errors: magnitude (1-σ fraction) and pointing (1-σ degrees), seeded.

    The magnitude factor is lognormal with mean 1 and standard deviation
    ``magnitude_sigma``: always positive, so an error never reverses a burn
    (``1 + σ·N`` goes negative for large σ, e.g. 13% of draws at σ = 0.9), and
    close to ``1 + σ·N`` for small σ. The pointing error tilts the Δv by
    ``pointing_sigma_deg·N`` degrees about a uniformly random axis
    perpendicular to it (RMS tilt = σ).
    """

    magnitude_sigma: float = 0.0
    pointing_sigma_deg: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.magnitude_sigma) and 0 <= self.magnitude_sigma < 1):
            raise ValueError('exec_error_magnitude must be in [0, 1)')
        if not (math.isfinite(self.pointing_sigma_deg) and 0 <= self.pointing_sigma_deg < 90):
            raise ValueError('exec_error_pointing_deg must be in [0, 90)')

    @property
    def active(self) -> bool:
        return self.magnitude_sigma > 0 or self.pointing_sigma_deg > 0

    def magnitude_factor(self, rng: np.random.Generator) -> float:
        """One draw of the delivered/commanded magnitude ratio: lognormal, mean 1, sd σ_m."""
        s2 = math.log1p(self.magnitude_sigma ** 2)       # variance of the underlying normal
        return math.exp(math.sqrt(s2) * rng.standard_normal() - 0.5 * s2)

    def apply(self, dv_kms: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The Δv actually delivered: scaled by a positive factor, tilted by σ_p·N degrees."""
        norm = float(np.linalg.norm(dv_kms))
        if norm == 0.0 or not self.active:
            return np.array(dv_kms, dtype=float)
        u = dv_kms / norm
        # A random axis perpendicular to u, then a rotation of the tilt angle about it.
        helper = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        p1 = np.cross(u, helper)
        p1 /= np.linalg.norm(p1)
        p2 = np.cross(u, p1)
        phi = rng.uniform(0, 2 * np.pi)
        axis_perp = math.cos(phi) * p1 + math.sin(phi) * p2
        tilt = math.radians(self.pointing_sigma_deg) * rng.standard_normal()
        u_new = math.cos(tilt) * u + math.sin(tilt) * axis_perp
        scale = self.magnitude_factor(rng)
        return norm * scale * u_new
