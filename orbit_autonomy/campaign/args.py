"""The ``campaign`` verb's options and the scenario it flies: argument and YAML parsing.

Light at import (the standard library only), so building the CLI loads no numba;
what turns options into a ``CampaignConfig`` imports the rest when called.
The dispersion defaults (``orbit_autonomy.campaign.constants``) are the help text's
and ``orbit_autonomy.campaign.config.Dispersions``'s, so the two cannot disagree.
"""
from __future__ import annotations

from copy import copy
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

from orbit_autonomy.arg_types import n_slots_arg, thrust_arg
from orbit_autonomy.campaign.constants import CONSTELLATION, ELEMENTS, SIGMA_DEFAULTS
from orbit_autonomy.campaign.navigation import add_navigation_arguments, navigation_settings

if TYPE_CHECKING:
    from orbit_sim.scenario import Spacecraft


#: The constellation design's options: the orbit_planner parameters of the same names.
CONSTELLATION_OPTIONS = ('planes', 'pattern', 'raan0_deg', 'i_deg', 'a_km', 'slots', 'phasing',
                         'u0_deg')


def add_constellation_arguments(c) -> None:
    """``--constellation-planes`` … : a design of one's own for ``--goal constellation``
    (default: the bundled polar Walker star, or the planner section of ``--scenario FILE``)."""
    g = c.add_argument_group('constellation design (--goal constellation; as the planner '
                             'parameters constellation_*)')
    g.add_argument('--constellation-planes', type=int, default=None,
                   help='number of planes N (1-64; bundled: 4)')
    g.add_argument('--constellation-pattern', choices=('star', 'delta'), default=None,
                   help='Walker pattern: star spreads the planes over 180°, delta over 360°')
    g.add_argument('--constellation-raan0-deg', type=float, default=None,
                   help='RAAN of plane 0 in degrees (bundled: 0)')
    g.add_argument('--constellation-i-deg', type=float, default=None,
                   help='inclination of every plane in degrees (bundled: 90)')
    g.add_argument('--constellation-a-km', type=float, default=None,
                   help='common semi-major axis in km (bundled: none, circularise at apoapsis; '
                        'required with more than one slot per plane)')
    g.add_argument('--constellation-slots', type=int, default=None,
                   help='slots per plane S, 360°/S apart in argument of latitude (bundled: 1, '
                        'planes only)')
    g.add_argument('--constellation-phasing', type=int, default=None,
                   help='Walker phasing F (0..planes-1): plane k+1 is F·360°/(P·S) ahead')
    g.add_argument('--constellation-u0-deg', type=float, default=None,
                   help='argument of latitude of slot (0, 0) at the mission end (bundled: 0)')


def constellation_overrides(args) -> dict:
    """The constellation options given on the command line, as planner parameter values."""
    return {f'constellation_{k}': getattr(args, f'constellation_{k}')
            for k in CONSTELLATION_OPTIONS if getattr(args, f'constellation_{k}', None) is not None}


