"""One run of a campaign: dispersed initial orbits, the closed loop in every mode, the rows.

Run i draws everything random from ``numpy.random.SeedSequence([campaign seed, i])``,
so its rows depend on nothing else (not on the worker, nor on the other runs). It
spawns three children: the dispersions (one stream, drawn in fleet order before
anything flies), the execution errors and the planner seeds; the last two are
spawned again, one child per spacecraft in fleet order. So each spacecraft's
execution errors and GA stream are its own: another spacecraft's refused or idle
burn shifts none of them, and in every mode a spacecraft draws from the same
stream (paired modes stay paired until that spacecraft itself burns differently).
"""
from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Sequence

import numpy as np

from orbit_autonomy.campaign.constants import CONSTELLATION, ELEMENTS
from orbit_autonomy.campaign.config import CampaignConfig, Dispersions
from orbit_sim.goals import dv_ratio
from orbit_planner.onboard.cycle import OnboardCycle
from orbit_planner.types import CycleConfig, SlotGrid
from orbit_planner.onboard.closed_loop import fly_closed_loop
from orbit_planner.fleet.constellation import Constellation
from orbit_sim.dynamics import R_EARTH_KM
from orbit_sim.goals import dv_reference_kms, fitness, goal_from_name
from orbit_sim.execution import ExecutionError
from orbit_sim.mission import MissionSim
from orbit_sim.scenario import Spacecraft
from orbit_autonomy.campaign.navigation import gnss_seed, navigation_columns, navigators

__all__ = ['run_one', 'mission_sim']

RAD_PER_DEG = math.pi / 180.0


