"""The bundled mission: four spacecraft in different non-polar, non-circular orbits.

Pure data and validation (no rclpy). The same four orbits are the simulator's
default, the planner's reproduce table and the demo; the reasons for each are
in the README ("The four orbits"). Each spacecraft carries its propulsion
(``orbit_sim.spacecraft``: dry mass, propellant, Isp; README "The spacecraft
and their propellant").
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from orbit_sim.dynamics import R_EARTH_KM, state_from_elements
from orbit_sim.spacecraft import BUNDLED_PROPULSION, DEFAULT_PROPULSION, Propulsion

__all__ = ['Spacecraft', 'DEFAULT_SPACECRAFT', 'validate_name']

RAD_PER_DEG = np.pi / 180.0


@dataclass(frozen=True)
class Spacecraft:
    """A spacecraft's name, initial classical elements (km, degrees) and propulsion."""

    name: str
    a_km: float
    e: float
    i_deg: float
    raan_deg: float
    argp_deg: float
    nu_deg: float
    propulsion: Propulsion = field(default=DEFAULT_PROPULSION)

    def __post_init__(self) -> None:
        validate_name(self.name)
        for key in ('a_km', 'e', 'i_deg', 'raan_deg', 'argp_deg', 'nu_deg'):
            if not np.isfinite(getattr(self, key)):
                raise ValueError(f'spacecraft {self.name}: {key}={getattr(self, key)} must be '
                                 'a finite number')
        if not isinstance(self.propulsion, Propulsion):
            raise ValueError(f'spacecraft {self.name}: propulsion must be a Propulsion')
        if not 0.0 <= self.e < 1.0:
            raise ValueError(f'spacecraft {self.name}: e={self.e} must be in [0, 1) '
                             '(closed orbits only)')
        if self.a_km <= 0:
            raise ValueError(f'spacecraft {self.name}: a_km={self.a_km} must be positive')
        if self.a_km * (1 - self.e) <= R_EARTH_KM:
            raise ValueError(f'spacecraft {self.name}: perigee radius '
                             f'{self.a_km * (1 - self.e):.1f} km is below the Earth\'s surface '
                             f'({R_EARTH_KM} km)')
        if not 0.0 <= self.i_deg <= 180.0:
            raise ValueError(f'spacecraft {self.name}: i_deg={self.i_deg} must be in [0, 180]')

    def state_km(self) -> tuple[np.ndarray, np.ndarray]:
        """Initial inertial position (km) and velocity (km/s)."""
        return state_from_elements(self.a_km, self.e, self.i_deg * RAD_PER_DEG,
                                   self.raan_deg * RAD_PER_DEG, self.argp_deg * RAD_PER_DEG,
                                   self.nu_deg * RAD_PER_DEG)


#: A ROS name token (rcl's rule for a namespace or topic part): ASCII only.
_ROS_TOKEN = re.compile(r'[A-Za-z][A-Za-z0-9_]*')


def validate_name(name: str) -> None:
    """A spacecraft name must be usable as a ROS namespace token: ``[A-Za-z][A-Za-z0-9_]*``.

    ``str.isalpha`` would accept non-ASCII letters ('sät1'), which rcl rejects.
    """
    if not isinstance(name, str) or not _ROS_TOKEN.fullmatch(name):
        raise ValueError(f'spacecraft name {name!r} is not a ROS name token '
                         '[A-Za-z][A-Za-z0-9_]*: it must start with an ASCII letter and hold '
                         'only ASCII letters, digits and underscores (it becomes a ROS '
                         'namespace)')


DEFAULT_SPACECRAFT: tuple[Spacecraft, ...] = (
    Spacecraft('sat1', a_km=10000.0, e=0.12, i_deg=70.0, raan_deg=20.0, argp_deg=40.0,
               nu_deg=0.0, propulsion=BUNDLED_PROPULSION['sat1']),
    Spacecraft('sat2', a_km=12000.0, e=0.20, i_deg=75.0, raan_deg=340.0, argp_deg=120.0,
               nu_deg=90.0, propulsion=BUNDLED_PROPULSION['sat2']),
    Spacecraft('sat3', a_km=17000.0, e=0.25, i_deg=66.0, raan_deg=12.0, argp_deg=200.0,
               nu_deg=180.0, propulsion=BUNDLED_PROPULSION['sat3']),
    Spacecraft('sat4', a_km=21000.0, e=0.15, i_deg=110.0, raan_deg=345.0, argp_deg=300.0,
               nu_deg=270.0, propulsion=BUNDLED_PROPULSION['sat4']),
)
