"""Node parameters as data: name, type, unit, default, range, read-only (pure, no rclpy).

Each node lists its parameters once, as ``ParamSpec`` rows. From that one
table the node builds its ``ParameterDescriptor``s (``orbit_sim.ros.node_params``),
its on-set callback checks values with ``check`` (the same sentence whether the
value came from the command line or from ``ros2 param set``), and the README's
parameter tables are rendered by ``markdown_table`` (a test compares them), so
the three cannot drift apart.

A range is inclusive. ``unset`` is a value outside the range that means "not
given, use the profile's or the simulator's value" (NaN for a float, 0 for a
count, '' for a string); such a parameter gets no ``FloatingPointRange`` (ROS
would refuse the sentinel) and states its range in ``additional_constraints``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Iterable, Mapping, Sequence

__all__ = ['ParamSpec', 'check', 'check_all', 'markdown_table', 'type_name', 'with_default',
           'SIM_PARAMS', 'SIM_CRAFT_PARAMS', 'SIM_SENSOR_PARAMS', 'MARKERS_PARAMS',
           'craft_specs', 'sensor_specs']


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: what ``ros2 param describe`` shows and what a set must satisfy."""

    name: str
    default: Any
    description: str                     # one line, saying the unit and what it does
    unit: str = ''                       # for the table; '' when unitless
    range: tuple[float, float] | None = None
    read_only: bool = False
    unset: Any = None                    # a sentinel outside ``range`` meaning "not given"
    choices: tuple[str, ...] | None = None
    integer_range: bool = False          # an int parameter (IntegerRange) when ranged
    number: bool = False                 # a float that also takes an int (dynamic typing)
    doc_default: str | None = None       # the default as the README shows it
    array: bool = False                  # a double array (one without a default: unset)

    @property
    def constraints(self) -> str:
        """The constraint in words (``additional_constraints`` and the README)."""
        parts = []
        if self.choices:
            parts.append('one of ' + ', '.join(repr(c) for c in self.choices))
        if self.range is not None:
            lo, hi = self.range
            parts.append(f'{_fmt(lo)} to {_fmt(hi)}')
        if self.unset is not None and (self.range is not None or self.choices):
            parts.append(f'or {_fmt(self.unset)} = not set')
        return ', '.join(parts)


def _fmt(x: Any) -> str:
    if isinstance(x, float):
        if math.isnan(x):
            return 'NaN'
        if math.isinf(x):
            return 'inf' if x > 0 else '-inf'
        return f'{x:g}'
    if isinstance(x, str):
        return repr(x)
    return str(x)


def type_name(spec: ParamSpec) -> str:
    """The ROS parameter type the default has (bool, integer, double, string, ``*_array``)."""
    d = spec.default
    if spec.array:
        return 'double_array'
    if isinstance(d, bool):
        return 'bool'
    if isinstance(d, int):
        return 'integer'
    if isinstance(d, float) or spec.number:
        return 'double'
    if isinstance(d, str):
        return 'string'
    if isinstance(d, (list, tuple)):
        inner = d[0] if d else ''
        return {bool: 'bool_array', int: 'integer_array', float: 'double_array'}.get(
            type(inner), 'string_array')
    return 'any'


def with_default(spec: ParamSpec, default: Any) -> ParamSpec:
    """The same parameter with another default (e.g. a bundled spacecraft's tank)."""
    return replace(spec, default=default)


def _is_unset(spec: ParamSpec, value: Any) -> bool:
    if spec.unset is None:
        return False
    if isinstance(spec.unset, float) and math.isnan(spec.unset):
        return isinstance(value, float) and math.isnan(value)
    return value == spec.unset and type(value) is type(spec.unset)


def check(spec: ParamSpec, value: Any) -> str | None:
    """Why ``value`` is not acceptable for ``spec`` (one sentence), or None if it is."""
    if _is_unset(spec, value):
        return None
    if spec.choices is not None:
        if value not in spec.choices:
            return (f'{spec.name} must be one of {", ".join(spec.choices)}, not {value!r}')
        return None
    numbers = value if isinstance(value, (list, tuple)) else [value]
    for x in numbers:
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            if spec.range is not None or spec.number:
                return f'{spec.name} must be a number, not {x!r}'
            continue
        if isinstance(x, float) and not math.isfinite(x) and spec.range is not None:
            return f'{spec.name} must be a finite number, not {x}'
        if spec.range is not None:
            lo, hi = spec.range
            if not lo <= x <= hi:
                unit = f' {spec.unit}' if spec.unit not in ('', '1') else ''
                return f'{spec.name} = {_fmt(x)} is out of range: {spec.constraints}{unit}'
    return None


def check_all(specs: Iterable[ParamSpec], values: Mapping[str, Any]) -> list[str]:
    """Every reason a set of values fails its specs (values absent from ``values`` skipped)."""
    out = []
    for s in specs:
        if s.name in values:
            reason = check(s, values[s.name])
            if reason:
                out.append(reason)
    return out


