"""The planner node's worker and its jobs, free of ROS: slots, ~/replan, the fleet's plane.

``SlotJobs`` is a mixin that ``orbit_planner.ros.planner_node.PlannerNode``
inherits: the executor side routes each slot state to a queue (``_route``), and
one worker thread takes the jobs (``_work``): it flies slots through the
``OnboardCycle`` (``_fly_slot``), answers ``~/replan`` (``_replan``) and, for a
constellation, waits for the fleet's agreement before the first slot
(``_fleet_goal``). It imports no rclpy; what it needs of its host:

* ``craft``, ``grid`` (``SlotGrid``), ``cycle`` (``OnboardCycle``), ``goal``,
  ``base_config``, ``backend``, ``propulsion``, ``mission`` (``lockstep``,
  ``spacecraft``), ``fleet`` (``negotiate``/``start``, or None), ``constellation``;
* ``active`` with ``_active_lock``, ``_goal_lock``, ``_stop`` (Event), ``_jobs``
  (Queue), ``_handled`` (set), ``_latest_state``, ``ready``, ``busy``;
* ``_publish(output)``, ``retarget(goal)``, ``get_logger()`` (``warning``, ``error``)
  and ``_wake`` (``trigger()``: the executor resumes ``~/replan``'s answer).
"""
from __future__ import annotations

import queue
import threading
from dataclasses import replace

import numpy as np

from orbit_planner.autonomy import Command, Level, Report
from orbit_planner.evaluator import PlanEvaluator
from orbit_planner.fleet import UNASSIGNED
from orbit_planner.planner_core import replan_answer
from orbit_sim.mission import slot_index_at

__all__ = ['SlotJobs']


