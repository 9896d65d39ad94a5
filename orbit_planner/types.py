"""The planner's shared types: its settings, what a batch of plans scores, the slot grid,
and what the onboard cycle yields.

The leaf of ``orbit_planner``: the search, the refinement, the cycle, the node and the ROS
adapter all take these, and this module imports from the package only the two formula
modules a ``GAConfig`` validates its encoding with (``orbit_planner.flight.encoding``,
``orbit_planner.flight.thrust``), which import nothing of the package. The modes
(``OBJECTIVES``, ``REFINE_MODES``, ``REPLAN_WHEN``, ``BURN_MODELS``) are here too.
``orbit_planner.onboard.cycle.OnboardCycle`` yields ``Command``, ``PlanOut`` and ``Report``
values; the planner node turns them into messages. ROS-free, numpy only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from orbit_planner.flight.thrust import capped_levels_kms
from orbit_planner.flight.encoding import PlanEncoding
from orbit_sim.dynamics import MU_EARTH_KM3_S2, R_EARTH_KM, Elements
from orbit_sim.spacecraft import STEERINGS

__all__ = ['Level', 'SlotGrid', 'CycleConfig', 'Command', 'PlanOut', 'Report', 'REPLAN_WHEN',
           'Output', 'GAConfig', 'Evaluation', 'OBJECTIVES', 'REFINE_MODES', 'BURN_MODELS']

#: The GA's objectives: the paper's fitness alone, or the least Δv within a tolerance.
OBJECTIVES = ('paper', 'fuel')
#: Values of ``GAConfig.refine`` (``orbit_planner.refine.search``).
REFINE_MODES = ('none', 'continuous')
#: How the planner models its engine: finite burns (capped levels, finite prediction) when
#: the thrust is finite, or impulses.
BURN_MODELS = ('finite', 'impulsive')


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


@dataclass(frozen=True)
class GAConfig:
    """GA and plan settings; defaults are the paper's values or documented choices."""

    n_slots: int = 30                 # the paper: thirty impulses
    slot_s: float = 1200.0            # the paper: one every 20 minutes
    frame: str = 'eci'                # 'eci' (the paper) or 'vnb' (local orbital frame)
    dv_levels_kms: tuple[float, ...] = (0.2,)   # impulse sizes (the paper: one, see README)
    directions: str = 'axes'          # 'axes' (±1, ±2, ±3: the paper) or 'diagonal' (+12)
    objective: str = 'paper'          # 'paper' (goal fitness) or 'fuel' (tolerance, least Δv)
    goal_tolerance: float = 0.01      # fuel: the fitness a plan must reach
    fuel_weight: float = 0.01         # fuel: evolution penalty per Δv_ref of Δv
    idle_prob: float | None = None    # P(idle) of a random gene; None: uniform (the paper)
    dv_budget_kms: float = math.inf   # Δv the propellant on board can give (rocket equation)
    pop_size: int = 100               # per population (two populations)
    generations: int = 200            # the paper: 200 generations
    elite: int = 20                   # best plans kept unchanged per population (see README)
    mutation_rate: float = 0.02       # per gene, even where the parents agree
    interbreed_every: int = 5         # the paper: every five generations
    stagnation_generations: int = 12  # no improvement this long in both → immigrants
    stagnation_tol: float = 1e-6      # an improvement smaller than this is none
    immigrant_keep_prob: float = 0.8  # immigrant genes copied from the best plan
    polish_rounds: int = 20           # final window local search (0 = the paper's GA)
    polish_width: int = 0             # widest window of the local search (0: ~700 plans)
    restarts: int = 1                 # independent evolutions + polish; the best one wins
    transfer_tries: int = 4           # fuel polish: samples of transfer moves in a row that
                                      # may bring nothing before it stops
    #: fuel polish: rounds it may take once the plan is within goal_tolerance (None: no
    #: such stop). With the continuous refinement 2: the refinement trims the Δv.
    polish_past_goal: int | None = None
    min_perigee_alt_km: float = 200.0
    mu: float = MU_EARTH_KM3_S2
    #: Finite burns (orbit_planner.flight.thrust): (thrust N, Isp s, mass kg at the start); the
    #: levels are then capped to what one slot's burn delivers. None: impulses.
    engine: tuple[float, float, float] | None = None
    #: How a finite burn points (``orbit_sim.spacecraft.STEERINGS``), as the simulator's
    #: ``<sc>.steering``: the finite-burn prediction flies it so.
    steering: str = 'inertial'
    #: The mass at the plan's first slot (kg), which its finite burns are flown from (the
    #: refinement's); None: the engine's start mass (``engine``).
    mass_kg: float | None = None
    refine: str = 'none'              # 'continuous': refine the best plan's burns (fuel only)
    #: The largest |Δv| of one command (km/s): levels and refined burns are capped to it.
    #: The simulator's max_dv_mps default (1000 m/s); a planner node takes its /mission's.
    max_burn_kms: float = 1.0
    refine_margin: float = 0.0        # refinement: fraction of goal_tolerance left free
    #: refinement: the engine's 1-σ execution errors (as the simulator's parameters of the
    #: same names) the last two slots' burns are sized for, since their errors are never
    #: measured (``orbit_planner.refine.uncorrected_burns``, within refine_margin); 0 and 0, or
    #: refine_margin 0: no such bound.
    exec_error_magnitude: float = 0.0
    exec_error_pointing_deg: float = 0.0

    def __post_init__(self) -> None:
        # Sorted, as the encoding keeps them (smallest first), so both say the same.
        object.__setattr__(self, 'dv_levels_kms',
                           tuple(sorted(float(x) for x in self.dv_levels_kms)))
        checks = [
            (self.n_slots >= 1, 'n_slots must be >= 1'),
            (self.slot_s > 0, 'slot_s must be > 0'),
            (self.objective in OBJECTIVES,
             f'objective must be one of {", ".join(OBJECTIVES)}, not {self.objective!r}'),
            (np.isfinite(self.goal_tolerance) and self.goal_tolerance > 0,
             f'goal_tolerance must be finite and > 0, got {self.goal_tolerance}'),
            (np.isfinite(self.fuel_weight) and self.fuel_weight >= 0,
             f'fuel_weight must be finite and >= 0, got {self.fuel_weight}'),
            (not np.isnan(self.dv_budget_kms) and self.dv_budget_kms >= 0,
             f'dv_budget_kms must be >= 0, got {self.dv_budget_kms}'),
            (self.idle_prob is None or 0.0 <= self.idle_prob < 1.0,
             f'idle_prob must be in [0, 1) or None, got {self.idle_prob}'),
            (self.pop_size >= 4, 'pop_size must be >= 4'),
            (self.generations >= 0, 'generations must be >= 0'),
            (0 <= self.elite < self.pop_size, 'elite must be in [0, pop_size)'),
            (0.0 <= self.mutation_rate <= 1.0, 'mutation_rate must be in [0, 1]'),
            (self.interbreed_every >= 1, 'interbreed_every must be >= 1'),
            (self.stagnation_generations >= 1, 'stagnation_generations must be >= 1'),
            (0.0 <= self.immigrant_keep_prob <= 1.0, 'immigrant_keep_prob must be in [0, 1]'),
            (self.polish_rounds >= 0, 'polish_rounds must be >= 0'),
            (self.polish_width >= 0, 'polish_width must be >= 0'),
            (self.restarts >= 1, 'restarts must be >= 1'),
            (self.transfer_tries >= 1, 'transfer_tries must be >= 1'),
            (self.polish_past_goal is None or self.polish_past_goal >= 0,
             f'polish_past_goal must be >= 0 or None, not {self.polish_past_goal}'),
            (self.min_perigee_alt_km > -R_EARTH_KM, 'min_perigee_alt_km is below the centre'),
            (self.steering in STEERINGS,
             f'steering must be one of {", ".join(STEERINGS)}, not {self.steering!r}'),
        ]
        checks += _refine_checks(self)
        for ok, msg in checks:
            if not ok:
                raise ValueError(msg)
        self.encoding  # validates frame and levels  # noqa: B018

    @property
    def encoding(self) -> PlanEncoding:
        """The plan encoding: the levels capped to one slot's burn (``engine``) and to the
        largest command the simulator accepts (``max_burn_kms``), equal ones merged."""
        levels = self.dv_levels_kms if self.engine is None else \
            capped_levels_kms(self.dv_levels_kms, self.engine, self.slot_s)
        if max(levels) > self.max_burn_kms:
            levels = tuple(dict.fromkeys(min(x, self.max_burn_kms) for x in levels))
        return PlanEncoding(self.frame, levels, self.directions)

    @property
    def n_values(self) -> int:
        return self.encoding.n_values


