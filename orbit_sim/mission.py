"""The simulator's core, free of ROS: truth propagation, the slot schedule, command checks.

``MissionSim`` holds the true states of all spacecraft, the slot grid
(slot k at ``start_time_s + k·slot_s``), the buffered Δv commands and the
execution-error model. The ROS node drives it from a steady clock and
publishes what it reports; the tests drive it directly.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from orbit_sim.dynamics import MU_EARTH_KM3_S2, elements_from_state, propagate
from orbit_sim.scenario import Spacecraft

__all__ = ['ExecutionError', 'MissionSim', 'CommandRejected', 'SLOT_TIME_TOL_S',
           'slot_index_at']

#: A stamp within this of a slot time is for that slot.
SLOT_TIME_TOL_S = 1e-3


def slot_index_at(t_s: float, start_time_s: float, slot_s: float) -> int | None:
    """The slot k whose time start + k·slot_s is ``t_s`` (within ``SLOT_TIME_TOL_S``), else None."""
    k = round((t_s - start_time_s) / slot_s)
    return int(k) if abs(start_time_s + k * slot_s - t_s) <= SLOT_TIME_TOL_S else None


class CommandRejected(ValueError):
    """A Δv command that the simulator refuses; the message is one sentence."""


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


@dataclass
class SpacecraftState:
    spec: Spacecraft
    r_km: np.ndarray
    v_kms: np.ndarray
    commands: dict = field(default_factory=dict)   # slot index → dv_kms
    last_dv_kms: np.ndarray = field(default_factory=lambda: np.zeros(3))
    dv_total_kms: float = 0.0
    rejected: int = 0
    missed_slots: int = 0


class MissionSim:
    """True states of a set of spacecraft on a shared sim clock with a maneuver-slot grid."""

    def __init__(self, spacecraft: Sequence[Spacecraft], *, slot_s: float = 1200.0,
                 n_slots: int = 30, start_time_s: float = 0.0, truth_model: str = 'two_body',
                 max_dv_kms: float = 1.0, execution_error: ExecutionError | None = None,
                 rng: np.random.Generator | None = None, mu: float = MU_EARTH_KM3_S2) -> None:
        if not spacecraft:
            raise ValueError('at least one spacecraft is needed')
        names = [s.name for s in spacecraft]
        if len(set(names)) != len(names):
            raise ValueError(f'spacecraft names must be unique, got {names}')
        if not (math.isfinite(slot_s) and slot_s > 0):
            raise ValueError('slot_s must be a positive number of seconds')
        if n_slots < 1:
            raise ValueError('n_slots must be at least 1')
        if truth_model not in ('two_body', 'j2'):
            raise ValueError(f"truth_model must be 'two_body' or 'j2', not {truth_model!r}")
        if not (math.isfinite(max_dv_kms) and max_dv_kms > 0):
            raise ValueError('max_dv must be positive')
        if not (math.isfinite(start_time_s) and start_time_s >= 0):
            raise ValueError('start_time_s must be >= 0')
        self.slot_s, self.n_slots = float(slot_s), int(n_slots)
        self.start_time_s = float(start_time_s)
        self.truth_model, self.max_dv_kms, self.mu = truth_model, float(max_dv_kms), mu
        self.execution_error = execution_error or ExecutionError()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.t_s = self.start_time_s
        self.next_slot = 0          # the next slot whose impulse is still to be applied
        self.craft: dict[str, SpacecraftState] = {}
        for s in spacecraft:
            r, v = s.state_km()
            self.craft[s.name] = SpacecraftState(s, np.asarray(r, float), np.asarray(v, float))

    # ------------------------------------------------------------------ schedule
    @property
    def names(self) -> list[str]:
        return list(self.craft)

    @property
    def end_time_s(self) -> float:
        return self.start_time_s + self.n_slots * self.slot_s

    def slot_time(self, k: int) -> float:
        return self.start_time_s + k * self.slot_s

    @property
    def next_slot_time(self) -> float:
        return self.slot_time(self.next_slot) if self.next_slot < self.n_slots else math.inf

    @property
    def complete(self) -> bool:
        return self.next_slot >= self.n_slots and self.t_s >= self.end_time_s - 1e-9

    def slot_index(self, t_s: float) -> int | None:
        """The slot whose time is ``t_s`` (within ``SLOT_TIME_TOL_S``), else None."""
        return slot_index_at(t_s, self.start_time_s, self.slot_s)

    # ------------------------------------------------------------------ commands
    def submit_command(self, name: str, dv_kms, slot_time_s: float, frame_id: str) -> int:
        """Buffer a Δv for one slot; returns the slot index or raises ``CommandRejected``.

        A later command for the same slot replaces the earlier one (replanning).
        """
        sc = self.craft.get(name)
        if sc is None:
            raise CommandRejected(f'command for unknown spacecraft {name!r}')
        try:
            reason = self._check(dv_kms, slot_time_s, frame_id)
        except CommandRejected:
            sc.rejected += 1
            raise
        k, dv = reason
        sc.commands[k] = dv
        return k

    def _check(self, dv_kms, slot_time_s: float, frame_id: str) -> tuple[int, np.ndarray]:
        if frame_id != 'eci':
            raise CommandRejected(f"frame {frame_id!r} is not 'eci'")
        dv = np.asarray(dv_kms, dtype=float)
        if dv.shape != (3,) or not np.all(np.isfinite(dv)):
            raise CommandRejected('the Δv is not a finite 3-vector')
        if not math.isfinite(slot_time_s):
            raise CommandRejected('the stamp is not a finite time')
        norm = float(np.linalg.norm(dv))
        if norm > self.max_dv_kms + 1e-12:
            raise CommandRejected(f'|Δv| = {norm * 1000:.1f} m/s exceeds the limit of '
                                  f'{self.max_dv_kms * 1000:.1f} m/s')
        k = self.slot_index(slot_time_s)
        if k is None:
            raise CommandRejected(f'stamp {slot_time_s:.3f} s is not a slot time (slots every '
                                  f'{self.slot_s:g} s from {self.start_time_s:g} s)')
        if k < self.next_slot:
            raise CommandRejected(f'slot {k} is in the past (next slot is {self.next_slot})')
        if k >= self.n_slots:
            raise CommandRejected(f'slot {k} is beyond the last slot {self.n_slots - 1}')
        return k, dv

    def has_commands_for_next_slot(self) -> bool:
        return all(self.next_slot in sc.commands for sc in self.craft.values())

    def missing_commands(self) -> list[str]:
        return [n for n, sc in self.craft.items() if self.next_slot not in sc.commands]

    # ------------------------------------------------------------------ time
    def advance_to(self, t_s: float) -> None:
        """Propagate the truth to ``t_s``; never past the next slot's impulse."""
        if t_s > self.next_slot_time + 1e-9:
            raise ValueError('advance_to would skip a slot impulse')
        dt = t_s - self.t_s
        if dt < 0:
            raise ValueError('time does not run backwards')
        if dt > 0:
            r = np.stack([sc.r_km for sc in self.craft.values()])
            v = np.stack([sc.v_kms for sc in self.craft.values()])
            r, v = propagate(r, v, dt, model=self.truth_model, mu=self.mu)
            for j, sc in enumerate(self.craft.values()):
                sc.r_km, sc.v_kms = r[j], v[j]
        self.t_s = t_s

    def apply_slot(self) -> dict[str, np.ndarray]:
        """Apply every spacecraft's command for the current slot (idle if none).

        Must be called at the slot's time. Returns the delivered Δv per
        spacecraft (km/s); the slot then counts as executed.
        """
        k = self.next_slot
        if k >= self.n_slots or abs(self.t_s - self.slot_time(k)) > 1e-9:
            raise ValueError('apply_slot called away from a slot time')
        delivered = {}
        for name, sc in self.craft.items():
            cmd = sc.commands.pop(k, None)
            if cmd is None:
                sc.missed_slots += 1
                cmd = np.zeros(3)
            dv = self.execution_error.apply(cmd, self.rng)
            sc.v_kms = sc.v_kms + dv
            sc.last_dv_kms = dv
            sc.dv_total_kms += float(np.linalg.norm(dv))
            delivered[name] = dv
        self.next_slot += 1
        return delivered

    def elements(self, name: str):
        sc = self.craft[name]
        return elements_from_state(sc.r_km, sc.v_kms, self.mu)
