"""Named planner profiles: the paper's settings and the fuel-aware product (pure, no rclpy).

A profile bundles the plan encoding and the objective; the objective brings
its own search settings. ``ga_config`` applies a profile, then the user's
overrides of single settings, and validates the result with one clear error:

* ``paper``: inertial ±x/±y/±z, one level of 200 m/s, the goal fitness alone
  (``orbit_autonomy reproduce`` defaults to it: it reproduces the paper);
* ``fuel``: the local VNB frame, four levels (50, 100, 200, 400 m/s) along the
  axes and the diagonals between them, reach ``goal_tolerance`` with the
  least Δv (the demo and the nodes default to it).

``--profile paper --objective fuel`` is the paper's encoding made fuel-aware.
"""
from __future__ import annotations

from dataclasses import fields, replace
from typing import Any, Mapping, Sequence

from orbit_planner.types import REFINE_MODES
from orbit_planner.types import GAConfig

__all__ = ['PROFILES', 'OBJECTIVE_SETTINGS', 'REFINE_SETTINGS', 'ga_config', 'parse_levels_mps',
           'describe', 'settings_of']

PROFILES: dict[str, dict[str, Any]] = {
    'paper': {'frame': 'eci', 'dv_levels_kms': (0.2,), 'directions': 'axes',
              'objective': 'paper', 'refine': 'none'},
    # refine: the best plan's burns made continuous (orbit_planner.refine.search).
    'fuel': {'frame': 'vnb', 'dv_levels_kms': (0.05, 0.1, 0.2, 0.4), 'directions': 'diagonal',
             'objective': 'fuel', 'refine': 'continuous'},
}

#: Search settings that come with an objective (README "The fuel objective" says why).
OBJECTIVE_SETTINGS: dict[str, dict[str, Any]] = {
    # The paper's GA: uniform random genes; the window search up to ~700 plans a window.
    'paper': {'idle_prob': None, 'polish_rounds': 20, 'polish_width': 0},
    # Sparse random plans (most genes idle), a Δv penalty of 0.5 per Δv_ref while evolving,
    # a longer lexicographic local search of single-gene and transfer moves, and three
    # evolutions of 67 generations (about the paper's 200 in all) of which the best one
    # wins (two of 100 left one run of 60 at 1.504 x dv_ref; three: worst 1.452).
    'fuel': {'idle_prob': 0.9, 'fuel_weight': 0.5, 'polish_rounds': 200, 'polish_width': 0,
             'restarts': 3, 'generations': 67},
}


#: Search settings that come with the continuous refinement (of either encoding with the
#: fuel objective): one evolution of 30 generations is enough when its best plan is refined.
#: The restarts were there to remove tails of poor structure, which the refinement removes:
#: on the five worst reproduce pairs x 5 seeds (evolutions of 67 generations) the median
#: Δv/dv_ref was 0.979-1.252 with one evolution and 0.982-1.249 with three, each refined
#: (issue #19), for a third of the GA's work. The refined Δv does not depend on the
#: evolution's length either: over 15 seeds of the 12 pairs, plan / SLSQP peer at the median
#: pair was 1.0003 (20 generations), 1.0002 (30), 1.0002 (40) and 1.0003 (67), and 30 takes
#: 17 % fewer plan evaluations than 67 (the paper's encoding with the fuel objective, seeds
#: 0-4: 1.0000 with 30, 1.0001 with 67). The local search stops two rounds after
#: its plan reaches the tolerance (``polish_past_goal``): its later rounds trim Δv in
#: discrete steps, which the refinement does continuously.
REFINE_SETTINGS: dict[str, dict[str, Any]] = {'none': {},
                                              'continuous': {'restarts': 1, 'generations': 30,
                                                             'polish_past_goal': 2}}


def parse_levels_mps(text: str | Sequence[float]) -> tuple[float, ...]:
    """Impulse levels in m/s from ``'50,100,200'`` or a sequence; km/s out. One clear error."""
    items = text.split(',') if isinstance(text, str) else list(text)
    try:
        levels = tuple(float(x) for x in items if str(x).strip() != '')
    except ValueError:
        raise ValueError(f'impulse levels must be numbers in m/s separated by commas, '
                         f'got {text!r}') from None
    if not levels:
        raise ValueError('at least one impulse level (m/s) is needed')
    bad = [x for x in levels if not (x > 0 and x < float('inf'))]
    if bad:
        raise ValueError(f'impulse levels must be finite and > 0 m/s, got {bad[0]:g}')
    return tuple(x / 1000.0 for x in levels)


def ga_config(profile: str = 'paper', *, frame: str | None = None,
              dv_levels_kms: Sequence[float] | None = None, directions: str | None = None,
              objective: str | None = None, goal_tolerance: float | None = None,
              refine: str | None = None, base: GAConfig | None = None,
              **settings: Any) -> GAConfig:
    """A GAConfig from a profile, then single-setting overrides (None keeps the profile's).

    ``settings`` are further GAConfig fields (generations, pop_size, ...). ``refine``
    (none, continuous) defaults to the profile's, or none for the paper objective.
    """
    if profile not in PROFILES:
        raise ValueError(f'unknown profile {profile!r}; expected one of {", ".join(PROFILES)}')
    chosen = dict(PROFILES[profile])
    for key, value in (('frame', frame), ('dv_levels_kms', dv_levels_kms),
                       ('directions', directions), ('objective', objective)):
        if value is not None:
            chosen[key] = tuple(value) if key == 'dv_levels_kms' else value
    if chosen['objective'] not in OBJECTIVE_SETTINGS:
        raise ValueError(f'unknown objective {chosen["objective"]!r}; expected one of '
                         f'{", ".join(OBJECTIVE_SETTINGS)}')
    chosen.update(OBJECTIVE_SETTINGS[chosen['objective']])
    chosen['refine'] = _refine_mode(chosen, refine)
    chosen.update(REFINE_SETTINGS[chosen['refine']])
    if goal_tolerance is not None:
        chosen['goal_tolerance'] = goal_tolerance
    names = {f.name for f in fields(GAConfig)}
    unknown = sorted(set(settings) - names)
    if unknown:
        raise ValueError(f'unknown GA setting {unknown[0]!r}')
    chosen.update({k: v for k, v in settings.items() if v is not None})
    return replace(base, **chosen) if base is not None else GAConfig(**chosen)


def _refine_mode(chosen: Mapping[str, Any], refine: str | None) -> str:
    """The refine setting: the user's, else the profile's (none for the paper objective)."""
    if refine is not None:
        if refine not in REFINE_MODES:
            raise ValueError(f'unknown refine {refine!r}; expected one of '
                             f'{", ".join(REFINE_MODES)}')
        return refine
    return chosen['refine'] if chosen['objective'] == 'fuel' else 'none'


def describe(cfg: GAConfig) -> str:
    """One line naming the encoding and the objective, for logs and tables."""
    levels = '/'.join(f'{x * 1000:g}' for x in cfg.dv_levels_kms)
    obj = f'fuel (tolerance {cfg.goal_tolerance:g})' if cfg.objective == 'fuel' else 'paper'
    refine = ', refine continuous' if cfg.refine == 'continuous' else ''
    return f'frame {cfg.frame}, {cfg.directions}, levels {levels} m/s, objective {obj}{refine}'


def settings_of(cfg: GAConfig) -> Mapping[str, Any]:
    """The config as a plain dict (JSON output)."""
    return {f.name: getattr(cfg, f.name) for f in fields(cfg)}
