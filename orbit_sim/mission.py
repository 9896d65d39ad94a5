"""The simulator's core, free of ROS: truth propagation, the slot schedule, command checks.

``MissionSim`` holds the true states of all spacecraft, the slot grid
(slot k at ``start_time_s + k·slot_s``), the buffered Δv commands, the
execution-error model, each spacecraft's mass and propellant, and the safety
of the truth. The ROS node drives it from a steady clock and publishes what
it reports; the tests drive it directly.

Propellant: every executed burn burns propellant by the rocket equation
(``orbit_sim.spacecraft``). A commanded burn the tank cannot deliver is
refused (counted in ``refused_burns``; the spacecraft flies that slot idle).
If the execution error makes the delivered burn larger than what is left,
the engine burns to depletion and delivers only the Δv the tank held. With a
finite thrust the burn is a constant-thrust arc centred on the slot time, and
one longer than its window, or whose command arrived after its ignition time,
is refused too (``orbit_sim.burns``); with ``thrust_n`` inf it is an impulse.
Every command is stamped with the sim time it arrived (``submit_command``);
``command_deadline_s`` is the earliest ignition any burn of a slot can have,
where a lockstep simulator holds its clock for the slot's commands.

Safety: a spacecraft whose true orbit reaches ``r_min = R_earth +
min_altitude_km`` at any time is lost at that instant: its state is frozen
at the crossing point, its commands are refused, the others fly on. Between
two propagation times the crossing is found exactly for two-body truth
(``orbit_sim.safety.first_descent_time_s``). For J2 truth the interval is cut
into steps of at most ``j2_check_step_s`` (60 s); in each, the two-body
crossing from the step's start state is the candidate and Newton's method on
the J2 trajectory refines it to 1 mm in radius. What this can miss: a pass
that dips below r_min by less than the J2-vs-two-body radial drift over one
step (0.5 · a_J2 · h², about 26 m at 100 km altitude for h = 60 s) and that
the osculating orbit does not show. An osculating perigee below
``warn_perigee_alt_km`` (the planner's minimum, 200 km) is a warning.

A burn that leaves a spacecraft on an unbound orbit (specific energy ≥ 0) is a
warning too (``escaping``): it is not lost, its commands still fly.

Events (refusals, losses, low perigee, escape) are recorded as one sentence each in
``events``; the node logs and drains them with ``pop_events``.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from orbit_sim.burns import execute_command
from orbit_sim.craft_state import SimEvent, SpacecraftState
from orbit_sim.earth import gmst_rad, parse_epoch
from orbit_sim._moved import moved_names
from orbit_sim.execution import ExecutionError
from orbit_sim.gnss import GnssFix, Receivers
from orbit_sim.dynamics import (MU_EARTH_KM3_S2, R_EARTH_KM, elements_from_state,
                                orbit_energy, perigee_radius_km, propagate_kepler)
from orbit_sim.propagators import propagate
from orbit_sim.safety import first_descent_time_s, refine_crossing_j2
from orbit_sim.scenario import Spacecraft

__all__ = ['MissionSim', 'CommandRejected', 'SLOT_TIME_TOL_S', 'slot_index_at']

#: A stamp within this of a slot time is for that slot.
SLOT_TIME_TOL_S = 1e-3
#: The mission epoch when none is given (UTC; the sidereal angle of ECEF at the start).
DEFAULT_EPOCH = '2026-03-20T12:00:00Z'


def slot_index_at(t_s: float, start_time_s: float, slot_s: float) -> int | None:
    """The slot k whose time start + k·slot_s is ``t_s`` (within ``SLOT_TIME_TOL_S``), else None."""
    k = round((t_s - start_time_s) / slot_s)
    return int(k) if abs(start_time_s + k * slot_s - t_s) <= SLOT_TIME_TOL_S else None


class CommandRejected(ValueError):
    """A Δv command that the simulator refuses; the message is one sentence."""


class MissionSim:
    """True states of a set of spacecraft on a shared sim clock with a maneuver-slot grid."""

    def __init__(self, spacecraft: Sequence[Spacecraft], *, slot_s: float = 1200.0,
                 n_slots: int = 30, start_time_s: float = 0.0, truth_model: str = 'two_body',
                 max_dv_kms: float = 1.0, execution_error: ExecutionError | None = None,
                 rng: np.random.Generator | dict | None = None, mu: float = MU_EARTH_KM3_S2,
                 min_altitude_km: float = 100.0, warn_perigee_alt_km: float = 200.0,
                 j2_check_step_s: float = 60.0, thrust_scale: dict | None = None,
                 gnss: dict | None = None, gnss_seed=0, epoch: str = DEFAULT_EPOCH) -> None:
        if not spacecraft:
            raise ValueError('at least one spacecraft is needed')
        names = [s.name for s in spacecraft]
        if len(set(names)) != len(names):
            raise ValueError(f'spacecraft names must be unique, got {names}')
        if not (math.isfinite(slot_s) and slot_s > 0):
            raise ValueError('slot_s must be a positive number of seconds')
        if n_slots < 1:
            raise ValueError('n_slots must be at least 1')
        if truth_model not in ('two_body', 'j2'):
            raise ValueError(f"truth_model must be 'two_body' or 'j2', not {truth_model!r}")
        if not (math.isfinite(max_dv_kms) and max_dv_kms > 0):
            raise ValueError('max_dv must be positive')
        if not (math.isfinite(start_time_s) and start_time_s >= 0):
            raise ValueError('start_time_s must be >= 0')
        for label, value in (('min_altitude_km', min_altitude_km),
                             ('min_perigee_alt_km', warn_perigee_alt_km)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f'{label}={value} must be a finite altitude >= 0 km')
        if not (math.isfinite(j2_check_step_s) and j2_check_step_s > 0):
            raise ValueError(f'j2_check_step_s={j2_check_step_s} must be positive')
        self.slot_s, self.n_slots = float(slot_s), int(n_slots)
        self.start_time_s = float(start_time_s)
        self.truth_model, self.max_dv_kms, self.mu = truth_model, float(max_dv_kms), mu
        self.execution_error = execution_error or ExecutionError()
        # One Generator for the whole fleet, or {name: Generator}: each spacecraft its own
        # execution-error stream, so one spacecraft's burns never shift another's errors.
        if isinstance(rng, dict) and set(rng) != set(names):
            raise ValueError(f'rng names {sorted(rng)} are not the spacecraft {sorted(names)}')
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.min_altitude_km = float(min_altitude_km)
        self.r_min_km = R_EARTH_KM + self.min_altitude_km
        self.warn_perigee_alt_km = float(warn_perigee_alt_km)
        self.j2_check_step_s = float(j2_check_step_s)
        self.t_s = self.start_time_s
        self.next_slot = 0          # the next slot whose impulse is still to be applied
        self.events: list[SimEvent] = []
        self.craft: dict[str, SpacecraftState] = {}
        for s in spacecraft:
            r, v = s.state_km()
            self.craft[s.name] = SpacecraftState(s, np.asarray(r, float), np.asarray(v, float),
                                                 propellant_left_kg=s.propulsion.propellant_kg)
        self._set_engines_and_receivers(thrust_scale or {}, gnss or {}, gnss_seed, epoch)
        for name, sc in self.craft.items():
            if float(np.linalg.norm(sc.r_km)) <= self.r_min_km:
                self._mark_lost(sc, self.t_s, sc.r_km, sc.v_kms,
                                f'it starts at or below the minimum altitude of '
                                f'{self.min_altitude_km:g} km')
            self._update_perigee(sc)

    def _set_engines_and_receivers(self, thrust_scale: dict, gnss: dict, gnss_seed,
                                   epoch: str) -> None:
        """Each spacecraft's true thrust scale, and a GNSS receiver for those ``gnss``
        names (its ``GnssConfig``; ``orbit_sim.gnss.Receivers``)."""
        unknown = sorted((set(thrust_scale) | set(gnss)) - set(self.craft))
        if unknown:
            raise ValueError(f'thrust_scale or gnss names unknown spacecraft {unknown[0]!r}')
        for name, scale in thrust_scale.items():
            if not (math.isfinite(scale) and 0.0 < scale <= 10.0):
                raise ValueError(f'{name}.thrust_scale={scale} must be in (0, 10]')
            self.craft[name].thrust_scale = float(scale)
        self.epoch = parse_epoch(epoch)
        self.theta0_rad = gmst_rad(self.epoch)
        self.receivers = Receivers(gnss, gnss_seed, self.names, theta0_rad=self.theta0_rad,
                                   t0_s=self.start_time_s)

    @property
    def next_fix_time(self) -> float:
        """When the next GNSS fix of a spacecraft still flying is due (inf: none)."""
        return self.receivers.next_time([sc.spec.name for sc in self._active()])

    def fixes_now(self) -> list[tuple[str, GnssFix | None]]:
        """The fixes due now of the spacecraft still flying, (name, fix) in fleet order; fix
        None: the receiver has none (an outage)."""
        return self.receivers.due(self.t_s, {sc.spec.name: (sc.r_km, sc.v_kms)
                                             for sc in self._active()})

    # ------------------------------------------------------------------ schedule
    @property
    def names(self) -> list[str]:
        return list(self.craft)

    @property
    def active_names(self) -> list[str]:
        """The spacecraft that are not lost."""
        return [n for n, sc in self.craft.items() if not sc.lost]

    @property
    def end_time_s(self) -> float:
        return self.start_time_s + self.n_slots * self.slot_s

    def slot_time(self, k: int) -> float:
        return self.start_time_s + k * self.slot_s

    @property
    def next_slot_time(self) -> float:
        return self.slot_time(self.next_slot) if self.next_slot < self.n_slots else math.inf

    @property
    def complete(self) -> bool:
        return self.next_slot >= self.n_slots and self.t_s >= self.end_time_s - 1e-9

    def command_deadline_s(self, k: int, name: str | None = None) -> float:
        """The earliest ignition a burn of slot k can have (sim s): t_k − slot_s/2 for a
        spacecraft with a finite thrust (a burn longer than its slot is refused), t_k for
        impulses; never before the mission's start. ``name`` None: the earliest of the
        spacecraft still flying. A command must arrive by its burn's ignition, so a lockstep
        simulator holds its clock here until those spacecraft's commands are in."""
        t_k = self.slot_time(k)
        crafts = self._active() if name is None else [self.craft[name]]
        finite = any(not sc.spec.propulsion.impulsive for sc in crafts)
        return max(t_k - (0.5 * self.slot_s if finite else 0.0), self.start_time_s)

    def finite_names(self) -> list[str]:
        """The spacecraft still flying whose engine has a finite thrust."""
        return [sc.spec.name for sc in self._active() if not sc.spec.propulsion.impulsive]

    def slot_index(self, t_s: float) -> int | None:
        """The slot whose time is ``t_s`` (within ``SLOT_TIME_TOL_S``), else None."""
        return slot_index_at(t_s, self.start_time_s, self.slot_s)

    # ------------------------------------------------------------------ events
    def _event(self, level: str, name: str, text: str, t_s: float | None = None) -> None:
        self.events.append(SimEvent(self.t_s if t_s is None else t_s, level, name, text))

    def pop_events(self) -> list[SimEvent]:
        """The events recorded since the last call (oldest first), removed from ``events``."""
        out, self.events = self.events, []
        return out

    # ------------------------------------------------------------------ commands
    def submit_command(self, name: str, dv_kms, slot_time_s: float, frame_id: str) -> int:
        """Buffer a Δv for one slot; returns the slot index or raises ``CommandRejected``.

        A later command for the same slot replaces the earlier one (replanning). The
        command is stamped with the sim time now: a burn whose ignition has passed when
        its command arrives is refused when the slot flies (``orbit_sim.burns``).
        A lost spacecraft's commands are all rejected.
        """
        sc = self.craft.get(name)
        if sc is None:
            raise CommandRejected(f'command for unknown spacecraft {name!r}')
        try:
            if sc.lost:
                raise CommandRejected(f'{name} was lost at t = {sc.lost_time_s:.1f} s '
                                      f'({sc.lost_reason}), so its commands are refused')
            reason = self._check(dv_kms, slot_time_s, frame_id)
        except CommandRejected:
            sc.rejected += 1
            raise
        k, dv = reason
        sc.commands[k] = dv
        sc.arrivals[k] = self.t_s
        return k

    def _check(self, dv_kms, slot_time_s: float, frame_id: str) -> tuple[int, np.ndarray]:
        if frame_id != 'eci':
            raise CommandRejected(f"frame {frame_id!r} is not 'eci'")
        dv = np.asarray(dv_kms, dtype=float)
        if dv.shape != (3,) or not np.all(np.isfinite(dv)):
            raise CommandRejected('the Δv is not a finite 3-vector')
        if not math.isfinite(slot_time_s):
            raise CommandRejected('the stamp is not a finite time')
        norm = float(np.linalg.norm(dv))
        if norm > self.max_dv_kms + 1e-12:
            raise CommandRejected(f'|Δv| = {norm * 1000:.1f} m/s exceeds the limit of '
                                  f'{self.max_dv_kms * 1000:.1f} m/s')
        k = self.slot_index(slot_time_s)
        if k is None:
            raise CommandRejected(f'stamp {slot_time_s:.3f} s is not a slot time (slots every '
                                  f'{self.slot_s:g} s from {self.start_time_s:g} s)')
        if k < self.next_slot:
            raise CommandRejected(f'slot {k} is in the past (next slot is {self.next_slot})')
        if k >= self.n_slots:
            raise CommandRejected(f'slot {k} is beyond the last slot {self.n_slots - 1}')
        return k, dv

    def has_commands_for_next_slot(self) -> bool:
        """Every spacecraft still flying has a command for the next slot (lockstep waits)."""
        return all(self.next_slot in sc.commands for sc in self.craft.values() if not sc.lost)

    def missing_commands(self, names=None) -> list[str]:
        """The spacecraft still flying (of ``names``, default all) without a command for the
        next slot."""
        return [n for n, sc in self.craft.items() if not sc.lost and (names is None or n in
                                                                       names)
                and self.next_slot not in sc.commands]

    # ------------------------------------------------------------------ time
    def advance_to(self, t_s: float) -> None:
        """Propagate the truth to ``t_s``; never past the next slot's impulse.

        A spacecraft that reaches the minimum altitude on the way is lost at
        the crossing and stays there; the others reach ``t_s``.
        """
        if t_s > self.next_slot_time + 1e-9:
            raise ValueError('advance_to would skip a slot impulse')
        dt = t_s - self.t_s
        if dt < 0:
            raise ValueError('time does not run backwards')
        if dt > 0:
            if self.truth_model == 'two_body':
                self._advance_two_body(dt)
            else:
                n_steps = max(1, math.ceil(dt / self.j2_check_step_s - 1e-9))
                for j in range(n_steps):
                    t_from = self.t_s + dt * j / n_steps
                    self._advance_j2(t_from, dt / n_steps)
            # Two-body perigees change only at impulses, where they are refreshed; J2
            # refreshes them at the end of every check step.
        self.t_s = t_s

    def _active(self) -> list[SpacecraftState]:
        return [sc for sc in self.craft.values() if not sc.lost]

    def _active_states(self):
        """(spacecraft not lost, their positions (N, 3), velocities (N, 3)), or None."""
        active = self._active()
        if not active:
            return None
        return (active, np.stack([sc.r_km for sc in active]),
                np.stack([sc.v_kms for sc in active]))

    def _descent_times(self, active, r, v, horizon_s: float) -> np.ndarray:
        """Two-body time (s) at which each orbit first reaches r_min within ``horizon_s``,
        NaN if it does not; only orbits whose perigee is below r_min are solved."""
        t_hit = np.full(len(active), np.nan)
        dips = [j for j, sc in enumerate(active)
                if sc.perigee_alt_km + R_EARTH_KM < self.r_min_km]
        if dips:
            t_hit[dips] = first_descent_time_s(r[dips], v[dips], horizon_s, self.r_min_km,
                                               self.mu)
        return t_hit

    def _advance_two_body(self, dt: float) -> None:
        batch = self._active_states()
        if batch is None:
            return
        active, r, v = batch
        r1, v1 = propagate(r, v, dt, model='two_body', mu=self.mu)
        # Only an orbit whose perigee (exact, kept since the last impulse) is below r_min
        # can cross: the check costs nothing for the others, which is the usual case.
        t_hit = self._descent_times(active, r, v, dt)
        for j, sc in enumerate(active):
            if np.isfinite(t_hit[j]):
                rc, vc = propagate_kepler(r[j], v[j], float(t_hit[j]), self.mu)
                self._mark_lost(sc, self.t_s + float(t_hit[j]), rc, vc, self._entry_reason())
            else:
                sc.r_km, sc.v_kms = r1[j], v1[j]

    def _advance_j2(self, t_from: float, h: float) -> None:
        """One check step of J2 truth from ``t_from``: propagate, then look for a crossing."""
        batch = self._active_states()
        if batch is None:
            return
        active, r, v = batch
        r1, v1 = propagate(r, v, h, model='j2', mu=self.mu)
        # Candidate: the osculating orbit at the step's start (its perigee is known from the
        # last step) crosses within the step, with 5 % margin for the J2 drift of the
        # crossing time; or the step ends below r_min.
        t_hit = self._descent_times(active, r, v, 1.05 * h)
        below_end = np.linalg.norm(r1, axis=1) <= self.r_min_km
        rp_end = perigee_radius_km(r1, v1, self.mu)
        for j, sc in enumerate(active):
            if np.isfinite(t_hit[j]) or below_end[j]:
                guess = float(t_hit[j]) if np.isfinite(t_hit[j]) else h
                tc, rc, vc = refine_crossing_j2(r[j], v[j], guess, self.r_min_km, mu=self.mu)
                if tc <= h + 1e-9 and float(np.linalg.norm(rc)) <= self.r_min_km + 1e-3:
                    self._mark_lost(sc, t_from + max(tc, 0.0), rc, vc, self._entry_reason())
                    continue
            sc.r_km, sc.v_kms = r1[j], v1[j]
            self._update_perigee(sc, float(rp_end[j]))

    def _entry_reason(self) -> str:
        if self.min_altitude_km == 0.0:
            return 'its orbit reached the surface'
        return f'its orbit reached the minimum altitude of {self.min_altitude_km:g} km'

    def _mark_lost(self, sc: SpacecraftState, t_s: float, r_km, v_kms, reason: str) -> None:
        sc.r_km, sc.v_kms = np.asarray(r_km, float), np.asarray(v_kms, float)
        sc.lost, sc.lost_time_s, sc.lost_reason = True, float(t_s), reason
        sc.commands.clear()
        sc.arrivals.clear()
        self._event('error', sc.spec.name,
                    f'{sc.spec.name} lost at t = {t_s:.1f} s: {reason} '
                    f'(altitude {float(np.linalg.norm(sc.r_km)) - R_EARTH_KM:.1f} km); '
                    'its state is frozen and its commands are refused.', t_s)

    def _update_perigee(self, sc: SpacecraftState, rp_km: float | None = None) -> None:
        """Record the osculating perigee altitude; a warning when it drops below the minimum."""
        if rp_km is None:
            rp_km = float(perigee_radius_km(sc.r_km, sc.v_kms, self.mu)[0])
        alt = rp_km - R_EARTH_KM
        sc.perigee_alt_km = alt
        low = alt < self.warn_perigee_alt_km
        if low and not sc.perigee_low and not sc.lost:
            self._event('warn', sc.spec.name,
                        f'{sc.spec.name}: osculating perigee altitude {alt:.1f} km is below the '
                        f'planner minimum of {self.warn_perigee_alt_km:g} km.')
        sc.perigee_low = low

    def _update_escape(self, sc: SpacecraftState, k: int) -> None:
        """A warning when a burn leaves the spacecraft on an unbound (escape) orbit.

        Only a burn changes the orbit's energy, so the check runs after each delivered
        burn (with J2 truth the point-mass energy also swings by ~0.05 km²/s² along a
        LEO orbit: an idle slot must not flip the flag). The spacecraft is not lost: it
        still obeys commands, and a later burn can bring it back. ``escaping`` is the
        state after the last burn.
        """
        energy = float(orbit_energy(sc.r_km, sc.v_kms, self.mu)[0])
        escaping = energy >= 0.0
        if escaping and not sc.escaping and not sc.lost:
            self._event('warn', sc.spec.name,
                        f'{sc.spec.name}: the burn at slot {k} left it on an escape trajectory '
                        f'(specific orbital energy {energy:+.3f} km²/s², C3 {2 * energy:.3f} '
                        'km²/s²): it will not return unless a later burn brings it back.')
        sc.escaping = escaping

    def apply_slot(self) -> dict[str, np.ndarray]:
        """Apply every spacecraft's command for the current slot (idle if none).

        Must be called at the slot's time. Returns the delivered Δv per
        spacecraft (km/s; zero for a refused burn and for a lost spacecraft);
        the slot then counts as executed.
        """
        k = self.next_slot
        if k >= self.n_slots or abs(self.t_s - self.slot_time(k)) > 1e-9:
            raise ValueError('apply_slot called away from a slot time')
        delivered = {}
        for name, sc in self.craft.items():
            cmd = sc.commands.pop(k, None)
            arrival = sc.arrivals.pop(k, None)
            if sc.lost:
                delivered[name] = np.zeros(3)
                continue
            if cmd is None:
                sc.missed_slots += 1
                cmd = np.zeros(3)
            dv = execute_command(self, sc, k, np.asarray(cmd, dtype=float), arrival)
            sc.last_dv_kms = dv
            sc.dv_total_kms += float(np.linalg.norm(dv))
            delivered[name] = dv
            self._update_perigee(sc)
            if np.any(dv):
                self._update_escape(sc, k)
        self.next_slot += 1
        return delivered

    def elements(self, name: str):
        sc = self.craft[name]
        return elements_from_state(sc.r_km, sc.v_kms, self.mu)


#: Moved to ``orbit_sim.execution`` (issue #32); the old names import with a warning.
__getattr__ = moved_names(__name__, {'execution_streams': 'orbit_sim.execution'},
                          moved_in='0.3.0', removed_in='0.4.0')