def add_arguments(c) -> None:
    """The ``campaign`` verb's options (wired in ``orbit_autonomy.cli``)."""
    c.add_argument('--runs', type=int, default=None,
                   help='missions to fly (default 100; with --resume, the file\'s count)')
    c.add_argument('--seed', type=int, default=None,
                   help="campaign seed: run i uses (seed, i) (default: the --scenario file's "
                        'seed, else 0)')
    c.add_argument('--refine', default=None, metavar='MODE',
                   help="continuous (the fuel profile's) or none: the GA's discrete plans")
    c.add_argument('--thrust-n', type=thrust_arg, default=None, metavar='N',
                   help="every spacecraft's engine thrust in N, in the truth and its planner "
                        '(inf = impulses; default: the scenario\'s, bundled 400 N)')
    c.add_argument('--out', default='runs/campaign', help='folder of results.jsonl and figures')
    c.add_argument('--resume', action='store_true', help='continue the results file in --out')
    c.add_argument('--workers', type=int, default=None,
                   help='Dask LocalCluster worker processes (default: one per core; 0 = in '
                        'this process, no Dask)')
    c.add_argument('--scheduler', default=None, help='tcp://HOST:PORT of an existing Dask '
                                                     'scheduler')
    c.add_argument('--threads', type=int, default=1, help='numba threads per worker (1)')
    c.add_argument('--scenario', default=None,
                   help="'paper' (the four bundled orbits; the default), 'constellation' (the "
                        "bundled constellation fleet; the default with --goal constellation) "
                        'or a parameters file like config/mission.yaml: its spacecraft and '
                        'every orbit_sim setting a campaign flies (slot grid, truth model, '
                        'execution errors, max_dv_mps, start_time_s, ...; an option given '
                        'wins over the file)')
    c.add_argument('--n-slots', type=n_slots_arg, default=None, metavar='N',
                   help="slots of every mission (default: the --scenario file's n_slots, "
                        'else 30); the slot length is the file\'s slot_s, else 1200 s')
    c.add_argument('--spacecraft', nargs='+', default=None, help='subset of the scenario')
    c.add_argument('--goal', default=None,
                   help="a goal preset (default: the --scenario file's orbit_sim goal, else "
                        'polar_circular), or constellation: the fleet negotiates the planes of '
                        'a Walker constellation (the bundled polar star unless designed with '
                        'the --constellation-* options), then each flies its own')
    add_constellation_arguments(c)
    c.add_argument('--timeline', default=None, metavar='SPEC',
                   help="every spacecraft's mission as phases 'goal@slot, goal@slot' (for "
                        "example 'sma_circular@15, polar_circular@30'); a --scenario file's "
                        'planner sections may give one per spacecraft (timeline); success is '
                        'then every phase met')
    add_truth_arguments(c)
    add_navigation_arguments(c)         # orbit_autonomy.campaign.navigation
    c.add_argument('--no-replan', action='store_true', help='fly every first plan open loop')
    c.add_argument('--replan-when', choices=('auto', 'needed', 'every_slot'), default='auto',
                   help="replan only when the plan's prediction leaves the goal tolerance "
                        "('needed'), at every slot, or 'auto': needed for the fuel objective")
    c.add_argument('--compare-open-loop', action='store_true',
                   help='also fly every run open loop (same dispersions and errors)')
    c.add_argument('--tolerance', type=float, default=0.01,
                   help='success = true final fitness at or below this (0.01)')
    c.add_argument('--profile', choices=('paper', 'fuel'), default=None,
                   help='planner settings (default: fuel, as the demo)')
    c.add_argument('--frame', choices=('eci', 'vnb'), default=None)
    c.add_argument('--dv-levels', default=None, metavar='M_S,...',
                   help='impulse magnitudes in m/s, comma-separated')
    c.add_argument('--directions', choices=('axes', 'diagonal'), default=None)
    c.add_argument('--objective', choices=('paper', 'fuel'), default=None)
    c.add_argument('--goal-tolerance', type=float, default=None,
                   help="the fitness the planner's fuel objective aims for (0.01)")
    c.add_argument('--generations', type=int, default=None)
    c.add_argument('--replan-generations', type=int, default=None)
    c.add_argument('--pop-size', type=int, default=None)
    c.add_argument('--polish-rounds', type=int, default=None)
    c.add_argument('--no-plots', action='store_true')
    c.add_argument('--no-progress', action='store_true')
    c.add_argument('--json', action='store_true', help='print the summary as JSON')


def add_truth_arguments(c) -> None:
    """The campaign's truth: its model, execution errors and initial-orbit dispersions (the
    first two default to a ``--scenario`` file's, then to ``CAMPAIGN_DEFAULTS``)."""
    truth = c.add_mutually_exclusive_group()
    truth.add_argument('--j2', action='store_true',
                       help="J2 truth (the default unless the --scenario file's truth_model "
                            'says two_body)')
    truth.add_argument('--no-j2', action='store_true', help='two-body truth')
    c.add_argument('--exec-error-magnitude', type=float, default=None,
                   help="1-σ fraction of |Δv| (default: the --scenario file's "
                        'exec_error_magnitude, else 0.02)')
    c.add_argument('--exec-error-pointing-deg', type=float, default=None,
                   help="1-σ degrees (default: the --scenario file's exec_error_pointing_deg, "
                        'else 1)')
    for k, sigma in SIGMA_DEFAULTS.items():
        c.add_argument(f'--sigma-{k.replace("_", "-")}', dest=f'sigma_{k}', type=float,
                       default=sigma, help=f'1-σ dispersion of {k} (default {sigma:g})')


# --------------------------------------------------------------------------- scenario