def _cell(text: str) -> str:
    return text.replace('|', '\\|')


def markdown_table(specs: Sequence[ParamSpec]) -> str:
    """The README table: name, type, unit, default, range, read-only, description."""
    lines = ['| name | type | unit | default | range | read-only | description |',
             '|---|---|---|---|---|---|---|']
    for s in specs:
        default = s.doc_default if s.doc_default is not None else _fmt_default(s.default)
        lines.append(f'| `{s.name}` | {type_name(s)} | {s.unit or "—"} | {_cell(default)} | '
                     f'{_cell(s.constraints) or "—"} | {"yes" if s.read_only else "no"} | '
                     f'{_cell(s.description)} |')
    return '\n'.join(lines)


def _fmt_default(d: Any) -> str:
    if isinstance(d, (list, tuple)):
        return '[' + ', '.join(_fmt(x) for x in d) + ']'
    if isinstance(d, bool):
        return 'true' if d else 'false'
    if d is None:
        return '(none)'
    return _fmt(d)


# --------------------------------------------------------------------------- orbit_sim

_RO = dict(read_only=True)
#: The simulator's parameters. The spacecraft list, slot grid, truth model, clock and
#: error model are fixed at start-up: /mission is latched and the truth is seeded.
SIM_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec('spacecraft', ['sat1', 'sat2', 'sat3', 'sat4'],
              'names of the spacecraft to fly (each has <name>.* elements and tank)', **_RO),
    ParamSpec('state_period_s', 60.0, 'sim seconds between published states (also at slots)',
              's', (0.001, 1e6), **_RO),
    ParamSpec('real_time_factor', 0.0, 'sim seconds per wall second; 0 runs as fast as the '
              'planners allow', '×', (0.0, 1e6), **_RO),
    ParamSpec('lockstep', True, 'hold the clock at a slot until every command has arrived',
              **_RO),
    ParamSpec('lockstep_timeout_s', 30.0, 'wall seconds a lockstep hold waits before flying '
              'the slot idle', 's', (0.001, 1e6)),
    ParamSpec('tick_period_s', 0.005, 'wall seconds between step-loop ticks', 's',
              (1e-4, 10.0), **_RO),
    ParamSpec('goal', '', "goal preset scored on /diagnostics ('' = none)",
              choices=('polar_circular', 'sma_circular', 'raan_circular'), unset=''),
    ParamSpec('min_altitude_km', 100.0, 'altitude below which a spacecraft is lost', 'km',
              (0.0, 1e5), number=True, **_RO),
    ParamSpec('min_perigee_alt_km', 200.0, 'perigee altitude below which a WARN is raised',
              'km', (0.0, 1e5), number=True, **_RO),
    ParamSpec('exec_error_magnitude', 0.0, 'execution error: 1σ relative error of |Δv|', '1',
              (0.0, 1.0), **_RO),
    ParamSpec('exec_error_pointing_deg', 0.0, 'execution error: 1σ pointing error', 'deg',
              (0.0, 90.0), **_RO),
    ParamSpec('start_time_s', 0.0, 'sim time of slot 0', 's', (0.0, 1e12), **_RO),
    ParamSpec('slot_s', 1200.0, 'sim seconds between impulse slots', 's', (1.0, 1e7), **_RO),
    ParamSpec('n_slots', 30, 'number of impulse slots', '', (1, 100000), integer_range=True,
              **_RO),
    ParamSpec('truth_model', 'two_body', 'dynamics of the truth', choices=('two_body', 'j2'),
              **_RO),
    ParamSpec('max_dv_mps', 1000.0, 'largest |Δv| a command may ask for', 'm/s', (0.0, 1e5),
              **_RO),
    ParamSpec('seed', 0, 'seed of the execution-error stream', '', (0, 2**31 - 1),
              integer_range=True, **_RO),
    ParamSpec('autostart', True, 'start the mission at once (false: wait for ~/start)', **_RO),
    ParamSpec('epoch_utc', '2026-03-20T12:00:00Z', 'UTC of sim time start_time_s (ISO 8601): '
              'the sidereal angle of ECEF for the GNSS fixes', **_RO),
    ParamSpec('gnss', True, 'publish GNSS fixes (<sc>/gnss/fix, <sc>/gnss/velocity) of '
              'every spacecraft', **_RO),
)

