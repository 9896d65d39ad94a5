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

import threading
from dataclasses import replace
from typing import Callable, Iterator

import numpy as np
from numpy.typing import NDArray

from orbit_planner.flight.reference import predict_plan
from orbit_planner.onboard.keep import keep_plan
from orbit_planner.onboard.planning import plan_slots
from orbit_planner.onboard.reports import phase_reports, plan_outputs, slot_report
from orbit_planner.onboard.calibration import EngineCalibration
from orbit_planner.onboard.tank import Tank
from orbit_planner.search.evaluator import PlanEvaluator
from orbit_planner.search.ga import GAResult
from orbit_planner.types import (Command, CycleConfig, GAConfig, Level, Output, PlanOut,
                                 Report, SlotGrid)
from orbit_sim.goals import Goal
from orbit_planner.onboard.timeline import Timeline
from orbit_sim.dynamics import propagate_kepler
from orbit_sim.spacecraft import burn_duration_s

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
        #: The tank reports and the commands sent (``orbit_planner.onboard.tank``).
        self.tank = Tank(self.commanded)
        #: The covariance of the state being handled (a navigation estimate's), or None.
        self.nav_cov: NDArray[np.float64] | None = None
        #: The engine's thrust scale as the navigation estimates it (``calibrate``).
        self.calibration = EngineCalibration(self.ga_config)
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
            self.ga_config = self.calibration.renominal(self.ga_config)  # the scale stays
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
        """The phases due at slot k (``orbit_planner.onboard.reports.phase_reports``)."""
        return phase_reports(self, k, r_km, v_kms)

    def measure_used(self, next_slot: int, dv_used_kms: float) -> None:
        """The Δv the tank has given before slot ``next_slot``, measured (thread-safe;
        ``orbit_planner.onboard.tank``)."""
        self.tank.report(next_slot, dv_used_kms)

    @property
    def measured(self) -> tuple[int, float] | None:
        """The newest tank report: (next slot, Δv used before it in km/s)."""
        return self.tank.measured

    def discard_command(self, k: int) -> None:
        """Forget slot k's command: it was never sent (the node was deactivated)."""
        self.commanded.pop(k, None)

    # ------------------------------------------------------------------ the cycle
    def handle_slot(self, k: int, r_km, v_kms, cov=None) -> Iterator[Output]:
        """Outputs for the measured state at slot k, yielded as soon as each is ready. While
        it plans, the tank reports of slot k's own burn and later are not known yet. ``cov``
        ``(6, 6)`` (km², km²/s²): the state's covariance when it is a navigation estimate; a
        plan is then kept only if it meets the goal within that uncertainty
        (``orbit_planner.onboard.keep``)."""
        if not 0 <= k < self.grid.n_slots:
            return
        self.nav_cov = None if cov is None else np.asarray(cov, dtype=np.float64)
        self.tank.known_upto = k
        try:
            yield from self._handle_slot(k, np.asarray(r_km, float), np.asarray(v_kms, float))
        finally:
            self.tank.known_upto = None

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
        self.tank.known_upto = k0                 # the reports of slots flown before t_s
        try:
            yield from self._replan_from(k0, k, t_s, r_km, v_kms, retargeted)
        finally:
            self.tank.known_upto = None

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
        """Keep the current plan from slot k if it still meets the goal from this state
        (``orbit_planner.onboard.keep``): the kept plan and its report, or None to replan."""
        return keep_plan(self, k, r_km, v_kms)


    def tail(self, k: int) -> list[NDArray[np.int8]]:
        """The current plan's genes from slot k on (the warm start), if any."""
        if self.plan is None or k < self.plan_start:
            return []
        tail = self.plan[k - self.plan_start:]
        return [tail] if tail.size == self.grid.n_slots - k else []

    def dv_budget_kms(self, k: int) -> float:
        """Δv the tank still holds for slots k.. (``Tank.budget_kms``)."""
        return self.tank.budget_kms(self.ga_config.dv_budget_kms, k)


    def mass_at_kg(self, k: int) -> float | None:
        """The spacecraft's mass before slot k (kg; ``Tank.mass_kg``), None for impulses."""
        return self.tank.mass_kg(self.ga_config.engine, k)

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
        """Run the GA for slots k.. from the predicted state at slot k; keeps the result
        (``orbit_planner.onboard.planning``). Returns (the GA's result, its evaluator)."""
        return plan_slots(self, k, r_km, v_kms, generations, seeds)


    def choose_command(self, k: int) -> Command:
        """Slot k's Δv from the current plan; zero (idle) if that plan is infeasible."""
        if self.plan is None or not self.plan_feasible or k < self.plan_start:
            dv = np.zeros(3)
        else:
            dv = np.array(self.plan_dv_kms[k - self.plan_start], dtype=float)
        self.commanded[k] = dv
        return Command(k, self.grid.time_s(k), dv)

    @property
    def thrust_scale(self) -> float:
        return self.calibration.scale

    def calibrate(self, thrust_scale: float) -> None:
        """Plan and command from now on with the engine's estimated thrust scale
        (``orbit_planner.onboard.calibration``); ValueError, one sentence, outside (0.1, 10)."""
        self.ga_config = self.calibration.calibrated(self.ga_config, thrust_scale)

    def send_command(self, k: int) -> Iterator[Output]:
        """Slot k's command (``choose_command``); never a burn whose ignition has passed on
        the sim clock (free-running: that slot flies idle, with a WARN). The message asks
        for the planned Δv over the calibrated thrust scale."""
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
        yield self.calibration.command(cmd)

    def report(self, k: int, res: GAResult, *, missed: bool = False) -> Report:
        """The plan's diagnostics (``orbit_planner.onboard.reports.slot_report``)."""
        return slot_report(self, k, res, missed=missed)

    def _plan_outputs(self, k: int, planned: tuple, *, missed: bool = False) -> Iterator[Output]:
        return plan_outputs(self, k, planned, missed=missed)
