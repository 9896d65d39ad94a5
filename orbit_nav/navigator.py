"""One spacecraft's navigation: fixes and commanded burns in, estimates and diagnostics out.

Pure numpy, no rclpy: the ``orbit_nav`` node and the ROS-free closed loop both drive a
``Navigator``. It owns an ``orbit_nav.filter.OrbitFilter`` and knows the slot grid, the
engine (thrust, Isp, steering, the start mass and the execution errors' 1σ) and the
commands sent. Events arrive in time order:

* ``fix(fix)``: a GNSS fix (``orbit_sim.gnss.GnssFix``) is turned into an ECI state at its
  sidereal angle and fed to the filter; slot times before it are caught up first. A fix
  behind the estimate (or at or before a slot already flown) is counted and dropped;
* ``clock(t_s)``: sim time reached ``t_s``: the slot times up to it are caught up;
* ``command(k, dv_kms)``: slot k's commanded Δv (ECI km/s), to be flown at its slot time.

Catching up slot k: the filter is predicted to t_k (a fix at t_k is taken first), the
estimate there is handed out as slot k's (``Estimate.slot``; the state before slot k's
burn, which is what the planner plans from), then slot k's burn is flown in the filter. The
mass at a burn is the start mass less the propellant burnt so far (``mass_kg``). Units: km, km/s, s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from orbit_nav.filter import FilterConfig, OrbitFilter
from orbit_sim.earth import OMEGA_EARTH_RADPS
from orbit_sim.gnss import GnssFix, fix_to_eci
from orbit_sim.spacecraft import propellant_for_dv_kg

__all__ = ['Engine', 'Estimate', 'Navigator', 'navigators_for']

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Engine:
    """What the navigator knows of the engine: datasheet thrust (N), Isp (s), how a burn
    points, the mass at the start (kg) and the execution errors' 1σ (fraction, degrees)."""

    thrust_n: float
    isp_s: float
    wet_mass_kg: float
    steering: str = 'inertial'
    magnitude_sigma: float = 0.0
    pointing_sigma_deg: float = 0.0


class Estimate(NamedTuple):
    """The filter's state at ``t_s``: position (km), velocity (km/s), their covariance
    ``(6, 6)`` (km², km²/s²), the thrust scale and its 1σ; ``slot`` k when it is slot k's
    state before its burn, else None."""

    t_s: float
    r_km: FloatArray
    v_kms: FloatArray
    cov: FloatArray
    thrust_scale: float
    thrust_scale_sigma: float
    slot: int | None


