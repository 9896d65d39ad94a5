"""Goal functions (fitness terms, lower is better) and the textbook Δv reference.

A goal is a weighted sum of per-element terms. The paper's three experiments
are presets:

* ``polar_circular``: |i − 90°| (rad) + e  (the paper's main goal);
* ``sma_circular``: |a − 15000 km| / 15000 km + e  (relative error of a: 0.01 is
  150 km, so one unit of the a-term weighs like one unit of eccentricity);
* ``raan_circular``: angular distance of RAAN from 0, wrapped to [0, π] (rad) + e.

A goal is defined by targets named as ``TERM_NAMES`` (``a_km`` in km, ``e``,
``i_deg``, ``raan_deg``, ``argp_deg``, ``u_deg`` in degrees). The terms it scores, as
``goal_terms`` returns them, are named for their own units (``TERM_KEYS``):
``a_rel`` the relative error |a − a*| / a*; ``e`` |e − e*|; ``i_rad``,
``raan_rad``, ``argp_rad``, ``u_rad`` angles in radians, wrapped to [0, π] for the
node, the periapsis and the argument of latitude.

**Time-dependent goals.** ``u_deg`` is the argument of latitude u = ω + ν (the
angle from the ascending node to the spacecraft, along its motion) *at the goal's
deadline*: where the spacecraft is along its orbit at that time, which in-plane
phasing changes. A goal with it (``Goal.time_dependent``) is scored on the state
at the deadline itself, not on the orbit right after the last burn, and its Δv
reference needs the time left (``time_s``).
The goal functions score an orbit, so they live beside the dynamics: the
simulator scores its true orbit with them, the planner optimises them. This is the
numpy home of the goal terms (and their angle wrapping) and of the Δv reference, a
single goal's and a timeline's (``dv_reference_timeline_kms``);
``orbit_planner.flight.compiled`` holds their compiled twins. Pure numpy; no rclpy.
"""
from __future__ import annotations

import math

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from orbit_sim.dynamics import MU_EARTH_KM3_S2, Elements, elements_from_state

__all__ = ['Goal', 'PRESETS', 'goal_from_name', 'goal_terms', 'fitness', 'dv_reference_kms',
           'dv_reference_from_elements', 'dv_ratio', 'DV_REF_FLOOR_KMS', 'TERM_NAMES',
           'TERM_KEYS', 'RAD_PER_DEG', 'TIME_DEPENDENT_TERMS', 'argument_of_latitude_rad',
           'phasing_dv_kms', 'ideal_end_elements', 'dv_reference_timeline_kms',
           'signed_goal_terms', 'wrap_signed']

#: The goal's target names (user-facing, in km and degrees).
TERM_NAMES = ('a_km', 'e', 'i_deg', 'raan_deg', 'argp_deg', 'u_deg')
#: The key of each target's term in ``goal_terms``, named for the term's unit.
TERM_KEYS = {'a_km': 'a_rel', 'e': 'e', 'i_deg': 'i_rad', 'raan_deg': 'raan_rad',
             'argp_deg': 'argp_rad', 'u_deg': 'u_rad'}
#: The targets that depend on where the spacecraft is along its orbit at the deadline.
TIME_DEPENDENT_TERMS = frozenset({'u_deg'})
RAD_PER_DEG = np.pi / 180.0


