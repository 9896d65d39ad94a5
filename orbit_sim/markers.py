"""Marker geometry of the fleet for a 3D viewer (pure numpy, no messages).

``fleet_markers`` returns ``MarkerGeom`` rows in km in the inertial frame; the
conversion to ``visualization_msgs/MarkerArray`` (metres, frame ``eci``, as
every other topic) is ``orbit_sim.ros.conversions.markers_to_msg``. Namespaces and
ids are stable, so a viewer replaces markers instead of accumulating them:

* ``earth`` / 0: a sphere of the Earth's equatorial radius (6378.137 km);
* ``<sc>/orbit`` / 0: the current osculating orbit, a closed line strip;
* ``<sc>/path`` / 0: the path predicted under the current plan (two-body, the
  planner's model) from the latest state to the end of the plan;
* ``<sc>/burns`` / k: an arrow per slot k of the plan, from the predicted position
  along the Δv (``arrow_km_per_kms`` km per km/s); a slot without a burn is a
  ``delete`` of id k, so an old arrow disappears when a replan drops it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from orbit_sim.dynamics import (MU_EARTH_KM3_S2, R_EARTH_KM, elements_from_state,
                                propagate_kepler, state_from_elements)

__all__ = ['MarkerGeom', 'orbit_points_km', 'predicted_path_km', 'burn_arrows_km',
           'fleet_markers', 'PALETTE']

#: RGBA per spacecraft, in fleet order (then repeated).
PALETTE = ((0.95, 0.35, 0.25, 1.0), (0.25, 0.65, 0.95, 1.0), (0.35, 0.85, 0.35, 1.0),
           (0.95, 0.80, 0.20, 1.0), (0.80, 0.40, 0.90, 1.0), (0.30, 0.90, 0.85, 1.0))
EARTH_RGBA = (0.20, 0.35, 0.70, 0.85)


@dataclass(frozen=True)
class MarkerGeom:
    """One marker: ``kind`` sphere | line_strip | arrow | delete, points ``(n, 3)`` km."""

    ns: str
    id: int
    kind: str
    points_km: NDArray[np.float64]
    scale_km: tuple[float, float, float]
    rgba: tuple[float, float, float, float]


def orbit_points_km(r_km, v_kms, n: int = 180, mu: float = MU_EARTH_KM3_S2
                    ) -> NDArray[np.float64]:
    """``(n + 1, 3)`` points of the osculating orbit, closed (the last equals the first).

    Sampled evenly in eccentric anomaly, which spaces points well at high e. An
    open orbit (e ≥ 1) is drawn over the true anomalies where r ≤ 10 |a|, open.
    """
    el = elements_from_state(np.asarray(r_km, float), np.asarray(v_kms, float), mu)
    e = float(el.e)
    if e < 1.0:
        ecc_anom = np.linspace(0.0, 2.0 * np.pi, n + 1)
        nu = 2.0 * np.arctan2(np.sqrt(1 + e) * np.sin(ecc_anom / 2),
                              np.sqrt(1 - e) * np.cos(ecc_anom / 2))
        nu[-1] = nu[0]
    else:
        p = abs(float(el.a_km)) * (e * e - 1.0)
        # r = p / (1 + e cos nu) <= 10 |a|  →  cos nu >= (p / (10 |a|) - 1) / e
        lim = np.arccos(np.clip((p / (10 * abs(float(el.a_km))) - 1.0) / e, -1.0, 1.0))
        nu = np.linspace(-lim, lim, n + 1)
    r, _ = state_from_elements(np.full(nu.shape, float(el.a_km)), np.full(nu.shape, e),
                               float(el.i_rad), float(el.raan_rad), float(el.argp_rad), nu, mu)
    return r


def predicted_path_km(r_km, v_kms, t_s: float, slot_times_s, dv_kms,
                      points_per_slot: int = 8, mu: float = MU_EARTH_KM3_S2
                      ) -> NDArray[np.float64]:
    """Positions from the state at ``t_s`` through the plan's burns to one slot past its last.

    ``slot_times_s`` ``(n,)`` and ``dv_kms`` ``(n, 3)``: the plan. Burns at slots
    before ``t_s`` are already flown and skipped; between slots the two-body
    model is sampled ``points_per_slot`` times.
    """
    times = np.asarray(slot_times_s, float)
    dv = np.asarray(dv_kms, float).reshape(-1, 3)
    r, v, t = np.asarray(r_km, float), np.asarray(v_kms, float), float(t_s)
    out = [r[None]]
    if times.size == 0:
        return out[0]
    slot_s = float(times[1] - times[0]) if times.size > 1 else 1200.0

    def coast(t_end: float) -> None:
        nonlocal r, v, t
        if t_end <= t:
            return
        dts = np.linspace(0.0, t_end - t, points_per_slot + 1)[1:]
        rr, vv = propagate_kepler(np.repeat(r[None], dts.size, 0),
                                  np.repeat(v[None], dts.size, 0), dts, mu)
        out.append(rr)
        r, v, t = rr[-1], vv[-1], t_end

    for tj, dvj in zip(times, dv):
        if tj < t - 1e-6:
            continue                  # flown already
        coast(tj)
        v = v + dvj
    coast(float(times[-1]) + slot_s)
    return np.concatenate(out)


def burn_arrows_km(positions_km, dv_kms, arrow_km_per_kms: float = 4000.0
                   ) -> list[NDArray[np.float64] | None]:
    """Per slot: ``(2, 3)`` arrow start and end in km, or None for an idle slot."""
    pos = np.asarray(positions_km, float).reshape(-1, 3)
    dv = np.asarray(dv_kms, float).reshape(-1, 3)
    out: list[NDArray[np.float64] | None] = []
    for p, d in zip(pos, dv):
        out.append(np.stack([p, p + d * arrow_km_per_kms]) if np.any(d != 0) else None)
    return out


def fleet_markers(states: dict, plans: dict, *, n_slots: int, orbit_points: int = 180,
                  path_points_per_slot: int = 8, order: list[str] | None = None
                  ) -> list[MarkerGeom]:
    """Markers of the whole fleet.

    ``states``: name → (r_km, v_kms, t_s); ``plans``: name → (first_slot,
    slot_times_s (n,), dv_kms (n, 3), positions_km (n, 3)). Burn ids 0..n_slots-1
    are all sent: an arrow, or a delete for a slot without a burn in the plan.
    """
    names = order or sorted(set(states) | set(plans))
    out = [MarkerGeom('earth', 0, 'sphere', np.zeros((1, 3)),
                      (2 * R_EARTH_KM,) * 3, EARTH_RGBA)]
    # Line widths and arrow sizes in km, readable at the fleet's scale (~50 000 km across).
    for idx, name in enumerate(names):
        rgba = PALETTE[idx % len(PALETTE)]
        dim = (rgba[0], rgba[1], rgba[2], 0.6)
        if name in states:
            r, v, t = states[name]
            out.append(MarkerGeom(f'{name}/orbit', 0, 'line_strip',
                                  orbit_points_km(r, v, orbit_points), (60.0, 0, 0), rgba))
        arrows: dict[int, NDArray[np.float64]] = {}
        if name in plans:
            first, times, dv, pos = plans[name]
            if name in states:
                r, v, t = states[name]
                out.append(MarkerGeom(f'{name}/path', 0, 'line_strip', predicted_path_km(
                    r, v, t, times, dv, path_points_per_slot), (30.0, 0, 0), dim))
            arrows = {first + j: a for j, a in enumerate(burn_arrows_km(pos, dv))
                      if a is not None}
        for k in range(n_slots):
            if k in arrows:
                out.append(MarkerGeom(f'{name}/burns', k, 'arrow', arrows[k],
                                      (150.0, 400.0, 600.0), rgba))
            else:
                out.append(MarkerGeom(f'{name}/burns', k, 'delete', np.zeros((0, 3)),
                                      (0.0, 0.0, 0.0), rgba))
    return out
