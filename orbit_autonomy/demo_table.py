"""The demo's result table: one row per spacecraft (``spacecraft_row``; ``--json`` prints
them as they are) and its text form (``format_result``)."""
from __future__ import annotations

import math

from orbit_autonomy import fleet_mission as fm
from orbit_sim.goals import dv_ratio, dv_reference_kms, fitness

__all__ = ['spacecraft_row', 'engine_columns', 'format_result']


def _el_dict(el) -> dict:
    return {'a_km': float(el.a_km), 'e': float(el.e), 'i_deg': math.degrees(float(el.i_rad)),
            'raan_deg': math.degrees(float(el.raan_rad))}


def spacecraft_row(m, n: str, p, g, fleet: bool) -> dict:
    """One spacecraft's line of the result table (``g``: the goal, None for the fleet's)."""
    sc = m.sim.sim.craft[n]
    final = m.sim.sim.elements(n)
    if fleet:
        ag = p.fleet.agreement
        plane = ag.target_of(n) if ag is not None else fm.UNASSIGNED
        g = p.goal
    dv_ref_kms = dv_reference_kms(g, *m.initial_state[n],
                                  time_s=m.sim.sim.n_slots * m.sim.sim.slot_s)
    row = {
        'name': n,
        'fitness': float(fitness(g, final)),
        'dv_used_kms': sc.dv_total_kms,
        'dv_ref_kms': dv_ref_kms,
        'dv_ratio': dv_ratio(sc.dv_total_kms, dv_ref_kms),      # None: already on the goal
        'plan_wall_s': float(sum(h['wall_s'] for h in p.history)),
        'plans': len(p.history),
        'initial': _el_dict(m.initial[n]),
        'final': _el_dict(final),
        'rejected_commands': sc.rejected,
        'missed_slots': sc.missed_slots,
        'propellant_used_kg': sc.propellant_used_kg,
        'propellant_left_kg': sc.propellant_left_kg,
        'refused_burns': sc.refused_burns,
        'lost': sc.lost,
        'lost_time_s': sc.lost_time_s if sc.lost else None,
    }
    if fleet:
        row.update(fm.spacecraft_row(p.constellation, n, plane, final,
                                     dv_used_kms=sc.dv_total_kms, dv_ref_kms=dv_ref_kms))
    row.update(engine_columns(sc))
    return row


def engine_columns(sc) -> dict:
    """A spacecraft's burn columns: longest and total burn (s) and the finite-burn loss
    (m/s: Σ delivered |Δv| − |equivalent impulse at the slot time|, orbit_sim.burns)."""
    return {'thrust_n': sc.spec.propulsion.thrust_n, 'burn_s_max': sc.burn_s_max,
            'burn_s_total': sc.burn_s_total, 'finite_burn_loss_mps': sc.burn_loss_kms * 1000}


def format_result(res: dict) -> str:
    if res.get('negotiation') is not None:
        return fm.format_constellation(res)
    lines = [f'{"":5s} {"initial a [km]":>14s} {"e":>6s} {"i [deg]":>8s} {"RAAN":>7s} | '
             f'{"final a [km]":>12s} {"e":>7s} {"i [deg]":>8s} {"RAAN":>7s} | {"fitness":>8s} '
             f'{"dv used":>7s} {"dv ref":>6s} {"ratio":>5s} {"plan s":>6s} | {"prop kg":>7s} '
             f'{"left kg":>7s}']
    for r in res['spacecraft']:
        i, f = r['initial'], r['final']
        lines.append(f'{r["name"]:5s} {i["a_km"]:14.1f} {i["e"]:6.3f} {i["i_deg"]:8.2f} '
                     f'{i["raan_deg"]:7.2f} | {f["a_km"]:12.1f} {f["e"]:7.4f} {f["i_deg"]:8.2f} '
                     f'{f["raan_deg"]:7.2f} | {r["fitness"]:8.4f} {r["dv_used_kms"]:7.2f} '
                     f'{r["dv_ref_kms"]:6.2f} {_ratio(r["dv_ratio"])} {r["plan_wall_s"]:6.2f} | '
                     f'{r["propellant_used_kg"]:7.1f} {r["propellant_left_kg"]:7.1f}'
                     + (f' LOST at t = {r["lost_time_s"]:.0f} s' if r['lost'] else '')
                     + (f' ({r["refused_burns"]} burns refused)' if r['refused_burns'] else '')
                     + (f' | burns {r["burn_s_max"]:.0f} s max, {r["burn_s_total"]:.0f} s in all,'
                        f' loss {r["finite_burn_loss_mps"]:.2f} m/s' if r.get('burn_s_total')
                        else ''))
    for r in res['spacecraft']:
        if 'nav_position_rms_m' in r:
            lines.append(
                f'{r["name"]:5s} navigation: error RMS {r["nav_position_rms_m"]:.2f} m, '
                f'{r["nav_velocity_rms_mmps"]:.2f} mm/s, NEES mean {r["nav_nees_mean"]:.1f} '
                f'(6 if honest), in its 95 % band {r["nav_nees_in_band"]:.0%} of '
                f'{r["nav_epochs"]} epochs, '
                f'{r["nav_rejected_fixes"]} fixes rejected, thrust scale '
                f'{r["thrust_scale_estimate"]:.4f} (true {r["thrust_scale_true"]:g})')
    for r in res['spacecraft']:
        if r.get('phases'):
            lines.append(f'{r["name"]:5s} phases: ' + '; '.join(
                f'{ph["goal"]}@{ph["deadline_slot"]} ' + (
                    'not reported' if ph['fitness'] is None else
                    f'{ph["fitness"]:.4f} {"met" if ph["met"] else "MISSED"}')
                for ph in r['phases']))
    worst = max(r['fitness'] for r in res['spacecraft'])
    ratio = max((r['dv_ratio'] for r in res['spacecraft'] if r['dv_ratio'] is not None),
                default=None)
    tl = res['settings'].get('timeline')
    what = (f'timeline {tl}' if isinstance(tl, str) else 'timelines per spacecraft' if tl
            else f'goal {res["settings"]["goal"]}')
    lines.append(f'{what}: worst true final fitness {worst:.4f} '
                 f'({"all below" if worst < 0.1 else "NOT all below"} the paper\'s 0.1); '
                 f'worst dv/dv_ref {_ratio(ratio).strip()}; dv in km/s; whole run {res["wall_s"]:.1f} s')
    lines.append(f'planner: {res["settings"]["planner"]}; navigation '
                 f'{res["settings"].get("navigation", "truth")}')
    lost = [r['name'] for r in res['spacecraft'] if r['lost']]
    if lost:
        lines.append(f'lost (reached the minimum altitude): {", ".join(lost)}')
    lines.append(f'recording: {res["mcap"]}')
    for fpath in res['figures']:
        lines.append(f'figure:    {fpath}')
    return '\n'.join(lines)


def _ratio(value: float | None) -> str:
    """A Δv ratio for the table: '—' when undefined (a spacecraft already on its goal)."""
    return f'{value:5.2f}' if value is not None else f'{"—":>5s}'