@dataclass(frozen=True)
class Goal:
    """Target element values and weights; only the named terms count.

    ``targets`` maps a term name in ``TERM_NAMES`` to its target (km or degrees
    as the name says; ``e`` dimensionless); ``weights`` defaults to 1 per term.
    """

    name: str
    targets: Mapping[str, float]
    weights: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.targets:
            raise ValueError('a goal needs at least one target term')
        for key, value in self.targets.items():
            if key not in TERM_NAMES:
                raise ValueError(f'unknown goal term {key!r}; expected one of {TERM_NAMES}')
            if not np.isfinite(value):
                raise ValueError(f'goal target {key} must be finite, got {value}')
        if 'a_km' in self.targets and self.targets['a_km'] <= 0:
            raise ValueError('goal target a_km must be positive')
        if 'e' in self.targets and not 0 <= self.targets['e'] < 1:
            raise ValueError('goal target e must be in [0, 1)')
        for key, w in self.weights.items():
            if key not in self.targets:
                raise ValueError(f'weight given for {key!r}, which has no target')
            if not (np.isfinite(w) and w >= 0):
                raise ValueError(f'weight for {key} must be finite and >= 0')

    def weight(self, key: str) -> float:
        return float(self.weights.get(key, 1.0))

    @property
    def time_dependent(self) -> bool:
        """Whether a term depends on the position along the orbit at the deadline
        (``u_deg``): then the goal is scored at the deadline's state and its Δv
        reference needs the time left."""
        return not TIME_DEPENDENT_TERMS.isdisjoint(self.targets)


PRESETS: dict[str, Goal] = {
    'polar_circular': Goal('polar_circular', {'i_deg': 90.0, 'e': 0.0}),
    'sma_circular': Goal('sma_circular', {'a_km': 15000.0, 'e': 0.0}),
    'raan_circular': Goal('raan_circular', {'raan_deg': 0.0, 'e': 0.0}),
}


def goal_from_name(name: str) -> Goal:
    """A preset goal by name; one clear error for an unknown name."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f'unknown goal {name!r}; expected one of {sorted(PRESETS)}') from None


def wrap_signed(angle_rad: NDArray[np.float64]) -> NDArray[np.float64]:
    """An angle wrapped to [−π, π) (rad)."""
    return np.mod(angle_rad + np.pi, 2.0 * np.pi) - np.pi


def _wrapped(angle_rad: NDArray[np.float64]) -> NDArray[np.float64]:
    """Distance of an angle from 0, wrapped to [0, π]."""
    return np.abs(wrap_signed(angle_rad))


def signed_goal_terms(goal: Goal, el: Elements) -> dict[str, NDArray[np.float64]]:
    """The goal's terms before their absolute value, keyed by ``TERM_KEYS`` in ``TERM_NAMES``
    order: (a − a*)/a*, e − e*, i − i* (rad), and the node, the periapsis and the argument
    of latitude from their targets wrapped to [−π, π) (rad). The one home of the terms and
    of their angle wrapping; ``goal_terms`` is their absolute values, the refinement's
    constraints take them signed."""
    out: dict[str, NDArray[np.float64]] = {}
    t = goal.targets
    if 'a_km' in t:
        out['a_rel'] = (np.asarray(el.a_km) - t['a_km']) / t['a_km']
    if 'e' in t:
        out['e'] = np.asarray(el.e) - t['e']
    if 'i_deg' in t:
        out['i_rad'] = np.asarray(el.i_rad) - t['i_deg'] * RAD_PER_DEG
    if 'raan_deg' in t:
        out['raan_rad'] = wrap_signed(np.asarray(el.raan_rad) - t['raan_deg'] * RAD_PER_DEG)
    if 'argp_deg' in t:
        out['argp_rad'] = wrap_signed(np.asarray(el.argp_rad) - t['argp_deg'] * RAD_PER_DEG)
    if 'u_deg' in t:
        out['u_rad'] = wrap_signed(argument_of_latitude_rad(el) - t['u_deg'] * RAD_PER_DEG)
    return out


def goal_terms(goal: Goal, el: Elements) -> dict[str, NDArray[np.float64]]:
    """Unweighted terms of the goal for a batch of element sets, keyed by ``TERM_KEYS``
    (``a_rel`` relative, ``e`` dimensionless, ``i_rad``/``raan_rad``/``argp_rad`` radians),
    in ``TERM_NAMES`` order: the absolute values of ``signed_goal_terms``."""
    return {k: np.abs(x) for k, x in signed_goal_terms(goal, el).items()}


def argument_of_latitude_rad(el: Elements) -> NDArray[np.float64]:
    """u = ω + ν (rad, not wrapped). ``elements_from_state`` gives a circular orbit
    ω = 0 and ν = u, so the sum is u on every orbit (the true longitude when
    equatorial, where no node exists)."""
    return np.asarray(el.argp_rad) + np.asarray(el.nu_rad)


def fitness(goal: Goal, el: Elements) -> NDArray[np.float64]:
    """Weighted sum of the goal's terms; lower is better, 0 is the goal."""
    terms = goal_terms(goal, el)
    return sum(goal.weight(name) * terms[TERM_KEYS[name]] for name in TERM_NAMES
               if name in goal.targets)


