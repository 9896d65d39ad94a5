"""The simulator's record of each spacecraft (``SpacecraftState``: its truth, commands,
counters, mass and safety status) and of what it reports once (``SimEvent``);
``orbit_sim.mission.MissionSim`` holds and updates them."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from orbit_sim.burns import BurnRecord
from orbit_sim.scenario import Spacecraft
from orbit_sim.spacecraft import dv_capacity_kms

__all__ = ['SimEvent', 'SpacecraftState']


class SimEvent(NamedTuple):
    """Something the simulator reports once: sim time, level, spacecraft, one sentence."""

    t_s: float
    level: str          # 'info' | 'warn' | 'error'
    name: str
    text: str


@dataclass
class SpacecraftState:
    """One spacecraft's truth: state, commands, counters, mass and safety status."""

    spec: Spacecraft
    r_km: np.ndarray
    v_kms: np.ndarray
    commands: dict = field(default_factory=dict)   # slot index → dv_kms
    arrivals: dict = field(default_factory=dict)   # slot index → sim time it arrived (s)
    last_dv_kms: np.ndarray = field(default_factory=lambda: np.zeros(3))
    dv_total_kms: float = 0.0
    rejected: int = 0
    missed_slots: int = 0
    propellant_left_kg: float = 0.0
    refused_burns: int = 0
    late_commands: int = 0                         # refused: arrived after their ignition
    lost: bool = False
    lost_time_s: float = math.nan
    lost_reason: str = ''
    perigee_alt_km: float = math.nan
    perigee_low: bool = False
    escaping: bool = False                         # unbound orbit (specific energy >= 0)
    last_burn: BurnRecord | None = None            # the last burn flown (orbit_sim.burns)
    burn_s_total: float = 0.0
    burn_s_max: float = 0.0
    burn_loss_kms: float = 0.0                     # Σ delivered |Δv| − |equivalent impulse|
    #: The engine's true thrust over its datasheet's (1: as specified); nobody tells the
    #: planner (the navigation filter estimates it). Scales every burn like a magnitude
    #: execution error: the thrust and the mass flow over the commanded burn time.
    thrust_scale: float = 1.0

    @property
    def dry_mass_kg(self) -> float:
        return self.spec.propulsion.dry_mass_kg

    @property
    def mass_kg(self) -> float:
        """Current mass, dry plus the propellant left (kg)."""
        return self.dry_mass_kg + self.propellant_left_kg

    @property
    def propellant_used_kg(self) -> float:
        return self.spec.propulsion.propellant_kg - self.propellant_left_kg

    @property
    def dv_left_kms(self) -> float:
        """Δv the propellant left can still deliver (km/s)."""
        return float(dv_capacity_kms(self.mass_kg, self.dry_mass_kg,
                                     self.spec.propulsion.isp_s))
