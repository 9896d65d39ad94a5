"""What the onboard cycle knows of its tank: the commands it sent and the simulator's reports.

The simulator reports the propellant left after each slot; as Δv (the start tank's
capacity less the capacity left) it replaces, in the budget, the sum of the commands
before that slot, so refused burns, rejected commands and execution errors count as they
were flown. Impulsive burns add up in Δv (the rocket equation), so between two reports
the commands add exactly. Each slot's planning takes the newest report before it: a
report that arrives while slot k is planned, of the burn at slot k itself, is not yet
known there (``known_upto``), so a ROS host, whose reports can overtake its planning, and
the ROS-free loop plan from the same numbers. Thread-safe; numpy only.
"""
from __future__ import annotations

import math
import threading

import numpy as np
from numpy.typing import NDArray

from orbit_sim.spacecraft import G0_MPS2

__all__ = ['Tank']


class Tank:
    """The Δv used before each slot, from the tank reports and the commands sent since."""

    def __init__(self, commanded: dict[int, NDArray[np.float64]]) -> None:
        #: The cycle's commands, slot → ECI Δv sent (km/s): the same dict, not a copy.
        self.commanded = commanded
        #: The newest report: (next slot, Δv used before it in km/s); None before the first.
        self.measured: tuple[int, float] | None = None
        #: The slot whose state is being handled: later slots' reports are not known yet.
        self.known_upto: int | None = None
        self._reports: dict[int, float] = {}
        self._lock = threading.Lock()

    def report(self, next_slot: int, dv_used_kms: float) -> None:
        """The Δv the tank has given before slot ``next_slot``, measured (ValueError, one
        sentence, if it is not finite)."""
        used = float(dv_used_kms)
        if not math.isfinite(used):
            raise ValueError(f'a measured Δv used must be finite, not {used}')
        with self._lock:
            self._reports[int(next_slot)] = used
            if self.measured is None or next_slot >= self.measured[0]:
                self.measured = (int(next_slot), used)

    def used_before_kms(self, k: int) -> float:
        """Δv the tank has given before slot k: the newest report before slot n ≤ k (and
        not after ``known_upto``), plus the commands n..k-1 (km/s)."""
        known = k if self.known_upto is None else min(k, self.known_upto)
        with self._lock:
            first = max((n for n in self._reports if n <= known), default=None)
            used = 0.0 if first is None else self._reports[first]
        first = 0 if first is None else first
        return used + sum(float(np.linalg.norm(dv)) for j, dv in self.commanded.items()
                          if first <= j < k)

    def budget_kms(self, start_kms: float, k: int) -> float:
        """Δv the tank still holds for slots k..: ``start_kms`` less what was used before k."""
        return max(start_kms - self.used_before_kms(k), 0.0)

    def mass_kg(self, engine: tuple[float, float, float] | None, k: int) -> float | None:
        """The mass before slot k (kg): ``engine``'s start mass (thrust N, Isp s, mass kg)
        less the propellant of ``used_before_kms`` (the rocket equation); None without an
        engine."""
        if engine is None:
            return None
        _, isp_s, m0 = engine
        return m0 * math.exp(-self.used_before_kms(k) * 1000.0 / (isp_s * G0_MPS2))