def dv_reference_kms(goal: Goal, r_km, v_kms, mu: float = MU_EARTH_KM3_S2, *,
                     time_s: float | None = None) -> float:
    """Textbook lower-bound estimate of the Δv a goal needs from one elliptic state (km/s).

    * Plane: the angle θ between the current plane and the nearest plane the
      goal accepts (|i − i*| for an inclination target; the dihedral angle
      cos θ = cos²i + sin²i cos ΔΩ for a node target at fixed i).
    * Shape: a circular orbit of radius r* (a* if given, else the apoapsis, the
      cheapest place to circularise and to turn the plane).
    * Combined: the first burn of a Hohmann-type transfer at periapsis (when r*
      is above the apoapsis) and a final burn at r* that circularises and turns
      the plane together, Δv = sqrt(v₁² + v_c² − 2 v₁ v_c cos θ) (Curtis §6.9,
      Vallado §6.4); the cheaper of starting at periapsis or apoapsis.

    * Phasing (a ``u_deg`` target, ``time_s`` to the deadline): ``phasing_dv_kms``,
      added to the rest.

    This is the classic single-revolution estimate a planner is judged against,
    not a proof: bi-elliptic transfers can beat it for plane changes above ~40°.
    """
    el = elements_from_state(np.asarray(r_km, float), np.asarray(v_kms, float), mu)
    return float(np.asarray(dv_reference_from_elements(goal, el, mu, time_s=time_s)
                            ).reshape(-1)[0])