def load_scenario(spec: str, names: Sequence[str] | None = None) -> tuple:
    """``paper`` (the four bundled orbits), ``constellation`` (its fleet) or a ROS parameters
    file with an orbit_sim section, read as the simulator reads it (``spacecraft_from_section``)."""
    from orbit_sim.scenario import DEFAULT_SPACECRAFT
    if spec == 'paper':
        fleet = DEFAULT_SPACECRAFT
    elif spec == CONSTELLATION:
        from orbit_planner.fleet.constellation import CONSTELLATION_FLEET
        fleet = CONSTELLATION_FLEET
    else:
        fleet = _fleet_from_file(spec)
    if names:
        known = {s.name: s for s in fleet}
        unknown = [n for n in names if n not in known]
        if unknown:
            raise ValueError(f'unknown spacecraft {", ".join(unknown)}; the scenario has '
                             f'{", ".join(known)}')
        fleet = tuple(known[n] for n in names)
    return fleet


def load_mission_file(spec: str, names: Sequence[str] | None = None) -> tuple[tuple, dict]:
    """``load_scenario``'s fleet and the file's simulator settings (``sim_settings``; ``{}``
    for ``paper`` and ``constellation``); ValueError, one sentence, for a bad file or value."""
    fleet = load_scenario(spec, names)
    return fleet, ({} if spec in ('paper', CONSTELLATION) else sim_settings(spec))


def sim_settings(spec: str) -> dict:
    """Every setting of a parameters file's orbit_sim section (all but ``spacecraft`` and the
    spacecraft's own sections, which ``load_scenario`` reads), checked as the simulator
    checks them (``orbit_sim.parameters.SIM_PARAMS`` and ``check``, and the type its
    parameter has: a number for a double, given as a float; a whole number for an integer;
    true or false for a bool). An unknown key, a bad value: ValueError, one sentence naming
    the key."""
    from orbit_sim.parameters import SIM_PARAMS, check, type_name
    params, crafts = _sim_sections(spec)
    specs = {s.name: s for s in SIM_PARAMS if s.name != 'spacecraft'}
    out = {}
    for key, value in params.items():
        if key == 'spacecraft' or key in crafts:
            continue
        if key == 'use_sim_time':           # rclpy's own; the simulator owns /clock
            if value is not False:
                raise ValueError(f'scenario file {spec}: orbit_sim owns /clock, so its '
                                 f'use_sim_time must be false, not {value!r}')
            continue
        s = specs.get(key)
        if s is None:
            raise ValueError(f'scenario file {spec}: {key} is not a parameter of orbit_sim '
                             f'(it has spacecraft, {", ".join(specs)} and a section per '
                             'spacecraft)')
        why = check(s, value) or _type_error(key, type_name(s), value)
        if why:
            raise ValueError(f'scenario file {spec}: {why}')
        out[key] = float(value) if type_name(s) == 'double' else value
    return out


def _type_error(key: str, kind: str, value) -> str | None:
    """Why ``value`` is not of the parameter type ``kind`` (``check`` tests ranges and
    choices, not every type), or None."""
    if kind == 'bool' and not isinstance(value, bool):
        return f'{key} must be true or false, not {value!r}'
    if kind == 'integer' and (isinstance(value, bool) or not isinstance(value, int)):
        return f'{key} must be a whole number, not {value!r}'
    if kind == 'double' and (isinstance(value, bool) or not isinstance(value, (int, float))):
        return f'{key} must be a number, not {value!r}'
    if kind == 'string' and not isinstance(value, str):
        return f'{key} must be a string, not {value!r}'
    return None


def _sim_section(spec: str) -> dict:
    """A parameters file's ``orbit_sim.ros__parameters`` (one sentence if there is none)."""
    import yaml
    path = Path(spec)
    if not path.is_file():
        raise ValueError(f"scenario {spec!r} is neither 'paper', 'constellation' nor a "
                         'parameters file')
    try:
        doc = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f'line {mark.line + 1}, column {mark.column + 1}: ' if mark else ''
        why = getattr(exc, 'problem', None) or type(exc).__name__
        raise ValueError(f'scenario file {spec} is not YAML ({where}{why})') from None
    params = (doc.get('orbit_sim') or {}).get('ros__parameters') if isinstance(doc, dict) \
        else None
    if not isinstance(params, dict):
        raise ValueError(f'scenario file {spec} lacks an orbit_sim.ros__parameters section')
    return params


