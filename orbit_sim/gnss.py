"""A spacecraft's GNSS receiver: position and velocity fixes with seeded noise, outages and
outliers, as ROS GNSS drivers report them (WGS-84 geodetic, ENU velocity).

Pure numpy, no rclpy. Every ``period_s`` of sim time from the mission start the receiver
measures the true state: the position in ECEF with a 1σ error of ``position_sigma_m`` per
axis, the velocity relative to the rotating Earth with ``velocity_sigma_mps`` per axis
(``orbit_sim.earth``: ECI → ECEF at the sidereal angle of the fix). The fix is published
as geodetic latitude, longitude and height (``sensor_msgs/NavSatFix``, its covariance in
ENU m²) and the velocity in the local ENU frame (``geometry_msgs/TwistWithCovarianceStamped``,
m/s), as ublox_gps and nmea_navsat_driver do. Inside an outage window there is no fix. With
probability ``outlier_prob`` a fix is an outlier: its position is ``outlier_m`` off in a
random direction (a multipath or a bad solution). Each spacecraft draws from its own
stream. ``fix_to_eci`` turns a fix back into an ECI state and its covariance, for a filter.
Units: km, km/s, s internally; the messages' m, m/s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np
from numpy.typing import NDArray

from orbit_sim.execution import execution_streams
from orbit_sim.earth import (OMEGA_EARTH_RADPS, ecef_to_eci, ecef_to_geodetic, eci_to_ecef,
                             enu_basis, geodetic_to_ecef)

__all__ = ['GnssConfig', 'GnssFix', 'GnssReceiver', 'Receivers', 'fix_to_eci', 'check_outages']

FloatArray = NDArray[np.float64]


def check_outages(pairs: Sequence[float]) -> tuple[tuple[float, float], ...]:
    """Outage windows from a flat list [start, end, start, end, …] (sim s); ValueError, one
    sentence, for an odd count, a non-finite time or a window that ends before it starts."""
    values = [float(x) for x in pairs]
    if len(values) % 2:
        raise ValueError(f'gnss_outages_s needs [start, end] pairs of sim seconds, not '
                         f'{len(values)} values')
    out = []
    for start, end in zip(values[::2], values[1::2]):
        if not (math.isfinite(start) and math.isfinite(end)) or end <= start:
            raise ValueError(f'the GNSS outage [{start:g}, {end:g}] s must end after it '
                             'starts')
        out.append((start, end))
    return tuple(out)


@dataclass(frozen=True)
class GnssConfig:
    """A receiver's noise and schedule (the ``<sc>.gnss_*`` simulator parameters)."""

    position_sigma_m: float = 10.0        # 1σ per axis
    velocity_sigma_mps: float = 0.05      # 1σ per axis
    period_s: float = 30.0                # a fix every this many sim seconds
    outages_s: tuple[tuple[float, float], ...] = ()   # (start, end) sim seconds: no fix
    outlier_prob: float = 0.0             # chance that a fix is an outlier
    outlier_m: float = 1000.0             # how far off an outlier's position is

    def __post_init__(self) -> None:
        for key in ('position_sigma_m', 'velocity_sigma_mps', 'outlier_m'):
            value = getattr(self, key)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f'gnss_{key}={value} must be a finite number >= 0')
        if not (math.isfinite(self.period_s) and self.period_s > 0):
            raise ValueError(f'gnss_period_s={self.period_s} must be a positive number of '
                             'seconds')
        if not 0.0 <= self.outlier_prob < 1.0:
            raise ValueError(f'gnss_outlier_prob={self.outlier_prob} must be in [0, 1)')
        object.__setattr__(self, 'outages_s', check_outages(
            [x for pair in self.outages_s for x in pair]))

    def in_outage(self, t_s: float) -> bool:
        """Whether ``t_s`` falls in an outage window (start included, end excluded)."""
        return any(start <= t_s < end for start, end in self.outages_s)


class GnssFix(NamedTuple):
    """One fix: sim time (s), WGS-84 latitude and longitude (rad), height (km), the ENU
    velocity relative to the Earth (m/s), the 1σ per axis of both, and whether the receiver
    made it an outlier (the truth's label: a filter is not told)."""

    t_s: float
    lat_rad: float
    lon_rad: float
    h_km: float
    vel_enu_mps: FloatArray
    position_sigma_m: float
    velocity_sigma_mps: float
    outlier: bool


