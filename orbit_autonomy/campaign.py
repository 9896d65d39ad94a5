"""``orbit_autonomy campaign``: Monte Carlo campaigns of dispersed closed-loop missions.

Each run flies the whole fleet through the ROS-free closed loop
(``orbit_planner.closed_loop.fly_closed_loop`` over ``orbit_sim.mission.MissionSim``,
lockstep: every slot's command exists before the slot is applied). Run i
draws everything random from ``numpy.random.SeedSequence([campaign seed, i])``:
the initial-orbit dispersions, the execution errors and the planners' seeds.
So a row does not depend on the number of workers or on where it ran, and
a resumed campaign gives the same rows as an uninterrupted one.

Runs execute in-process (``workers=0``) or on Dask (``dask.distributed``): a
``LocalCluster`` of K single-threaded worker processes, or an existing
cluster at ``scheduler``. Each worker limits numba's thread pool to
``threads`` (default 1) so that K workers on K cores do not oversubscribe.

The results file (JSON Lines) starts with one header line holding the
campaign's settings, then one line per run and spacecraft (and mode, with the
open-loop comparison). The lines of a run are written together, flushed and
fsynced as soon as the run finishes: an interrupted campaign keeps every
finished run, and ``resume`` continues from the file.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time
import typing
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from orbit_autonomy.campaign_args import SIGMA_DEFAULTS
from orbit_planner.autonomy import CycleConfig, OnboardCycle, SlotGrid
from orbit_planner.closed_loop import fly_closed_loop
from orbit_planner.constellation import BUNDLED_CONSTELLATION, Constellation
from orbit_planner.ga import GAConfig
from orbit_planner.profiles import ga_config, parse_levels_mps
from orbit_sim.dynamics import R_EARTH_KM
from orbit_sim.goals import PRESETS, dv_reference_kms, fitness, goal_from_name
from orbit_sim.mission import ExecutionError, MissionSim
from orbit_sim.scenario import DEFAULT_SPACECRAFT, Spacecraft

#: The goal under which the fleet negotiates the planes of the bundled constellation first
#: (orbit_planner.fleet, issue #11); the default scenario is then its fleet.
CONSTELLATION = 'constellation'

__all__ = ['Dispersions', 'CampaignConfig', 'run_one', 'run_campaign', 'summarize',
           'format_summary', 'read_results', 'make_campaign_figures', 'RESULTS_NAME']

RESULTS_NAME = 'results.jsonl'
FORMAT_VERSION = 1
_DEG = math.pi / 180.0
_ELEMENTS = ('a_km', 'e', 'i_deg', 'raan_deg', 'argp_deg', 'nu_deg')
#: Row fields that measure time, not outcome: they differ between identical runs.
TIMING_FIELDS = ('plan_wall_s', 'run_wall_s')


@dataclass(frozen=True)
class Dispersions:
    """1-σ Gaussian dispersions of the initial orbit (km, -, degrees).

    Injection-like errors, large enough that every run needs its own plan
    (defaults in ``orbit_autonomy.campaign_args``: 100 km, 0.01, 1°, 1°, 5°, 5°).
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

    def __post_init__(self) -> None:
        if self.runs < 1:
            raise ValueError(f'--runs must be at least 1, not {self.runs}')
        if not self.fleet:
            raise ValueError('the fleet has no spacecraft')
        if self.goal != CONSTELLATION and self.goal not in PRESETS:
            raise ValueError(f'unknown goal {self.goal!r}; expected {CONSTELLATION} or one of '
                             f'{", ".join(sorted(PRESETS))}')
        if self.truth_model not in ('two_body', 'j2'):
            raise ValueError(f"truth model must be 'two_body' or 'j2', not {self.truth_model!r}")
        ExecutionError(self.exec_error_magnitude, self.exec_error_pointing_deg)
        if not (math.isfinite(self.tolerance) and self.tolerance > 0):
            raise ValueError(f'--tolerance must be a positive number, not {self.tolerance}')
        CycleConfig(replan_generations=self.replan_generations, replan_when=self.replan_when)
        if self.goal == CONSTELLATION and self.constellation is None:
            object.__setattr__(self, 'constellation', BUNDLED_CONSTELLATION)
        if self.goal != CONSTELLATION and self.constellation is not None:
            raise ValueError('a constellation design is for --goal constellation only')

    @property
    def modes(self) -> tuple[str, ...]:
        first = 'replan' if self.replan else 'open_loop'
        return (first, 'open_loop') if self.compare_open_loop and self.replan else (first,)

    def header(self) -> dict:
        """The settings as plain JSON (what ``resume`` checks)."""
        d = asdict(self)
        d['fleet'] = [asdict(s) for s in self.fleet]
        d.pop('runs')
        if self.constellation is None:
            d.pop('constellation')                      # headers of other goals as before
        elif math.isnan(self.constellation.a_km):
            d['constellation']['a_km'] = None           # JSON has no NaN: None is "not given"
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