def _dispersed(sc: Spacecraft, d: Dispersions, rng: np.random.Generator,
               min_perigee_alt_km: float) -> tuple[Spacecraft, dict]:
    """The spacecraft with dispersed elements, redrawn until its perigee is above the minimum."""
    for _ in range(100):
        n = rng.standard_normal(6)
        delta = dict(zip(ELEMENTS, (d.a_km * n[0], d.e * n[1], d.i_deg * n[2],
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


def _planner_ga(cfg: CampaignConfig, propulsion):
    """A planner's GA settings for its spacecraft: its tank's Δv as the budget, for a
    finite thrust its engine (levels capped, plans predicted with finite burns), and the
    engine's execution errors (its accuracy, as its thrust, is known on board), as the
    planner node builds them from its parameters."""
    from orbit_planner.flight.thrust import engine_of
    return replace(cfg.ga, dv_budget_kms=float(propulsion.dv_capacity_kms()),
                   engine=engine_of(propulsion), exec_error_magnitude=cfg.exec_error_magnitude,
                   exec_error_pointing_deg=cfg.exec_error_pointing_deg,
                   max_burn_kms=min(cfg.ga.max_burn_kms, cfg.max_dv_mps / 1000.0))


def mission_sim(cfg: CampaignConfig, fleet: Sequence[Spacecraft],
                streams: dict[str, np.random.SeedSequence], gnss_seed: int = 0) -> MissionSim:
    """The truth of one mode: ``fleet`` on the campaign's slot grid with its truth settings
    (as the simulator's parameters), each spacecraft on its own exec-error stream."""
    gnss = {sc.name: cfg.gnss for sc in fleet} if cfg.navigation == 'gnss' else {}
    return MissionSim(fleet, slot_s=cfg.ga.slot_s, n_slots=cfg.ga.n_slots,
                      start_time_s=cfg.start_time_s, truth_model=cfg.truth_model,
                      max_dv_kms=cfg.max_dv_mps / 1000.0,
                      execution_error=ExecutionError(cfg.exec_error_magnitude,
                                                     cfg.exec_error_pointing_deg),
                      rng={n: np.random.default_rng(s) for n, s in streams.items()},
                      min_altitude_km=cfg.min_altitude_km,
                      warn_perigee_alt_km=cfg.min_perigee_alt_km,
                      thrust_scale={sc.name: cfg.thrust_scale for sc in fleet},
                      gnss=gnss, gnss_seed=gnss_seed, epoch=cfg.epoch_utc)


def run_one(cfg: CampaignConfig, i: int, *, threads: int | None = 1) -> list[dict]:
    """Fly run ``i`` of the campaign in every mode; one row per mode and spacecraft."""
    if threads is not None:
        _set_threads(threads)
    disp_ss, exec_ss, plan_ss = np.random.SeedSequence([cfg.seed, i]).spawn(3)
    disp_rng = np.random.default_rng(disp_ss)
    fleet, deltas = [], {}
    for sc in cfg.fleet:
        new, delta = _dispersed(sc, cfg.dispersions, disp_rng, cfg.ga.min_perigee_alt_km)
        fleet.append(new)
        deltas[sc.name] = delta
    names = [sc.name for sc in cfg.fleet]
    streams = dict(zip(names, exec_ss.spawn(len(names))))
    seeds = {n: int(s.generate_state(1)[0]) for n, s in zip(names, plan_ss.spawn(len(names)))}
    # One goal per spacecraft: the preset, or the plane the fleet agrees on from the
    # dispersed states (None: no plane, the spacecraft flies idle).
    goals, planes = (_negotiated_goals(fleet, cfg.constellation,
                                       cfg.ga.n_slots * cfg.ga.slot_s)
                     if cfg.goal == CONSTELLATION
                     else ({sc.name: goal_from_name(cfg.goal) for sc in fleet}, {}))
    for sc in fleet:                  # a timeline: its last phase's goal is the final one
        tl = cfg.timeline_for(sc.name)
        if tl is not None:
            goals[sc.name] = tl.phases[-1].goal
    rows = []
    # The modes fly the same first plans (same state, seed and settings): computed once.
    caches: dict[str, dict] = {sc.name: {} for sc in fleet}
    for mode in cfg.modes:
        rows += _fly_mode(cfg, i, mode, fleet, goals, streams, seeds, caches,
                          {n: {**deltas[n], **planes.get(n, {})} for n in deltas})
    return rows


def _fly_mode(cfg: CampaignConfig, i: int, mode: str, fleet: Sequence[Spacecraft],
              goals: dict, streams: dict[str, np.random.SeedSequence], seeds: dict[str, int],
              caches: dict[str, dict], extra: dict[str, dict]) -> list[dict]:
    """One mode of run ``i``: the closed loop from the dispersed fleet, one row per spacecraft.

    ``streams``: each spacecraft's execution-error seed sequence; ``seeds``: its planner's.
    """
    t0 = time.perf_counter()
    grid = SlotGrid(cfg.start_time_s, cfg.ga.slot_s, cfg.ga.n_slots)
    # Each spacecraft's own exec-error stream, the same in every mode (paired comparison).
    sim = mission_sim(cfg, fleet, streams, gnss_seed(cfg.seed, i))
    navs = navigators(cfg, sim)               # none with truth navigation
    initial = {n: sim.elements(n) for n in sim.names}
    timelines = {n: cfg.timeline_for(n) for n in sim.names}
    dv_ref = {n: _dv_ref_kms(goals[n], timelines[n], sim.craft[n].r_km, sim.craft[n].v_kms,
                             grid) for n in sim.names}
    # Each planner has its own seed and knows its tank (plans needing more Δv than it
    # holds are infeasible).
    cycles = {n: OnboardCycle(goals[n], _planner_ga(cfg, sim.craft[n].spec.propulsion), grid,
                  CycleConfig(replan=mode == 'replan', replan_generations=cfg.replan_generations,
                              replan_when=cfg.replan_when, seed=seeds[n]),
                  plan_cache=caches[n], timeline=timelines[n])
              for n in sim.names if goals[n] is not None}
    # By default one truth step per slot (the node steps 60 s to publish states; same
    # physics, J2 then differs at the integrator's tolerance, see docs/howto/campaign-dask.md).
    res = fly_closed_loop(sim, cycles, state_period_s=cfg.state_period_s or grid.slot_s,
                          navigators=navs)
    run_wall = time.perf_counter() - t0
    return [{**_row(cfg, i, mode, n, sim, cycles.get(n), goals[n], initial[n], dv_ref[n],
                    extra[n], run_wall),
             **navigation_columns(cfg, n, sim, navs, res, res.commands.get(n, {}))}
            for n in sim.names]


def _dv_ref_kms(goal, timeline, r_km, v_kms, grid: SlotGrid) -> float:
    """The textbook Δv of the goal, or of a timeline's changes in sequence; 0 without a
    goal (no plane)."""
    if goal is None:
        return 0.0
    if timeline is None:
        return dv_reference_kms(goal, r_km, v_kms, time_s=grid.n_slots * grid.slot_s)
    from orbit_sim.goals import dv_reference_timeline_kms
    return dv_reference_timeline_kms([p.goal for p in timeline.phases], r_km, v_kms,
                                     deadlines_s=[p.deadline_slot * grid.slot_s
                                                  for p in timeline.phases])


def _row(cfg: CampaignConfig, i: int, mode: str, n: str, sim: MissionSim,
         cyc: OnboardCycle | None, goal, initial, dv_ref_kms: float, extra: dict,
         run_wall_s: float) -> dict:
    """The results row of spacecraft ``n`` after one mode of run ``i``."""
    sc = sim.craft[n]
    final = sim.elements(n)
    f = float(fitness(goal, final)) if cyc is not None else None
    hist = cyc.history if cyc is not None else []
    row = {'run': i, 'seed': [cfg.seed, i], 'mode': mode, 'spacecraft': n,
           **{k: v for k, v in extra.items() if k.startswith('d_')},
           'initial': _el(initial), 'final': _el(final),
           **{k: v for k, v in extra.items() if not k.startswith('d_')},
           # A lost spacecraft is never a success, however well its last orbit scores.
           'fitness': f, 'success': f is not None and f <= cfg.tolerance and not sc.lost,
           'dv_used_kms': float(sc.dv_total_kms), 'dv_ref_kms': float(dv_ref_kms),
           'dv_ratio': dv_ratio(sc.dv_total_kms, dv_ref_kms) if cyc is not None else None,
           'plans': len(hist),
           'kept_slots': int(cyc.kept_slots) if cyc else 0,
           'infeasible_plans': sum(not h['feasible'] for h in hist),
           'stopped_early_plans': sum(bool(h['stopped_early']) for h in hist),
           'missed_slots': int(sc.missed_slots), 'rejected_commands': int(sc.rejected),
           'plan_wall_s': float(sum(h['wall_s'] for h in hist)) if cyc else 0.0,
           'run_wall_s': run_wall_s}
    if cyc is not None and cyc.report_phases:
        # A timeline: each phase at its deadline; success is every phase met (and not lost).
        row['phases'] = [dict(p) for p in cyc.phase_results]
        row['success'] = row['success'] and len(row['phases']) == len(cyc.timeline.phases) \
            and all(p['fitness'] <= cfg.tolerance for p in row['phases'])
    # Propellant and loss (MissionSim gains them with the spacecraft model).
    for key in ('propellant_used_kg', 'propellant_left_kg', 'lost', 'escaping'):
        val = getattr(sc, key, None)
        if val is not None:
            row[key] = bool(val) if key in ('lost', 'escaping') else float(val)
    # The engine: refused burns, the longest and total burn, the finite-burn loss.
    row.update(refused_burns=int(sc.refused_burns), burn_s_max=float(sc.burn_s_max),
               burn_s_total=float(sc.burn_s_total),
               finite_burn_loss_mps=float(sc.burn_loss_kms) * 1000.0)
    return row


def _negotiated_goals(fleet: Sequence[Spacecraft], design: Constellation,
                      horizon_s: float) -> tuple[dict, dict]:
    """Goals from the fleet's negotiation over ``design`` (a lossless bus).

    Returns each spacecraft's target goal (None without one) and its row fields: the
    plane, the plane's RAAN, the slot, and whether the agreed total is the centralised
    optimum. ``horizon_s``: the time to the mission's end (a phased pattern's epoch).
    """
    from orbit_planner.fleet.constellation import cost_row_kms
    from orbit_planner.fleet.assignment import UNASSIGNED, solve_assignment
    from orbit_planner.fleet.offline import negotiate_offline
    rows = {sc.name: cost_row_kms(design, *sc.state_km(), sc.propulsion.dv_capacity_kms(),
                                  time_s=horizon_s) for sc in fleet}
    agreements, _ = negotiate_offline(rows, design.key())
    ag = agreements[fleet[0].name]
    _, optimum = solve_assignment(np.array(list(rows.values())))
    goals, info = {}, {}
    for sc in fleet:
        k = ag.target_of(sc.name)
        goals[sc.name] = design.goal_of_target(k) if k != UNASSIGNED else None
        plane, slot = design.plane_slot(k) if k != UNASSIGNED else (UNASSIGNED, UNASSIGNED)
        info[sc.name] = {'assigned_plane': plane, 'assigned_slot': slot,
                         'assigned_raan_deg': (float(design.raans_deg()[plane])
                                               if k != UNASSIGNED else None),
                         'negotiated_total_kms': ag.total_cost_kms,
                         'negotiation_optimal': bool(abs(ag.total_cost_kms - optimum)
                                                     <= 1e-12 * max(1.0, optimum))}
    return goals, info


def _el(el) -> dict:
    """Classical elements for a row: km, -, degrees."""
    return {'a_km': float(el.a_km), 'e': float(el.e), 'i_deg': float(el.i_rad) / RAD_PER_DEG,
            'raan_deg': float(el.raan_rad) / RAD_PER_DEG,
            'argp_deg': float(el.argp_rad) / RAD_PER_DEG}
