"""The constellation goal: N planes of a Walker pattern, and what each plane costs a spacecraft.

Pure numpy, no rclpy. The operator designs the constellation (pattern, N,
Ω₀, inclination, optionally a); the spacecraft decide who flies to which
plane (``orbit_planner.fleet``). Plane k's RAAN is

* ``star``:  Ω₀ + k·180°/N  (planes spread over half a turn: polar "star" patterns);
* ``delta``: Ω₀ + k·360°/N  (spread over the whole turn).

Each plane is flown as a custom goal (``Goal``): the plane's RAAN and the
target inclination, circular (e = 0), and a* when given.

**Cost estimate**: the textbook Δv reference (``dv_reference_from_elements``:
the dihedral angle to the plane, turned together with circularisation at
apoapsis or at a*). Why not a short GA run: the reference is deterministic
and costs microseconds, so a cost row is a pure function of the spacecraft's
state, any spacecraft can recompute and check any row it receives, and the
rows do not depend on seeds or on CPU load. The fuel planner flies within
1.5× of it (60/60 reproduce runs, worst 1.50), which is what makes it a fair
ranking of planes. A plane is **unreachable** (infinite cost) when its
reference times ``reach_margin`` (1.5, that worst ratio) exceeds the Δv the
spacecraft's tank holds.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from orbit_sim.dynamics import MU_EARTH_KM3_S2, elements_from_state
from orbit_sim.goals import Goal, dv_reference_from_elements
from orbit_sim.scenario import Spacecraft
from orbit_sim.spacecraft import DEFAULT_PROPULSION

__all__ = ['Constellation', 'PATTERNS', 'REACH_MARGIN', 'cost_row_kms', 'BUNDLED_CONSTELLATION',
           'CONSTELLATION_FLEET']

PATTERNS = ('star', 'delta')
#: A plane is reachable when dv_ref · REACH_MARGIN fits in the tank (the fuel planner's
#: worst measured Δv / dv_ref over the 60 reproduce runs is 1.50).
REACH_MARGIN = 1.5


@dataclass(frozen=True)
class Constellation:
    """A Walker pattern of ``n_planes`` circular planes at inclination ``i_deg``.

    ``a_km`` (optional, NaN = not given) is the common semi-major axis; without it
    each spacecraft circularises where it is cheapest (at its apoapsis).
    ``weight_i`` weighs the inclination term of every plane's goal: 1.25 makes a
    fitness of 0.01 mean |Δi| ≤ 0.46° (the issue asks for 0.5°).
    """

    n_planes: int
    pattern: str = 'star'
    raan0_deg: float = 0.0
    i_deg: float = 90.0
    a_km: float = math.nan
    weight_i: float = 1.25

    def __post_init__(self) -> None:
        if isinstance(self.n_planes, bool) or int(self.n_planes) != self.n_planes \
                or not 1 <= self.n_planes <= 64:
            raise ValueError(f'a constellation needs 1 to 64 planes, not {self.n_planes}')
        object.__setattr__(self, 'n_planes', int(self.n_planes))
        if self.pattern not in PATTERNS:
            raise ValueError(f'unknown Walker pattern {self.pattern!r}; expected star or delta')
        if not math.isfinite(self.raan0_deg):
            raise ValueError(f'constellation raan0_deg must be finite, not {self.raan0_deg}')
        if not (math.isfinite(self.i_deg) and 0.0 <= self.i_deg <= 180.0):
            raise ValueError(f'constellation i_deg must be in [0, 180], not {self.i_deg}')
        if not (math.isnan(self.a_km) or (math.isfinite(self.a_km) and self.a_km > 0)):
            raise ValueError(f'constellation a_km must be positive (or unset), not {self.a_km}')
        if not (math.isfinite(self.weight_i) and self.weight_i > 0):
            raise ValueError(f'constellation weight_i must be positive, not {self.weight_i}')

    @property
    def spacing_deg(self) -> float:
        return (180.0 if self.pattern == 'star' else 360.0) / self.n_planes

    def raans_deg(self) -> NDArray[np.float64]:
        """RAAN of each plane (degrees, in [0, 360))."""
        return np.mod(self.raan0_deg + self.spacing_deg * np.arange(self.n_planes), 360.0)

    def goal_for(self, plane: int) -> Goal:
        """Plane ``plane`` as a custom goal: its RAAN, the inclination, e = 0 (and a*)."""
        if not 0 <= plane < self.n_planes:
            raise ValueError(f'plane {plane} is not one of the {self.n_planes} planes')
        targets = {'i_deg': float(self.i_deg), 'raan_deg': float(self.raans_deg()[plane]),
                   'e': 0.0}
        if not math.isnan(self.a_km):
            targets['a_km'] = float(self.a_km)
        return Goal(f'constellation_plane{plane}', targets, {'i_deg': float(self.weight_i)})

    def key(self) -> str:
        """A short hash of the design: two members with different designs never agree."""
        text = (f'{self.n_planes}|{self.pattern}|{float(self.raan0_deg).hex()}|'
                f'{float(self.i_deg).hex()}|{float(self.a_km).hex()}|'
                f'{float(self.weight_i).hex()}')
        return hashlib.sha256(text.encode()).hexdigest()[:12]

    def describe(self) -> str:
        a = '' if math.isnan(self.a_km) else f', a {self.a_km:g} km'
        return (f'Walker {self.pattern}, {self.n_planes} planes from RAAN {self.raan0_deg:g}° '
                f'every {self.spacing_deg:g}°, i {self.i_deg:g}°, circular{a}')


def cost_row_kms(constellation: Constellation, r_km, v_kms, dv_capacity_kms: float, *,
                 reach_margin: float = REACH_MARGIN,
                 mu: float = MU_EARTH_KM3_S2) -> NDArray[np.float64]:
    """Textbook Δv (km/s) from one state to each plane, ``(n_planes,)``; inf if unreachable.

    Unreachable: the reference times ``reach_margin`` exceeds ``dv_capacity_kms``
    (the tank), or the orbit is not elliptic (the reference is NaN).
    """
    el = elements_from_state(np.asarray(r_km, float), np.asarray(v_kms, float), mu)
    row = np.array([float(np.asarray(dv_reference_from_elements(
        constellation.goal_for(k), el, mu)).reshape(-1)[0])
        for k in range(constellation.n_planes)])
    ok = np.isfinite(row) & (row * reach_margin <= dv_capacity_kms)
    return np.where(ok, row, np.inf)


#: The bundled constellation: a polar Walker star of four planes 45° apart from RAAN 0.
BUNDLED_CONSTELLATION = Constellation(n_planes=4, pattern='star', raan0_deg=0.0, i_deg=90.0)

#: The bundled fleet for it: two launches, each of which left two spacecraft in near-polar
#: orbits between two planes (RAAN 24°/28° between planes 0° and 45°; 111°/116° between 90°
#: and 135°). Apoapsis over a pole (ω = 90° or 270°), where the plane turn is cheapest.
#: Each can reach its two neighbouring planes with sat1's tank (290 kg, 3.27 km/s: the
#: textbook Δv is 1.29-2.11 km/s, at most 3.27 / 1.5 = 2.18) and not the other two (>= 3.5
#: km/s): those costs are infinite. Greedy choice in name order costs 6.33 km/s, the
#: optimum 5.73 km/s (node1, the slowest, leaves the nearer plane to node2).
CONSTELLATION_FLEET: tuple[Spacecraft, ...] = (
    Spacecraft('node1', a_km=24000.0, e=0.10, i_deg=91.0, raan_deg=24.0, argp_deg=90.0,
               nu_deg=120.0, propulsion=DEFAULT_PROPULSION),
    Spacecraft('node2', a_km=18000.0, e=0.12, i_deg=88.0, raan_deg=28.0, argp_deg=270.0,
               nu_deg=60.0, propulsion=DEFAULT_PROPULSION),
    Spacecraft('node3', a_km=19000.0, e=0.15, i_deg=92.0, raan_deg=111.0, argp_deg=90.0,
               nu_deg=150.0, propulsion=DEFAULT_PROPULSION),
    Spacecraft('node4', a_km=23000.0, e=0.10, i_deg=89.0, raan_deg=116.0, argp_deg=270.0,
               nu_deg=90.0, propulsion=DEFAULT_PROPULSION),
)