def _refine_checks(cfg: GAConfig) -> list[tuple[bool, str]]:
    """The ``refine`` setting's checks: a known mode, and continuous only for the fuel
    objective (the paper's objective has no Δv to lower)."""
    return [(cfg.refine in REFINE_MODES,
             f'refine must be one of {", ".join(REFINE_MODES)}, not {cfg.refine!r}'),
            (cfg.refine == 'none' or cfg.objective == 'fuel',
             f'refine {cfg.refine!r} needs the fuel objective, not {cfg.objective!r}'),
            (cfg.max_burn_kms > 0, f'max_burn_kms must be > 0, not {cfg.max_burn_kms}'),
            (0.0 <= cfg.refine_margin < 1.0,
             f'refine_margin must be in [0, 1), not {cfg.refine_margin}'),
            (math.isfinite(cfg.exec_error_magnitude) and 0.0 <= cfg.exec_error_magnitude < 1.0,
             f'exec_error_magnitude must be in [0, 1), not {cfg.exec_error_magnitude}'),
            (math.isfinite(cfg.exec_error_pointing_deg)
             and 0.0 <= cfg.exec_error_pointing_deg < 90.0,
             f'exec_error_pointing_deg must be in [0, 90), not {cfg.exec_error_pointing_deg}')]


class Evaluation(NamedTuple):
    """A batch of plans, ``(M,)`` each: goal fitness (``INFEASIBLE`` when infeasible),
    feasibility, total Δv (km/s), the score the evolution ranks by, the lexicographic
    score of the final search, and the elements of each final orbit."""

    fitness: NDArray[np.float64]
    feasible: NDArray[np.bool_]
    elements: Elements
    dv_kms: NDArray[np.float64]
    score: NDArray[np.float64]
    lex: NDArray[np.float64]
