"""The rotating Earth: sidereal time, ECI ↔ ECEF, and WGS-84 geodetic coordinates.

Pure numpy, no rclpy. ECEF is ECI turned about the z axis by the Greenwich mean sidereal
angle θ(t) = θ0 + ω⊕ (t − t0), where θ0 is the GMST at the mission epoch (IAU 1982,
Vallado, *Fundamentals of Astrodynamics and Applications*, 4th ed., eq. 3-47, with UT1
taken as UTC) and ω⊕ the IERS rotation rate. Nutation, precession after the epoch and
polar motion are left out: ECI here is the mean-of-epoch frame the simulator integrates in,
and the model errs by at most ~1 arcsecond over a month, ~30 m at GEO (a GNSS fix's noise
is ~10 m). Geodetic coordinates are WGS-84 (Zhu's closed form, exact at any altitude).
Units: km, km/s, rad, s.
"""
from __future__ import annotations

import math
from datetime import datetime, timezone

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ['OMEGA_EARTH_RADPS', 'WGS84_A_KM', 'WGS84_F', 'parse_epoch', 'gmst_rad',
           'rotation_eci_to_ecef', 'eci_to_ecef', 'ecef_to_eci', 'ecef_to_geodetic',
           'geodetic_to_ecef', 'enu_basis']

#: Earth's rotation rate (IERS conventions), rad/s.
OMEGA_EARTH_RADPS = 7.292115e-5
#: WGS-84 equatorial radius (km) and flattening.
WGS84_A_KM = 6378.137
WGS84_F = 1.0 / 298.257223563
_E2 = WGS84_F * (2.0 - WGS84_F)                  # first eccentricity squared
_J2000 = datetime(2000, 1, 1, 12, 0, 0, tzinfo=timezone.utc)

FloatArray = NDArray[np.float64]


def parse_epoch(text: str) -> datetime:
    """A mission epoch from ISO 8601 UTC (``2026-03-20T12:00:00Z``); ValueError, one
    sentence, otherwise."""
    try:
        when = datetime.fromisoformat(str(text).strip().replace('Z', '+00:00'))
    except ValueError:
        raise ValueError(f'epoch_utc={text!r} is not an ISO 8601 UTC time such as '
                         '2026-03-20T12:00:00Z') from None
    if when.tzinfo is None:
        when = when.replace(tzinfo=timezone.utc)
    return when.astimezone(timezone.utc)


def gmst_rad(epoch: datetime) -> float:
    """Greenwich mean sidereal angle at ``epoch`` (rad, in [0, 2π)): IAU 1982 (Vallado eq.
    3-47) in seconds of time, with UT1 = UTC."""
    t = (epoch - _J2000).total_seconds() / 86400.0 / 36525.0
    seconds = (67310.54841 + (876600.0 * 3600.0 + 8640184.812866) * t
               + 0.093104 * t * t - 6.2e-6 * t ** 3)
    return math.radians((seconds % 86400.0) / 240.0) % (2.0 * math.pi)


def rotation_eci_to_ecef(theta_rad: ArrayLike) -> FloatArray:
    """The rotation ``(…, 3, 3)`` taking ECI vectors to ECEF at sidereal angle θ: R3(θ)."""
    th = np.asarray(theta_rad, dtype=np.float64)
    c, s = np.cos(th), np.sin(th)
    z, o = np.zeros_like(th), np.ones_like(th)
    return np.stack([np.stack([c, s, z], -1), np.stack([-s, c, z], -1),
                     np.stack([z, z, o], -1)], -2)


def eci_to_ecef(r_km: ArrayLike, v_kms: ArrayLike, theta_rad: ArrayLike
                ) -> tuple[FloatArray, FloatArray]:
    """ECEF position and velocity (relative to the rotating Earth) of ECI states ``(N, 3)``
    at sidereal angles ``theta_rad`` ``(N,)`` (or one): v_ecef = R v − ω × r_ecef."""
    rot = rotation_eci_to_ecef(theta_rad)
    r = np.einsum('...ij,...j->...i', rot, np.asarray(r_km, dtype=np.float64))
    v = np.einsum('...ij,...j->...i', rot, np.asarray(v_kms, dtype=np.float64))
    w = np.array([0.0, 0.0, OMEGA_EARTH_RADPS])
    return r, v - np.cross(w, r)


