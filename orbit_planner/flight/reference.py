"""The planner's numpy flights: a plan's Δv flown slot by slot, as the truth flies it.

The numpy reference of the flight model (``orbit_planner.flight``): finite burns through
the truth's own core (``orbit_sim.burns.fly_centred``: constant thrust centred on each slot,
steered inertially or in VNB, under two-body or J2 gravity), coasts by Kepler's equation,
and the Δv reference of a timeline of goals. Pure numpy, no rclpy. Units: km, km/s, s, kg.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from orbit_sim.burns import coast, fly_centred
from orbit_sim.dynamics import MU_EARTH_KM3_S2

__all__ = ['predict_plan']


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
        r1, v1 = coast(rk, vk, slot_s, model, mu)
        r[k + 1], v[k + 1], m[k + 1] = r1[0], v1[0], mk[0]
    return r, v, m
