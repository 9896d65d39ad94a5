"""The planner node's ROS-free decisions: its spacecraft, the slot grid, the measured tank,
the Δv limit, the engine the simulator flies.

``orbit_planner.node.core`` (the node's state) and ``orbit_planner.ros.planner_node``
(the messages) call these; they take plain values (a ``MissionInfo``-like object with
``start_time_s``, ``slot_s``, ``n_slots``, ``max_dv_mps``; dicts of a diagnostics
status's named values), so they are tested without ROS. No rclpy here.
"""
from __future__ import annotations

import math
from typing import Mapping, Sequence

from orbit_planner.flight.thrust import dv_used_kms
from orbit_planner.types import Report, SlotGrid

__all__ = ['DEFAULT_GRID', 'SIM_STATUS_PREFIX', 'craft_name', 'grid_override_from',
           'grid_mismatch', 'grid_from', 'dv_used_kms', 'sim_tank_report', 'max_burn_kms',
           'max_dv_warning', 'replan_answer', 'engine_mismatch', 'report_values']

#: The grid used when neither /mission nor a parameter gives it (the bundled mission).
DEFAULT_GRID = SlotGrid(0.0, 1200.0, 30)
#: The simulator's per-spacecraft /diagnostics status is named ``orbit_sim: <name>``.
SIM_STATUS_PREFIX = 'orbit_sim: '


def craft_name(parameter: str, namespace: str) -> str:
    """The spacecraft a planner plans for: its ``spacecraft`` parameter, else the last part
    of its namespace (``/sat1``: sat1). ValueError, one sentence, with neither."""
    ns = namespace.strip('/')
    craft = str(parameter or (ns.split('/')[-1] if ns else ''))
    if not craft:
        raise ValueError('orbit_planner needs a namespace (-r __ns:=/sat1) or the '
                         'spacecraft parameter')
    return craft


def grid_override_from(values: Mapping[str, float]) -> dict[str, float]:
    """The slot-grid parameters that are set (``mission_start_s``, ``slot_s``: not NaN;
    ``n_slots``: not 0), as floats: they override the simulator's ``/mission``."""
    grid_params = {'mission_start_s': values['mission_start_s'], 'slot_s': values['slot_s'],
                   'n_slots': float(values['n_slots'])}
    return {k: v for k, v in grid_params.items()
            if not (math.isnan(v) or (k == 'n_slots' and v == 0))}


def grid_mismatch(override: Mapping[str, float], info) -> list[str]:
    """Human-readable differences between the planner's grid parameters and the simulator's."""
    sim = {'mission_start_s': info.start_time_s, 'slot_s': info.slot_s, 'n_slots': info.n_slots}
    return [f'{k} {override[k]:g} (simulator: {sim[k]:g})' for k in override
            if abs(override[k] - sim[k]) > 1e-9]


def grid_from(override: Mapping[str, float], info=None) -> SlotGrid:
    """The simulator's grid (``DEFAULT_GRID`` without one), with the parameters that are set."""
    base = DEFAULT_GRID if info is None else SlotGrid(info.start_time_s, info.slot_s,
                                                      info.n_slots)
    return SlotGrid(override.get('mission_start_s', base.start_time_s),
                    override.get('slot_s', base.slot_s),
                    int(override.get('n_slots', base.n_slots)))


def sim_tank_report(craft: str, name: str, values: Mapping[str, str]) -> tuple[int, float] | None:
    """(next slot, propellant left in kg) from the simulator's /diagnostics status for
    ``craft`` (``name`` and its named ``values``); None for any other status.

    The simulator reports after each slot: ``slot_index`` is the next slot still to
    fly, ``propellant_left_kg`` what its tank holds before it. ValueError, one
    sentence, for a status of this spacecraft with a missing or bad value.
    """
    if name != SIM_STATUS_PREFIX + craft or 'propellant_left_kg' not in values:
        return None
    try:
        slot, left = int(values['slot_index']), float(values['propellant_left_kg'])
    except (KeyError, ValueError):
        raise ValueError(f'the simulator\'s diagnostics for {craft} have no valid '
                         f'slot_index and propellant_left_kg ({dict(values)})') from None
    if not (math.isfinite(left) and left >= 0 and slot >= 0):
        raise ValueError(f'the simulator reports {left} kg of propellant left for {craft} '
                         f'before slot {slot}')
    return slot, left