def config_from_header(header: dict, runs: int) -> CampaignConfig:
    """The campaign a results file was written with (its header), for ``--resume``."""
    h = dict(header)
    try:
        h['fleet'] = tuple(_from_json(Spacecraft, s) for s in h['fleet'])
        h['dispersions'] = _from_json(Dispersions, h['dispersions'])
        h['ga'] = _from_json(GAConfig, h['ga'])
        if h.get('constellation') is not None:
            c = dict(h['constellation'])
            c['a_km'] = math.nan if c.get('a_km') is None else c['a_km']
            h['constellation'] = _from_json(Constellation, c)
        return CampaignConfig(runs=runs, **h)
    except (TypeError, KeyError) as exc:
        raise ValueError(f'the results file was written by another version ({exc}); '
                         'start a new campaign') from None


def load_scenario(spec: str, names: Sequence[str] | None = None) -> tuple[Spacecraft, ...]:
    """``paper`` (the four bundled orbits) or a ROS parameters file with an orbit_sim section."""
    if spec == 'paper':
        fleet = DEFAULT_SPACECRAFT
    elif spec == CONSTELLATION:
        from orbit_planner.constellation import CONSTELLATION_FLEET
        fleet = CONSTELLATION_FLEET
    else:
        import yaml
        path = Path(spec)
        if not path.is_file():
            raise ValueError(f"scenario {spec!r} is neither 'paper', 'constellation' nor a "
                             'parameters file')
        doc = yaml.safe_load(path.read_text()) or {}
        try:
            params = doc['orbit_sim']['ros__parameters']
            fleet = tuple(Spacecraft(n, **{k: float(params[n][k]) for k in _ELEMENTS})
                          for n in params['spacecraft'])
        except (KeyError, TypeError) as exc:
            raise ValueError(f'scenario file {spec} lacks orbit_sim.ros__parameters '
                             f'spacecraft and their elements ({exc})') from None
    if names:
        known = {s.name: s for s in fleet}
        unknown = [n for n in names if n not in known]
        if unknown:
            raise ValueError(f'unknown spacecraft {", ".join(unknown)}; the scenario has '
                             f'{", ".join(known)}')
        fleet = tuple(known[n] for n in names)
    return fleet


# --------------------------------------------------------------------------- one run