def dv_reference_from_elements(goal: Goal, el: Elements, mu: float = MU_EARTH_KM3_S2, *,
                               time_s: float | None = None) -> NDArray[np.float64]:
    """``dv_reference_kms`` for a batch of element sets, ``(N,)`` km/s (NaN if not elliptic).

    ``time_s`` (seconds from these elements to the goal's deadline) is required
    when the goal is time-dependent (``Goal.time_dependent``) and unused otherwise.

    The planner's fuel objective uses it as the Δv still to go from each
    plan's final orbit: Δv used plus Δv to go stays level along an efficient
    maneuver, where the goal fitness alone can get worse before it gets better.
    """
    a = np.atleast_1d(np.asarray(el.a_km, dtype=float))
    e = np.atleast_1d(np.asarray(el.e, dtype=float))
    inc = np.atleast_1d(np.asarray(el.i_rad, dtype=float))
    raan = np.atleast_1d(np.asarray(el.raan_rad, dtype=float))
    t = goal.targets
    with np.errstate(all='ignore'):
        theta = np.zeros_like(a)
        if 'i_deg' in t:
            theta = np.abs(inc - t['i_deg'] * RAD_PER_DEG)
        if 'raan_deg' in t:
            dn = _wrapped(raan - t['raan_deg'] * RAD_PER_DEG)
            i_end = t['i_deg'] * RAD_PER_DEG if 'i_deg' in t else inc
            cos_th = np.cos(inc) * np.cos(i_end) + np.sin(inc) * np.sin(i_end) * np.cos(dn)
            theta = np.arccos(np.clip(cos_th, -1, 1))
        rp, ra = a * (1 - e), a * (1 + e)
        circularise = 'e' in t or 'a_km' in t
        r_target = np.full_like(a, t['a_km']) if 'a_km' in t else ra
        best = np.full_like(a, np.inf)
        sin_half2 = np.sin(theta / 2)**2
        for r_burn in (rp, ra):
            v_now = np.sqrt(mu * (2 / r_burn - 1 / a))
            if not circularise:
                # Plane only: turn at the slowest point of the current orbit.
                v_slow = np.sqrt(mu * (2 / ra - 1 / a))
                best = np.minimum(best, 2 * v_slow * np.sin(theta / 2))
                continue
            v_c = np.sqrt(mu / r_target)
            same = np.abs(r_target - r_burn) <= 1e-9 * np.abs(r_burn)
            # The law of cosines as (v − v_c)² + 4 v v_c sin²(θ/2): the same value, never
            # negative; v² + v_c² − 2 v v_c cos θ rounds below 0 (NaN) when v ≈ v_c, θ ≈ 0.
            direct = np.sqrt((v_now - v_c)**2 + 4 * v_now * v_c * sin_half2)
            # Transfer ellipse from r_burn to r_target, then circularise + turn at r_target.
            a_t = 0.5 * (r_burn + r_target)
            v_dep = np.sqrt(mu * (2 / r_burn - 1 / a_t))
            v_arr = np.sqrt(mu * (2 / r_target - 1 / a_t))
            transfer = np.abs(v_dep - v_now) + np.sqrt((v_arr - v_c)**2
                                                       + 4 * v_arr * v_c * sin_half2)
            best = np.minimum(best, np.where(same, direct, transfer))
        if goal.time_dependent:
            if time_s is None or not time_s >= 0:
                raise ValueError(f'goal {goal.name!r} has a u_deg target: its Δv reference '
                                 f'needs the time to its deadline (time_s >= 0), not {time_s}')
            best = best + phasing_dv_kms(el, t['u_deg'] * RAD_PER_DEG,
                                         np.full_like(a, t['a_km']) if 'a_km' in t else a,
                                         time_s, mu)
        return np.where((a > 0) & (e < 1), best, np.nan)


def phasing_dv_kms(el: Elements, target_u_rad: float, r_target_km, time_s: float,
                   mu: float = MU_EARTH_KM3_S2) -> NDArray[np.float64]:
    """Textbook Δv (km/s) to be at argument of latitude ``target_u_rad`` after ``time_s``,
    on a circular orbit of radius ``r_target_km``, by a phasing orbit (Vallado §6.6.1,
    Curtis §6.7): two tangential burns, one into an orbit of period P(1 − Δu / (2π n))
    and one back out after its n whole revolutions.

    * The spacecraft is taken on the target circle from now (the plane and shape
      change is counted by the rest of the reference), so with no burn it would be
      at u + n*·``time_s`` (n* the circle's mean motion) at the deadline; Δu is the
      signed distance from there to the target, wrapped to [−π, π].
    * n = the whole revolutions of the target circle in ``time_s``, at least one.
    * Linearised vis-viva (δv/v = δa/(2a), δa/a = (2/3) δP/P): each burn is
      (v*/3)·|Δu|/(2π n), so Δv = v*·|Δu| / (3π n).
    """
    r_t = np.asarray(r_target_km, dtype=float)
    with np.errstate(all='ignore'):
        n_star = np.sqrt(mu / r_t**3)
        u_free = argument_of_latitude_rad(el) + n_star * float(time_s)
        du = np.abs(np.mod(target_u_rad - u_free + np.pi, 2.0 * np.pi) - np.pi)
        revs = np.maximum(1.0, np.floor(float(time_s) * n_star / (2.0 * np.pi)))
        return np.sqrt(mu / r_t) * du / (3.0 * np.pi * revs)