def _sim_sections(spec: str) -> tuple[dict, list[str]]:
    """A parameters file's orbit_sim section and its ``spacecraft`` names (as the simulator:
    without a list, the bundled four), a spacecraft's dotted keys (``sat1.a_km: ...``, which
    ROS reads as the nested ones) folded into its section; one sentence for a bad list."""
    from orbit_sim.scenario import DEFAULT_SPACECRAFT
    params = _sim_section(spec)
    names = params.get('spacecraft', [s.name for s in DEFAULT_SPACECRAFT])
    if not isinstance(names, list) or not names:
        raise ValueError(f'scenario file {spec}: orbit_sim.ros__parameters.spacecraft must be '
                         'a non-empty list of spacecraft names')
    names = [str(n) for n in names]
    folded: dict = {}
    for key, value in params.items():
        key = str(key)
        head, dot, tail = key.partition('.')
        if dot and head in names:
            key, value = head, {tail: value}
        if isinstance(value, dict) and isinstance(folded.get(key), dict):
            value = {**folded[key], **value}
        folded[key] = value
    return folded, names


def _fleet_from_file(spec: str) -> tuple:
    """The ``spacecraft`` of a parameters file's orbit_sim section, each with its own values."""
    params, names = _sim_sections(spec)
    try:
        return tuple(spacecraft_from_section(n, params.get(n)) for n in names)
    except ValueError as exc:
        raise ValueError(f'scenario file {spec}: {exc}') from None


def spacecraft_from_section(name: str, section) -> Spacecraft:
    """One spacecraft from its ``<name>: {...}`` parameters, as ``orbit_sim`` reads them.

    The keys and their checks are the simulator's own table
    (``orbit_sim.parameters.SIM_CRAFT_PARAMS`` and ``check``: the same sentence as
    ``orbit_sim`` gives); each key goes to the ``Spacecraft`` or ``Propulsion`` field of
    its name, so a parameter both gain (thrust) comes along. As in the simulator, a
    bundled spacecraft defaults to its bundled values, another must give its elements
    and defaults to the default propulsion. An unknown key (a typo), a bad or a missing
    value: ValueError, one sentence naming ``<name>.<key>``.
    """
    from dataclasses import MISSING, fields, replace

    from orbit_sim.parameters import SIM_CRAFT_PARAMS, check
    from orbit_sim.scenario import DEFAULT_SPACECRAFT, Spacecraft
    from orbit_sim.spacecraft import DEFAULT_PROPULSION, Propulsion
    section = {} if section is None else section
    if not isinstance(section, dict):
        raise ValueError(f'{name} must map its parameters to values, not {section!r}')
    specs = {s.name.split('.', 1)[1]: s for s in SIM_CRAFT_PARAMS}
    for key, value in section.items():
        if key not in specs:
            raise ValueError(f'{name}.{key} is not a spacecraft parameter of orbit_sim (it '
                             f'has {", ".join(specs)})')
        why = check(replace(specs[key], name=f'{name}.{key}'), value)
        if why:
            raise ValueError(why)
    base = {s.name: s for s in DEFAULT_SPACECRAFT}.get(name)
    own = {f.name: f for f in fields(Spacecraft) if f.name not in ('name', 'propulsion')}
    prop_keys = {f.name for f in fields(Propulsion)}
    stray = sorted(set(section) - set(own) - prop_keys)
    if stray:
        raise ValueError(f'{name}.{stray[0]} is an orbit_sim parameter campaigns cannot fly')
    values, missing = {}, []
    for key, f in own.items():
        if key in section:
            values[key] = float(section[key])
        elif base is not None:
            values[key] = getattr(base, key)
        elif f.default is MISSING and f.default_factory is MISSING:
            missing.append(f'{name}.{key}')
    if missing:
        raise ValueError(f'spacecraft {name!r} is not bundled, so its elements must be given; '
                         f'{", ".join(missing)} {"is" if len(missing) == 1 else "are"} not set')
    try:
        propulsion = replace(base.propulsion if base is not None else DEFAULT_PROPULSION,
                             **{k: v if k == 'steering' else float(v)
                                for k, v in section.items() if k in prop_keys})
    except ValueError as exc:
        raise ValueError(f'{name}.{exc}') from None
    return Spacecraft(name, **values, propulsion=propulsion)


# --------------------------------------------------------------------------- options → config

#: The campaign's own defaults, where neither an option nor a ``--scenario`` file's orbit_sim
#: section gives a value (the options of the same names; ``truth_model``: ``--j2``/``--no-j2``).
CAMPAIGN_DEFAULTS = {'goal': 'polar_circular', 'seed': 0, 'truth_model': 'j2',
                     'exec_error_magnitude': 0.02, 'exec_error_pointing_deg': 1.0}
