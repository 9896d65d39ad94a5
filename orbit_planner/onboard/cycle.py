"""The planner's onboard cycle, free of ROS: predict, replan, command one slot ahead, report.

``OnboardCycle`` is what ``orbit_planner`` runs for one spacecraft. It is fed
the measured state at each slot time (the simulator publishes it before the
slot's impulse) and returns what to publish, in order, as it becomes ready:

* ``Command``: the Δv for one slot (ECI, km/s), one slot ahead;
* ``PlanOut``: the Δv per remaining slot and the predicted position at each;
* ``Report``: diagnostics values with a ``Level`` (OK, WARN, ERROR).

Per slot state k (``handle_slot``):

1. **stale?** If slot k has no command yet and the sim clock is already past
   it (a free-running simulator), it flew idle; planning starts from k+1.
2. **plan k** (first state, or slot k's command was missed) and command it.
3. **predict** slot k+1's state from the measured state and command k with
   the onboard two-body model, **replan** slots k+1.. warm-started with the
   rest of the current plan, and **command** slot k+1.

Each command is yielded as soon as its plan exists, before the plan's
trajectory and report are computed: in real time the command is what can
be late.

Safety (issue #9): a plan the GA reports infeasible is never commanded; that
slot flies idle (a zero Δv is still sent so a lockstep simulator does not
wait), the report is ERROR, and the next slot plans again from scratch.

``orbit_planner.onboard.closed_loop.fly_closed_loop`` drives a ``orbit_sim.mission.MissionSim``
with one cycle per spacecraft in lockstep: every slot's command exists before the slot
is applied, as with the ROS simulator's ``lockstep``. It is the campaigns' loop.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import replace
from typing import Callable, Iterator

import numpy as np
from numpy.typing import NDArray

from orbit_planner.flight.reference import predict_plan
from orbit_planner.onboard.weak_engine import engine_outputs
from orbit_planner.search.primer import primer_plan
from orbit_planner.search.evaluator import PlanEvaluator
from orbit_planner.search.ga import GAResult, Generation, plan_report, run_ga
from orbit_planner.types import (Command, CycleConfig, GAConfig, Level, Output, PlanOut,
                                 Report, SlotGrid)
from orbit_sim.goals import Goal
from orbit_planner.onboard.timeline import Timeline, phase_result
from orbit_sim.dynamics import propagate_kepler
from orbit_sim.spacecraft import G0_MPS2, burn_duration_s

__all__ = ['OnboardCycle']

class OnboardCycle:
    """One spacecraft's onboard cycle over a slot grid (see the module docstring).

    ``sim_now`` returns the current sim time (s); ``clock_holds`` says whether the
    simulator holds its clock at a slot until the command arrives (lockstep): then
    no plan is stopped on sim time. ``should_stop`` ends any GA run early
    (shutdown). ``on_progress`` receives a ``Report`` per GA generation; the caller
    decides how often to publish it.
    """

    def __init__(self, goal: Goal, ga_config: GAConfig, grid: SlotGrid,
                 config: CycleConfig = CycleConfig(), *,
                 sim_now: Callable[[], float] | None = None,
                 clock_holds: Callable[[], bool] | None = None,
                 should_stop: Callable[[], bool] | None = None,
                 on_progress: Callable[[Report], None] | None = None,
                 plan_cache: dict | None = None, timeline: Timeline | None = None) -> None:
        self.goal, self.config = goal, config
        #: The mission's phases (``orbit_planner.onboard.timeline``): ``goal`` alone is the one phase
        #: due at the last slot. With a timeline each phase's result is reported at its
        #: deadline (``phase_results``); ``goal`` is then the phase in force.
        self.report_phases = timeline is not None
        if timeline is not None:
            timeline.check_slots(grid.n_slots)
            self.goal = goal = timeline.current(0).goal
        self.timeline = timeline or Timeline.single(goal, grid.n_slots)
        self.phase_results: list[dict] = []
        #: Finished GA runs by their inputs, shared by cycles that fly the same spacecraft
        #: (a campaign's replanning and open-loop runs share their first plan).
        self.plan_cache = plan_cache
        self.grid = grid
        self.ga_config = replace(ga_config, n_slots=grid.n_slots, slot_s=grid.slot_s)
        self.sim_now = sim_now
        self.clock_holds = clock_holds or (lambda: sim_now is None)
        self.should_stop = should_stop or (lambda: False)
        self.on_progress = on_progress
        self.plan: NDArray[np.int8] | None = None    # genes for slots plan_start..n_slots-1
        self.plan_dv_kms: NDArray[np.float64] | None = None
        self.plan_refined = False                    # plan_dv_kms is a refined plan's
        self.plan_feasible = False
        self.plan_start = 0
        self.commanded: dict[int, NDArray[np.float64]] = {}   # slot → ECI Δv sent (km/s)
        self.history: list[dict] = []                # one entry per GA run
        self.missed_slots = 0
        self.kept_slots = 0                          # slots flown on a kept plan (no GA)
        self._warned_budget = False
        self._warned_engine = False                  # the weak-engine WARN, once per goal
        self._pending: dict = {}                      # retarget(): applied at the next plan
        self._pending_lock = threading.Lock()
        #: (next slot, Δv used in km/s before it) from the last tank report (``measure_used``).
        self.measured: tuple[int, float] | None = None
        self._tank: dict[int, float] = {}             # next slot -> Δv used before it (km/s)
        self._known_upto: int | None = None           # the slot whose state is handled
        # Fails now, with one sentence, for an unknown or unavailable backend.
        PlanEvaluator(np.array([7000.0, 0.0, 0.0]), np.array([0.0, 7.6, 0.0]), goal,
                      self.ga_config, backend=config.backend)

    # ------------------------------------------------------------------ run-time changes
    def retarget(self, goal: Goal | None = None, ga_config: GAConfig | None = None,
                 config: CycleConfig | None = None, *, timeline: Timeline | None = None) -> None:
        """Take a new goal and/or settings from the next plan on (safe from another thread).

        A new goal makes the next slot plan afresh for it (full generations, no
        warm start from the old goal's plan): commands already sent are flown,
        the slots after them are replanned. The Δv budget and the slot grid stay.
        A goal replaces the rest of the timeline (it is then the one phase, due at
        the last slot); a ``timeline`` replaces the timeline (its phases already
        past are done).
        """
        if timeline is not None:
            timeline.check_slots(self.grid.n_slots)
        with self._pending_lock:
            for key, value in (('goal', goal), ('ga_config', ga_config), ('config', config),
                               ('timeline', timeline)):
                if value is not None:
                    self._pending[key] = value

    def _take_pending(self) -> bool:
        """Apply what ``retarget`` left; True if the goal changed."""
        with self._pending_lock:
            pending, self._pending = self._pending, {}
        if 'ga_config' in pending:
            self.ga_config = replace(pending['ga_config'], n_slots=self.grid.n_slots,
                                     slot_s=self.grid.slot_s,
                                     dv_budget_kms=self.ga_config.dv_budget_kms)
        if 'config' in pending:
            self.config = replace(pending['config'], backend=self.config.backend)
        goal, timeline = pending.get('goal'), pending.get('timeline')
        if goal is not None:                  # a goal replaces the rest of the timeline
            timeline = Timeline.single(goal, self.grid.n_slots)
        if timeline is None or timeline == self.timeline:
            return False
        self.timeline, self.goal = timeline, timeline.phases[-1].goal
        self.report_phases = self.report_phases or len(timeline.phases) > 1
        self._warned_budget = self._warned_engine = False
        return True

    def _evaluator(self, k: int, r_km, v_kms, cfg: GAConfig) -> PlanEvaluator:
        """The evaluator of a plan of slots k.. (``cfg``): the timeline's phases from k."""
        end, inner = self.timeline.plan_phases(k, self.grid.n_slots)
        return PlanEvaluator(r_km, v_kms, end, cfg, backend=self.config.backend, phases=inner)

    def phase_reports(self, k: int, r_km, v_kms) -> Iterator[Report]:
        """The results of the phases due at slot k (``k = n_slots``: the mission's end) from
        the measured state there: OK when met, ERROR with the numbers when missed (the
        mission goes on to the next phase)."""
        if not self.report_phases:
            return
        tol = self.ga_config.goal_tolerance
        for phase in self.timeline.due_at(k):
            res = phase_result(phase, r_km, v_kms, tol, self.ga_config.mu)
            self.phase_results.append(res)
            i = self.timeline.phases.index(phase) + 1
            text = (f'phase {i} ({phase.goal.name}@{k}) ' + (
                f'met: fitness {res["fitness"]:.4g} <= {tol:g}' if res['met'] else
                f'missed: fitness {res["fitness"]:.4g} > tolerance {tol:g} at slot {k}'
                + ('; going on to the next phase' if i < len(self.timeline.phases) else '')))
            yield Report(k, Level.OK if res['met'] else Level.ERROR, text, {
                'phase_index': i, 'phase_goal': phase.goal.name, 'phase_deadline_slot': k,
                'phase_fitness': res['fitness'], 'phase_met': res['met']})

    def measure_used(self, next_slot: int, dv_used_kms: float) -> None:
        """The Δv the tank has given before slot ``next_slot``, measured (thread-safe).

        The simulator reports the propellant left after each slot; as Δv (the start
        tank's capacity less the capacity left) it replaces the sum of the commands
        before ``next_slot`` in the budget, so refused burns, rejected commands and
        execution errors count as they were flown. ``measured`` is the newest report;
        each slot's planning takes the newest report before it (``used_before_kms``): a
        report that arrives while slot k is planned, of the burn at slot k itself, is not
        yet known there (the ROS and ROS-free hosts then plan from the same numbers).
        """
        used = float(dv_used_kms)
        if not math.isfinite(used):
            raise ValueError(f'a measured Δv used must be finite, not {used}')
        with self._pending_lock:
            self._tank[int(next_slot)] = used
            if self.measured is None or next_slot >= self.measured[0]:
                self.measured = (int(next_slot), used)

    def discard_command(self, k: int) -> None:
        """Forget slot k's command: it was never sent (the node was deactivated)."""
        self.commanded.pop(k, None)

    # ------------------------------------------------------------------ the cycle
    def handle_slot(self, k: int, r_km, v_kms) -> Iterator[Output]:
        """Outputs for the measured state at slot k, yielded as soon as each is ready. While
        it plans, the tank reports of slot k's own burn and later are not known yet."""
        if not 0 <= k < self.grid.n_slots:
            return
        self._known_upto = k
        try:
            yield from self._handle_slot(k, np.asarray(r_km, float), np.asarray(v_kms, float))
        finally:
            self._known_upto = None

    def _handle_slot(self, k: int, r_km, v_kms) -> Iterator[Output]:
        n = self.grid.n_slots
        retargeted = self._take_pending()
        yield from self.phase_reports(k, r_km, v_kms)
        self.goal = self.timeline.current(k).goal
        # No plan to warm-start from (or one for another goal): plan afresh.
        fresh = self.plan is None or not self.plan_feasible or retargeted
        if retargeted:
            yield Report(k, Level.OK, f'new goal {self.goal.name}: replanning the slots after '
                         f'slot {k} for it', {'goal': self.goal.name})
        missed = False
        if k not in self.commanded:
            if self.sim_now is not None and self.sim_now() > self.grid.time_s(k) + 1e-6:
                # Slot k is already past (free-running sim): it flew idle; plan from k+1.
                self.commanded[k] = np.zeros(3)
                self.missed_slots += 1
                missed = True
                yield Report(k, Level.WARN, f'slot {k} passed before a command was ready; '
                             'assuming idle and planning from the next slot',
                             {'missed_slots': self.missed_slots})
            elif self.ga_config.engine is not None:
                # A finite burn centred on slot k ignites before its state is measured:
                # the slot flies idle (a zero command, so lockstep goes on) and k+1 is planned.
                self.commanded[k] = np.zeros(3)
                yield Command(k, self.grid.time_s(k), np.zeros(3))
                yield Report(k, Level.OK, f'slot {k}: a burn there would ignite before its '
                             f'state was measured; flying it idle and planning from slot '
                             f'{k + 1}')
                fresh = True
            else:
                # First plan (or slot k's command was missed): plan k.. and command k now.
                planned = self.plan_from(k, r_km, v_kms, self.ga_config.generations,
                                         seeds=[] if fresh else self.tail(k))
                yield from self.send_command(k)        # first: the command is what is late
                yield from self._plan_outputs(k, planned)
                fresh = not self.plan_feasible
        if k + 1 >= n:
            return
        if fresh or self.config.replan:
            r1, v1 = self.predict(r_km, v_kms, self.commanded[k], k)
            if np.all(np.isfinite(r1)) and np.all(np.isfinite(v1)):
                kept = None if fresh else self.keep_plan(k + 1, r1, v1)
                if kept is not None:
                    yield from self.send_command(k + 1)
                    yield from kept
                    return
                gens = self.ga_config.generations if fresh else self.config.replan_generations
                planned = self.plan_from(k + 1, r1, v1, gens,
                                         seeds=[] if fresh else self.tail(k + 1))
                yield from self.send_command(k + 1)
                yield from self._plan_outputs(k + 1, planned, missed=missed)
                return
        yield from self.send_command(k + 1)

    def replan_now(self, t_s: float, r_km, v_kms) -> Iterator[Output]:
        """Replan from a state measured at ``t_s`` (any time): the slots not yet commanded.

        The state is carried to the first such slot with the onboard model and the
        commands already sent (they are flown as sent). Yields the plan and its
        report (not a command: the next slot's state sends that); nothing if no
        slot is left.
        """
        retargeted = self._take_pending()
        n = self.grid.n_slots
        # The first slot whose longest burn would still ignite after t_s.
        k0 = next((j for j in range(n)
                   if self.grid.time_s(j) - self.burn_lead_s() >= t_s - 1e-6), n)
        k = max(max(self.commanded, default=-1) + 1, k0)
        if k >= n:
            yield Report(-1, Level.WARN, 'no slot is left to plan')
            return
        self._known_upto = k0                 # the reports of slots flown before t_s
        try:
            yield from self._replan_from(k0, k, t_s, r_km, v_kms, retargeted)
        finally:
            self._known_upto = None

    def _replan_from(self, k0: int, k: int, t_s: float, r_km, v_kms, retargeted: bool
                     ) -> Iterator[Output]:
        """``replan_now``'s plan of slots k.. from the state at ``t_s`` (before slot k0)."""
        r, v, t = np.asarray(r_km, float), np.asarray(v_kms, float), float(t_s)
        for j in range(k0, k + 1):
            tj = self.grid.time_s(j)
            if tj > t:
                r, v = propagate_kepler(r, v, tj - t, self.ga_config.mu)
                t = tj
            if j < k:                      # slot j's command as flown, to slot j + 1
                r, v = self.predict(r, v, self.commanded.get(j, np.zeros(3)), j)
                t = self.grid.time_s(j + 1)
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(v))):
            yield Report(k, Level.ERROR, f'cannot predict the state at slot {k}')
            return
        planned = self.plan_from(k, r, v, self.ga_config.generations,
                                 seeds=[] if retargeted else self.tail(k))
        yield from self._plan_outputs(k, planned)

    # ------------------------------------------------------------------ steps
    def predict(self, r_km, v_kms, dv_kms, k: int | None = None
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """State one slot later after slot k's burn ``dv_kms`` from this state at its slot
        time (the onboard two-body model): an impulse, or with a finite engine the burn the
        truth flies (``flight.reference.predict_plan``) from the mass before slot k (None:
        the mass the commands so far leave)."""
        r, v, dv = np.asarray(r_km, float), np.asarray(v_kms, float), np.asarray(dv_kms, float)
        engine = self.ga_config.engine
        if engine is None or not np.any(dv):
            return propagate_kepler(r, v + dv, self.grid.slot_s, self.ga_config.mu)
        thrust_n, isp_s, _ = engine
        mass = self.mass_at_kg(max(self.commanded, default=-1) + 1 if k is None else k)
        rs, vs, _ = predict_plan(r, v, dv[None], mass_kg=mass, thrust_n=thrust_n,
                                 isp_s=isp_s, slot_s=self.grid.slot_s,
                                 steering=self.ga_config.steering, mu=self.ga_config.mu)
        return rs[1], vs[1]

    def keep_plan(self, k: int, r_km, v_kms) -> tuple[PlanOut, Report] | None:
        """Keep the current plan from slot k if it still meets the goal from this state.

        With ``replan_when='needed'`` the rest of the plan is flown once with the
        onboard model from the predicted state at slot k: if it stays feasible
        and within the goal tolerance (a refined plan: within
        ``orbit_planner.refine.uncorrected_burns.keep_tolerance``, halfway into the margin it
        was aimed with, so the rest is left for the errors to come), it is kept (its VNB
        impulses resolved at the new state) and no GA runs. Returns the kept plan
        from slot k (its Δv and the positions predicted from this state: what is
        flown now, for the latched plan topic) and its report, or None to replan.

        ``auto`` keeps plans for the fuel objective only. Its contract is "within
        the tolerance at the least Δv": a plan that still meets the tolerance is
        the cheapest one known, and a replan would spend ~0.3 s of CPU to find
        the same. The paper's objective is "as low as possible", so every new
        state is used to lower it (kept paper plans drift up to the tolerance).
        """
        tail = self.tail(k)
        when = self.config.replan_when
        if when == 'auto':
            when = 'needed' if self.ga_config.objective == 'fuel' else 'every_slot'
        if when != 'needed' or not tail:
            return None
        cfg = replace(self.ga_config, n_slots=self.grid.n_slots - k,
                      dv_budget_kms=self.dv_budget_kms(k), mass_kg=self.mass_at_kg(k))
        if self.plan_refined:
            return self._keep_refined(k, r_km, v_kms, cfg)
        ev = self._evaluator(k, r_km, v_kms, cfg)
        out = ev.evaluate(tail[0][None])
        fit = float(out.fitness[0])
        if not (out.feasible[0] and fit <= cfg.goal_tolerance):
            return None
        self.plan, self.plan_start = tail[0].copy(), k
        # One flight resolves the VNB impulses (the command needs them) and gives the
        # positions: the published plan costs nothing more than the command.
        positions, _, self.plan_dv_kms = ev.fly(tail[0])
        self.kept_slots += 1
        return (PlanOut(k, self.grid.time_s(k), self.grid.slot_s, self.plan_dv_kms.copy(),
                        positions[:-1]),
                Report(k, Level.OK, f'kept the plan for slot {k}: predicted fitness {fit:.4g}',
                       {'best_fitness': fit, 'feasible': True, 'kept': True,
                        'dv_kms': float(out.dv_kms[0]), 'kept_slots': self.kept_slots}))

    def _keep_refined(self, k: int, r_km, v_kms, cfg: GAConfig):
        """``keep_plan`` for a refined plan: its ECI burns from slot k flown from this state."""
        from orbit_planner.refine.search import check_refined_tail
        from orbit_planner.refine.uncorrected_burns import keep_tolerance
        dv = self.plan_dv_kms[k - self.plan_start:]
        ok, fit, total, positions = check_refined_tail(
            self._evaluator(k, r_km, v_kms, cfg), dv,
            keep_tolerance(cfg.goal_tolerance, self.config.refine_margin))
        if not ok:
            return None
        self.plan, self.plan_dv_kms = self.plan[k - self.plan_start:].copy(), dv.copy()
        self.plan_start, self.kept_slots = k, self.kept_slots + 1
        return (PlanOut(k, self.grid.time_s(k), self.grid.slot_s, dv.copy(), positions),
                Report(k, Level.OK, f'kept the refined plan for slot {k}: predicted fitness '
                       f'{fit:.4g}', {'best_fitness': fit, 'feasible': True, 'kept': True,
                                      'dv_kms': total, 'kept_slots': self.kept_slots}))

    def tail(self, k: int) -> list[NDArray[np.int8]]:
        """The current plan's genes from slot k on (the warm start), if any."""
        if self.plan is None or k < self.plan_start:
            return []
        tail = self.plan[k - self.plan_start:]
        return [tail] if tail.size == self.grid.n_slots - k else []

    def dv_budget_kms(self, k: int) -> float:
        """Δv the tank still holds for slots k..: the start budget less what was used before k.

        Used (``used_before_kms``): the last measurement (``measure_used``, before slot
        n ≤ k) plus the commands n..k-1, or without one every command before k. Impulsive
        burns add up in Δv (the rocket equation), so the commands add exactly; the
        measurement brings in what the truth consumed instead.
        """
        return max(self.ga_config.dv_budget_kms - self.used_before_kms(k), 0.0)

    def used_before_kms(self, k: int) -> float:
        """Δv the tank has given before slot k: the newest report before slot n ≤ k (and
        not after the slot whose state is being handled: its own burn's report is not known
        there), plus the commands n..k-1 (km/s)."""
        known = k if self._known_upto is None else min(k, self._known_upto)
        with self._pending_lock:
            first = max((n for n in self._tank if n <= known), default=None)
            used = 0.0 if first is None else self._tank[first]
        first = 0 if first is None else first
        return used + sum(float(np.linalg.norm(dv)) for j, dv in self.commanded.items()
                          if first <= j < k)

    def mass_at_kg(self, k: int) -> float | None:
        """The spacecraft's mass before slot k (kg): the start mass less the propellant of
        ``used_before_kms`` (the rocket equation); None without a finite engine."""
        if self.ga_config.engine is None:
            return None
        _, isp_s, m0 = self.ga_config.engine
        return m0 * math.exp(-self.used_before_kms(k) * 1000.0 / (isp_s * G0_MPS2))

    def burn_lead_s(self, k: int | None = None, dv_kms=None) -> float:
        """Seconds from ignition to the slot time of slot k's burn ``dv_kms`` (half its
        duration), or with no burn given, of the longest burn a plan may command (half a
        capped level's, or of a slot for a refined plan); 0 for impulses."""
        engine = self.ga_config.engine
        if engine is None:
            return 0.0
        thrust_n, isp_s, m0 = engine
        mass = m0 if k is None else self.mass_at_kg(k)
        if dv_kms is None:
            largest = float(np.max(self.ga_config.encoding.magnitudes_kms))
            if self.ga_config.refine != 'none':
                return 0.5 * self.grid.slot_s
        else:
            largest = float(np.linalg.norm(dv_kms))
        return 0.5 * float(burn_duration_s(mass, largest, isp_s, thrust_n))

    def plan_from(self, k: int, r_km, v_kms, generations: int, seeds) -> tuple:
        """Run the GA for slots k.. from the predicted state at slot k; keeps the result."""
        # A warm-started replan evolves once and stops its search at the first empty sample
        # of transfer moves: the plan it starts from was searched already.
        cfg = replace(self.ga_config, n_slots=self.grid.n_slots - k, generations=generations,
                      dv_budget_kms=self.dv_budget_kms(k), mass_kg=self.mass_at_kg(k),
                      refine_margin=self.config.refine_margin)
        if seeds:
            cfg = replace(cfg, restarts=1, transfer_tries=1)
        ev = self._evaluator(k, r_km, v_kms, cfg)
        primer = primer_plan(ev)                   # a weak engine's seed (search.primer)
        if primer is not None:
            seeds = [*seeds, primer]
        # A command must arrive before its burn ignites: half the longest burn before t_k.
        t_slot = self.grid.time_s(k) - self.burn_lead_s(k)
        wall_start = time.monotonic()
        wall_deadline = wall_start + self.config.plan_deadline_s
        margin = self.config.command_margin_s

        def should_stop() -> bool:
            if self.should_stop() or time.monotonic() > wall_deadline:
                return True
            if self.sim_now is None or self.clock_holds():
                return False
            now = self.sim_now()
            return now > t_slot - margin + 1e-6 and now > 0

        def progress(g: Generation) -> None:
            if self.on_progress is not None:
                self.on_progress(Report(k, Level.OK, f'planning slot {k}', {
                    'generation': g.generation, 'best_fitness': g.best_fitness,
                    'evaluations': g.evaluations, 'wall_s': time.monotonic() - wall_start}))

        key = None
        if self.plan_cache is not None:
            # The GA is deterministic for these inputs unless a stop cuts it short.
            key = (repr(self.timeline.plan_phases(k, self.grid.n_slots)), repr(cfg),
                   self.config.seed, self.config.backend, k,
                   np.asarray(r_km, float).tobytes(), np.asarray(v_kms, float).tobytes(),
                   tuple(np.asarray(x, np.int8).tobytes() for x in seeds))
        if key is not None and key in self.plan_cache:
            res = self.plan_cache[key]
        else:
            rng = np.random.default_rng([self.config.seed, k])
            res = run_ga(ev, rng, seeds=seeds, callback=progress, should_stop=should_stop)
            if key is not None and not res.stopped_early:
                self.plan_cache[key] = res
        self.plan, self.plan_start = res.plan.copy(), k
        self.plan_refined = res.dv_eci_kms is not None
        self.plan_dv_kms = res.dv_eci_kms.copy() if self.plan_refined else \
            ev.impulses_kms(res.plan[None])[0]
        self.plan_feasible = bool(res.feasible)
        self.history.append({'slot': k, 'fitness': res.fitness, 'feasible': res.feasible,
                             'dv_kms': res.dv_kms, 'dv_budget_kms': cfg.dv_budget_kms,
                             'generations': res.generations, 'evaluations': res.evaluations,
                             'wall_s': res.wall_s, 'stopped_early': res.stopped_early,
                             'logbook': [(g.generation, g.best_fitness) for g in res.logbook],
                             **_refine_values(res)})
        return res, ev

    def describe(self, planned: tuple) -> NDArray[np.float64]:
        """After the command is out: the plan's predicted positions and its Δv reference."""
        res, ev = planned
        self.history[-1]['dv_ref_kms'] = plan_report(ev, res.plan)['dv_ref_kms']
        if res.dv_eci_kms is not None:
            from orbit_planner.refine.search import check_refined_tail
            return check_refined_tail(ev, res.dv_eci_kms)[3]
        return ev.trajectory(res.plan)[0][:-1]

    def choose_command(self, k: int) -> Command:
        """Slot k's Δv from the current plan; zero (idle) if that plan is infeasible."""
        if self.plan is None or not self.plan_feasible or k < self.plan_start:
            dv = np.zeros(3)
        else:
            dv = np.array(self.plan_dv_kms[k - self.plan_start], dtype=float)
        self.commanded[k] = dv
        return Command(k, self.grid.time_s(k), dv)

    def send_command(self, k: int) -> Iterator[Output]:
        """Slot k's command (``choose_command``); never a burn whose ignition has passed on
        the sim clock (free-running: that slot flies idle, with a WARN)."""
        cmd = self.choose_command(k)
        if self.sim_now is not None and np.any(cmd.dv_kms):
            ignition = cmd.t_s - self.burn_lead_s(k, cmd.dv_kms)
            now = self.sim_now()
            if now > ignition + 1e-6:
                self.commanded[k] = np.zeros(3)
                yield Command(k, cmd.t_s, np.zeros(3))
                yield Report(k, Level.WARN, f'slot {k}: its burn would have ignited at t = '
                             f'{ignition:.1f} s, before now (t = {now:.1f} s); flying it idle',
                             {'late_burns': 1})
                return
        yield cmd

    def report(self, k: int, res: GAResult, *, missed: bool = False) -> Report:
        """The plan's diagnostics: ERROR infeasible, WARN stopped early or slot missed, else OK."""
        if not res.feasible:
            level, msg = Level.ERROR, (f'no feasible plan for slot {k}: flying idle and '
                                       'planning again at the next slot')
        elif res.stopped_early or missed:
            level = Level.WARN
            msg = (f'planned slot {k}: ' + ('stopped early after '
                   f'{res.generations} generations, using the best so far' if res.stopped_early
                   else 'a slot was missed before it'))
        else:
            level, msg = Level.OK, f'planned slot {k}'
        if res.feasible and res.refined is not None and res.refined.limited:
            level = max(level, Level.WARN)
            msg += f'; {res.refined.message}'
        curve = ','.join(f'{g.best_fitness:.6g}' for g in res.logbook)
        return Report(k, level, msg, {
            'generation': res.generations, 'best_fitness': res.fitness,
            'feasible': bool(res.feasible), 'evaluations': res.evaluations,
            'wall_s': res.wall_s, 'stopped_early': res.stopped_early,
            'missed_slots': self.missed_slots, 'fitness_by_generation': curve,
            **_refine_values(res)})

    def _plan_outputs(self, k: int, planned: tuple, *, missed: bool = False) -> Iterator[Output]:
        res, ev = planned
        r_pred = self.describe(planned)
        need, have = self.history[-1]['dv_ref_kms'], ev.config.dv_budget_kms
        if need > have and not self._warned_budget:
            self._warned_budget = True
            yield Report(k, Level.WARN, f'the propellant left gives {have * 1000:.0f} m/s, less '
                         f'than the textbook {need * 1000:.0f} m/s of goal {self.goal.name}',
                         {'dv_budget_mps': have * 1000, 'dv_ref_mps': need * 1000})
        r_pred, engine_reports = engine_outputs(self, k, ev, self.plan_dv_kms, need, r_pred)
        yield from engine_reports                  # finite burns (onboard.weak_engine)
        if res.feasible:
            yield PlanOut(k, self.grid.time_s(k), self.grid.slot_s, self.plan_dv_kms.copy(),
                          r_pred)
        yield self.report(k, res, missed=missed)


def _refine_values(res: GAResult) -> dict:
    """Diagnostics values of the plan's continuous refinement, if it had one."""
    from orbit_planner.refine.search import refine_values
    return refine_values(res.refined)