def ideal_end_elements(goal: Goal, el: Elements, time_s: float | None = None,
                       mu: float = MU_EARTH_KM3_S2) -> Elements:
    """The orbit a goal's textbook maneuver ends on, from elements ``el`` ``(N,)``, and
    where along it the spacecraft is at the goal's deadline ``time_s`` seconds later.

    Each targeted element takes its target; a goal that circularises (an ``e`` or
    ``a_km`` target) ends circular at a* or, without a*, at the apoapsis (where
    ``dv_reference_from_elements`` circularises); the other elements are kept. The
    argument of latitude is the target's with a u target; without one it moves on by the
    end orbit's mean motion times ``time_s`` (the phasing reference's own assumption:
    on the end orbit from the start), so a later phasing phase starts from where the
    spacecraft then is. ``time_s`` None keeps it.
    """
    t = goal.targets
    a, e = np.atleast_1d(np.asarray(el.a_km, float)), np.atleast_1d(np.asarray(el.e, float))
    circularise = 'e' in t or 'a_km' in t
    a_end = np.full_like(a, t['a_km']) if 'a_km' in t else (a * (1 + e) if circularise else a)
    e_end = np.full_like(e, t.get('e', 0.0)) if circularise else e

    def angle(key: str, now) -> np.ndarray:
        now = np.atleast_1d(np.asarray(now, float))
        return np.full_like(now, t[key] * RAD_PER_DEG) if key in t else now

    argp = angle('argp_deg', el.argp_rad)
    nu = np.atleast_1d(np.asarray(el.nu_rad, float))
    if 'u_deg' in t:                        # at the target argument of latitude u = ω + ν
        nu = np.mod(t['u_deg'] * RAD_PER_DEG - argp, 2.0 * np.pi)
    elif time_s is not None:                # u = ω + ν carried on, ω as the end orbit's
        u_then = np.atleast_1d(np.asarray(el.argp_rad, float)) + nu + \
            np.sqrt(mu / a_end**3) * float(time_s)
        nu = np.mod(u_then - argp, 2.0 * np.pi)
    return Elements(a_end, e_end, angle('i_deg', el.i_rad), angle('raan_deg', el.raan_rad),
                    argp, nu)


def dv_reference_timeline_kms(goals: Sequence[Goal], r_km, v_kms,
                              mu: float = MU_EARTH_KM3_S2, *,
                              deadlines_s: Sequence[float] | None = None) -> float:
    """The textbook Δv of a timeline's changes in sequence (km/s): goal 1's reference
    (``orbit_sim.goals.dv_reference_kms``) from the initial state, plus goal 2's from goal
    1's ideal end orbit (``ideal_end_elements``), and so on. One goal: its reference.

    ``deadlines_s``: each goal's deadline in seconds from the start; a time-dependent
    goal's phasing is counted over the time from the previous deadline to its own.
    """
    el = elements_from_state(np.asarray(r_km, float), np.asarray(v_kms, float), mu)
    el = Elements(*(np.atleast_1d(np.asarray(x, float)) for x in el))
    total, before_s = 0.0, 0.0
    for j, goal in enumerate(goals):
        time_s = None if deadlines_s is None else float(deadlines_s[j]) - before_s
        total += float(np.asarray(dv_reference_from_elements(goal, el, mu, time_s=time_s)
                                  ).reshape(-1)[0])
        before_s += 0.0 if time_s is None else time_s
        el = ideal_end_elements(goal, el, time_s, mu)
    return total if math.isfinite(total) else math.nan


#: Below this reference (km/s, 1 mm/s) a spacecraft is already on its goal: no ratio.
DV_REF_FLOOR_KMS = 1e-6


def dv_ratio(dv_used_kms: float, dv_ref_kms: float | None) -> float | None:
    """Δv used over the textbook reference; None when the reference is under 1 mm/s (or
    missing or not finite): a spacecraft already on its goal has no ratio."""
    if dv_ref_kms is None or not math.isfinite(dv_ref_kms) or dv_ref_kms < DV_REF_FLOOR_KMS:
        return None
    return float(dv_used_kms) / float(dv_ref_kms)
