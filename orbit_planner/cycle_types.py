"""The onboard cycle's data: the slot grid, its settings and what it yields.

``orbit_planner.autonomy.OnboardCycle`` yields ``Command``, ``PlanOut`` and ``Report``
values; the planner node turns them into messages. ROS-free, numpy only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

__all__ = ['Level', 'SlotGrid', 'CycleConfig', 'Command', 'PlanOut', 'Report', 'REPLAN_WHEN',
           'Output']


class Level(IntEnum):
    """Diagnostics level, numbered as diagnostic_msgs/DiagnosticStatus."""

    OK = 0
    WARN = 1
    ERROR = 2


@dataclass(frozen=True)
class SlotGrid:
    """Slot k is at ``start_time_s + k·slot_s``, for k in 0..n_slots-1."""

    start_time_s: float = 0.0
    slot_s: float = 1200.0
    n_slots: int = 30

    def __post_init__(self) -> None:
        if not (math.isfinite(self.start_time_s) and self.start_time_s >= 0):
            raise ValueError(f'start_time_s must be >= 0, not {self.start_time_s}')
        if not (math.isfinite(self.slot_s) and self.slot_s > 0):
            raise ValueError(f'slot_s must be a positive number of seconds, not {self.slot_s}')
        if self.n_slots < 1:
            raise ValueError(f'n_slots must be at least 1, not {self.n_slots}')

    def time_s(self, k: int) -> float:
        return self.start_time_s + k * self.slot_s


#: When the cycle replans (``CycleConfig.replan_when``).
REPLAN_WHEN = ('auto', 'needed', 'every_slot')


@dataclass(frozen=True)
class CycleConfig:
    """How the cycle plans and when it stops a plan early (wall and sim time)."""

    replan: bool = True
    # 'needed': keep the plan while its prediction from the measured state still meets the
    # goal tolerance (and stays feasible), replan otherwise; 'every_slot': always replan;
    # 'auto': 'needed' for the fuel objective, 'every_slot' for the paper's (see keep_plan).
    replan_when: str = 'auto'
    replan_generations: int = 40
    plan_deadline_s: float = math.inf    # wall time per GA run; inf in campaigns (determinism)
    # Sim seconds before a slot at which its plan stops, so the command arrives in time
    # when the simulator does not hold its clock (see README "The planner's cycle").
    command_margin_s: float = 300.0
    seed: int = 0
    backend: str = 'auto'
    # refine continuous: the fraction of goal_tolerance a refined plan leaves free, so that
    # execution errors and J2 do not push a kept plan over it (issue #19; campaign of 40 runs,
    # J2 and errors: success 90.6 % with 0.5, 97.5 % with 0.75, 93.8 % without refinement).
    refine_margin: float = 0.75

    def __post_init__(self) -> None:
        if self.replan_when not in REPLAN_WHEN:
            raise ValueError(f'replan_when must be one of {", ".join(REPLAN_WHEN)}, '
                             f'not {self.replan_when!r}')
        if self.replan_generations < 0:
            raise ValueError(f'replan_generations must be >= 0, not {self.replan_generations}')
        if not self.plan_deadline_s > 0:
            raise ValueError(f'plan_deadline_s must be > 0, not {self.plan_deadline_s}')
        if not (math.isfinite(self.command_margin_s) and self.command_margin_s >= 0):
            raise ValueError(f'command_margin_s must be >= 0, not {self.command_margin_s}')


@dataclass(frozen=True)
class Command:
    """Δv for one slot: ``dv_kms`` (3,) in ECI, to be applied at ``t_s``."""

    slot: int
    t_s: float
    dv_kms: NDArray[np.float64]


@dataclass(frozen=True)
class PlanOut:
    """A plan from slot ``first_slot``: Δv ``(n, 3)`` km/s and predicted positions ``(n, 3)`` km."""

    first_slot: int
    t_s: float
    slot_s: float
    dv_kms: NDArray[np.float64]
    positions_km: NDArray[np.float64]


@dataclass(frozen=True)
class Report:
    """One diagnostics status: level, a one-line message and named values."""

    slot: int
    level: Level
    message: str
    values: dict = field(default_factory=dict)


Output = Command | PlanOut | Report