class GnssReceiver:
    """Fixes of one spacecraft from its true state (see the module docstring)."""

    def __init__(self, config: GnssConfig, rng: np.random.Generator, *, theta0_rad: float,
                 t0_s: float) -> None:
        self.config, self.rng = config, rng
        self.theta0_rad, self.t0_s = float(theta0_rad), float(t0_s)
        self.fixes = self.outliers = 0

    def theta_rad(self, t_s: float) -> float:
        """The sidereal angle at sim time ``t_s``."""
        return self.theta0_rad + OMEGA_EARTH_RADPS * (t_s - self.t0_s)

    def fix(self, t_s: float, r_km: FloatArray, v_kms: FloatArray) -> GnssFix | None:
        """The fix of the true state (``r_km``, ``v_kms``, ECI) at ``t_s``; None in an
        outage. Draws three normals for the position, three for the velocity and one
        uniform, and an outlier's direction when it is one."""
        cfg = self.config
        if cfg.in_outage(t_s):
            return None
        r_e, v_e = eci_to_ecef(np.asarray(r_km, float), np.asarray(v_kms, float),
                               self.theta_rad(t_s))
        r_m = r_e + self.rng.normal(0.0, cfg.position_sigma_m / 1000.0, 3)
        v_m = v_e + self.rng.normal(0.0, cfg.velocity_sigma_mps / 1000.0, 3)
        outlier = bool(self.rng.random() < cfg.outlier_prob)
        if outlier:
            d = self.rng.normal(size=3)
            r_m = r_m + cfg.outlier_m / 1000.0 * d / np.linalg.norm(d)
            self.outliers += 1
        lat, lon, h = (float(x[0]) for x in ecef_to_geodetic(r_m))
        vel_enu = enu_basis(lat, lon) @ v_m * 1000.0
        self.fixes += 1
        return GnssFix(float(t_s), lat, lon, h, vel_enu, cfg.position_sigma_m,
                       cfg.velocity_sigma_mps, outlier)


class Receivers:
    """The GNSS receivers of a fleet (name → ``GnssConfig``), each drawing from its own
    stream of ``seed`` (never the execution errors' streams of the same number), and when
    each one's next fix is due: every ``period_s`` from ``t0_s``."""

    def __init__(self, configs: dict, seed, names, *, theta0_rad: float, t0_s: float) -> None:
        streams = execution_streams([int(seed), 7007], list(names))
        self.receivers = {n: GnssReceiver(c, streams[n], theta0_rad=theta0_rad, t0_s=t0_s)
                          for n, c in configs.items()}
        self.next_s = {n: float(t0_s) for n in self.receivers}

    def __contains__(self, name: str) -> bool:
        return name in self.receivers

    def next_time(self, names) -> float:
        """When the next fix of one of ``names`` is due (inf: none)."""
        return min((self.next_s[n] for n in names if n in self.next_s), default=math.inf)

    def due(self, t_s: float, states: dict) -> list[tuple[str, GnssFix | None]]:
        """The fixes due at ``t_s`` of ``states`` (name → true ECI r, v), in their order: a
        ``GnssFix``, or None in an outage (a receiver that has no fix says so, as a GNSS
        driver publishes ``STATUS_NO_FIX``); each one's next is a period on. A fix time a
        host stepped past is skipped to the next on the grid, none is made up."""
        out = []
        for name, (r, v) in states.items():
            rx = self.receivers.get(name)
            if rx is None or self.next_s[name] > t_s + 1e-9:
                continue
            period = rx.config.period_s
            if self.next_s[name] < t_s - 1e-9:
                self.next_s[name] += math.ceil((t_s - 1e-9 - self.next_s[name]) / period) * period
                continue
            self.next_s[name] = t_s + period
            out.append((name, rx.fix(t_s, r, v)))
        return out


def fix_to_eci(fix: GnssFix, theta_rad: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The ECI state a fix measures (km, km/s) and its covariance ``(6, 6)`` (km², km²/s²;
    isotropic, so the same in every frame; the velocity's share of the position noise through
    ω × r, 7e-4 m/s per 10 m, is left out) at sidereal angle ``theta_rad``."""
    r_e = geodetic_to_ecef(fix.lat_rad, fix.lon_rad, fix.h_km)
    v_e = enu_basis(fix.lat_rad, fix.lon_rad).T @ np.asarray(fix.vel_enu_mps, float) / 1000.0
    r, v = ecef_to_eci(r_e, v_e, theta_rad)
    cov = np.diag([(fix.position_sigma_m / 1000.0) ** 2] * 3
                  + [(fix.velocity_sigma_mps / 1000.0) ** 2] * 3)
    return r, v, cov