def max_burn_kms(max_dv_mps: float, default_kms: float) -> float:
    """The largest command the planner may send (km/s): ``default_kms`` (the planner's
    ``GAConfig.max_burn_kms``), or the simulator's ``max_dv_mps`` when it is smaller (NaN:
    not said)."""
    if not math.isfinite(max_dv_mps) or max_dv_mps <= 0:
        return default_kms
    return min(default_kms, max_dv_mps / 1000.0)


def max_dv_warning(levels_kms: Sequence[float], max_dv_mps: float,
                   refine_cap_kms: float | None = None) -> str | None:
    """A one-sentence warning when the largest impulse level, or the refinement's own cap on
    a burn (``refine_cap_kms``; None: no refinement), exceeds what the simulator accepts per
    slot (``max_dv_mps``; NaN when the simulator does not say), else None: the planner then
    caps both at ``max_dv_mps``."""
    if not math.isfinite(max_dv_mps):
        return None
    largest_mps = max(levels_kms) * 1000.0
    over = []
    if largest_mps > max_dv_mps * (1 + 1e-12):
        over.append(f'its largest impulse level is {largest_mps:g} m/s')
    if refine_cap_kms is not None and refine_cap_kms * 1000.0 > max_dv_mps * (1 + 1e-12):
        over.append(f'its refinement would size burns up to {refine_cap_kms * 1000.0:g} m/s')
    if not over:
        return None
    return (f'the simulator accepts at most {max_dv_mps:g} m/s per slot (max_dv_mps), but '
            f'{" and ".join(over)}: the planner caps its levels and refined burns at '
            f'{max_dv_mps:g} m/s')


def replan_answer(history: list[dict], n_before: int, n_slots: int, t_s: float
                  ) -> tuple[bool, str]:
    """``~/replan``'s (success, message) from the cycle's history after the replan."""
    if len(history) <= n_before:
        return False, 'no slot is left to plan'
    h = history[-1]
    return bool(h['feasible']), (
        f'replanned slots {h["slot"]}..{n_slots - 1} from the state at t = {t_s:g} s: '
        f'fitness {h["fitness"]:.6g}, dv {h["dv_kms"] * 1000:.1f} m/s'
        + ('' if h['feasible'] else ' (infeasible: not flown)'))


def report_values(rep: Report, goal_name: str, active: bool) -> list[tuple[str, str]]:
    """The named values of the planner's ``/diagnostics`` status for ``rep``: its slot, the
    goal in force, whether autonomy is on, then the report's own values (floats to 6
    significant digits)."""
    values = [('slot_index', str(rep.slot)), ('goal', goal_name),
              ('active', 'true' if active else 'false')]
    return values + [(key, f'{val:.6g}' if isinstance(val, float) else str(val))
                     for key, val in rep.values.items()]


def engine_mismatch(engines, craft: str, propulsion, steerings=()) -> str | None:
    """One sentence when the simulator's engine for ``craft`` (``/mission`` ``engines``:
    (name, thrust N, Isp s, mass kg); ``steerings``: (name, steering)) differs from the
    planner's ``propulsion``; None when they agree or the simulator does not say."""
    theirs = next((e for e in engines if e[0] == craft), None)
    steer = next((st for n, st in steerings if n == craft), None)
    if theirs is None and steer is None:
        return None
    ours = (propulsion.thrust_n, propulsion.isp_s, propulsion.wet_mass_kg)
    same = theirs is None or all(
        a == b or (math.isfinite(a) and math.isfinite(b)
                   and abs(a - b) <= 1e-9 * max(abs(a), abs(b)))
        for a, b in zip(ours, theirs[1:]))
    steer_same = steer is None or steer == propulsion.steering or propulsion.impulsive
    if same and steer_same:
        return None
    parts_sim, parts_ours, keys = [], [], []
    if not same:
        parts_sim.append(f'thrust {theirs[1]:g} N, Isp {theirs[2]:g} s, {theirs[3]:g} kg')
        parts_ours.append(f'{ours[0]:g} N, {ours[1]:g} s, {ours[2]:g} kg')
        keys += ['thrust_n', 'isp_s', 'dry_mass_kg', 'propellant_kg']
    if not steer_same:
        parts_sim.append(f'steering {steer}')
        parts_ours.append(f'steering {propulsion.steering}')
        keys.append('steering')
    return (f'{craft}: the simulator flies {", ".join(parts_sim)}, but the planner assumes '
            f'{", ".join(parts_ours)}: set {", ".join(keys[:-1])}{" and " if len(keys) > 1 else ""}'
            f'{keys[-1]} to match')
