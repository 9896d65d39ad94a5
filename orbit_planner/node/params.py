"""The planner node's parameters and what they build (pure, no rclpy).

``PLANNER_PARAMS`` is the one table the node declares from, checks sets
against, and the README renders. ``settings_from`` turns a full set of values
into the goal, GA settings and cycle settings, raising ``ValueError`` with one
sentence for a combination that cannot work, so a bad start-up value and a bad
``ros2 param set`` are refused with the same words.

What may change at run time takes effect at the next plan (``RUNTIME``): the
goal and its targets (a new goal retargets the spacecraft from the next slot),
the GA settings, ``replan`` and the cycle's deadlines. The spacecraft, its
tank, the slot grid and the backend are fixed at start-up (read-only).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from orbit_planner.types import REPLAN_WHEN, CycleConfig
from orbit_planner.fleet.constellation import BUNDLED_CONSTELLATION, PATTERNS, Constellation
from orbit_planner.flight.thrust import engine_of
from orbit_planner.types import BURN_MODELS
from orbit_planner.fleet.negotiation import FleetMember
from orbit_planner.types import REFINE_MODES
from orbit_planner.types import GAConfig
from orbit_sim.goals import PRESETS, Goal, goal_from_name
from orbit_planner.search.profiles import PROFILES, ga_config, parse_levels_mps
from orbit_planner.onboard.timeline import Timeline, parse_timeline
from orbit_sim.parameters import ParamSpec, with_default
from orbit_sim.scenario import DEFAULT_SPACECRAFT
from orbit_sim.spacecraft import DEFAULT_PROPULSION, STEERINGS, Propulsion

__all__ = ['PLANNER_PARAMS', 'TARGETS', 'RUNTIME', 'PlannerSettings', 'settings_from',
           'goal_from_values', 'ga_config_from_values', 'propulsion_from_values',
           'constellation_from_values', 'fleet_options_from_values',
           'planner_specs', 'engine_from_values', 'timeline_from_values']

TARGETS = ('a_km', 'e', 'i_deg', 'raan_deg', 'argp_deg', 'u_deg')
_NAN = math.nan
_RO = dict(read_only=True)
_TARGET_RANGES = {'a_km': (6378.137, 1e7, 'km', 'semi-major axis'),
                  'e': (0.0, 0.999999, '1', 'eccentricity'),
                  'i_deg': (0.0, 180.0, 'deg', 'inclination'),
                  'raan_deg': (-360.0, 360.0, 'deg', 'right ascension of the ascending node'),
                  'argp_deg': (-360.0, 360.0, 'deg', 'argument of perigee'),
                  'u_deg': (-360.0, 360.0, 'deg', 'argument of latitude at the end of the '
                            'horizon (time-dependent: in-plane phasing)')}

PLANNER_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec('spacecraft', '', "the spacecraft planned for ('' = the last namespace part)",
              doc_default="'' (namespace)", **_RO),
    ParamSpec('goal', 'polar_circular', 'goal preset, or custom (from the target_* '
              'parameters), or constellation (the fleet negotiates the plane, from the '
              'constellation_* parameters; start-up only); a change retargets from the next slot',
              choices=('custom', 'constellation', *sorted(PRESETS))),
    ParamSpec('timeline', '', "the mission as phases 'goal@slot, goal@slot' (a preset or "
              "custom per phase; deadlines increasing, at most n_slots); '' = goal alone, due "
              'at the last slot; a run-time goal set replaces the rest of the timeline'),
    ParamSpec('constellation_planes', BUNDLED_CONSTELLATION.n_planes, 'constellation goal: '
              'number of Walker planes', '', (1, 64), integer_range=True, **_RO),
    ParamSpec('constellation_pattern', BUNDLED_CONSTELLATION.pattern, 'constellation goal: '
              'star (RAAN0 + k 180°/N) or delta (RAAN0 + k 360°/N)', choices=PATTERNS, **_RO),
    ParamSpec('constellation_raan0_deg', BUNDLED_CONSTELLATION.raan0_deg, 'constellation '
              "goal: RAAN of plane 0", 'deg', (-360.0, 360.0), **_RO),
    ParamSpec('constellation_i_deg', BUNDLED_CONSTELLATION.i_deg, 'constellation goal: '
              'inclination of every plane', 'deg', (0.0, 180.0), **_RO),
    ParamSpec('constellation_a_km', _NAN, 'constellation goal: common semi-major axis (NaN = '
              'circularise at apoapsis; required with constellation_slots > 1)', 'km',
              (6378.137, 1e7), unset=_NAN, **_RO),
    ParamSpec('constellation_slots', BUNDLED_CONSTELLATION.slots_per_plane, 'constellation '
              'goal: slots per plane S, 360°/S apart in argument of latitude (1 = planes only)',
              '', (1, 64), integer_range=True, **_RO),
    ParamSpec('constellation_phasing', BUNDLED_CONSTELLATION.phasing, 'constellation goal: '
              'Walker phasing F (0..planes-1): plane k+1 is F 360°/(P S) ahead (S > 1)', '',
              (0, 63), integer_range=True, **_RO),
    ParamSpec('constellation_u0_deg', BUNDLED_CONSTELLATION.u0_deg, 'constellation goal: '
              'argument of latitude of slot (0, 0) at the mission end (S > 1)', 'deg',
              (-360.0, 360.0), **_RO),
    ParamSpec('fleet_period_s', 0.2, 'fleet negotiation: wall seconds between heartbeats', 's',
              (0.001, 60.0), **_RO),
    ParamSpec('fleet_heartbeat_timeout_s', 2.0, 'fleet negotiation: a member not heard this '
              'long is dropped (> fleet_period_s)', 's', (0.002, 3600.0), **_RO),
    ParamSpec('fleet_join_timeout_s', 5.0, 'fleet negotiation: how long an expected member '
              'never heard holds it open', 's', (0.001, 3600.0), **_RO),
    ParamSpec('fleet_test_drop_rate', 0.0, 'test hook: fraction of received fleet messages '
              'dropped at random (seeded; 0 in operation)', '1', (0.0, 0.99), **_RO),
    ParamSpec('fleet_test_seed', 0, 'test hook: seed of the dropped messages', '',
              (0, 2**31 - 1), integer_range=True, **_RO),
    *(ParamSpec(f'target_{k}', _NAN, f'custom goal: target {text} (NaN = not a term)', unit,
                (lo, hi), unset=_NAN) for k, (lo, hi, unit, text) in _TARGET_RANGES.items()),
    *(ParamSpec(f'weight_{k}', 1.0, f'custom goal: weight of the target_{k} term', '1',
                (0.0, 1e6)) for k in TARGETS),
    ParamSpec('profile', 'fuel', 'planner profile: the plan encoding and objective',
              choices=tuple(PROFILES)),
    ParamSpec('frame', '', "impulse frame ('' = the profile's)", choices=('eci', 'vnb'),
              unset=''),
    ParamSpec('dv_levels_mps', [0.0], "impulse sizes ([0.0] = the profile's)", 'm/s',
              (0.0, 1e5), doc_default='[0.0] (profile)'),
    ParamSpec('directions', '', "impulse directions ('' = the profile's)",
              choices=('axes', 'diagonal'), unset=''),
    ParamSpec('objective', '', "objective ('' = the profile's)", choices=('paper', 'fuel'),
              unset=''),
    ParamSpec('refine', '', "continuous: refine the GA's best plan as free ECI burns (least "
              "Δv within goal_tolerance); none: the GA's discrete plan ('' = the profile's)",
              choices=REFINE_MODES, unset=''),
    ParamSpec('exec_error_magnitude', 0.0, "refine continuous: the engine's 1σ relative "
              "error of |Δv| (as the simulator's); the last two slots' burns are sized for it "
              "(0 = no bound)", '1', (0.0, 1.0), **_RO),
    ParamSpec('exec_error_pointing_deg', 0.0, "refine continuous: the engine's 1σ pointing "
              "error (as the simulator's); the last two slots' burns are sized for it "
              "(0 = no bound)", 'deg', (0.0, 90.0), **_RO),
    ParamSpec('goal_tolerance', _NAN, "fuel objective: fitness to reach (NaN = the profile's)",
              '1', (1e-9, 10.0), unset=_NAN),
    ParamSpec('pop_size', 0, "GA plans per population (0 = the profile's)", '', (4, 100000),
              integer_range=True, unset=0),
    ParamSpec('elite', 0, "GA plans kept per population, < pop_size (0 = the profile's)", '',
              (1, 100000), integer_range=True, unset=0),
    ParamSpec('generations', 0, "GA generations of a fresh plan (0 = the profile's)", '',
              (1, 100000), integer_range=True, unset=0),
    ParamSpec('polish_rounds', 0, "local-search rounds (0 = the profile's)", '', (1, 100000),
              integer_range=True, unset=0),
    ParamSpec('mutation_rate', _NAN, "GA mutation rate per gene (NaN = the profile's)", '1',
              (0.0, 1.0), unset=_NAN),
    ParamSpec('min_perigee_alt_km', 200.0, 'plans below this perigee altitude are infeasible',
              'km', (0.0, 1e5)),
    ParamSpec('dry_mass_kg', DEFAULT_PROPULSION.dry_mass_kg, 'dry mass (the Δv budget)', 'kg',
              (1e-3, 1e7), doc_default='bundled', **_RO),
    ParamSpec('propellant_kg', DEFAULT_PROPULSION.propellant_kg, 'propellant at start (the '
              'Δv budget)', 'kg', (0.0, 1e7), doc_default='bundled', **_RO),
    ParamSpec('isp_s', DEFAULT_PROPULSION.isp_s, 'specific impulse (the Δv budget)', 's',
              (1.0, 1e5), doc_default='bundled', **_RO),
    ParamSpec('thrust_n', DEFAULT_PROPULSION.thrust_n, 'engine thrust: levels are capped to '
              "one slot's burn (inf = impulses)", 'N', number=True,
              doc_default='bundled (400)', **_RO),
    ParamSpec('steering', 'inertial', "how a finite burn points, as the simulator's "
              '<sc>.steering: fixed inertially along the command, or fixed in the local VNB '
              'frame', choices=STEERINGS, **_RO),
    ParamSpec('burn_model', 'finite', 'finite: cap the levels and predict the plan with '
              'finite burns (when thrust_n is finite); impulsive: plan as impulses',
              choices=BURN_MODELS, **_RO),
    ParamSpec('replan', True, 'replan the remaining slots after every slot'),
    ParamSpec('replan_when', CycleConfig.replan_when, "when to replan: 'needed' keeps a plan "
              "whose prediction still meets goal_tolerance (a refined plan: halfway into its "
              "margin), 'every_slot' always replans, "
              "'auto' is needed for the fuel objective", choices=REPLAN_WHEN),
    ParamSpec('replan_generations', 40, 'GA generations of a warm-started replan', '',
              (0, 100000), integer_range=True),
    ParamSpec('plan_deadline_s', 10.0, 'wall seconds one GA run may take', 's', (0.001, 1e6)),
    ParamSpec('command_margin_s', CycleConfig.command_margin_s, 'free-running sim: sim '
              'seconds before a slot at which its plan stops', 's', (0.0, 1e7)),
    ParamSpec('seed', 0, 'seed of the GA (slot k plans with [seed, k])', '', (0, 2**31 - 1),
              integer_range=True),
    ParamSpec('backend', 'auto', 'GA kernel', choices=('auto', 'numba', 'numpy'), **_RO),
    ParamSpec('mission_start_s', _NAN, 'slot grid override: sim time of slot 0 (NaN = from '
              '/mission)', 's', (0.0, 1e12), unset=_NAN, **_RO),
    ParamSpec('slot_s', _NAN, 'slot grid override: seconds between slots (NaN = from '
              '/mission)', 's', (1.0, 1e7), unset=_NAN, **_RO),
    ParamSpec('n_slots', 0, 'slot grid override: number of slots (0 = from /mission)', '',
              (1, 100000), integer_range=True, unset=0, **_RO),
    ParamSpec('navigation', 'truth', "what the plans start from: 'truth' (the simulator's "
              "state) or 'gnss' (orbit_nav's estimate, its covariance in the keep/replan "
              'rule, and its engine calibration)', choices=('truth', 'gnss'), **_RO),
    ParamSpec('state_topic', '', "the state subscribed to ('' = state for truth, "
              'odometry/filtered for gnss; relative names resolve in the namespace)', **_RO),
    ParamSpec('calibrate_engine', True, "navigation gnss: plan and command with the thrust "
              'scale orbit_nav estimates (engine/calibration)', **_RO),
    ParamSpec('mission_wait_s', 2.0, 'wall seconds to wait for /mission before the bundled '
              'grid', 's', (0.0, 3600.0), **_RO),
    ParamSpec('autostart', True, 'configure and activate at start-up (false: wait for '
              'lifecycle transitions)', **_RO),
)

#: Parameters that take effect at the next plan when set at run time.
RUNTIME = frozenset(s.name for s in PLANNER_PARAMS if not s.read_only)


def planner_specs(craft: str) -> list[ParamSpec]:
    """The table with ``craft``'s bundled tank as the propulsion defaults."""
    bundled = {s.name: s.propulsion for s in DEFAULT_SPACECRAFT}.get(craft, DEFAULT_PROPULSION)
    out = []
    for s in PLANNER_PARAMS:
        if s.name in ('dry_mass_kg', 'propellant_kg', 'isp_s', 'thrust_n'):
            s = with_default(s, getattr(bundled, s.name))
        out.append(s)
    return out