#: Per spacecraft ``<sc>.*``: initial osculating elements and the propulsion. Defaults are
#: the bundled spacecraft's; a spacecraft that is not bundled must give its elements.
SIM_CRAFT_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec('<sc>.a_km', 10000.0, 'initial semi-major axis', 'km', (6378.137, 1e7),
              number=True, doc_default='bundled', **_RO),
    ParamSpec('<sc>.e', 0.12, 'initial eccentricity (elliptic)', '1', (0.0, 0.999999),
              number=True, doc_default='bundled', **_RO),
    ParamSpec('<sc>.i_deg', 70.0, 'initial inclination', 'deg', (0.0, 180.0), number=True,
              doc_default='bundled', **_RO),
    ParamSpec('<sc>.raan_deg', 20.0, 'initial right ascension of the ascending node', 'deg',
              (-360.0, 360.0), number=True, doc_default='bundled', **_RO),
    ParamSpec('<sc>.argp_deg', 0.0, 'initial argument of perigee', 'deg', (-360.0, 360.0),
              number=True, doc_default='bundled', **_RO),
    ParamSpec('<sc>.nu_deg', 0.0, 'initial true anomaly', 'deg', (-360.0, 360.0), number=True,
              doc_default='bundled', **_RO),
    ParamSpec('<sc>.dry_mass_kg', 150.0, 'dry mass', 'kg', (1e-3, 1e7), number=True,
              doc_default='bundled', **_RO),
    ParamSpec('<sc>.propellant_kg', 290.0, 'propellant in the tank at start', 'kg', (0.0, 1e7),
              number=True, doc_default='bundled', **_RO),
    ParamSpec('<sc>.isp_s', 310.0, 'specific impulse', 's', (1.0, 1e5), number=True,
              doc_default='bundled', **_RO),
    ParamSpec('<sc>.thrust_n', 400.0, 'engine thrust: burns are constant-thrust arcs '
              'centred on the slot; inf flies impulses', 'N', number=True,
              doc_default='bundled (400)', **_RO),
    ParamSpec('<sc>.steering', 'inertial', 'a finite burn points fixed inertially along the '
              'command, or fixed in the local VNB frame', choices=('inertial', 'vnb'), **_RO),
)


#: Per spacecraft ``<sc>.*``, the same default for every one: the engine's true thrust (the
#: planner is not told) and its GNSS receiver (``orbit_sim.gnss``). The seed is ``seed``'s.
SIM_SENSOR_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec('<sc>.thrust_scale', 1.0, "the engine's true thrust over its datasheet's "
              '(nobody tells the planner; the navigation estimates it)', '1', (0.1, 10.0),
              number=True, **_RO),
    ParamSpec('<sc>.gnss_position_sigma_m', 10.0, 'GNSS fix: 1σ position error per axis',
              'm', (0.0, 1e6), number=True, **_RO),
    ParamSpec('<sc>.gnss_velocity_sigma_mps', 0.05, 'GNSS fix: 1σ velocity error per axis',
              'm/s', (0.0, 1e4), number=True, **_RO),
    ParamSpec('<sc>.gnss_period_s', 30.0, 'sim seconds between GNSS fixes (from the start)',
              's', (0.001, 1e6), number=True, **_RO),
    ParamSpec('<sc>.gnss_outages_s', None, 'GNSS outage windows [start, end, start, end, …] '
              'in sim seconds: no fix inside', 's', doc_default='(none)', array=True, **_RO),
    ParamSpec('<sc>.gnss_outlier_prob', 0.0, 'chance that a GNSS fix is an outlier', '1',
              (0.0, 0.999), number=True, **_RO),
    ParamSpec('<sc>.gnss_outlier_m', 1000.0, "how far off an outlier fix's position is", 'm',
              (0.0, 1e7), number=True, **_RO),
)


def sensor_specs(name: str) -> list[ParamSpec]:
    """``SIM_SENSOR_PARAMS`` for one spacecraft."""
    return [replace(s, name=f'{name}.' + s.name.split('.', 1)[1]) for s in SIM_SENSOR_PARAMS]


def craft_specs(name: str, defaults: Mapping[str, Any] | None) -> list[ParamSpec]:
    """``SIM_CRAFT_PARAMS`` for one spacecraft; ``defaults`` None = no default (must be set)."""
    out = []
    for s in SIM_CRAFT_PARAMS:
        key = s.name.split('.', 1)[1]
        d = None if defaults is None else defaults.get(key)
        out.append(replace(s, name=f'{name}.{key}', default=d))
    return out


# --------------------------------------------------------------------------- orbit_markers

MARKERS_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec('spacecraft', [''], "spacecraft to draw ([''] = those /mission names)",
              doc_default="[''] (from /mission)", **_RO),
    ParamSpec('period_s', 600.0, 'sim seconds between marker updates (and at every plan)', 's',
              (0.0, 1e7), **_RO),
    ParamSpec('orbit_points', 180, 'points of each osculating-orbit line strip', '', (8, 100000),
              integer_range=True, **_RO),
    ParamSpec('path_points_per_slot', 8, 'points per slot of each predicted path', '',
              (1, 1000), integer_range=True, **_RO),
)