#: The orbit_sim settings a campaign's truth flies as the simulator does (``CampaignConfig``
#: fields of the same names; ``slot_s`` and ``n_slots`` are its planners' grid).
SIM_KEYS = ('start_time_s', 'max_dv_mps', 'min_altitude_km', 'min_perigee_alt_km',
            'state_period_s', 'epoch_utc')
#: orbit_sim settings that pace only a node's wall clock or its start: a campaign, lockstep
#: and as fast as it can, accepts them (lockstep only true, real_time_factor only 0) and has
#: no use for them.
WALL_CLOCK_KEYS = ('lockstep', 'real_time_factor', 'lockstep_timeout_s', 'tick_period_s',
                   'autostart')
#: Every orbit_sim setting a campaign flies or accepts; a file's other one is refused.
CAMPAIGN_KEYS = frozenset({*CAMPAIGN_DEFAULTS, *SIM_KEYS, *WALL_CLOCK_KEYS, 'slot_s',
                           'n_slots', 'gnss'})      # gnss: campaign.navigation


def config_from_args(args, runs: int):
    """The ``CampaignConfig`` the parsed options describe (one sentence on bad input)."""
    from orbit_autonomy.campaign.config import CampaignConfig, Dispersions
    from orbit_planner.types import CycleConfig
    scenario = args.scenario or (CONSTELLATION if args.goal == CONSTELLATION else 'paper')
    fleet, settings = load_mission_file(scenario, args.spacecraft)
    flown = campaign_settings(args, settings, scenario)
    args = copy(args)
    args.goal = flown['goal']
    if getattr(args, 'thrust_n', None) is not None:
        from dataclasses import replace
        fleet = tuple(replace(sc, propulsion=replace(sc.propulsion, thrust_n=args.thrust_n))
                      for sc in fleet)
    disp = Dispersions(**{k: getattr(args, f'sigma_{k}') for k in ELEMENTS})
    cfg = CampaignConfig(
        runs=runs, fleet=fleet, constellation=constellation_from_args(args), **flown,
        dispersions=disp, ga=_ga_from_args(args, settings),
        replan_generations=(args.replan_generations if args.replan_generations is not None
                            else CycleConfig.replan_generations),
        replan=not args.no_replan, replan_when=args.replan_when,
        compare_open_loop=args.compare_open_loop, tolerance=args.tolerance,
        **navigation_settings(args, settings),
        timelines=timelines_of(args, [sc.name for sc in fleet]))
    _check_file_goal(cfg, settings.get('goal') or '', scenario)
    return cfg


def campaign_settings(args, settings: dict, scenario: str) -> dict:
    """The ``CampaignConfig`` fields a scenario file's orbit_sim ``settings``
    (``sim_settings``) and the options give: an option given wins over the file, the file
    over ``CAMPAIGN_DEFAULTS``; ``SIM_KEYS`` from the file. A setting a campaign cannot
    fly (lockstep false, a real-time factor, one not in ``CAMPAIGN_KEYS``): ValueError,
    one sentence naming it."""
    other = sorted(set(settings) - CAMPAIGN_KEYS)
    if other:
        raise ValueError(f"scenario file {scenario}: a campaign cannot fly orbit_sim's "
                         f'{other[0]}')
    if settings.get('lockstep') is False:
        raise ValueError(f'scenario file {scenario}: lockstep false cannot be flown by a '
                         "campaign, whose closed loop is lockstep (every slot's commands are "
                         'in before the slot flies)')
    if settings.get('real_time_factor', 0.0) != 0.0:
        raise ValueError(f'scenario file {scenario}: real_time_factor '
                         f'{settings["real_time_factor"]:g} cannot be flown by a campaign, '
                         'which runs as fast as it can (real_time_factor 0)')
    truth = 'j2' if getattr(args, 'j2', False) else 'two_body' if args.no_j2 else None
    given = {'goal': args.goal, 'seed': args.seed, 'truth_model': truth,
             'exec_error_magnitude': args.exec_error_magnitude,
             'exec_error_pointing_deg': args.exec_error_pointing_deg}
    in_file = {k: v for k, v in settings.items() if k in CAMPAIGN_DEFAULTS and v != ''}
    out = {k: given[k] if given[k] is not None else in_file.get(k, default)
           for k, default in CAMPAIGN_DEFAULTS.items()}
    return {**out, **{k: settings[k] for k in SIM_KEYS if k in settings}}


