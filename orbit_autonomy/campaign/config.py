"""A campaign's settings: what decides its rows, and the header of its results file."""
from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import asdict, dataclass, field, fields

from orbit_autonomy.campaign.constants import CONSTELLATION, SIGMA_DEFAULTS
from orbit_planner.types import CycleConfig, SlotGrid
from orbit_planner.fleet.constellation import BUNDLED_CONSTELLATION, Constellation
from orbit_planner.types import GAConfig
from orbit_planner.search.profiles import ga_config
from orbit_sim.goals import PRESETS
from orbit_sim.execution import ExecutionError
from orbit_sim.gnss import GnssConfig
from orbit_sim.earth import parse_epoch
from orbit_sim.mission import DEFAULT_EPOCH
from orbit_sim.scenario import DEFAULT_SPACECRAFT, Spacecraft

__all__ = ['Dispersions', 'CampaignConfig', 'config_from_header', 'TIMING_FIELDS', 'build_info',
           'UNRECORDED_TRUTH', 'with_unrecorded']

#: Row fields that measure time, not outcome: they differ between identical runs.
TIMING_FIELDS = ('plan_wall_s', 'run_wall_s')


def build_info() -> dict:
    """What else decides the rows bit for bit: the kernel backend and the package version.

    The backend is numba when ``orbit_sim._jit`` compiled its kernels (numba imports and
    ``ORBIT_AUTONOMY_NO_JIT`` is unset or 0), numpy otherwise; the two agree to rounding,
    not bit for bit, so a campaign's rows must all come from one of them.
    """
    from importlib.metadata import PackageNotFoundError, version

    from orbit_sim import _jit
    try:
        package = version('orbit_autonomy')
    except PackageNotFoundError:          # run from a source tree that is not installed
        package = 'not installed'
    return {'backend': 'numba' if _jit.AVAILABLE else 'numpy', 'package_version': package}


def build_difference(written: dict | None, here: dict, *, labels=('in the file', 'here')
                     ) -> str | None:
    """Why rows made with build ``here`` must not join rows made with ``written``
    (one clause naming both, ``labels`` saying where each is), or None when they may."""
    written = written or {}
    for key, what in (('backend', 'backend'), ('package_version', 'orbit_autonomy version')):
        if written.get(key) != here[key]:
            return (f'the {what} differs ({written.get(key) or "not recorded"} {labels[0]}, '
                    f'{here[key]} {labels[1]})')
    return None


@dataclass(frozen=True)
class Dispersions:
    """1-σ Gaussian dispersions of the initial orbit (km, -, degrees).

    Injection-like errors, large enough that every run needs its own plan
    (defaults in ``orbit_autonomy.campaign.constants``: 100 km, 0.01, 1°, 1°, 5°, 5°).
    e is folded at 0 (|e0 + σN|), so it stays a valid eccentricity.
    """

    a_km: float = SIGMA_DEFAULTS['a_km']
    e: float = SIGMA_DEFAULTS['e']
    i_deg: float = SIGMA_DEFAULTS['i_deg']
    raan_deg: float = SIGMA_DEFAULTS['raan_deg']
    argp_deg: float = SIGMA_DEFAULTS['argp_deg']
    nu_deg: float = SIGMA_DEFAULTS['nu_deg']

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f'dispersion sigma of {f.name} must be finite and >= 0, not {v}')