def _dispersed(sc: Spacecraft, d: Dispersions, rng: np.random.Generator,
               min_perigee_alt_km: float) -> tuple[Spacecraft, dict]:
    """The spacecraft with dispersed elements, redrawn until its perigee is above the minimum."""
    for _ in range(100):
        n = rng.standard_normal(6)
        delta = dict(zip(_ELEMENTS, (d.a_km * n[0], d.e * n[1], d.i_deg * n[2],
                                     d.raan_deg * n[3], d.argp_deg * n[4], d.nu_deg * n[5])))
        e = abs(sc.e + delta['e'])
        i = min(max(sc.i_deg + delta['i_deg'], 0.0), 180.0)
        a = sc.a_km + delta['a_km']
        if e < 0.95 and a * (1 - e) > R_EARTH_KM + min_perigee_alt_km:
            # dataclasses.replace keeps everything else, the spacecraft's own tank included.
            new = replace(sc, a_km=a, e=e, i_deg=i,
                          raan_deg=(sc.raan_deg + delta['raan_deg']) % 360.0,
                          argp_deg=(sc.argp_deg + delta['argp_deg']) % 360.0,
                          nu_deg=(sc.nu_deg + delta['nu_deg']) % 360.0)
            return new, {f'd_{k}': float(v) for k, v in delta.items()}
    raise ValueError(f'{sc.name}: the dispersions keep its perigee below the minimum altitude')


def _set_threads(threads: int) -> None:
    """Limit numba's pool in this process (a Dask worker: one per core)."""
    try:
        import numba
        numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    except ImportError:  # pragma: no cover - numpy backend
        pass


def run_one(cfg: CampaignConfig, i: int, *, threads: int | None = 1) -> list[dict]:
    """Fly run ``i`` of the campaign in every mode; one row per mode and spacecraft."""
    if threads is not None:
        _set_threads(threads)
    ss = np.random.SeedSequence([cfg.seed, i])
    disp_ss, exec_ss, plan_ss = ss.spawn(3)
    disp_rng = np.random.default_rng(disp_ss)
    fleet, deltas = [], {}
    for sc in cfg.fleet:
        new, delta = _dispersed(sc, cfg.dispersions, disp_rng, cfg.ga.min_perigee_alt_km)
        fleet.append(new)
        deltas[sc.name] = delta
    planner_seed = int(plan_ss.generate_state(1)[0])
    # One goal per spacecraft: the preset, or the plane the fleet agrees on from the
    # dispersed states (None: no plane, the spacecraft flies idle).
    goals, planes = (_negotiated_goals(fleet, cfg.constellation) if cfg.goal == CONSTELLATION
                     else ({sc.name: goal_from_name(cfg.goal) for sc in fleet}, {}))
    grid = SlotGrid(0.0, cfg.ga.slot_s, cfg.ga.n_slots)
    rows = []
    # The modes fly the same first plans (same state, seed and settings): computed once.
    caches: dict[str, dict] = {sc.name: {} for sc in fleet}
    for mode in cfg.modes:
        t0 = time.perf_counter()
        # The same exec-error stream in every mode: paired comparison of the same run.
        sim = MissionSim(fleet, slot_s=grid.slot_s, n_slots=grid.n_slots,
                         truth_model=cfg.truth_model,
                         execution_error=ExecutionError(cfg.exec_error_magnitude,
                                                        cfg.exec_error_pointing_deg),
                         rng=np.random.default_rng(exec_ss))
        initial = {n: sim.elements(n) for n in sim.names}
        dv_ref = {n: dv_reference_kms(goals[n], sim.craft[n].r_km, sim.craft[n].v_kms)
                  if goals[n] is not None else 0.0 for n in sim.names}
        ccfg = CycleConfig(replan=mode == 'replan', replan_generations=cfg.replan_generations,
                           replan_when=cfg.replan_when, seed=planner_seed)
        # Each planner knows its tank: plans needing more Δv than it holds are infeasible.
        cycles = {n: OnboardCycle(goals[n], replace(cfg.ga, dv_budget_kms=float(
                      sim.craft[n].spec.propulsion.dv_capacity_kms())), grid, ccfg,
                      plan_cache=caches[n])
                  for n in sim.names if goals[n] is not None}
        # One truth step per slot (the node steps 60 s to publish states; same physics,
        # J2 then differs at the integrator's tolerance, see README "Campaigns").
        res = fly_closed_loop(sim, cycles, state_period_s=grid.slot_s)
        run_wall = time.perf_counter() - t0
        for n in sim.names:
            sc, cyc = sim.craft[n], cycles.get(n)
            final = sim.elements(n)
            f = float(fitness(goals[n], final)) if cyc is not None else None
            row = {'run': i, 'seed': [cfg.seed, i], 'mode': mode, 'spacecraft': n,
                   **deltas[n],
                   'initial': _el(initial[n]), 'final': _el(final),
                   **planes.get(n, {}),
                   'fitness': f, 'success': f is not None and f <= cfg.tolerance,
                   'dv_used_kms': float(sc.dv_total_kms), 'dv_ref_kms': float(dv_ref[n]),
                   'plans': len(cyc.history) if cyc else 0,
                   'kept_slots': int(cyc.kept_slots) if cyc else 0,
                   'infeasible_plans': sum(not h['feasible'] for h in cyc.history) if cyc else 0,
                   'stopped_early_plans': (sum(bool(h['stopped_early']) for h in cyc.history)
                                           if cyc else 0),
                   'missed_slots': int(sc.missed_slots), 'rejected_commands': int(sc.rejected),
                   'plan_wall_s': float(sum(h['wall_s'] for h in cyc.history)) if cyc else 0.0,
                   'run_wall_s': run_wall}
            # Propellant and loss (MissionSim gains them with the spacecraft model).
            for key in ('propellant_used_kg', 'propellant_left_kg', 'lost', 'escaping'):
                val = getattr(sc, key, None)
                if val is not None:
                    row[key] = bool(val) if key in ('lost', 'escaping') else float(val)
            rows.append(row)
        del res
    return rows