def constellation_from_values(v: Mapping[str, Any]) -> Constellation | None:
    """The constellation design for ``goal: constellation`` (None for another goal)."""
    if str(v.get('goal', '')) != 'constellation':
        return None
    b = BUNDLED_CONSTELLATION
    return Constellation(n_planes=int(v.get('constellation_planes', b.n_planes)),
                         pattern=str(v.get('constellation_pattern', b.pattern)),
                         raan0_deg=float(v.get('constellation_raan0_deg', b.raan0_deg)),
                         i_deg=float(v.get('constellation_i_deg', b.i_deg)),
                         a_km=float(v.get('constellation_a_km', _NAN)),
                         slots_per_plane=int(v.get('constellation_slots', b.slots_per_plane)),
                         phasing=int(v.get('constellation_phasing', b.phasing)),
                         u0_deg=float(v.get('constellation_u0_deg', b.u0_deg)))


def fleet_options_from_values(v: Mapping[str, Any]) -> dict[str, float]:
    """The negotiation's timing and test hook (``FleetLink`` options), checked."""
    timing = {k: float(v.get(f'fleet_{k}', d)) for k, d in
              (('period_s', 0.2), ('heartbeat_timeout_s', 2.0), ('join_timeout_s', 5.0))}
    FleetMember('check', '', [0.0], (), 0.0, **timing)     # one sentence if inconsistent
    return {**timing, 'drop_rate': float(v.get('fleet_test_drop_rate', 0.0)),
            'drop_seed': int(v.get('fleet_test_seed', 0))}