@dataclass(frozen=True)
class CampaignConfig:
    """Everything that decides a campaign's rows (the header of the results file)."""

    runs: int = 100
    seed: int = 0
    fleet: tuple[Spacecraft, ...] = DEFAULT_SPACECRAFT
    goal: str = 'polar_circular'
    truth_model: str = 'j2'
    exec_error_magnitude: float = 0.02
    exec_error_pointing_deg: float = 1.0
    dispersions: Dispersions = field(default_factory=Dispersions)
    # The demo's planner (the CLI's default too): the fuel profile.
    ga: GAConfig = field(default_factory=lambda: ga_config('fuel'))
    replan_generations: int = CycleConfig.replan_generations
    replan: bool = True
    replan_when: str = CycleConfig.replan_when
    compare_open_loop: bool = False
    tolerance: float = 0.01
    # goal constellation: the design the fleet negotiates (None: the bundled polar star).
    constellation: Constellation | None = None
    # Timelines (orbit_planner.onboard.timeline): (spacecraft, 'goal@slot, ...') pairs; a spacecraft
    # named here flies its phases instead of ``goal``; success: every phase met.
    timelines: tuple[tuple[str, str], ...] = ()
    # The truth's settings, as the simulator parameters of the same names (a --scenario
    # file's orbit_sim section): slot 0's sim time (s), the largest |Δv| one command may ask
    # for (m/s; the planners' refined burns are capped to it too), the altitude where a
    # spacecraft is lost and the perigee altitude of the low-perigee warning (km; the
    # planners' own floor is ga.min_perigee_alt_km), the truth's step between slots
    # (s; None: one step per slot).
    start_time_s: float = 0.0
    max_dv_mps: float = 1000.0
    min_altitude_km: float = 100.0
    min_perigee_alt_km: float = 200.0
    state_period_s: float | None = None
    epoch_utc: str = DEFAULT_EPOCH                  # UTC of start_time_s (the GNSS fixes' ECEF)
    # Navigation (orbit_autonomy.campaign.navigation): truth, or each spacecraft's orbit_nav
    # filter on its GNSS fixes (``gnss``: the receivers' settings); the engines' true
    # thrust over their datasheet's, which the planners are not told.
    navigation: str = 'truth'
    gnss: GnssConfig = field(default_factory=GnssConfig)
    thrust_scale: float = 1.0

    def __post_init__(self) -> None:
        if self.runs < 1:
            raise ValueError(f'--runs must be at least 1, not {self.runs}')
        if not self.fleet:
            raise ValueError('the fleet has no spacecraft')
        names = [sc.name for sc in self.fleet]
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ValueError(f'the fleet names {", ".join(dup)} more than once: each spacecraft '
                             'needs its own name')
        if self.goal != CONSTELLATION and self.goal not in PRESETS:
            raise ValueError(f'unknown goal {self.goal!r}; expected {CONSTELLATION} or one of '
                             f'{", ".join(sorted(PRESETS))}')
        if self.truth_model not in ('two_body', 'j2'):
            raise ValueError(f"truth model must be 'two_body' or 'j2', not {self.truth_model!r}")
        ExecutionError(self.exec_error_magnitude, self.exec_error_pointing_deg)
        self._check_truth()
        if self.navigation not in ('truth', 'gnss'):
            raise ValueError(f'unknown navigation {self.navigation!r}; expected truth or gnss')
        if not (math.isfinite(self.thrust_scale) and 0.1 <= self.thrust_scale <= 10.0):
            raise ValueError(f'--thrust-scale = {self.thrust_scale:g} is out of range: 0.1 '
                             'to 10')
        if not (math.isfinite(self.tolerance) and self.tolerance > 0):
            raise ValueError(f'--tolerance must be a positive number, not {self.tolerance}')
        CycleConfig(replan_generations=self.replan_generations, replan_when=self.replan_when)
        if self.goal == CONSTELLATION and self.constellation is None:
            object.__setattr__(self, 'constellation', BUNDLED_CONSTELLATION)
        if self.goal != CONSTELLATION and self.constellation is not None:
            raise ValueError('a constellation design is for --goal constellation only')
        self._check_timelines()

    def _check_truth(self) -> None:
        """The truth's settings as the simulator takes them (one sentence otherwise)."""
        SlotGrid(self.start_time_s, self.ga.slot_s, self.ga.n_slots)
        parse_epoch(self.epoch_utc)
        for name, value in (('max_dv_mps', self.max_dv_mps),
                            ('state_period_s', self.state_period_s)):
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be a positive number, not {value}')
        for name, value in (('min_altitude_km', self.min_altitude_km),
                            ('min_perigee_alt_km', self.min_perigee_alt_km)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f'{name} must be a finite altitude >= 0 km, not {value}')

    def _check_timelines(self) -> None:
        """Timelines as (name, spec) string pairs, each of a spacecraft of the fleet and
        within the slot grid (one sentence otherwise)."""
        pairs = tuple((str(n), str(spec)) for n, spec in self.timelines)
        object.__setattr__(self, 'timelines', pairs)
        unknown = sorted({n for n, _ in pairs} - {sc.name for sc in self.fleet})
        if unknown:
            raise ValueError(f'a timeline is given for {", ".join(unknown)}, which the fleet '
                             'does not have')
        if pairs and self.goal == CONSTELLATION:
            raise ValueError('--timeline cannot be flown with --goal constellation')
        for _, spec in pairs:
            self.timeline_of(spec)

    def timeline_of(self, spec: str):
        """The ``orbit_planner.onboard.timeline.Timeline`` of a spec, within ``ga.n_slots``."""
        from orbit_planner.onboard.timeline import parse_timeline
        return parse_timeline(spec, n_slots=self.ga.n_slots)

    def timeline_for(self, name: str):
        """Spacecraft ``name``'s timeline, or None (it flies ``goal``)."""
        spec = dict(self.timelines).get(name)
        return None if spec is None else self.timeline_of(spec)

    @property
    def modes(self) -> tuple[str, ...]:
        first = 'replan' if self.replan else 'open_loop'
        return (first, 'open_loop') if self.compare_open_loop and self.replan else (first,)

    def header(self) -> dict:
        """The settings as plain JSON (what ``resume`` checks)."""
        d = asdict(self)
        d['fleet'] = [asdict(s) for s in self.fleet]
        d.pop('runs')
        if not self.timelines:
            d.pop('timelines')                          # headers without timelines as before
        if self.constellation is None:
            d.pop('constellation')                      # headers of other goals as before
        elif math.isnan(self.constellation.a_km):
            d['constellation']['a_km'] = None           # JSON has no NaN: None is "not given"
        if self.navigation == 'truth' and self.gnss == GnssConfig():
            d.pop('gnss')                               # truth navigation: as before
        for key, default in {**UNRECORDED_NAVIGATION, 'epoch_utc': DEFAULT_EPOCH}.items():
            if d[key] == default:
                d.pop(key)
        return d