def _negotiated_goals(fleet: Sequence[Spacecraft],
                      design: Constellation) -> tuple[dict, dict]:
    """Goals from the fleet's negotiation over ``design`` (a lossless bus).

    Returns each spacecraft's plane goal (None without a plane) and its row fields:
    the plane, the plane's RAAN, and whether the agreed total is the centralised optimum.
    """
    from orbit_planner.constellation import cost_row_kms
    from orbit_planner.fleet import UNASSIGNED, negotiate_offline, solve_assignment
    rows = {sc.name: cost_row_kms(design, *sc.state_km(), sc.propulsion.dv_capacity_kms())
            for sc in fleet}
    agreements, _ = negotiate_offline(rows, design.key())
    ag = agreements[fleet[0].name]
    _, optimum = solve_assignment(np.array(list(rows.values())))
    goals, info = {}, {}
    for sc in fleet:
        k = ag.plane_of(sc.name)
        goals[sc.name] = design.goal_for(k) if k != UNASSIGNED else None
        info[sc.name] = {'assigned_plane': k,
                         'assigned_raan_deg': (float(design.raans_deg()[k])
                                               if k != UNASSIGNED else None),
                         'negotiated_total_kms': ag.total_cost_kms,
                         'negotiation_optimal': bool(abs(ag.total_cost_kms - optimum)
                                                     <= 1e-12 * max(1.0, optimum))}
    return goals, info


def _el(el) -> dict:
    return {'a_km': float(el.a_km), 'e': float(el.e), 'i_deg': float(el.i_rad) / _DEG,
            'raan_deg': float(el.raan_rad) / _DEG, 'argp_deg': float(el.argp_rad) / _DEG}


# --------------------------------------------------------------------------- the results file

def read_results(path: Path) -> tuple[dict | None, list[dict]]:
    """Header and rows of a results file; a torn last line (a killed writer) is dropped."""
    header, rows = None, []
    with open(path, encoding='utf-8') as fh:
        for line in fh:
            try:
                obj = json.loads(line)
            except json.JSONDecodeError:
                break                      # the line being written when the process died
            if not line.endswith('\n'):
                break
            if header is None:
                if 'campaign' not in obj:
                    raise ValueError(f'{path} is not a campaign results file')
                header = obj
            else:
                rows.append(obj)
    return header, rows


