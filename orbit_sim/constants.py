"""Physical constants and numerical tables that every propagator shares.

One module that both the numpy reference (``orbit_sim.dynamics``,
``orbit_sim.propagators``) and the compiled twin (``orbit_sim._jit``) import, so
neither imports the other for a number. Units: km, km³/s², s.
"""
from __future__ import annotations

import numpy as np

__all__ = ['MU_EARTH_KM3_S2', 'R_EARTH_KM', 'J2_EARTH', 'ECC_TOL', 'ANGLE_TOL', 'TWO_PI',
           'DP_C', 'DP_A', 'DP_B5', 'DP_B4']

#: Earth's gravitational parameter (EGM-96 / WGS-84), km³/s².
MU_EARTH_KM3_S2 = 398600.4418
#: Earth's equatorial radius (WGS-84), km.
R_EARTH_KM = 6378.137
#: Earth's second zonal harmonic (EGM-96), dimensionless.
J2_EARTH = 1.08262668e-3
#: Below these, an orbit counts as circular / equatorial (the element conventions).
ECC_TOL = 1e-11
ANGLE_TOL = 1e-11
TWO_PI = 2.0 * np.pi

# Dormand–Prince 5(4) tableau (Dormand & Prince 1980; Hairer, Nørsett & Wanner, table 5.2).
DP_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0])
DP_A = [
    [],
    [1 / 5],
    [3 / 40, 9 / 40],
    [44 / 45, -56 / 15, 32 / 9],
    [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729],
    [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656],
    [35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84],
]
DP_B5 = np.array([35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0.0])
DP_B4 = np.array([5179 / 57600, 0.0, 7571 / 16695, 393 / 640, -92097 / 339200,
                  187 / 2100, 1 / 40])