def _check_file_goal(cfg, file_goal: str, scenario: str) -> None:
    """One sentence if a scenario file's orbit_sim ``goal`` is not the goal every spacecraft
    flies in the end (the campaign's, or its timeline's last phase)."""
    if not file_goal:
        return
    for sc in cfg.fleet:
        tl = cfg.timeline_for(sc.name)
        final = tl.phases[-1].goal.name if tl is not None else cfg.goal
        if final != file_goal:
            raise ValueError(f'scenario file {scenario}: its orbit_sim goal {file_goal} '
                             f'disagrees with the goal {sc.name} flies, {final} (--goal, or '
                             'the last phase of its timeline)')


def _ga_from_args(args, settings: dict):
    """The planners' GA settings: the demo's fuel profile unless told otherwise, on the
    file's slot grid (``--n-slots`` over its count)."""
    from orbit_planner.search.profiles import ga_config, parse_levels_mps
    grid = {k: settings[k] for k in ('slot_s', 'n_slots') if k in settings}
    if getattr(args, 'n_slots', None) is not None:
        grid['n_slots'] = int(args.n_slots)
    levels = parse_levels_mps(args.dv_levels) if args.dv_levels is not None else None
    over = {k: getattr(args, k) for k in ('generations', 'pop_size', 'polish_rounds')
            if getattr(args, k) is not None}
    if 'pop_size' in over:
        over['elite'] = max(1, over['pop_size'] // 5)
    return ga_config(args.profile or 'fuel', frame=args.frame, dv_levels_kms=levels,
                     directions=args.directions, objective=args.objective,
                     goal_tolerance=args.goal_tolerance, refine=getattr(args, 'refine', None),
                     **grid, **over)


def timelines_of(args, names: Sequence[str]) -> tuple[tuple[str, str], ...]:
    """(spacecraft, timeline spec) pairs: a ``--scenario`` file's planner sections
    (``timeline``: ``/**/orbit_planner`` for all, ``/<name>/orbit_planner`` for one), then
    ``--timeline`` for every spacecraft."""
    scenario = getattr(args, 'scenario', None)
    found = {} if scenario in (None, 'paper', CONSTELLATION) else \
        planner_timelines(scenario, names)
    if getattr(args, 'timeline', None):
        found = {n: args.timeline for n in names}
    return tuple((n, found[n]) for n in names if found.get(n))


def planner_timelines(path: str, names: Sequence[str]) -> dict[str, str]:
    """Each spacecraft's ``timeline`` from a ROS parameters file's planner sections: a key
    ``/<name>/orbit_planner`` for that spacecraft, any other key ending in
    ``orbit_planner`` (``/**/orbit_planner``) for every one; an empty spec is none (a
    spacecraft's own empty one: it flies the goal)."""
    import yaml
    doc = yaml.safe_load(Path(path).read_text()) or {}
    common, own = '', {}
    for key, section in (doc.items() if isinstance(doc, dict) else ()):
        parts = str(key).strip('/').split('/')
        if parts[-1] != 'orbit_planner' or not isinstance(section, dict):
            continue
        params = section.get('ros__parameters') or {}
        if 'timeline' not in params:
            continue
        spec = str(params['timeline'] or '')
        if len(parts) == 2 and parts[0] in names:
            own[parts[0]] = spec
        else:
            common = spec
    return {n: own.get(n, common) for n in names if own.get(n, common)}


def constellation_from_args(args):
    """The design for ``--goal constellation``: the bundled one, or the planner section of a
    ``--scenario`` parameters file (``constellation_*``), then the ``--constellation-*``
    options; None for another goal (one sentence if design options come with one)."""
    from orbit_planner.node.params import constellation_from_values
    given = constellation_overrides(args)
    if args.goal != CONSTELLATION:
        if given:
            raise ValueError(f'--{next(iter(given)).replace("_", "-")} is for --goal '
                             'constellation only')
        return None
    values = {'goal': CONSTELLATION}
    scenario = getattr(args, 'scenario', None)
    if scenario not in (None, 'paper', CONSTELLATION):
        values.update(planner_section(scenario))
    values.update(given)
    return constellation_from_values(values)


def planner_section(path: str) -> dict:
    """The ``constellation_*`` planner parameters of a ROS parameters file (any key that ends
    in ``orbit_planner``, as ``/**/orbit_planner``), or none."""
    import yaml
    doc = yaml.safe_load(Path(path).read_text()) or {}
    out = {}
    for key, section in doc.items():
        if str(key).rstrip('/').endswith('orbit_planner') and isinstance(section, dict):
            params = section.get('ros__parameters') or {}
            out.update({k: v for k, v in params.items() if str(k).startswith('constellation_')})
    return out