def _from_json(cls, d: dict):
    """A dataclass from its ``asdict`` JSON: nested dataclasses rebuilt, lists as tuples."""
    hints = typing.get_type_hints(cls)
    unknown = set(d) - {f.name for f in fields(cls)}
    if unknown:
        raise TypeError(f'{cls.__name__} has no field {", ".join(sorted(unknown))}')
    kw = {}
    for f in fields(cls):
        if f.name not in d:
            continue
        v, t = d[f.name], hints.get(f.name)
        if isinstance(v, dict) and dataclasses.is_dataclass(t):
            v = _from_json(t, v)
        elif isinstance(v, list):
            v = tuple(v)
        kw[f.name] = v
    return cls(**kw)


#: The truth's settings results files did not record before they were settings (issue #33),
#: as those campaigns flew them: such a file's header reads as if it held these.
UNRECORDED_TRUTH = {'start_time_s': 0.0, 'max_dv_mps': 1000.0, 'min_altitude_km': 100.0,
                    'min_perigee_alt_km': 200.0, 'state_period_s': None,
                    'epoch_utc': DEFAULT_EPOCH}


#: The navigation settings (issue #32) a header leaves out at their defaults, as every
#: campaign before them flew.
UNRECORDED_NAVIGATION = {'navigation': 'truth', 'thrust_scale': 1.0}


def with_unrecorded(header: dict) -> dict:
    """A results file's ``campaign`` header with ``UNRECORDED_TRUTH`` (and the navigation's
    defaults) where it has none."""
    return {**UNRECORDED_TRUTH, **UNRECORDED_NAVIGATION, **header}


def config_from_header(header: dict, runs: int) -> CampaignConfig:
    """The campaign a results file was written with (its header), for ``--resume``."""
    h = with_unrecorded(header)
    try:
        h['fleet'] = tuple(_from_json(Spacecraft, s) for s in h['fleet'])
        h['dispersions'] = _from_json(Dispersions, h['dispersions'])
        h['ga'] = _from_json(GAConfig, h['ga'])
        if 'gnss' in h:
            h['gnss'] = _from_json(GnssConfig, h['gnss'])
        if h.get('constellation') is not None:
            c = dict(h['constellation'])
            c['a_km'] = math.nan if c.get('a_km') is None else c['a_km']
            h['constellation'] = _from_json(Constellation, c)
        return CampaignConfig(runs=runs, **h)
    except (TypeError, KeyError) as exc:
        raise ValueError(f'the results file was written by another version ({exc}); '
                         'start a new campaign') from None
