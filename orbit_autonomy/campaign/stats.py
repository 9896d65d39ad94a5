"""A campaign's summary: per mode, the success rate and percentiles of fitness and Δv."""
from __future__ import annotations

from typing import Sequence

import numpy as np

from orbit_sim.goals import dv_ratio

__all__ = ['summarize', 'format_summary']

#: Below this textbook Δv reference (1 mm/s) a spacecraft is already on its goal: the
#: reference is float noise (8.9e-16 km/s measured for a polar circular orbit and


def _defined(values) -> list[float]:
    """The values that are numbers (None: undefined, e.g. a ratio without a reference)."""
    return [v for v in values if v is not None]


def _pct(values: Sequence[float]) -> dict:
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return {}
    return {'p50': float(np.percentile(a, 50)), 'p95': float(np.percentile(a, 95)),
            'p99': float(np.percentile(a, 99)), 'worst': float(a.max())}


def summarize(rows: Sequence[dict], cfg) -> dict:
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
            # Lost is never success (rows of any origin).
            'success_rate': sum(r['success'] and not r.get('lost', False) for r in rs) / len(rs),
            'fitness': _pct(_defined(fit)),
            'dv_used_kms': _pct([r['dv_used_kms'] for r in rs]),
            # Only spacecraft that had somewhere to go (a reference of 1 mm/s or more).
            'dv_ratio': _pct(_defined(dv_ratio(r['dv_used_kms'], r['dv_ref_kms']) for r in rs)),
            'infeasible_plans': sum(r['infeasible_plans'] for r in rs),
            'missed_slots': sum(r['missed_slots'] for r in rs),
            'rejected_commands': sum(r['rejected_commands'] for r in rs),
            'lost': sum(bool(r.get('lost', False)) for r in rs),
            'escaping': sum(bool(r.get('escaping', False)) for r in rs),
            **_navigation(rs),
        }
    return out


def _navigation(rs: Sequence[dict]) -> dict:
    """Percentiles of the navigation columns (rows flown on GNSS navigation), else {}."""
    nav = [r for r in rs if 'nav_position_rms_m' in r]
    if not nav:
        return {}
    return {'navigation': {
        'position_rms_m': _pct(_defined(r['nav_position_rms_m'] for r in nav)),
        'velocity_rms_mmps': _pct(_defined(r['nav_velocity_rms_mmps'] for r in nav)),
        'nees_mean': _pct(_defined(r['nav_nees_mean'] for r in nav)),
        'rejected_fixes': sum(r['nav_rejected_fixes'] for r in nav),
        'filter_resets': sum(r['nav_filter_resets'] for r in nav),
        'thrust_scale_error': _pct([abs(r['thrust_scale_estimate'] - r['thrust_scale_true'])
                                    for r in nav])}}


def _cell(pct: dict, key: str, width: int, digits: int) -> str:
    """A percentile for the table, or '—' when no value was defined (e.g. no Δv reference)."""
    return f'{pct[key]:{width}.{digits}f}' if key in pct else f'{"—":>{width}s}'


def format_summary(summary: dict, cfg) -> str:
    """The summary as a text table, one line per mode, and a line of settings and flags."""
    lines = [f'{"mode":10s} {"sc-runs":>7s} {"success":>8s} | {"fitness p50":>11s} '
             f'{"p95":>7s} {"p99":>7s} {"worst":>7s} | {"dv p50":>6s} {"p95":>5s} {"p99":>5s} '
             f'{"worst":>5s} | {"dv/ref p50":>10s} {"worst":>5s}']
    for mode, s in summary.items():
        f, d, q = s['fitness'], s['dv_used_kms'], s['dv_ratio']
        lines.append(f'{mode:10s} {s["spacecraft_runs"]:7d} {100 * s["success_rate"]:7.1f}% | '
                     f'{_cell(f, "p50", 11, 4)} {_cell(f, "p95", 7, 4)} '
                     f'{_cell(f, "p99", 7, 4)} {_cell(f, "worst", 7, 4)} | '
                     f'{_cell(d, "p50", 6, 2)} {_cell(d, "p95", 5, 2)} {_cell(d, "p99", 5, 2)} '
                     f'{_cell(d, "worst", 5, 2)} | {_cell(q, "p50", 10, 2)} '
                     f'{_cell(q, "worst", 5, 2)}')
    flags = '; '.join(f'{m}: {s["infeasible_plans"]} infeasible plans, {s["missed_slots"]} '
                      f'missed slots, {s["rejected_commands"]} rejected commands, '
                      f'{s["lost"]} lost, {s.get("escaping", 0)} escaping'
                      for m, s in summary.items())
    what = f'true final fitness <= {cfg.tolerance:g} (goal {cfg.goal})'
    if cfg.timelines:
        what = (f'every phase\'s true fitness at its deadline <= {cfg.tolerance:g} '
                f'(timelines{"" if len(cfg.timelines) == len(cfg.fleet) else "; " + what})')
    for mode, s in summary.items():
        n = s.get('navigation')
        if n:
            lines.append(
                f'{mode}: navigation error RMS p50 {_cell(n["position_rms_m"], "p50", 0, 2)} m '
                f'(worst {_cell(n["position_rms_m"], "worst", 0, 2)}), '
                f'{_cell(n["velocity_rms_mmps"], "p50", 0, 2)} mm/s; NEES mean p50 '
                f'{_cell(n["nees_mean"], "p50", 0, 1)} (6 if honest); '
                f'{n["rejected_fixes"]} fixes rejected, {n["filter_resets"]} filter resets; '
                f'thrust scale error p50 {_cell(n["thrust_scale_error"], "p50", 0, 4)}, worst '
                f'{_cell(n["thrust_scale_error"], "worst", 0, 4)}')
    lines.append(f'success = {what}; dv in '
                 f'km/s; truth {cfg.truth_model}, exec error {cfg.exec_error_magnitude:g} / '
                 f'{cfg.exec_error_pointing_deg:g} deg; navigation {cfg.navigation}'
                 + (f', thrust scale {cfg.thrust_scale:g}' if cfg.thrust_scale != 1.0 else '')
                 + f'; {flags}')
    return '\n'.join(lines)