def goal_from_values(v: Mapping[str, Any]) -> Goal:
    """A preset by name, ``custom`` from the target_* values (NaN = unused), or for
    ``constellation`` target 0, which stands in until the fleet has agreed."""
    name = str(v.get('goal', 'polar_circular'))
    if name == 'constellation':
        return constellation_from_values(v).goal_of_target(0)
    if name != 'custom':
        return goal_from_name(name)
    used = {k: float(v[f'target_{k}']) for k in TARGETS
            if not math.isnan(float(v.get(f'target_{k}', _NAN)))}
    if not used:
        raise ValueError("goal 'custom' needs at least one target_* parameter "
                         f'({", ".join("target_" + k for k in TARGETS)})')
    return Goal('custom', used, {k: float(v.get(f'weight_{k}', 1.0)) for k in used})


def ga_config_from_values(v: Mapping[str, Any]) -> GAConfig:
    """The GA settings: the profile, then single-setting overrides (unset keeps the profile's)."""
    levels = [float(x) for x in v.get('dv_levels_mps', [0.0])]
    tol = float(v.get('goal_tolerance', _NAN))
    mutation = float(v.get('mutation_rate', _NAN))
    counts = {k: int(v.get(k, 0)) for k in ('pop_size', 'elite', 'generations', 'polish_rounds')}
    return ga_config(
        str(v.get('profile', 'fuel')), frame=str(v.get('frame', '')) or None,
        dv_levels_kms=parse_levels_mps(levels) if levels != [0.0] else None,
        directions=str(v.get('directions', '')) or None,
        objective=str(v.get('objective', '')) or None,
        refine=str(v.get('refine', '')) or None,
        goal_tolerance=None if math.isnan(tol) else tol,
        mutation_rate=None if math.isnan(mutation) else mutation,
        min_perigee_alt_km=float(v.get('min_perigee_alt_km', 200.0)),
        exec_error_magnitude=float(v.get('exec_error_magnitude', 0.0)),
        exec_error_pointing_deg=float(v.get('exec_error_pointing_deg', 0.0)),
        engine=engine_from_values(v) if 'dry_mass_kg' in v else None,
        steering=str(v.get('steering', 'inertial')),
        **{k: (n or None) for k, n in counts.items()})


