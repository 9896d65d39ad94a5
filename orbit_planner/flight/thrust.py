"""The engine's window: what one slot's burn can deliver, the levels' cap, the useful Δv.

Pure math and numpy, no rclpy; the one home of these formulas (the encoding's levels, the
refinement's per-slot bounds, the weak-engine rule and the primer all call them). With a
finite thrust F a burn is centred on its slot and no longer than the slot
(``orbit_sim.burns``), so one slot's burn from mass m delivers at most
ve ln(m / (m − F slot_s / ve)) (``one_slot_dv_kms``).

* **The cap** (``slot_cap_kms``): ``CAP_MARGIN`` of that at the mass at the start. The mass
  only drops, so a burn within the cap fits its window at every later slot, and burns
  that fit their windows never overlap: the planner never commands a burn the truth
  refuses for its length. Execution errors never lengthen a burn (the truth flies a
  magnitude error as a thrust-level error over the commanded time); the margin keeps a
  capped burn clear of the window's edge when the planner's mass and the truth's differ
  in their last digits.
* **The useful Δv** (``useful_dv_kms``): ``ARC_EFFICIENCY`` of the largest level per slot.
  A weak engine must spread each maneuver over the orbit, and a plane change (or a
  circularisation) spread over the orbit only works at |cos| of the angle from the node
  (the apse). Burns of one direction per slot, on eccentric orbits, turning the plane and
  circularising together: a greedy slot-by-slot plan (``orbit_planner.search.primer``)
  reaches the goal from the four bundled orbits at 22 N with 0.48 to 0.55 of its Δv
  useful, so the rule takes 1/2.
* **The tank**: ``dv_used_kms``, the Δv a tank has given from what is left (the rocket
  equation).

Units: km/s, s, kg, N.
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Sequence

from orbit_sim.spacecraft import G0_MPS2, Propulsion

__all__ = ['CAP_MARGIN', 'ARC_EFFICIENCY', 'engine_of', 'one_slot_dv_kms', 'slot_cap_kms',
           'capped_levels_kms', 'useful_dv_kms', 'useful_slots_needed', 'dv_used_kms']

#: Levels stay this far below one full window's Δv: clear of the window's edge when the
#: planner's mass differs from the truth's in the last digits (errors never lengthen burns).
CAP_MARGIN = 0.98
#: The fraction of a weak engine's Δv that turns the plane or circularises (0.48-0.55
#: measured slot by slot: the module's docstring). Calibrated on the bundled plane changes
#: (polar_circular); a pure change of a by tangential thrust works at nearly 1, so for such
#: goals the rule is conservative (up to ~2x the slots).
ARC_EFFICIENCY = 0.5


def engine_of(propulsion: Propulsion, burn_model: str = 'finite'
              ) -> tuple[float, float, float] | None:
    """``GAConfig.engine`` of a ``Propulsion``: (thrust N, Isp s, wet mass kg) for a finite
    thrust and ``burn_model`` finite; None (impulses) otherwise."""
    if burn_model != 'finite' or propulsion.impulsive:
        return None
    return (float(propulsion.thrust_n), float(propulsion.isp_s),
            float(propulsion.wet_mass_kg))


def one_slot_dv_kms(mass_kg: float, thrust_n: float, isp_s: float, slot_s: float) -> float:
    """Δv (km/s) of a burn lasting one whole slot from ``mass_kg``; inf for impulses."""
    if math.isinf(thrust_n):
        return math.inf
    ve_mps = isp_s * G0_MPS2
    burnt = thrust_n * slot_s / ve_mps
    if burnt >= mass_kg:
        return math.inf
    return ve_mps / 1000.0 * math.log(mass_kg / (mass_kg - burnt))


def slot_cap_kms(engine: tuple[float, float, float], slot_s: float) -> float:
    """The largest burn a plan commands with ``engine`` = (thrust N, Isp s, mass kg):
    ``CAP_MARGIN`` × one slot's Δv at that mass (km/s)."""
    thrust_n, isp_s, mass_kg = engine
    return CAP_MARGIN * one_slot_dv_kms(mass_kg, thrust_n, isp_s, slot_s)


def capped_levels_kms(levels_kms: Sequence[float], engine: tuple[float, float, float],
                      slot_s: float) -> tuple[float, ...]:
    """``levels_kms`` clipped to ``slot_cap_kms``; order kept, levels that clip to the same
    value merged."""
    cap = slot_cap_kms(engine, slot_s)
    return tuple(dict.fromkeys(min(float(x), cap) for x in levels_kms))


def useful_dv_kms(mass_kg: float, thrust_n: float, isp_s: float, slot_s: float,
                  n_slots: int) -> float:
    """The Δv useful to the goal the planner can command over ``n_slots`` slots (km/s; inf
    for impulses): ``ARC_EFFICIENCY`` × the largest level (capped at ``mass_kg``) per slot."""
    return ARC_EFFICIENCY * slot_cap_kms((thrust_n, isp_s, mass_kg), slot_s) * n_slots


def useful_slots_needed(dv_needed_kms: float, mass_kg: float, thrust_n: float, isp_s: float,
                        slot_s: float) -> int:
    """The fewest slots whose ``useful_dv_kms`` reaches ``dv_needed_kms`` (0 for impulses or
    nothing needed)."""
    if math.isinf(thrust_n) or dv_needed_kms <= 0:
        return 0
    per_slot = useful_dv_kms(mass_kg, thrust_n, isp_s, slot_s, 1)
    return math.ceil(dv_needed_kms / per_slot - 1e-9)


def dv_used_kms(propulsion: Propulsion, propellant_left_kg: float) -> float:
    """Δv (km/s) the tank has given when ``propellant_left_kg`` is left: its full
    capacity less what is left gives (the rocket equation, its dry mass and Isp); below
    0 when more is left than it started with."""
    left = replace(propulsion, propellant_kg=float(propellant_left_kg)).dv_capacity_kms()
    return propulsion.dv_capacity_kms() - left