def _complete_runs(cfg: CampaignConfig, rows: Iterable[dict]) -> dict[int, list[dict]]:
    """Rows grouped by run, only for runs with every (mode, spacecraft) row."""
    want = {(m, s.name) for m in cfg.modes for s in cfg.fleet}
    by_run: dict[int, list[dict]] = {}
    for r in rows:
        by_run.setdefault(int(r['run']), []).append(r)
    return {i: rs for i, rs in by_run.items()
            if {(r['mode'], r['spacecraft']) for r in rs} == want}


class _ResultsFile:
    """Appends whole runs: one write, flush and fsync per run."""

    def __init__(self, path: Path, cfg: CampaignConfig, kept: dict[int, list[dict]]) -> None:
        tmp = path.with_suffix('.tmp')
        with open(tmp, 'w', encoding='utf-8') as fh:
            fh.write(json.dumps({'campaign': cfg.header(), 'runs': cfg.runs,
                                 'version': FORMAT_VERSION}) + '\n')
            for i in sorted(kept):
                fh.write(''.join(json.dumps(r) + '\n' for r in kept[i]))
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)              # a resume rewrites only the complete runs
        self.fh = open(path, 'a', encoding='utf-8')

    def add(self, rows: list[dict]) -> None:
        self.fh.write(''.join(json.dumps(r) + '\n' for r in rows))
        self.fh.flush()
        os.fsync(self.fh.fileno())

    def close(self) -> None:
        self.fh.close()


# --------------------------------------------------------------------------- the campaign

