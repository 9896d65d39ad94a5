"""``orbit_planner``: the onboard GA planner for one spacecraft, run in its namespace.

Subscribes to ``state`` (nav_msgs/Odometry, use_sim_time); publishes ``plan``
(trajectory_msgs/MultiDOFJointTrajectory), ``dv_command``
(geometry_msgs/Vector3Stamped) and progress on ``/diagnostics``.

Timing, per slot k at t_k (the simulator publishes the state at every slot
time, before the impulse):

* at the first slot state it sees, it plans the remaining slots from that
  state and commands slot k at once;
* at every slot state k it then commands slot k+1, one slot ahead: with
  ``replan`` it first predicts the state at t_{k+1} from the measured state and
  its own command for slot k (onboard two-body model) and replans slots
  k+1.. warm-started with the rest of the current plan.

The GA runs in a worker thread, so the node keeps serving its subscriptions,
parameters and shutdown. It is anytime: a plan stops early at
``plan_deadline_s`` of wall time, or once sim time passes the slot it is for
minus ``command_margin_s``, and the best plan so far is used.
"""
from __future__ import annotations

import math
import queue
import sys
import threading
import time
from dataclasses import replace

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.parameter import Parameter
from trajectory_msgs.msg import MultiDOFJointTrajectory

from orbit_planner.ga import DIRECTIONS, GAConfig, PlanEvaluator, plan_report, run_ga
from orbit_planner.goals import PRESETS, Goal, goal_from_name
from orbit_sim import conversions as conv
from orbit_sim.dynamics import propagate_kepler
from orbit_sim.mission import slot_index_at
from orbit_sim.node_main import GIL_SWITCH_INTERVAL_S, run_node
from orbit_sim.sim_node import COMMAND_QOS, STATE_QOS

_TARGETS = ('a_km', 'e', 'i_deg', 'raan_deg', 'argp_deg')


def goal_from_parameters(name: str, targets: dict[str, float], weights: dict[str, float]) -> Goal:
    """A preset by name, or ``custom`` from the target_* parameters (NaN = unused)."""
    if name != 'custom':
        return goal_from_name(name)
    used = {k: v for k, v in targets.items() if not math.isnan(v)}
    if not used:
        raise ValueError("goal 'custom' needs at least one target_* parameter "
                         f'({", ".join("target_" + k for k in _TARGETS)})')
    return Goal('custom', used, {k: weights[k] for k in used})


