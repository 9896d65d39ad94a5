"""The planner node's worker, free of ROS: one thread per configuration, and its jobs.

``PlannerWorker`` is what ``orbit_planner.ros.planner_node.PlannerNode`` runs its
``OnboardCycle`` in. The executor side routes each slot state to the worker's queue
(``route``); one thread takes the jobs: it flies slots through the cycle, answers
``~/replan`` (``replan``: a coroutine the executor awaits meanwhile) and, for a
constellation, waits for the fleet's agreement before the first slot (through its host).
The thread is handed its own queue and stop event when it starts, so a worker left
running past a teardown (a GA run or a warm-up that does not stop at once) reads only
its own, stopped, configuration: it can never take a new configuration's jobs or drive
its cycle. ``shutdown`` says whether the thread ended.

What the worker needs of its host is ``WorkerHost``: whether autonomy is on (and the
lock that orders that with a publication), where outputs go, a logger, the kernels'
warm-up and, with a fleet, the agreement. No rclpy here.
"""
from __future__ import annotations

import queue
import threading
import time
import types
from typing import Any, Callable, Protocol

import numpy as np

from orbit_planner.onboard.cycle import OnboardCycle
from orbit_planner.types import Command, SlotGrid
from orbit_planner.node.decisions import replan_answer
from orbit_sim.mission import slot_index_at

__all__ = ['WorkerHost', 'PlannerWorker']


@types.coroutine
def _next_wake():
    """Give the executor back until it wakes again (a timer, a message, the host's guard)."""
    yield


class WorkerHost(Protocol):
    """What a ``PlannerWorker`` asks of the node that hosts it."""

    active: bool                      # autonomy on (lifecycle active)
    active_lock: threading.Lock       # held while a publication checks ``active``

    def publish(self, out: Any) -> None:
        """Send a ``Command``, ``PlanOut`` or ``Report``."""

    def log_warning(self, text: str) -> None: ...

    def log_error(self, text: str) -> None: ...

    def warm_up(self) -> None:
        """Load or compile the GA kernels (the first slot is then not late)."""

    def fleet_goal(self, k: int, r, v, stopped: Callable[[], bool]) -> bool:
        """With a fleet: wait for the agreement and plan for its target; False when slot k
        must fly idle (no agreement, or no target). True without a fleet."""

    def replan_done(self) -> None:
        """A ``~/replan`` has its answer (the executor resumes the service's coroutine)."""