def run_campaign(cfg: CampaignConfig, out: str | Path, *, resume: bool = False,
                 workers: int | None = None, scheduler: str | None = None, threads: int = 1,
                 progress: bool = False, on_run: Callable[[int], None] | None = None,
                 client=None) -> dict:
    """Run the campaign into ``out``/results.jsonl; returns {'rows', 'summary', 'path', ...}.

    ``workers=0`` runs in this process; otherwise Dask (``scheduler`` address or a
    LocalCluster of ``workers`` processes, default one per core). ``on_run(i)``
    is called after each finished run is on disk (tests use it to interrupt).
    ``client``: an existing ``dask.distributed.Client`` to use (left open).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / RESULTS_NAME
    kept: dict[int, list[dict]] = {}
    if path.exists():
        if not resume:
            raise ValueError(f'{path} exists; pass --resume to continue it or choose another '
                             '--out')
        header, rows = read_results(path)
        if header is None:
            raise ValueError(f'{path} has no campaign header; it cannot be resumed')
        if header['campaign'] != json.loads(json.dumps(cfg.header())):
            diff = sorted(k for k in cfg.header()
                          if json.loads(json.dumps(cfg.header()[k])) != header['campaign'].get(k))
            raise ValueError(f'{path} was written with other settings ({", ".join(diff)}); '
                             'resume with the same options')
        kept = _complete_runs(cfg, rows)
    elif resume:
        raise ValueError(f'nothing to resume: {path} does not exist')
    todo = [i for i in range(cfg.runs) if i not in kept]
    own_client = client is None
    cluster = None
    in_process = workers == 0 and scheduler is None and client is None
    if todo and not in_process and client is None:
        # Before the results file is touched: an unreachable scheduler changes nothing.
        client, cluster = _dask_client(workers, scheduler, threads)
    results = _ResultsFile(path, cfg, kept)
    all_rows = [r for i in sorted(kept) for r in kept[i]]
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=cfg.runs, initial=len(kept), unit='run', file=sys.stderr,
                   dynamic_ncols=True, desc='campaign')
    t0 = time.perf_counter()
    interrupted = False
    try:
        if in_process:
            for i in todo:
                rows = run_one(cfg, i, threads=threads)
                results.add(rows)
                all_rows += rows
                if bar:
                    bar.update(1)
                if on_run:
                    on_run(i)
        elif todo:
            from dask.distributed import as_completed
            futures = client.map(run_one, [cfg] * len(todo), todo, threads=threads, pure=False)
            for fut in as_completed(futures):
                rows = fut.result()
                results.add(rows)
                all_rows += rows
                if bar:
                    bar.update(1)
                if on_run:
                    on_run(rows[0]['run'])
    except KeyboardInterrupt:
        interrupted = True
    finally:
        results.close()
        if bar:
            bar.close()
        if client is not None and own_client:
            client.close()
        if cluster is not None:
            cluster.close()
    all_rows.sort(key=lambda r: (r['run'], cfg.modes.index(r['mode']), r['spacecraft']))
    done = len({r['run'] for r in all_rows})
    return {'rows': all_rows, 'summary': summarize(all_rows, cfg), 'path': str(path),
            'runs_done': done, 'runs': cfg.runs, 'interrupted': interrupted,
            'wall_s': time.perf_counter() - t0, 'runs_this_session': done - len(kept)}


def _dask_client(workers: int | None, scheduler: str | None, threads: int):
    """A client on ``scheduler``, or on a fresh LocalCluster bound to loopback."""
    import dask
    from dask.distributed import Client, LocalCluster
    if scheduler:
        try:
            # dask's connect timeout (distributed.comm.timeouts.connect, 30 s by default).
            return Client(scheduler, timeout=dask.config.get('distributed.comm.timeouts.connect')
                          ), None
        except (OSError, TimeoutError) as exc:
            raise ValueError(f'cannot reach the Dask scheduler at {scheduler} ({exc})') from None
    k = workers or os.cpu_count() or 1
    # Set before the worker processes start: numba and OpenMP read these at import.
    env = {'NUMBA_NUM_THREADS': str(threads), 'OMP_NUM_THREADS': str(threads)}
    with dask.config.set({f'distributed.nanny.pre-spawn-environ.{k_}': v
                          for k_, v in env.items()}):
        cluster = LocalCluster(n_workers=k, threads_per_worker=1, processes=True,
                               host='127.0.0.1', dashboard_address='127.0.0.1:0',
                               silence_logs=40)   # logging.ERROR: progress stays readable
    return Client(cluster), cluster


# --------------------------------------------------------------------------- the summary

def _pct(values: Sequence[float]) -> dict:
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return {}
    return {'p50': float(np.percentile(a, 50)), 'p95': float(np.percentile(a, 95)),
            'p99': float(np.percentile(a, 99)), 'worst': float(a.max())}


def summarize(rows: Sequence[dict], cfg: CampaignConfig) -> dict:
    """Per mode: success rate at the tolerance, percentiles of fitness, Δv and Δv/dv_ref.

    Only outcome fields enter (no wall times), so identical rows give an
    identical summary whatever the order they finished in.
    """
    rows = sorted(rows, key=lambda r: (r['run'], r['mode'], r['spacecraft']))
    out = {}
    for mode in cfg.modes:
        every = [r for r in rows if r['mode'] == mode]
        # A spacecraft the fleet gave no plane (constellation) flies idle: not scored.
        rs = [r for r in every if r.get('assigned_plane', 0) != -1]
        if not rs:
            continue
        fit = [r['fitness'] for r in rs]
        out[mode] = {
            'spacecraft_runs': len(rs), 'runs': len({r['run'] for r in rs}),
            **({'unassigned': len(every) - len(rs)} if len(every) > len(rs) else {}),
            'success_rate': sum(r['success'] for r in rs) / len(rs),
            'fitness': _pct(fit),
            'dv_used_kms': _pct([r['dv_used_kms'] for r in rs]),
            'dv_ratio': _pct([r['dv_used_kms'] / r['dv_ref_kms'] for r in rs]),
            'infeasible_plans': sum(r['infeasible_plans'] for r in rs),
            'missed_slots': sum(r['missed_slots'] for r in rs),
            'rejected_commands': sum(r['rejected_commands'] for r in rs),
            'lost': sum(bool(r.get('lost', False)) for r in rs),
            'escaping': sum(bool(r.get('escaping', False)) for r in rs),
        }
    return out


def format_summary(summary: dict, cfg: CampaignConfig) -> str:
    lines = [f'{"mode":10s} {"sc-runs":>7s} {"success":>8s} | {"fitness p50":>11s} '
             f'{"p95":>7s} {"p99":>7s} {"worst":>7s} | {"dv p50":>6s} {"p95":>5s} {"p99":>5s} '
             f'{"worst":>5s} | {"dv/ref p50":>10s} {"worst":>5s}']
    for mode, s in summary.items():
        f, d, q = s['fitness'], s['dv_used_kms'], s['dv_ratio']
        lines.append(f'{mode:10s} {s["spacecraft_runs"]:7d} {100 * s["success_rate"]:7.1f}% | '
                     f'{f["p50"]:11.4f} {f["p95"]:7.4f} {f["p99"]:7.4f} {f["worst"]:7.4f} | '
                     f'{d["p50"]:6.2f} {d["p95"]:5.2f} {d["p99"]:5.2f} {d["worst"]:5.2f} | '
                     f'{q["p50"]:10.2f} {q["worst"]:5.2f}')
    flags = '; '.join(f'{m}: {s["infeasible_plans"]} infeasible plans, {s["missed_slots"]} '
                      f'missed slots, {s["rejected_commands"]} rejected commands, '
                      f'{s["lost"]} lost, {s.get("escaping", 0)} escaping'
                      for m, s in summary.items())
    lines.append(f'success = true final fitness <= {cfg.tolerance:g} (goal {cfg.goal}); dv in '
                 f'km/s; truth {cfg.truth_model}, exec error {cfg.exec_error_magnitude:g} / '
                 f'{cfg.exec_error_pointing_deg:g} deg; {flags}')
    return '\n'.join(lines)


def make_campaign_figures(rows: Sequence[dict], cfg: CampaignConfig, out: Path) -> list[Path]:
    """Distributions and CDFs of the true final fitness and of Δv, one curve per mode."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    paths = []
    for key, label, fname, logx in (
            ('fitness', 'true final fitness', 'campaign_fitness.png', True),
            ('dv_used_kms', 'Δv used [km/s]', 'campaign_dv.png', False)):
        fig, (ax_h, ax_c) = plt.subplots(1, 2, figsize=(11, 4.2))
        every = np.array([r[key] for r in rows], dtype=float)
        if every.size == 0:
            plt.close(fig)
            continue
        bins = (np.geomspace(max(every.min(), 1e-5), every.max() * 1.01, 40) if logx
                else np.linspace(every.min(), every.max() + 1e-9, 40))   # shared by the modes
        for mode in cfg.modes:
            vals = np.sort([r[key] for r in rows if r['mode'] == mode])
            if vals.size == 0:
                continue
            ax_h.hist(vals, bins=bins, alpha=0.55, label=f'{mode} ({vals.size})')
            ax_c.step(vals, np.arange(1, vals.size + 1) / vals.size, where='post', label=mode)
        for ax in (ax_h, ax_c):
            ax.set_xlabel(label)
            if logx:
                ax.set_xscale('log')
            ax.grid(alpha=0.3)
        if key == 'fitness':
            for ax in (ax_h, ax_c):
                ax.axvline(cfg.tolerance, color='k', ls='--', lw=1, label=f'tolerance')
        ax_h.set_ylabel('spacecraft-runs')
        ax_c.set_ylabel('fraction ≤ x')
        ax_c.legend()
        fig.suptitle(f'{label}: {len({r["run"] for r in rows})} runs, goal {cfg.goal}, truth '
                     f'{cfg.truth_model}')
        fig.tight_layout()
        path = out / fname
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