def propulsion_from_values(v: Mapping[str, Any]) -> Propulsion:
    """The tank and engine; ``thrust_n`` absent = impulses (ValueError: one sentence)."""
    return Propulsion(float(v['dry_mass_kg']), float(v['propellant_kg']), float(v['isp_s']),
                      v.get('thrust_n', math.inf), str(v.get('steering', 'inertial')))


def engine_from_values(v: Mapping[str, Any]) -> tuple[float, float, float] | None:
    """``GAConfig.engine`` (thrust N, Isp s, wet mass kg) for ``burn_model: finite`` and a
    finite thrust, else None (impulses)."""
    return engine_of(propulsion_from_values(v), str(v.get('burn_model', 'finite')))


def cycle_config_from_values(v: Mapping[str, Any]) -> CycleConfig:
    return CycleConfig(replan=bool(v['replan']), replan_when=str(v['replan_when']),
                       replan_generations=int(v['replan_generations']),
                       plan_deadline_s=float(v['plan_deadline_s']),
                       command_margin_s=float(v['command_margin_s']),
                       seed=int(v['seed']), backend=str(v['backend']))


@dataclass(frozen=True)
class PlannerSettings:
    """What a full set of planner parameter values builds."""

    goal: Goal
    ga_config: GAConfig
    cycle_config: CycleConfig
    propulsion: Propulsion
    constellation: Constellation | None = None
    fleet_options: Mapping[str, float] | None = None
    #: The ``timeline`` parameter's phases (None: the goal alone, today's single goal).
    timeline: Timeline | None = None


def timeline_from_values(v: Mapping[str, Any]) -> Timeline | None:
    """The ``timeline`` parameter's phases, None when it is empty; each phase a preset or
    ``custom`` (the target_* values); a deadline beyond a set ``n_slots`` is refused."""
    spec = str(v.get('timeline', '') or '').strip()
    if not spec:
        return None
    if str(v.get('goal', '')) == 'constellation':
        raise ValueError('a timeline cannot be flown with goal constellation (the fleet '
                         'negotiates one plane for the whole mission)')

    def goal_of(name: str) -> Goal:
        if name == 'custom':
            return goal_from_values({**v, 'goal': 'custom'})
        return goal_from_name(name)

    n_slots = int(v.get('n_slots', 0) or 0)
    return parse_timeline(spec, goal_of=goal_of, n_slots=n_slots or None)


def settings_from(v: Mapping[str, Any]) -> PlannerSettings:
    """The planner's settings from its parameter values; ValueError (one sentence) if bad."""
    return PlannerSettings(goal_from_values(v), ga_config_from_values(v),
                           cycle_config_from_values(v), propulsion_from_values(v),
                           constellation_from_values(v), fleet_options_from_values(v),
                           timeline_from_values(v))
