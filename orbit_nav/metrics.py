"""How good a navigation run was, from its estimates beside the truth (pure numpy): the
position and velocity error RMS and the NEES test of the covariance, over the epochs the
issue's goals name (after a settling time, outside a window after each burn).

NEES (normalised estimation error squared) e' P⁻¹ e of a 6-state estimate is χ²(6) when
the covariance is honest; the fraction of epochs inside its two-sided 95 % band
[1.237, 14.449] is ~0.95 for a consistent filter, over many runs: the errors of one run
are correlated over hours (an orbit is estimated from the fixes of the last one or two
revolutions), so one run's fraction scatters widely (measured over 24 bundled spacecraft
runs: median 0.97, lowest 0.45) while the mean NEES over the runs stays near 6 (6.9).
"""
from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np

__all__ = ['NavSummary', 'summarise', 'NEES_BAND_95']

#: The two-sided 95 % band of χ²(6).
NEES_BAND_95 = (1.2373442, 14.4493759)


class NavSummary(NamedTuple):
    """Position RMS (m), velocity RMS (mm/s), the fraction of NEES inside its 95 % band, the
    mean NEES (6 for an honest covariance) and the number of epochs they are over."""

    position_rms_m: float
    velocity_rms_mmps: float
    nees_in_band: float
    nees_mean: float
    epochs: int


def summarise(t_s: Sequence[float], errors, covs, *, burn_times_s: Sequence[float] = (),
              settle_s: float = 1800.0, after_burn_s: float = 600.0,
              start_time_s: float = 0.0) -> NavSummary:
    """The summary over the epochs ``t_s`` (s) at least ``settle_s`` after ``start_time_s``
    and not within ``after_burn_s`` after a burn time; ``errors`` ``(N, 6)`` estimate −
    truth (km, km/s), ``covs`` ``(N, 6, 6)`` (km², km²/s²). NaN with no epoch."""
    t = np.asarray(t_s, dtype=np.float64)
    e = np.asarray(errors, dtype=np.float64).reshape(-1, 6)
    c = np.asarray(covs, dtype=np.float64).reshape(-1, 6, 6)
    keep = t >= start_time_s + settle_s
    for b in burn_times_s:
        keep &= ~((t >= b) & (t < b + after_burn_s))
    if not np.any(keep):
        return NavSummary(math.nan, math.nan, math.nan, math.nan, 0)
    e, c = e[keep], c[keep]
    pos = math.sqrt(float(np.mean(np.sum(e[:, :3] ** 2, axis=1)))) * 1000.0
    vel = math.sqrt(float(np.mean(np.sum(e[:, 3:] ** 2, axis=1)))) * 1e6
    nees = np.einsum('ni,ni->n', e, np.linalg.solve(c, e[:, :, None])[:, :, 0])
    lo, hi = NEES_BAND_95
    return NavSummary(pos, vel, float(np.mean((nees > lo) & (nees < hi))), float(np.mean(nees)),
                      int(len(e)))
