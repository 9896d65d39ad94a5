"""The planner's numpy flights: the reference backend of the flight model.

One home per formula (``orbit_planner.flight``): coasts by the GA's Kepler step
(``orbit_sim.dynamics.kepler_step_soa``), impulses in a plan's frame (ECI, or VNB at the
state: ``orbit_sim.frames``), the perigee after a burn, burns flown at given slots, a plan
flown slot by slot, and finite burns through the truth's own core
(``orbit_sim.burns.fly_centred``: constant thrust centred on each slot, steered inertially
or in VNB, under two-body or J2 gravity). ``orbit_planner.flight.compiled`` holds their
numba twins. Pure numpy, no rclpy. Units: km, km/s, s, kg.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from orbit_sim.burns import coast as coast_truth
from orbit_sim.burns import fly_centred
from orbit_sim.dynamics import MU_EARTH_KM3_S2, kepler_step_soa
from orbit_sim.frames import vnb_basis

__all__ = ['coast', 'impulses_eci', 'perigee_radius_km', 'fly_burns', 'slot_states',
           'predict_plan', 'finite_defects']

FloatArray = NDArray[np.float64]


def coast(r: FloatArray, v: FloatArray, dt_s: float, mu: float) -> tuple[FloatArray, FloatArray]:
    """``(M, 3)`` states after ``dt_s`` of two-body motion (NaN if not elliptic): the GA's
    Kepler step in numpy; no step for ``dt_s`` ≤ 0."""
    if dt_s <= 0:
        return r, v
    r3, v3, _, _ = kepler_step_soa(np.ascontiguousarray(r.T), np.ascontiguousarray(v.T),
                                   dt_s, mu)
    return r3.T, v3.T


def impulses_eci(r: FloatArray, v: FloatArray, dv_plan: FloatArray, vnb: bool) -> FloatArray:
    """``(M, 3)`` inertial Δv of plan-frame Δv ``dv_plan`` at states ``r``, ``v``: itself in
    ECI, resolved in the VNB frame at each state when ``vnb``."""
    if not vnb:
        return dv_plan
    return np.einsum('mij,mi->mj', vnb_basis(r, v), dv_plan)


def perigee_radius_km(r: FloatArray, v: FloatArray, mu: float) -> FloatArray:
    """Perigee radius h²/(μ(1 + e)) of ``(M, 3)`` states, km; NaN unless elliptic (the
    refinement's feasibility: an escape has no perigee to keep)."""
    h = np.cross(r, v)
    h2 = np.sum(h * h, axis=1)
    rn = np.sqrt(np.sum(r * r, axis=1))
    energy = 0.5 * np.sum(v * v, axis=1) - mu / rn
    e = np.sqrt(np.maximum(1.0 + 2.0 * energy * h2 / (mu * mu), 0.0))
    return np.where(energy < 0, h2 / mu / (1.0 + e), np.nan)


def fly_burns(r0: FloatArray, v0: FloatArray, gaps_s: FloatArray, dv: FloatArray, mu: float,
              offsets: FloatArray | None = None):
    """Burns ``dv`` ``(M, n_burns, 3)`` km/s after coasts ``gaps_s`` ``(n_burns,)`` s from
    one state: the states right after the last burn ``(M, 3)`` each and the perigee radius
    after each burn ``(M, n_burns)`` km; ``offsets`` ``(n_burns, 6)`` shift each burn's state
    (a finite burn's defect, ``finite_defects``)."""
    m = dv.shape[0]
    r = np.repeat(np.asarray(r0, float).reshape(1, 3), m, axis=0)
    v = np.repeat(np.asarray(v0, float).reshape(1, 3), m, axis=0)
    rp = np.empty((m, dv.shape[1]))
    with np.errstate(all='ignore'):
        for b in range(dv.shape[1]):
            r, v = coast(r, v, float(gaps_s[b]), mu)
            v = v + dv[:, b]
            if offsets is not None and offsets.shape[0]:
                r, v = r + offsets[b, :3], v + offsets[b, 3:]
            rp[:, b] = perigee_radius_km(r, v, mu)
    return r, v, rp


def slot_states(r0: FloatArray, v0: FloatArray, dv_kms: FloatArray, slot_s: float,
                mu: float) -> tuple[FloatArray, FloatArray]:
    """States at every slot boundary ``(n + 1, 3)`` km and km/s (row k before slot k's
    burn) of an ECI impulse plan ``(n, 3)`` km/s."""
    n = dv_kms.shape[0]
    r, v = np.asarray(r0, float).reshape(1, 3), np.asarray(v0, float).reshape(1, 3)
    out_r, out_v = np.empty((n + 1, 3)), np.empty((n + 1, 3))
    with np.errstate(all='ignore'):
        for k in range(n):
            out_r[k], out_v[k] = r[0], v[0]
            r, v = coast(r, v + dv_kms[k], slot_s, mu)
    out_r[-1], out_v[-1] = r[0], v[0]
    return out_r, out_v


def predict_plan(r0_km, v0_kms, dv_kms: NDArray[np.float64], *, mass_kg: float,
                 thrust_n: float, isp_s: float, slot_s: float, steering: str = 'inertial',
                 model: str = 'two_body', mu: float = MU_EARTH_KM3_S2
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """A plan's inertial Δv per slot ``(n, 3)`` flown as the truth flies it (finite burns
    centred on each slot, ``orbit_sim.burns``): the states at every slot boundary
    ``(n + 1, 3)`` (row k before slot k's burn, as coast states) and the mass (kg) there."""
    dv = np.asarray(dv_kms, dtype=np.float64)
    n = dv.shape[0]
    r = np.empty((n + 1, 3))
    v = np.empty((n + 1, 3))
    m = np.empty(n + 1)
    r[0], v[0], m[0] = r0_km, v0_kms, mass_kg
    for k in range(n):
        rk, vk, mk, _ = fly_centred(r[k], v[k], m[k], dv[k], thrust_n=thrust_n, isp_s=isp_s,
                                    steering=steering, model=model, mu=mu)
        r1, v1 = coast_truth(rk, vk, slot_s, model, mu)
        r[k + 1], v[k + 1], m[k + 1] = r1[0], v1[0], mk[0]
    return r, v, m



def finite_defects(r0_km, v0_kms, dv_kms: FloatArray, *, mass_kg: float, thrust_n: float,
                   isp_s: float, slot_s: float, steering: str = 'inertial',
                   mu: float = MU_EARTH_KM3_S2) -> FloatArray:
    """What a finite burn changes of its impulse: for each slot of a plan ``(n, 3)`` ECI km/s
    flown with finite burns (``predict_plan``, two-body), the equivalent state at the slot
    time after the burn less the impulse's (r, v + Δv) from the same state before it,
    ``(n, 6)`` km and km/s (zero for an idle slot). Added after each impulse, they make the
    impulse flight the finite one at this plan (``orbit_planner.refine.problem``)."""
    dv = np.asarray(dv_kms, dtype=np.float64)
    r, v, m = predict_plan(r0_km, v0_kms, dv, mass_kg=mass_kg, thrust_n=thrust_n,
                           isp_s=isp_s, slot_s=slot_s, steering=steering, mu=mu)
    out = np.zeros((dv.shape[0], 6))
    burns = np.flatnonzero(np.any(dv != 0, axis=1))
    if burns.size:
        rk, vk, _, _ = fly_centred(r[burns], v[burns], m[burns], dv[burns], thrust_n=thrust_n,
                                   isp_s=isp_s, steering=steering, mu=mu)
        out[burns, :3] = rk - r[burns]
        out[burns, 3:] = vk - (v[burns] + dv[burns])
    return out