class SlotJobs:
    """The worker side of the planner node (see the module docstring for its host)."""

    # ------------------------------------------------------------------ views for callers
    @property
    def history(self) -> list[dict]:
        return self.cycle.history if self.cycle else []

    @property
    def commanded(self) -> dict:
        return self.cycle.commanded if self.cycle else {}

    @property
    def plan(self):
        return self.cycle.plan if self.cycle else None

    def _route(self, r, v, t) -> None:
        """A measured state (executor side): kept for ~/replan; its slot queued once, if active."""
        self._latest_state = (r, v, t)
        k = slot_index_at(t, self.grid.start_time_s, self.grid.slot_s)
        if k == self.grid.n_slots and self.cycle.report_phases and k not in self._handled:
            self._handled.add(k)             # the mission's end: the phases due there
            self._jobs.put(('final', k, r, v))
            return
        if k is None or not 0 <= k < self.grid.n_slots or k in self._handled:
            return
        if not self.active:
            return           # autonomy off: the slot is not handled (it may be, once active)
        self._handled.add(k)
        if self.fleet is not None:        # negotiate now, while the GA kernels warm up
            self.fleet.start(r, v, self.propulsion.dv_capacity_kms(), self._fleet_expected(),
                             time_s=self._time_left_s(t))
        self._jobs.put(('slot', k, r, v))

    def slot_time(self, k: int) -> float:
        return self.grid.time_s(k)

    # ------------------------------------------------------------------ ~/replan (worker side)
    def _replan(self, done: threading.Event, result: dict) -> None:
        """In the worker: ~/replan's plan from the latest state (no command is sent)."""
        r, v, t = self._latest_state
        n_before = len(self.cycle.history)
        try:
            for out in self.cycle.replan_now(t, r, v):
                if not self.active:
                    break
                self._publish(out)
        finally:
            result['success'], result['message'] = replan_answer(
                self.cycle.history, n_before, self.grid.n_slots, t)
            done.set()
            self._wake.trigger()          # the executor resumes ~/replan's coroutine

    # ------------------------------------------------------------------ worker
    def _warm_up(self) -> None:
        """Load or compile the GA kernels now, so the first slot is not late."""
        r, v = np.array([7000.0, 0.0, 0.0]), np.array([0.0, 7.6, 0.0])
        ev = PlanEvaluator(r, v, self.goal, replace(self.base_config, n_slots=2),
                           backend=self.backend)
        ev.evaluate(np.zeros((2, 2), dtype=np.int8))
        plan, start = np.zeros(2, dtype=np.int8), np.zeros(1, dtype=np.int64)
        rr, vv, ok = ev.prefix_states(plan)
        ev.evaluate_from(plan[None], start, rr[start], vv[start], ok[start])

    def _next_job(self):
        """The next job. Of several queued slot states only the newest when the simulator runs
        in real time (the older slots are past: planning for them would only make the next
        command late). In lockstep every slot state is handled in order, as the ROS-free loop
        does: a simulator that flew slot k on the command sent one slot ahead has already
        queued slot k+1's state while slot k's is still waiting, and skipping k would plan
        k+1 from another start than the ROS-free loop (the two-hosts test caught it)."""
        job = self._jobs.get(timeout=0.1)
        if self.mission is not None and self.mission.lockstep:
            return job
        while job[0] == 'slot':
            try:
                nxt = self._jobs.get_nowait()
            except queue.Empty:
                break
            if nxt[0] != 'slot':
                self._jobs.put(nxt)            # a replan request: after this slot
                break
            job = nxt
        return job

    def _work(self) -> None:
        try:
            self._warm_up()
        except Exception as exc:  # the GA still runs; only the first call is slower
            self.get_logger().warning(f'GA warm-up failed: {exc!r}')
        self.ready = True
        while not self._stop.is_set():
            try:
                job = self._next_job()
            except queue.Empty:
                continue
            try:
                self.busy = True
                if job[0] == 'replan':
                    self._replan(*job[1:])
                elif job[0] == 'final':
                    for out in self.cycle.phase_reports(*job[1:]):
                        self._publish(out)
                else:
                    self._fly_slot(*job[1:])
            except Exception as exc:  # keep the node alive; say what happened
                self.get_logger().error(f'planning ({job[0]}) failed: {exc!r}')
            finally:
                self.busy = False

    def _time_left_s(self, t_s: float) -> float:
        """Sim seconds from ``t_s`` to the mission's end (the phased targets' epoch)."""
        return self.grid.time_s(self.grid.n_slots) - float(t_s)

    def _fleet_expected(self) -> tuple[str, ...]:
        return self.mission.spacecraft if self.mission is not None else ()

    def _fleet_goal(self, k: int, r, v) -> bool:
        """Constellation: wait for the agreement, then plan for the agreed target.

        False (the slot flies idle: zero commands, so a lockstep simulator does not wait)
        while the spacecraft has no target (plane, or plane and slot).
        """
        # Waits only until the agreement (the executor joined at the first slot state).
        ag = self.fleet.negotiate(r, v, self.propulsion.dv_capacity_kms(),
                                  self._fleet_expected(),
                                  time_s=self._time_left_s(self.grid.time_s(k)),
                                  should_stop=lambda: self._stop.is_set() or not self.active)
        if ag is None and not self._stop.is_set() and self.active:
            self._publish(Report(k, Level.ERROR, 'the fleet did not agree within 60 s; '
                                 'flying idle and waiting for it again at the next slot'))
        elif ag is not None:
            self._adopt(ag)
        if ag is None or ag.target_of(self.craft) == UNASSIGNED:
            self._fly_idle(k)
            return False
        return True

    def _adopt(self, ag) -> None:
        """Once: plan for the agreed target (ordered with parameter sets by the goal lock)."""
        with self._goal_lock:
            if self._fleet_target is not None:
                return
            self._fleet_target = ag.target_of(self.craft)
            if self._fleet_target != UNASSIGNED:
                self.retarget(self.constellation.goal_of_target(self._fleet_target))

    def _fly_idle(self, k: int) -> None:
        """Zero commands for slots k and k+1 (a lockstep simulator does not wait for them);
        none while inactive (autonomy off sends nothing; the slot is handled again later)."""
        with self._active_lock:
            if not self.active:
                self._handled.discard(k)
                return
            for j in (k, k + 1):
                if j < self.grid.n_slots and j not in self.cycle.commanded:
                    self.cycle.commanded[j] = np.zeros(3)
                    self._publish(Command(j, self.grid.time_s(j), np.zeros(3)))

    def _fly_slot(self, k: int, r, v) -> None:
        """The cycle's outputs for slot k; stops (sending nothing more) once deactivated."""
        if self.fleet is not None and not self._fleet_goal(k, r, v):
            return
        outputs = self.cycle.handle_slot(k, r, v)
        for out in outputs:
            with self._active_lock:
                if not self.active:
                    if isinstance(out, Command):
                        self.cycle.discard_command(out.slot)
                    outputs.close()
                    self._handled.discard(k)   # handled again if activated at this slot
                    return
                self._publish(out)