def ecef_to_eci(r_km: ArrayLike, v_kms: ArrayLike, theta_rad: ArrayLike
                ) -> tuple[FloatArray, FloatArray]:
    """The inverse of ``eci_to_ecef``."""
    r_e = np.asarray(r_km, dtype=np.float64)
    w = np.array([0.0, 0.0, OMEGA_EARTH_RADPS])
    v_i = np.asarray(v_kms, dtype=np.float64) + np.cross(w, r_e)
    rot_t = np.swapaxes(rotation_eci_to_ecef(theta_rad), -1, -2)
    return (np.einsum('...ij,...j->...i', rot_t, r_e),
            np.einsum('...ij,...j->...i', rot_t, v_i))


def ecef_to_geodetic(r_km: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """WGS-84 latitude, longitude (rad) and height above the ellipsoid (km) of ECEF
    positions ``(N, 3)``: Zhu's closed form (J. Zhu, IEEE Trans. AES 30(3), 1994), exact
    from the centre's neighbourhood out to any altitude."""
    r = np.atleast_2d(np.asarray(r_km, dtype=np.float64))
    x, y, z = r[:, 0], r[:, 1], r[:, 2]
    a, e2 = WGS84_A_KM, _E2
    b = a * (1.0 - WGS84_F)
    w2 = x * x + y * y
    w = np.sqrt(w2)
    el2 = e2 / (1.0 - e2)
    f = 54.0 * b * b * z * z
    g = w2 + (1.0 - e2) * z * z - e2 * (a * a - b * b)
    c = e2 * e2 * f * w2 / (g ** 3)
    s = np.cbrt(1.0 + c + np.sqrt(c * c + 2.0 * c))
    p = f / (3.0 * (s + 1.0 / s + 1.0) ** 2 * g * g)
    q = np.sqrt(1.0 + 2.0 * e2 * e2 * p)
    r0 = -p * e2 * w / (1.0 + q) + np.sqrt(0.5 * a * a * (1.0 + 1.0 / q)
                                           - p * (1.0 - e2) * z * z / (q * (1.0 + q))
                                           - 0.5 * p * w2)
    u = np.sqrt((w - e2 * r0) ** 2 + z * z)
    v = np.sqrt((w - e2 * r0) ** 2 + (1.0 - e2) * z * z)
    z0 = b * b * z / (a * v)
    h = u * (1.0 - b * b / (a * v))
    lat = np.arctan2(z + el2 * z0, w)
    lon = np.arctan2(y, x)
    return lat, lon, h


def geodetic_to_ecef(lat_rad: ArrayLike, lon_rad: ArrayLike, h_km: ArrayLike) -> FloatArray:
    """ECEF positions ``(N, 3)`` km of WGS-84 geodetic coordinates."""
    lat, lon = np.asarray(lat_rad, dtype=np.float64), np.asarray(lon_rad, dtype=np.float64)
    h = np.asarray(h_km, dtype=np.float64)
    n = WGS84_A_KM / np.sqrt(1.0 - _E2 * np.sin(lat) ** 2)
    return np.stack([(n + h) * np.cos(lat) * np.cos(lon), (n + h) * np.cos(lat) * np.sin(lon),
                     (n * (1.0 - _E2) + h) * np.sin(lat)], axis=-1)


def enu_basis(lat_rad: ArrayLike, lon_rad: ArrayLike) -> FloatArray:
    """Rows east, north, up ``(…, 3, 3)`` of the local frame at geodetic (lat, lon), in
    ECEF: ENU components of an ECEF vector x are ``basis @ x``."""
    lat, lon = np.asarray(lat_rad, dtype=np.float64), np.asarray(lon_rad, dtype=np.float64)
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    z = np.zeros_like(lat)
    east = np.stack([-so, co, z], -1)
    north = np.stack([-sl * co, -sl * so, cl], -1)
    up = np.stack([cl * co, cl * so, sl], -1)
    return np.stack([east, north, up], -2)