# --------------------------------------------------------------------------- CLI

def config_from_args(args, runs: int) -> CampaignConfig:
    fleet = load_scenario(args.scenario or (CONSTELLATION if args.goal == CONSTELLATION
                                            else 'paper'), args.spacecraft)
    levels = parse_levels_mps(args.dv_levels) if args.dv_levels is not None else None
    over = {k: getattr(args, k) for k in ('generations', 'pop_size', 'polish_rounds')
            if getattr(args, k) is not None}
    if 'pop_size' in over:
        over['elite'] = max(1, over['pop_size'] // 5)
    # The demo's planner: the fuel profile unless told otherwise.
    ga = ga_config(args.profile or 'fuel', frame=args.frame, dv_levels_kms=levels,
                   directions=args.directions, objective=args.objective,
                   refine=getattr(args, 'refine', None),
                   goal_tolerance=args.goal_tolerance, **over)
    disp = Dispersions(**{k: getattr(args, f'sigma_{k}') for k in _ELEMENTS})
    return CampaignConfig(
        runs=runs, seed=args.seed, fleet=fleet, goal=args.goal,
        constellation=constellation_from_args(args),
        truth_model='two_body' if args.no_j2 else 'j2',
        exec_error_magnitude=args.exec_error_magnitude,
        exec_error_pointing_deg=args.exec_error_pointing_deg, dispersions=disp, ga=ga,
        replan_generations=(args.replan_generations if args.replan_generations is not None
                            else CycleConfig.replan_generations),
        replan=not args.no_replan, replan_when=args.replan_when,
        compare_open_loop=args.compare_open_loop, tolerance=args.tolerance)


def constellation_from_args(args) -> Constellation | None:
    """The design for ``--goal constellation``: the bundled one, or the planner section of a
    ``--scenario`` parameters file (``constellation_*``), then the ``--constellation-*``
    options; None for another goal (one sentence if design options come with one)."""
    from orbit_autonomy.campaign_args import constellation_overrides
    from orbit_planner.params import constellation_from_values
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


def main_campaign(args) -> int:
    if args.workers is not None and args.workers < 0:
        raise ValueError('--workers must be >= 0')
    if args.threads < 1:
        raise ValueError('--threads must be >= 1')
    cfg = config_from_args(args, runs=args.runs if args.runs is not None else 100)
    if args.resume:
        path = Path(args.out) / RESULTS_NAME
        if path.exists():
            header, _ = read_results(path)
            if header is not None:
                # The file's settings win on resume; only --runs may extend it.
                cfg = config_from_header(header['campaign'],
                                         max(int(header.get('runs', 1)), args.runs or 1))
    res = run_campaign(cfg, args.out, resume=args.resume, workers=args.workers,
                       scheduler=args.scheduler, threads=args.threads,
                       progress=not args.no_progress)
    figures = []
    if not args.no_plots and res['rows']:
        figures = [str(p) for p in make_campaign_figures(res['rows'], cfg, Path(args.out))]
    if args.json:
        json.dump({k: res[k] for k in ('summary', 'path', 'runs_done', 'runs', 'interrupted',
                                       'wall_s')} | {'figures': figures}, sys.stdout)
        print()
    else:
        print(format_summary(res['summary'], cfg))
        rate = res['runs_this_session'] / res['wall_s'] * 60 if res['wall_s'] > 0 else 0.0
        print(f'{res["runs_done"]}/{res["runs"]} runs in {res["path"]}; this session '
              f'{res["runs_this_session"]} runs in {res["wall_s"]:.1f} s ({rate:.1f} runs/min)')
        for f in figures:
            print(f'figure:  {f}')
    if res['interrupted']:
        print(f'interrupted: {res["runs_done"]} of {res["runs"]} runs are in {res["path"]}; '
              '--resume continues', file=sys.stderr)
        return 130
    return 0