class PlannerWorker:
    """One configuration's worker thread over the cycle its host attaches (the module)."""

    def __init__(self, host: WorkerHost, name: str) -> None:
        self.host = host
        self.jobs: queue.Queue = queue.Queue()
        self.stop = threading.Event()
        self.handled: set[int] = set()       # slot states already queued
        self.cycle: OnboardCycle | None = None
        self.grid: SlotGrid | None = None
        self.lockstep: Callable[[], bool] = lambda: False
        self.ready = False                   # kernels warmed up
        self.busy = False
        self._thread = threading.Thread(target=self._run, args=(self.jobs, self.stop),
                                        name=name, daemon=True)

    # ------------------------------------------------------------------ host side
    def start(self) -> None:
        self._thread.start()

    def attach(self, cycle: OnboardCycle, grid: SlotGrid, lockstep: Callable[[], bool]) -> None:
        """The cycle to fly, once the slot grid is known."""
        self.cycle, self.grid, self.lockstep = cycle, grid, lockstep

    def shutdown(self, timeout_s: float = 5.0) -> bool:
        """Stop the thread: True if it ended within ``timeout_s``; False if it is still in a
        job (it then ends at that job's end and takes no other)."""
        self.stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=timeout_s)
        return not self._thread.is_alive()

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def route(self, r, v, t: float, *, active: bool, extras: tuple = (None, None)
              ) -> int | None:
        """A measured state (executor side): its slot k queued once, if ``active``; the
        mission's end (k = n_slots) queued for the phases due there. ``extras``: the state's
        covariance and the engine's thrust scale when it is a navigation estimate. Returns
        the slot queued (to start the fleet's negotiation with), or None."""
        grid, cycle = self.grid, self.cycle
        k = slot_index_at(t, grid.start_time_s, grid.slot_s)
        if k == grid.n_slots and cycle.report_phases and k not in self.handled:
            self.handled.add(k)
            self.jobs.put(('final', k, r, v))
            return None
        if k is None or not 0 <= k < grid.n_slots or k in self.handled or not active:
            return None      # autonomy off: the slot is not handled (it may be, once active)
        self.handled.add(k)
        self.jobs.put(('slot', k, r, v, *extras))
        return k

    def request_replan(self, state: tuple, done: threading.Event, result: dict) -> None:
        """``~/replan`` from ``state`` = (r, v, t): answered in ``result`` when ``done``."""
        self.jobs.put(('replan', state, done, result))

    async def replan(self, state: tuple, timeout_s: float) -> tuple[bool, str]:
        """``~/replan`` from ``state``, awaited: (success, message) once the thread has
        answered; (False, why) after ``timeout_s`` wall seconds or a stop. It gives the
        executor back at every wake-up (the host's ``replan_done`` wakes it at the answer),
        so the executor serves its other callbacks while the thread plans."""
        done, result = threading.Event(), {}
        self.request_replan(state, done, result)
        deadline = time.monotonic() + timeout_s
        while not done.is_set():
            if time.monotonic() > deadline or self.stop.is_set():
                return False, 'the replan did not finish in time'
            await _next_wake()
        return bool(result.get('success')), result.get('message', '')

    # ------------------------------------------------------------------ the thread
    def _run(self, jobs: queue.Queue, stop: threading.Event) -> None:
        try:
            self.host.warm_up()
        except Exception as exc:  # the GA still runs; only the first call is slower
            self.host.log_warning(f'GA warm-up failed: {exc!r}')
        self.ready = True
        while not stop.is_set():
            try:
                job = self._next_job(jobs)
            except queue.Empty:
                continue
            if stop.is_set():
                break
            try:
                self.busy = True
                self._do(job, stop)
            except Exception as exc:  # keep the node alive; say what happened
                self.host.log_error(f'planning ({job[0]}) failed: {exc!r}')
            finally:
                self.busy = False

    def _do(self, job: tuple, stop: threading.Event) -> None:
        if job[0] == 'replan':
            self._replan(*job[1:])
        elif job[0] == 'final':
            for out in self.cycle.phase_reports(*job[1:]):
                self.host.publish(out)
        else:
            self._fly_slot(*job[1:], stop=stop)

    def _next_job(self, jobs: queue.Queue):
        """The next job. Of several queued slot states only the newest when the simulator runs
        in real time (the older slots are past: planning for them would only make the next
        command late). In lockstep every slot state is handled in order, as the ROS-free loop
        does: a simulator that flew slot k on the command sent one slot ahead has already
        queued slot k+1's state while slot k's is still waiting, and skipping k would plan
        k+1 from another start than the ROS-free loop (the two-hosts test caught it)."""
        job = jobs.get(timeout=0.1)
        if self.lockstep():
            return job
        while job[0] == 'slot':
            try:
                nxt = jobs.get_nowait()
            except queue.Empty:
                break
            if nxt[0] != 'slot':
                jobs.put(nxt)            # a replan request: after this slot
                break
            job = nxt
        return job

    def _replan(self, state: tuple, done: threading.Event, result: dict) -> None:
        """~/replan's plan from ``state`` (no command is sent)."""
        r, v, t = state
        cycle = self.cycle
        n_before = len(cycle.history)
        try:
            for out in cycle.replan_now(t, r, v):
                if not self.host.active:
                    break
                self.host.publish(out)
        finally:
            result['success'], result['message'] = replan_answer(
                cycle.history, n_before, self.grid.n_slots, t)
            done.set()
            self.host.replan_done()

    def _fly_slot(self, k: int, r, v, cov=None, scale=None, *,
                  stop: threading.Event) -> None:
        """The cycle's outputs for slot k (from a state of covariance ``cov``, the engine at
        thrust ``scale`` when given); stops (sending nothing more) once deactivated."""
        if not self.host.fleet_goal(k, r, v, lambda: stop.is_set() or not self.host.active):
            self._fly_idle(k)
            return
        cycle = self.cycle
        if scale is not None:
            cycle.calibrate(scale)
        outputs = cycle.handle_slot(k, r, v, cov)
        for out in outputs:
            with self.host.active_lock:
                if stop.is_set() or not self.host.active:
                    if isinstance(out, Command):
                        cycle.discard_command(out.slot)
                    outputs.close()
                    self.handled.discard(k)   # handled again if activated at this slot
                    return
                self.host.publish(out)

    def _fly_idle(self, k: int) -> None:
        """Zero commands for slots k and k+1 (a lockstep simulator does not wait for them);
        none while inactive (autonomy off sends nothing; the slot is handled again later)."""
        with self.host.active_lock:
            if not self.host.active:
                self.handled.discard(k)
                return
            for j in (k, k + 1):
                if j < self.grid.n_slots and j not in self.cycle.commanded:
                    self.cycle.commanded[j] = np.zeros(3)
                    self.host.publish(Command(j, self.grid.time_s(j), np.zeros(3)))
