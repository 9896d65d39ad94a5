"""The constellation goal: a Walker pattern of planes and slots, and what each costs a spacecraft.

Pure numpy, no rclpy. The operator designs the constellation (pattern, P
planes, S slots per plane, phasing F, Ω₀, inclination, a*, u₀); the
spacecraft decide who flies to which (plane, slot) (``orbit_planner.fleet.negotiation``).
Plane k's RAAN is

* ``star``:  Ω₀ + k·180°/P  (planes spread over half a turn: polar "star" patterns);
* ``delta``: Ω₀ + k·360°/P  (spread over the whole turn).

With S = 1 (the default) a plane is the whole target: its RAAN, the target
inclination, circular (e = 0), and a* when given; where along the orbit the
spacecraft is does not count. With **S > 1** the pattern is phased, in
Walker's notation i: T/P/F with T = P·S satellites (J. G. Walker, "Satellite
constellations", J. British Interplanetary Society 37, 559-572, 1984; Wertz &
Larson, *Space Mission Analysis and Design*, 3rd ed., §7.6): the S slots of a
plane are 360°/S apart in argument of latitude u = ω + ν, and a slot of plane
k + 1 is F·360°/T ahead of the same slot of plane k. Slot j of plane k is at

    u_kj = u₀ + 360°·j/S + 360°·F·k/(P·S)   (wrapped to [0, 360°))

at the **mission's end** (the end of the planning horizon, start + n_slots ·
slot_s, the state the simulator reports as final): u₀ is the argument of
latitude of slot (0, 0) then. Every slot shares one a* (required: slots
only stay phased at one period), so the goal of slot (k, j) is RAAN_k, i*,
e = 0, a* and the time-dependent term u_deg = u_kj. F is an integer in
0..P−1. The same formula is used for the star pattern (Walker's phasing
applied to planes over 180°).

Targets are numbered plane-major, ``target = k·S + j`` (``plane_slot``): the
fleet negotiates over the P·S targets, one column each.

**Cost estimate**: the textbook Δv reference (``dv_reference_from_elements``:
the dihedral angle to the plane, turned together with circularisation at
apoapsis or at a*, plus, with S > 1, the phasing orbit over the whole
revolutions left before the mission's end). Why not a short GA run: the
reference is deterministic and costs microseconds, so a cost row is a pure
function of the spacecraft's state and the time left, any spacecraft can
recompute and check any row it receives, and the rows do not depend on
seeds or on CPU load. The fuel planner flies within 1.5× of it (60/60
reproduce runs, worst 1.50), which is what makes it a fair ranking of
targets. A target is **unreachable** (infinite cost) when its reference
times ``reach_margin`` (1.5, that worst ratio) exceeds the Δv the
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


#: With S > 1: the weight of the u term makes a fitness of 0.01 mean |Δu| ≤ 2°.
WEIGHT_U = 0.01 / math.radians(2.0)
#: With S > 1: a*/A_TOLERANCE_KM weighs the relative a term, so that a fitness of 0.01
#: means |a − a*| ≤ 10 km (the slots stay phased only at one period).
A_TOLERANCE_KM = 1000.0


@dataclass(frozen=True)
class Constellation:
    """A Walker pattern of ``n_planes`` circular planes of ``slots_per_plane`` slots each.

    ``a_km`` (NaN = not given) is the common semi-major axis; without it (S = 1
    only) each spacecraft circularises where it is cheapest (at its apoapsis).
    ``phasing`` is Walker's F (0..P−1) and ``u0_deg`` the argument of latitude of
    slot (0, 0) at the mission's end; both count only with S > 1.
    ``weight_i`` weighs the inclination term of every goal: 1.25 makes a fitness
    of 0.01 mean |Δi| ≤ 0.46° (the issue asks for 0.5°). With S > 1 the a and u
    terms are weighed too (``A_TOLERANCE_KM``, ``WEIGHT_U``).
    """

    n_planes: int
    pattern: str = 'star'
    raan0_deg: float = 0.0
    i_deg: float = 90.0
    a_km: float = math.nan
    weight_i: float = 1.25
    slots_per_plane: int = 1
    phasing: int = 0
    u0_deg: float = 0.0

    def __post_init__(self) -> None:
        if isinstance(self.n_planes, bool) or int(self.n_planes) != self.n_planes \
                or not 1 <= self.n_planes <= 64:
            raise ValueError(f'a constellation needs 1 to 64 planes, not {self.n_planes}')
        object.__setattr__(self, 'n_planes', int(self.n_planes))
        self._check_slots()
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
        if self.slots_per_plane > 1 and math.isnan(self.a_km):
            raise ValueError(f'a constellation of {self.slots_per_plane} slots per plane needs '
                             'a common semi-major axis (constellation_a_km): slots stay '
                             'phased only at one period')

    def _check_slots(self) -> None:
        s, f = self.slots_per_plane, self.phasing
        if isinstance(s, bool) or int(s) != s or not 1 <= s <= 64:
            raise ValueError(f'a constellation needs 1 to 64 slots per plane, not {s}')
        if isinstance(f, bool) or int(f) != f or not 0 <= f < self.n_planes:
            raise ValueError(f'Walker phasing F must be an integer in 0..{self.n_planes - 1} '
                             f'(planes - 1), not {f}')
        if not math.isfinite(self.u0_deg):
            raise ValueError(f'constellation u0_deg must be finite, not {self.u0_deg}')
        object.__setattr__(self, 'slots_per_plane', int(s))
        object.__setattr__(self, 'phasing', int(f))

    @property
    def spacing_deg(self) -> float:
        return (180.0 if self.pattern == 'star' else 360.0) / self.n_planes

    @property
    def phased(self) -> bool:
        """True with S > 1: slots in u, a common a*, the time-dependent u term."""
        return self.slots_per_plane > 1

    @property
    def n_targets(self) -> int:
        """P·S: the columns of the fleet's cost matrix."""
        return self.n_planes * self.slots_per_plane

    def raans_deg(self) -> NDArray[np.float64]:
        """RAAN of each plane (degrees, in [0, 360))."""
        return np.mod(self.raan0_deg + self.spacing_deg * np.arange(self.n_planes), 360.0)

    def plane_slot(self, target: int) -> tuple[int, int]:
        """(plane, slot) of a target index (plane-major: target = plane·S + slot)."""
        if not 0 <= target < self.n_targets:
            raise ValueError(f'target {target} is not one of the {self.n_targets} targets')
        return divmod(int(target), self.slots_per_plane)

    def u_deg(self, plane: int, slot: int) -> float:
        """Walker argument of latitude of slot (plane, slot) at the mission's end, [0, 360)."""
        s, t = self.slots_per_plane, self.n_targets
        return float(np.mod(self.u0_deg + 360.0 * slot / s + 360.0 * self.phasing * plane / t,
                            360.0))

    def goal_for(self, plane: int, slot: int = 0) -> Goal:
        """Slot (plane, slot) as a custom goal: RAAN, i, e = 0 (and a*; with S > 1 the u
        target at the mission's end)."""
        if not 0 <= plane < self.n_planes:
            raise ValueError(f'plane {plane} is not one of the {self.n_planes} planes')
        if not 0 <= slot < self.slots_per_plane:
            raise ValueError(f'slot {slot} is not one of the {self.slots_per_plane} slots')
        targets = {'i_deg': float(self.i_deg), 'raan_deg': float(self.raans_deg()[plane]),
                   'e': 0.0}
        weights = {'i_deg': float(self.weight_i)}
        if not math.isnan(self.a_km):
            targets['a_km'] = float(self.a_km)
        if self.phased:
            targets['u_deg'] = self.u_deg(plane, slot)
            weights.update(a_km=float(self.a_km) / A_TOLERANCE_KM, u_deg=WEIGHT_U)
            return Goal(f'constellation_plane{plane}_slot{slot}', targets, weights)
        return Goal(f'constellation_plane{plane}', targets, weights)

    def goal_of_target(self, target: int) -> Goal:
        return self.goal_for(*self.plane_slot(target))

    def target_text(self, target: int) -> str:
        """'plane k (RAAN …°)' and, phased, ', slot j (u …° at the end)': for logs."""
        plane, slot = self.plane_slot(target)
        text = f'plane {plane} (RAAN {self.raans_deg()[plane]:g}°)'
        return text + (f', slot {slot} (u {self.u_deg(plane, slot):g}° at the end)'
                       if self.phased else '')

    def key(self) -> str:
        """A short hash of the design: two members with different designs never agree."""
        text = (f'{self.n_planes}|{self.pattern}|{float(self.raan0_deg).hex()}|'
                f'{float(self.i_deg).hex()}|{float(self.a_km).hex()}|'
                f'{float(self.weight_i).hex()}')
        if self.phased:        # S = 1 keeps its key: members of older builds still agree
            text += f'|{self.slots_per_plane}|{self.phasing}|{float(self.u0_deg).hex()}'
        return hashlib.sha256(text.encode()).hexdigest()[:12]

    def describe(self) -> str:
        a = '' if math.isnan(self.a_km) else f', a {self.a_km:g} km'
        text = (f'Walker {self.pattern}, {self.n_planes} planes from RAAN {self.raan0_deg:g}° '
                f'every {self.spacing_deg:g}°, i {self.i_deg:g}°, circular{a}')
        if self.phased:
            text += (f'; {self.slots_per_plane} slots per plane, F = {self.phasing} '
                     f'({self.n_targets}/{self.n_planes}/{self.phasing}), u {self.u0_deg:g}° '
                     'of slot (0, 0) at the end')
        return text


def cost_row_kms(constellation: Constellation, r_km, v_kms, dv_capacity_kms: float, *,
                 time_s: float = math.nan, reach_margin: float = REACH_MARGIN,
                 mu: float = MU_EARTH_KM3_S2) -> NDArray[np.float64]:
    """Textbook Δv (km/s) from one state to each target, ``(P·S,)``; inf if unreachable.

    ``time_s`` is the time left to the mission's end (s), which the phasing
    reference of a phased pattern (S > 1) needs; it is not used with S = 1.
    Unreachable: the reference times ``reach_margin`` exceeds ``dv_capacity_kms``
    (the tank), or the orbit is not elliptic (the reference is NaN).
    """
    el = elements_from_state(np.asarray(r_km, float), np.asarray(v_kms, float), mu)
    if constellation.phased and not (math.isfinite(time_s) and time_s > 0):
        raise ValueError(f'a phased constellation costs its slots over the time left to the '
                         f'mission\'s end, which must be positive seconds, not {time_s}')
    kw = {'time_s': float(time_s)} if constellation.phased else {}
    row = np.array([float(np.asarray(dv_reference_from_elements(
        constellation.goal_of_target(k), el, mu, **kw)).reshape(-1)[0])
        for k in range(constellation.n_targets)])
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
