"""The constellation mission without ROS: negotiate the targets, then fly each one's part.

The fleet's cost rows are computed from the true states at the first slot
(what each planner measures there, with the time left to the mission's end
for a phased pattern), the protocol of ``orbit_planner.fleet.negotiation`` runs on a
lossless simulated bus (the same state machine the planner nodes run over the
fleet topic), and each assigned spacecraft then flies its target (a plane, or
a plane and slot) as a custom goal through the same closed loop as campaigns
(``orbit_planner.onboard.closed_loop.fly_closed_loop`` over ``orbit_sim.mission.MissionSim``:
replanning, J2 and execution errors all apply). An unassigned spacecraft has
no cycle and flies idle.
"""
from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Sequence

import numpy as np

from orbit_planner.onboard.cycle import OnboardCycle
from orbit_planner.types import CycleConfig, SlotGrid
from orbit_planner.onboard.closed_loop import fly_closed_loop
from orbit_planner.fleet.constellation import (BUNDLED_CONSTELLATION, CONSTELLATION_FLEET,
                                         Constellation, cost_row_kms)
from orbit_planner.fleet.assignment import UNASSIGNED, solve_assignment
from orbit_planner.fleet.offline import negotiate_offline
from orbit_planner.types import GAConfig
from orbit_planner.search.profiles import ga_config
from orbit_sim.goals import fitness
from orbit_sim.execution import ExecutionError, execution_streams
from orbit_sim.mission import MissionSim
from orbit_sim.scenario import Spacecraft

__all__ = ['fly_constellation', 'spacecraft_row', 'negotiation_table']

DEG_PER_RAD = 180.0 / math.pi


def _angle_error_deg(a_deg: float, b_deg: float) -> float:
    """|a − b| wrapped to [0, 180] degrees."""
    return abs((a_deg - b_deg + 180.0) % 360.0 - 180.0)


def spacecraft_row(constellation: Constellation, name: str, target: int, final, *,
                   dv_used_kms: float, dv_ref_kms: float) -> dict:
    """The per-spacecraft result fields the issue names (``--json``), from the true orbit.

    ``assigned_plane`` and ``assigned_slot`` (-1: none); a phased pattern adds
    ``target_u_deg``, and the final ``u_deg`` (ω + ν) and ``u_error_deg``.
    """
    c = constellation
    plane, slot = c.plane_slot(target) if target != UNASSIGNED else (UNASSIGNED, UNASSIGNED)
    u_deg = float(np.mod(float(final.argp_rad) + float(final.nu_rad), 2 * math.pi)) * DEG_PER_RAD
    row = {'name': name, 'assigned_plane': plane, 'assigned_slot': slot,
           'assigned_raan_deg': float(c.raans_deg()[plane]) if plane != UNASSIGNED else None,
           'target_i_deg': float(c.i_deg),
           'raan_deg': float(final.raan_rad) * DEG_PER_RAD,
           'i_deg': float(final.i_rad) * DEG_PER_RAD,
           'e': float(final.e), 'a_km': float(final.a_km), 'u_deg': u_deg,
           'fitness': (float(fitness(c.goal_of_target(target), final))
                       if target != UNASSIGNED else None),
           'dv_used_kms': float(dv_used_kms), 'dv_ref_kms': float(dv_ref_kms)}
    if target != UNASSIGNED:
        row['raan_error_deg'] = _angle_error_deg(row['raan_deg'], row['assigned_raan_deg'])
        row['i_error_deg'] = abs(row['i_deg'] - row['target_i_deg'])
        if not math.isnan(c.a_km):
            row['a_error_km'] = abs(row['a_km'] - float(c.a_km))
        if c.phased:
            row['target_u_deg'] = c.u_deg(plane, slot)
            row['u_error_deg'] = _angle_error_deg(u_deg, row['target_u_deg'])
    return row