class Navigator:
    """A spacecraft's filter fed in time order (see the module docstring)."""

    def __init__(self, engine: Engine | None, *, theta0_rad: float, start_time_s: float,
                 slot_s: float, n_slots: int, config: FilterConfig = FilterConfig()) -> None:
        self.engine = engine
        self.theta0_rad, self.start_time_s = float(theta0_rad), float(start_time_s)
        self.slot_s, self.n_slots = float(slot_s), int(n_slots)
        self.filter = OrbitFilter(config)
        self.commands: dict[int, FloatArray] = {}
        self.next_slot = 0                  # the first slot not caught up yet
        #: Propellant of the burns flown at the datasheet's mass flow (``mass_kg``).
        self.burnt_datasheet_kg = 0.0
        self.warnings: list[str] = []       # resets, one sentence each (the node logs them)
        self.last_nis = math.nan
        self.last_innovation = np.full(6, np.nan)
        self.last_fix_s = math.nan
        self.stale_fixes = 0                # fixes behind the estimate, not used
        #: Each slot's estimate, before its burn, as it was caught up (``_catch_up``).
        self.slot_estimates: dict[int, Estimate] = {}

    def theta_rad(self, t_s: float) -> float:
        return self.theta0_rad + OMEGA_EARTH_RADPS * (t_s - self.start_time_s)

    def slot_time(self, k: int) -> float:
        return self.start_time_s + k * self.slot_s

    # ------------------------------------------------------------------ events
    def command(self, k: int, dv_kms) -> None:
        """Slot k's commanded Δv (ECI km/s); a later one replaces it, as in the simulator."""
        self.commands[int(k)] = np.asarray(dv_kms, dtype=np.float64).copy()

    def fix(self, fix: GnssFix) -> list[Estimate]:
        """Take a fix; the estimates it brings: those of the slots before it, the fix's own
        (after the update), and its slot's when it is at a slot time."""
        last_slot_s = self.slot_time(self.next_slot - 1) if self.next_slot else -math.inf
        if self.filter.started and (fix.t_s < self.filter.t_s - 1e-9
                                    or fix.t_s <= last_slot_s + 1e-9):
            self.stale_fixes += 1        # behind the estimate, or of a slot already flown
            return []
        out = self._catch_up(fix.t_s, inclusive=False)
        r, v, cov = fix_to_eci(fix, self.theta_rad(fix.t_s))
        if not self.filter.started:
            self.filter.start(fix.t_s, r, v, cov)
            self.last_nis, self.last_innovation = math.nan, np.zeros(6)
        else:
            up = self.filter.update(fix.t_s, r, v, cov)
            self.last_nis, self.last_innovation = up.nis, up.innovation
            if up.reset:
                self.warnings.append(up.reset)
        self.last_fix_s = fix.t_s
        out.append(self.estimate(None))
        return out + self._catch_up(fix.t_s, inclusive=True)

    def clock(self, t_s: float, *, inclusive: bool = True) -> list[Estimate]:
        """Sim time reached ``t_s``: the estimates of the slots up to it (``inclusive``) or
        before it (a host whose fix at a slot time may still be on its way: a fix at t_k
        is of the state before slot k's burn, so slot k waits for it or a later time)."""
        return self._catch_up(float(t_s), inclusive=inclusive)

    # ------------------------------------------------------------------ slots
    def _catch_up(self, t_s: float, *, inclusive: bool) -> list[Estimate]:
        out = []
        while self.next_slot < self.n_slots and self.filter.started:
            t_k = self.slot_time(self.next_slot)
            if t_k > t_s + 1e-9 or (not inclusive and t_k > t_s - 1e-9):
                break
            why = self.filter.predict(t_k)
            if why:
                self.warnings.append(why)
            est = self.estimate(self.next_slot)
            self.slot_estimates[self.next_slot] = est
            out.append(est)
            self._burn(self.next_slot)
            self.next_slot += 1
        return out

    def _burn(self, k: int) -> None:
        dv = self.commands.get(k)
        eng = self.engine
        if dv is None or not np.any(dv) or eng is None:
            return
        mass = self.mass_kg()
        why = self.filter.burn(dv, mass_kg=mass, thrust_n=eng.thrust_n, isp_s=eng.isp_s,
                               steering=eng.steering, magnitude_sigma=eng.magnitude_sigma,
                               pointing_sigma_deg=eng.pointing_sigma_deg)
        if why:
            self.warnings.append(why)
        # The engine burns the commanded time; at the datasheet's mass flow that takes this.
        self.burnt_datasheet_kg += float(propellant_for_dv_kg(
            mass, float(np.linalg.norm(dv)), eng.isp_s))

    def mass_kg(self) -> float:
        """The estimated mass now: the start mass less the propellant of the burns flown,
        each the commanded burn time at the datasheet's mass flow times the estimated
        thrust scale (thrust and mass flow scale together at one Isp)."""
        eng = self.engine
        if eng is None:
            return math.nan
        burnt = self.burnt_datasheet_kg * max(self.filter.thrust_scale, 0.0)
        return max(eng.wet_mass_kg - burnt, 1e-3 * eng.wet_mass_kg)

    def estimate(self, slot: int | None) -> Estimate:
        f = self.filter
        return Estimate(f.t_s, f.x[:3].copy(), f.x[3:6].copy(), f.P[:6, :6].copy(),
                        float(f.x[6]), float(math.sqrt(max(f.P[6, 6], 0.0))), slot)

    def pop_warnings(self) -> list[str]:
        out, self.warnings = self.warnings, []
        return out

    def values(self, now_s: float) -> dict[str, float]:
        """The /diagnostics values: the last innovation (m, mm/s) and NIS, the fixes taken
        and rejected, resets, the time since the last fix (s), the thrust scale and its 1σ."""
        f, nu = self.filter, self.last_innovation
        return {'innovation_position_m': float(np.linalg.norm(nu[:3]) * 1000.0),
                'innovation_velocity_mmps': float(np.linalg.norm(nu[3:]) * 1e6),
                'nis': float(self.last_nis), 'fixes_accepted': f.accepted,
                'stale_fixes': self.stale_fixes,
                'fixes_rejected': f.rejected, 'filter_resets': f.resets,
                'time_since_fix_s': float(now_s - self.last_fix_s),
                'thrust_scale': float(f.x[6]),
                'thrust_scale_sigma': float(math.sqrt(max(f.P[6, 6], 0.0)))}


def navigators_for(sim, *, magnitude_sigma: float = 0.0, pointing_sigma_deg: float = 0.0,
                   config: FilterConfig | None = None) -> dict[str, Navigator]:
    """A navigator per spacecraft of ``sim`` (a ``MissionSim``) that has a GNSS receiver:
    the datasheet engine of its spec, the slot grid, the sidereal angle of the mission
    epoch, the execution errors' 1σ as the planner is told them, and ``config`` (default:
    the sim's truth model)."""
    cfg = config or FilterConfig(truth_model=sim.truth_model)
    out = {}
    for name, sc in sim.craft.items():
        if name not in sim.receivers:
            continue
        p = sc.spec.propulsion
        engine = Engine(p.thrust_n, p.isp_s, p.wet_mass_kg, p.steering, magnitude_sigma,
                        pointing_sigma_deg)
        out[name] = Navigator(engine, theta0_rad=sim.theta0_rad, start_time_s=sim.start_time_s,
                              slot_s=sim.slot_s, n_slots=sim.n_slots, config=cfg)
    return out
