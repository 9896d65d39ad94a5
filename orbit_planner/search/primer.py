"""A weak engine's greedy plan, one more seed of the GA (``primer_plan``).

With little thrust the goal needs burns in most slots, and a random population of such
plans is far from any that reaches the goal (the 22 N demo's GA found 0.17 with 42 slots).
The primer takes, slot by slot, the gene whose impulse leaves the lowest goal fitness one
slot later. Pure numpy, no rclpy.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from orbit_planner.flight.thrust import useful_dv_kms
from orbit_sim.dynamics import elements_from_state, propagate_kepler
from orbit_sim.frames import vnb_basis
from orbit_sim.goals import fitness

__all__ = ['PRIMER_MARGIN', 'primer_plan']

#: A plan is primed (``primer_plan``) when the useful Δv of the slots left is below this
#: many times the goal's textbook Δv: the engine must then burn in most slots.
PRIMER_MARGIN = 1.5


def primer_plan(ev) -> NDArray[np.int8] | None:
    """A greedy plan for a weak engine, as one more seed of the GA; None for another engine.

    With little thrust the goal needs burns in most slots, and a random population
    of such plans is far from any that reaches the goal (the 22 N demo's GA found
    0.17 with 42 slots). This plan takes, slot by slot, the gene whose impulse
    leaves the lowest goal fitness one slot later (two-body; the perigee bound and
    the Δv budget kept), and idles once the fitness is below half the tolerance.
    Primed only when the useful Δv of the slots left is below ``PRIMER_MARGIN`` ×
    the textbook Δv (``ev.dv_scale_kms``): strong engines plan as before.
    """
    cfg = ev.config
    if cfg.engine is None:
        return None
    thrust_n, isp_s, mass_kg = cfg.engine
    useful = useful_dv_kms(mass_kg, thrust_n, isp_s, cfg.slot_s, cfg.n_slots)
    if useful >= PRIMER_MARGIN * ev.dv_scale_kms:
        return None
    table = np.asarray(ev.encoding.table)                   # (n_values, 3), plan frame
    mags = np.linalg.norm(table, axis=1)
    genes = np.zeros(cfg.n_slots, dtype=np.int8)
    r, v, used, stop_at = ev.r0, ev.v0, 0.0, 0.5 * cfg.goal_tolerance
    for k in range(cfg.n_slots):
        dv = table @ vnb_basis(r, v) if ev.vnb else table
        r1, v1 = propagate_kepler(np.broadcast_to(r, dv.shape), v + dv, cfg.slot_s, cfg.mu)
        el = elements_from_state(r1, v1, cfg.mu)
        f = np.asarray(fitness(ev.goal, el), dtype=np.float64)
        ok = (el.a_km * (1 - el.e) >= ev.rp_min_km) & (used + mags <= cfg.dv_budget_kms) & \
            np.isfinite(f)
        ok[0] = True                                          # idling is always allowed
        f = np.where(ok, f, np.inf)
        g = 0 if f[0] <= stop_at else int(np.argmin(f))
        genes[k], used, r, v = g, used + mags[g], r1[g], v1[g]
    return genes