def fly_constellation(fleet: Sequence[Spacecraft] = CONSTELLATION_FLEET,
                      constellation: Constellation = BUNDLED_CONSTELLATION, *,
                      ga: GAConfig | None = None, truth_model: str = 'two_body',
                      exec_error: ExecutionError | None = None, seed: int = 0,
                      replan: bool = True, replan_generations: int = 40,
                      state_period_s: float | None = None) -> dict:
    """Negotiate and fly the constellation; returns ``{'spacecraft': [...], 'negotiation': {...}}``.

    ``ga`` defaults to the fuel profile (its ``n_slots`` is the horizon; a phased
    pattern's targets are at its end); each planner's Δv budget is its tank.
    ``state_period_s`` (default: one truth step per slot, as campaigns) is passed
    to ``fly_closed_loop``.
    """
    ga = ga or ga_config('fuel')
    grid = SlotGrid(0.0, ga.slot_s, ga.n_slots)
    sim = MissionSim(list(fleet), slot_s=grid.slot_s, n_slots=grid.n_slots,
                     truth_model=truth_model, execution_error=exec_error,
                     rng=execution_streams([seed, 1], [s.name for s in fleet]))
    names = sim.names
    cap = {n: float(sim.craft[n].spec.propulsion.dv_capacity_kms()) for n in names}
    horizon_s = grid.time_s(grid.n_slots) - grid.time_s(0)
    rows = {n: cost_row_kms(constellation, sim.craft[n].r_km, sim.craft[n].v_kms, cap[n],
                            time_s=horizon_s) for n in names}
    t0 = time.perf_counter()
    agreements, stats = negotiate_offline(rows, constellation.key(), start_s=0.0)
    wall_s = time.perf_counter() - t0
    if len({(a.members, a.assignment) for a in agreements.values()}) != 1:
        raise RuntimeError('the fleet did not agree on one assignment')
    ag = agreements[names[0]]
    target = {n: ag.target_of(n) for n in names}
    initial = {n: sim.elements(n) for n in names}
    goals = {n: constellation.goal_of_target(k) for n, k in target.items() if k != UNASSIGNED}
    dv_ref = {n: float(rows[n][target[n]]) if n in goals else 0.0 for n in names}
    ccfg = CycleConfig(replan=replan, replan_generations=replan_generations, seed=seed)
    if exec_error is not None:              # the engine's accuracy is known on board
        ga = replace(ga, exec_error_magnitude=exec_error.magnitude_sigma,
                     exec_error_pointing_deg=exec_error.pointing_sigma_deg)
    cycles = {n: OnboardCycle(g, replace(ga, dv_budget_kms=cap[n]), grid, ccfg)
              for n, g in goals.items()}
    fly_closed_loop(sim, cycles, state_period_s=state_period_s or grid.slot_s)
    out = []
    for n in names:
        r = spacecraft_row(constellation, n, target[n], sim.elements(n),
                           dv_used_kms=sim.craft[n].dv_total_kms, dv_ref_kms=dv_ref[n])
        r['initial'] = {'a_km': float(initial[n].a_km), 'e': float(initial[n].e),
                        'i_deg': float(initial[n].i_rad) * DEG_PER_RAD,
                        'raan_deg': float(initial[n].raan_rad) * DEG_PER_RAD}
        r['plan_wall_s'] = float(sum(h['wall_s'] for h in cycles[n].history)) if n in cycles \
            else 0.0
        r['refused_burns'] = int(sim.craft[n].refused_burns)
        out.append(r)
    matrix = np.array([rows[n] for n in names])
    _, optimum = solve_assignment(matrix)
    return {'spacecraft': out, 'constellation': constellation.describe(),
            'negotiation': {'costs_kms': _json_costs(matrix),
                            'targets': target_labels(constellation),
                            'assignment': [target[n] for n in names],
                            'total_cost_kms': ag.total_cost_kms, 'optimum_kms': optimum,
                            'hash': ag.proposal, 'rounds': stats['rounds'],
                            'sim_s': stats['sim_s'], 'wall_s': wall_s,
                            'messages': stats['messages']}}


def _json_costs(matrix) -> list[list[float | None]]:
    """Rows of the cost matrix for JSON: an unreachable plane is null (JSON has no inf)."""
    return [[float(x) if math.isfinite(x) else None for x in row] for row in matrix]


def negotiation_of(planners) -> dict:
    """The ``negotiation`` block of the demo from the planner nodes' fleet links."""
    names = [p.craft for p in planners]
    ags = [p.fleet.agreement for p in planners]
    matrix = np.array([p.fleet.costs_kms if p.fleet.costs_kms is not None
                       else np.full(p.constellation.n_targets, np.inf) for p in planners])
    _, optimum = solve_assignment(matrix)
    first = next((a for a in ags if a is not None), None)
    return {'costs_kms': _json_costs(matrix),
            'targets': target_labels(planners[0].constellation),
            'assignment': [a.target_of(n) if a is not None else UNASSIGNED
                           for n, a in zip(names, ags)],
            'total_cost_kms': first.total_cost_kms if first else None,
            'optimum_kms': optimum,
            'agreed': first is not None and len({(a.members, a.assignment, a.proposal)
                                                 if a else None for a in ags}) == 1,
            'hash': first.proposal if first else None,
            'rounds': max((a.rounds for a in ags if a is not None), default=0),
            'wall_s': max((p.fleet.wall_s for p in planners), default=math.nan),
            # Broadcasts until each member closed (the heartbeats after it are not counted).
            'messages': sum(a.rounds for a in ags if a is not None)}