class PlannerNode(Node):
    """Plans and commands one spacecraft's 30 slots (parameters in ``__init__``)."""

    def __init__(self, **kwargs) -> None:
        kwargs.setdefault('parameter_overrides', [])
        if not any(p.name == 'use_sim_time' for p in kwargs['parameter_overrides']):
            kwargs['parameter_overrides'] = list(kwargs['parameter_overrides']) + [
                Parameter('use_sim_time', Parameter.Type.BOOL, True)]
        super().__init__('orbit_planner', **kwargs)
        p = self.declare_parameter
        ns = self.get_namespace().strip('/')
        self.craft = str(p('spacecraft', ns.split('/')[-1] if ns else '').value)
        if not self.craft:
            raise ValueError('orbit_planner needs a namespace (-r __ns:=/sat1) or the '
                             'spacecraft parameter')
        goal_name = str(p('goal', 'polar_circular').value)
        if goal_name != 'custom' and goal_name not in PRESETS:
            raise ValueError(f'unknown goal {goal_name!r}; expected custom or one of '
                             f'{", ".join(sorted(PRESETS))}')
        targets = {k: float(p(f'target_{k}', math.nan).value) for k in _TARGETS}
        weights = {k: float(p(f'weight_{k}', 1.0).value) for k in _TARGETS}
        self.goal = goal_from_parameters(goal_name, targets, weights)
        self.base_config = GAConfig(
            n_slots=int(p('n_slots', 30).value), slot_s=float(p('slot_s', 1200.0).value),
            dv_kms=float(p('dv_mps', 200.0).value) / 1000.0,
            pop_size=int(p('pop_size', 100).value),
            elite=int(p('elite', 20).value),
            generations=int(p('generations', 200).value),
            mutation_rate=float(p('mutation_rate', 0.02).value),
            polish_rounds=int(p('polish_rounds', 20).value),
            min_perigee_alt_km=float(p('min_perigee_alt_km', 200.0).value))
        self.replan = bool(p('replan', True).value)
        self.replan_generations = int(p('replan_generations', 40).value)
        self.mission_start_s = float(p('mission_start_s', 0.0).value)
        self.plan_deadline_s = float(p('plan_deadline_s', 10.0).value)
        self.command_margin_s = float(p('command_margin_s', 0.0).value)
        self.seed = int(p('seed', 0).value)
        self.backend = str(p('backend', 'auto').value)
        if self.replan_generations < 0 or not self.plan_deadline_s > 0:
            raise ValueError('replan_generations must be >= 0 and plan_deadline_s > 0')
        # Fails now, with one sentence, for an unknown or unavailable backend.
        PlanEvaluator(np.array([7000.0, 0.0, 0.0]), np.array([0.0, 7.6, 0.0]), self.goal,
                      self.base_config, backend=self.backend)

        self.plan_pub = self.create_publisher(MultiDOFJointTrajectory, 'plan', STATE_QOS)
        self.cmd_pub = self.create_publisher(Vector3Stamped, 'dv_command', COMMAND_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', STATE_QOS)
        self.create_subscription(Odometry, 'state', self._on_state, STATE_QOS)

        self._jobs: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        self._handled: set[int] = set()
        self.plan: np.ndarray | None = None       # genes for slots plan_start..n_slots-1
        self.plan_start = 0
        self.commanded: dict[int, int] = {}       # slot → gene sent
        self.history: list[dict] = []             # one entry per GA run (for demo and tests)
        self.busy = False
        self.ready = False                        # kernels warmed up
        self._last_progress = 0.0
        self._worker = threading.Thread(target=self._work, name=f'ga-{self.craft}', daemon=True)
        self._worker.start()
        self.get_logger().info(f'planning {self.craft} for goal {self.goal.name}, replan '
                               f'{"on" if self.replan else "off"}')

    # ------------------------------------------------------------------ input
    def _on_state(self, msg: Odometry) -> None:
        try:
            r, v, t = conv.odometry_to_state(msg)
        except ValueError as exc:
            self.get_logger().error(f'ignored state: {exc}.')
            return
        if not conv.finite(r, v, [t]):
            self.get_logger().error('ignored a non-finite state.')
            return
        k = slot_index_at(t, self.mission_start_s, self.base_config.slot_s)
        if k is None or not 0 <= k < self.base_config.n_slots or k in self._handled:
            return
        self._handled.add(k)
        self._jobs.put((k, r, v))

    def slot_time(self, k: int) -> float:
        return self.mission_start_s + k * self.base_config.slot_s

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

    def _work(self) -> None:
        try:
            self._warm_up()
        except Exception as exc:  # the GA still runs; only the first call is slower
            self.get_logger().warning(f'GA warm-up failed: {exc!r}')
        self.ready = True
        while not self._stop.is_set():
            try:
                k, r, v = self._jobs.get(timeout=0.1)
            except queue.Empty:
                continue
            while True:                        # behind (real time)? take the newest slot
                try:
                    k, r, v = self._jobs.get_nowait()
                except queue.Empty:
                    break
            try:
                self.busy = True
                self._handle_slot(k, r, v)
            except Exception as exc:  # keep the node alive; say what happened
                self.get_logger().error(f'planning for slot {k} failed: {exc!r}')
            finally:
                self.busy = False

    def _sim_now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _handle_slot(self, k: int, r_km, v_kms) -> None:
        n = self.base_config.n_slots
        first = self.plan is None
        if k not in self.commanded:
            if self._sim_now() > self.slot_time(k) + 1e-6:
                # Slot k is already past (free-running sim): it flew idle; plan from k+1.
                self.commanded[k] = 0
                self.get_logger().warning(f'slot {k} passed before a command was ready; '
                                          'assuming idle and planning from the next slot')
            else:
                # First plan (or slot k's command was missed): plan k.. and command k now.
                self._run_plan(k, r_km, v_kms, self.base_config.generations,
                               seeds=self._tail(k))
                self._send_command(k)
                first = False
        if k + 1 >= n:
            return
        if first or self.replan:
            # Predict slot k+1 from the measured state and our command k (onboard two-body).
            dv = self._gene_dv(self.commanded[k])
            r1, v1 = propagate_kepler(np.asarray(r_km), np.asarray(v_kms) + dv,
                                      self.base_config.slot_s, self.base_config.mu)
            if conv.finite(r1, v1):
                gens = self.base_config.generations if first else self.replan_generations
                self._run_plan(k + 1, r1, v1, gens, seeds=[] if first else self._tail(k + 1))
        self._send_command(k + 1)

    def _tail(self, k: int) -> list[np.ndarray]:
        """The current plan's genes from slot k on (the warm start), if any."""
        if self.plan is None or k < self.plan_start:
            return []
        tail = self.plan[k - self.plan_start:]
        return [tail] if tail.size == self.base_config.n_slots - k else []

    def _gene_dv(self, gene: int) -> np.ndarray:
        return DIRECTIONS[gene] * self.base_config.dv_kms

    def _run_plan(self, k: int, r_km, v_kms, generations: int, seeds) -> None:
        cfg = replace(self.base_config, n_slots=self.base_config.n_slots - k,
                      generations=generations)
        ev = PlanEvaluator(r_km, v_kms, self.goal, cfg, backend=self.backend)
        t_slot = self.slot_time(k)
        wall_start = time.monotonic()
        wall_deadline = wall_start + self.plan_deadline_s

        def should_stop() -> bool:
            if self._stop.is_set() or time.monotonic() > wall_deadline:
                return True
            now = self._sim_now()
            return now > t_slot - self.command_margin_s + 1e-6 and now > 0

        def progress(g) -> None:
            if time.monotonic() - self._last_progress > 0.5:
                self._last_progress = time.monotonic()
                self._publish_diag(k, 'planning', generation=g.generation,
                                   best_fitness=g.best_fitness, evaluations=g.evaluations,
                                   wall_s=time.monotonic() - wall_start)

        rng = np.random.default_rng([self.seed, k])
        res = run_ga(ev, rng, seeds=seeds, callback=progress, should_stop=should_stop)
        rep = plan_report(ev, res.plan)
        self.plan, self.plan_start = res.plan.copy(), k
        self.history.append({'slot': k, 'fitness': res.fitness, 'generations': res.generations,
                             'evaluations': res.evaluations, 'wall_s': res.wall_s,
                             'stopped_early': res.stopped_early,
                             'dv_bound_kms': rep['dv_bound_kms'],
                             'logbook': [(g.generation, g.best_fitness) for g in res.logbook]})
        r_pred, _ = ev.trajectory(res.plan)
        self.plan_pub.publish(conv.plan_to_msg(self.craft, t_slot, cfg.slot_s,
                                               ev.impulses_kms(res.plan[None])[0], r_pred[:-1]))
        curve = ','.join(f'{g.best_fitness:.6g}' for g in res.logbook)
        self._publish_diag(k, 'planned', generation=res.generations, best_fitness=res.fitness,
                           evaluations=res.evaluations, wall_s=res.wall_s,
                           stopped_early=res.stopped_early, fitness_by_generation=curve)
        if res.stopped_early:
            self.get_logger().warning(f'plan for slot {k} stopped early after '
                                      f'{res.generations} generations; using the best so far')

    def _send_command(self, k: int) -> None:
        gene = int(self.plan[k - self.plan_start])
        self.commanded[k] = gene
        self.cmd_pub.publish(conv.dv_to_command(self._gene_dv(gene), self.slot_time(k)))

    def _publish_diag(self, k: int, state: str, **values) -> None:
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        st = DiagnosticStatus(name=f'orbit_planner: {self.craft}', hardware_id=self.craft,
                              level=DiagnosticStatus.OK, message=f'{state} slot {k}')
        st.values = [KeyValue(key='slot_index', value=str(k)), KeyValue(key='goal',
                                                                       value=self.goal.name)]
        st.values += [KeyValue(key=key, value=f'{val:.6g}' if isinstance(val, float) else str(val))
                      for key, val in values.items()]
        arr.status.append(st)
        self.diag_pub.publish(arr)

    def destroy_node(self) -> None:
        self._stop.set()
        self._worker.join(timeout=5.0)
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)   # see orbit_sim.node_main
    return run_node('orbit_planner', PlannerNode, args)


if __name__ == '__main__':
    sys.exit(main())