def format_constellation(res: dict) -> str:
    """The demo's text output for the constellation goal: negotiation, then the targets."""
    neg = res['negotiation']
    names = [r['name'] for r in res['spacecraft']]
    phased = any('target_u_deg' in r for r in res['spacecraft'])
    u_head = f' {"slot":>4s} {"u*":>6s} {"u":>7s} {"du":>6s}' if phased else ''
    lines = [f'constellation: {res["constellation"]}',
             negotiation_table(neg, names), '',
             f'{"":6s} {"plane":>5s} {"RAAN*":>6s} {"i*":>5s}{u_head} | {"RAAN":>7s} '
             f'{"dRAAN":>6s} {"i [deg]":>7s} {"di":>5s} {"e":>7s} {"a [km]":>8s} | '
             f'{"fitness":>8s} {"dv used":>7s} {"dv ref":>6s} {"ratio":>5s} {"plan s":>6s}']
    for r in res['spacecraft']:
        if r['assigned_plane'] == UNASSIGNED:
            lines.append(f'{r["name"]:6s} {"none":>5s}  holds its orbit: RAAN '
                         f'{r["raan_deg"]:.2f}, i {r["i_deg"]:.2f}, e {r["e"]:.4f}')
            continue
        u_cells = (f' {r["assigned_slot"]:4d} {r["target_u_deg"]:6.1f} {r["u_deg"]:7.2f} '
                   f'{r["u_error_deg"]:6.2f}' if phased else '')
        lines.append(f'{r["name"]:6s} {r["assigned_plane"]:5d} {r["assigned_raan_deg"]:6.1f} '
                     f'{r["target_i_deg"]:5.1f}{u_cells} | {r["raan_deg"]:7.2f} '
                     f'{r["raan_error_deg"]:6.3f} {r["i_deg"]:7.2f} {r["i_error_deg"]:5.3f} '
                     f'{r["e"]:7.4f} {r["a_km"]:8.1f} | {r["fitness"]:8.4f} '
                     f'{r["dv_used_kms"]:7.3f} {r["dv_ref_kms"]:6.3f} '
                     f'{_ratio_cell(r["dv_used_kms"], r["dv_ref_kms"])} '
                     f'{r.get("plan_wall_s", 0.0):6.2f}')
    lines += _worst_lines(res, phased)
    if 'settings' in res:
        lines.append(f'planner: {res["settings"]["planner"]}')
    if 'mcap' in res:
        lines.append(f'recording: {res["mcap"]}')
    for fpath in res.get('figures', []):
        lines.append(f'figure:    {fpath}')
    return '\n'.join(lines)


def _worst_lines(res: dict, phased: bool) -> list[str]:
    """The worst errors over the assigned spacecraft, and the summed Δv against the references."""
    assigned = [r for r in res['spacecraft'] if r['assigned_plane'] != UNASSIGNED]
    if not assigned:
        return []
    text = (f'worst: RAAN {max(r["raan_error_deg"] for r in assigned):.3f}°, '
            f'i {max(r["i_error_deg"] for r in assigned):.3f}°, '
            f'e {max(r["e"] for r in assigned):.4f}')
    if 'a_error_km' in assigned[0]:
        text += f', a {max(r["a_error_km"] for r in assigned):.1f} km'
    if phased:
        text += f', u {max(r["u_error_deg"] for r in assigned):.2f}°'
    used = sum(r['dv_used_kms'] for r in res['spacecraft'])
    ref = sum(r['dv_ref_kms'] for r in assigned)
    return [text + f'; dv in km/s; whole run {res.get("wall_s", math.nan):.1f} s',
            f'total dv {used:.3f} km/s, summed references {ref:.3f} km/s'
            + (f' (ratio {used / ref:.2f})' if ref > 0 else '')]


def _ratio_cell(dv_used_kms: float, dv_ref_kms: float) -> str:
    """Δv used / reference for the table; '—' for a spacecraft already in its plane."""
    from orbit_sim.goals import dv_ratio
    ratio = dv_ratio(dv_used_kms, dv_ref_kms)
    return f'{ratio:5.2f}' if ratio is not None else f'{"—":>5s}'


def target_labels(constellation: Constellation) -> list[str]:
    """Column labels of the cost matrix: ``plane k (RAAN°)``, or ``k.j`` (plane.slot) phased."""
    c = constellation
    if c.phased:
        return [f'{k}.{j}' for k, j in map(c.plane_slot, range(c.n_targets))]
    return [f'plane {k} ({raan:g}°)' for k, raan in enumerate(c.raans_deg())]


def negotiation_table(neg: dict, names: Sequence[str]) -> str:
    """The negotiation as a text table: cost per spacecraft and target, the assignment marked.

    Columns are labelled by ``neg['targets']`` (``target_labels``), else ``plane k``.
    """
    n = len(neg['costs_kms'][0])
    labels = neg.get('targets') or [f'plane {k}' for k in range(n)]
    width = max(7, *(len(x) + 1 for x in labels))
    cell = max(width, 12) if any(c is None for row in neg['costs_kms'] for c in row) else width
    lines = [f'{"dv ref [km/s]":14s}' + ''.join(f'{x:>{cell}s} ' for x in labels)]
    for name, row, k in zip(names, neg['costs_kms'], neg['assignment']):
        cells = ''.join(f'{"unreachable" if c is None or not math.isfinite(c) else f"{c:.3f}":>{cell}s}'
                        f'{"*" if j == k else " ":1s}' for j, c in enumerate(row))
        lines.append(f'{name:14s}{cells}')
    lines.append(f'* assigned; total {neg["total_cost_kms"]:.3f} km/s '
                 f'(centralised optimum {neg["optimum_kms"]:.3f}); hash {neg["hash"]}; '
                 f'{neg["rounds"]} rounds, {neg["messages"]} messages, '
                 f'{neg["wall_s"]:.2f} s wall')
    return '\n'.join(lines)


#: The bundled phased Walker 12/3/1 scenario (twelve spacecraft of three launches).
WALKER12 = str(Path(__file__).resolve().parents[1] / 'config' / 'walker12.yaml')


def load_constellation_scenario(path: str = WALKER12) -> tuple[tuple, Constellation, dict]:
    """A parameters file's fleet, constellation design (its planner section) and simulator
    settings (every orbit_sim setting it gives, ``campaign.args.sim_settings``); one
    sentence if bad."""
    from orbit_autonomy.campaign.args import load_mission_file, planner_section
    from orbit_planner.node.params import constellation_from_values
    fleet, mission = load_mission_file(path)
    design = constellation_from_values({'goal': 'constellation', **planner_section(path)})
    return fleet, design, mission


def sim_parameters(fleet: Sequence[Spacecraft] = CONSTELLATION_FLEET) -> dict:
    """``orbit_sim`` parameters that fly ``fleet`` (names, elements, propulsion and engine)."""
    out: dict = {'spacecraft': [s.name for s in fleet]}
    for s in fleet:
        for key in ('a_km', 'e', 'i_deg', 'raan_deg', 'argp_deg', 'nu_deg'):
            out[f'{s.name}.{key}'] = float(getattr(s, key))
        for key in ('dry_mass_kg', 'propellant_kg', 'isp_s', 'thrust_n'):
            out[f'{s.name}.{key}'] = float(getattr(s.propulsion, key))
        out[f'{s.name}.steering'] = s.propulsion.steering
    return out


def planner_parameters(constellation: Constellation = BUNDLED_CONSTELLATION) -> dict:
    """``orbit_planner`` parameters for the constellation goal."""
    out = {'goal': 'constellation', 'constellation_planes': constellation.n_planes,
           'constellation_pattern': constellation.pattern,
           'constellation_raan0_deg': float(constellation.raan0_deg),
           'constellation_i_deg': float(constellation.i_deg),
           'constellation_slots': constellation.slots_per_plane,
           'constellation_phasing': constellation.phasing,
           'constellation_u0_deg': float(constellation.u0_deg)}
    if not math.isnan(constellation.a_km):
        out['constellation_a_km'] = float(constellation.a_km)
    return out


__all__ += ['WALKER12', 'load_constellation_scenario', 'target_labels', 'sim_parameters', 'planner_parameters', 'negotiation_of', 'format_constellation']
