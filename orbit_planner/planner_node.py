"""``orbit_planner``: the onboard GA planner for one spacecraft, run in its namespace.

A thin adapter over ``orbit_planner.autonomy.OnboardCycle`` (the cycle itself:
predict, replan, command one slot ahead, skip stale slots, never command an
infeasible plan). This node declares the parameters, learns the slot grid
from the simulator's latched ``/mission``, converts messages, runs the cycle
in a worker thread (so the node keeps serving its subscriptions, parameters
and shutdown) and publishes what the cycle returns: ``dv_command``
(geometry_msgs/Vector3Stamped), ``plan`` (trajectory_msgs/MultiDOFJointTrajectory)
and ``/diagnostics``.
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
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from trajectory_msgs.msg import MultiDOFJointTrajectory

from orbit_planner.autonomy import (Command, CycleConfig, Level, OnboardCycle, PlanOut, Report,
                                    SlotGrid)
from orbit_planner.fleet import UNASSIGNED
from orbit_planner.fleet_link import FleetLink, constellation_from_parameters
from orbit_planner.ga import GAConfig, PlanEvaluator
from orbit_planner.goals import PRESETS, Goal, dv_reference_kms, goal_from_name
from orbit_planner.profiles import describe, ga_config, parse_levels_mps
from orbit_sim import conversions as conv
from orbit_sim import interface as iface
from orbit_sim.mission import slot_index_at
from orbit_sim.node_main import GIL_SWITCH_INTERVAL_S, run_node
from orbit_sim.scenario import DEFAULT_SPACECRAFT
from orbit_sim.spacecraft import DEFAULT_PROPULSION, Propulsion

_TARGETS = ('a_km', 'e', 'i_deg', 'raan_deg', 'argp_deg')
_LEVELS = {Level.OK: DiagnosticStatus.OK, Level.WARN: DiagnosticStatus.WARN,
           Level.ERROR: DiagnosticStatus.ERROR}
#: The grid used when neither /mission nor a parameter gives it (the bundled mission).
DEFAULT_GRID = SlotGrid(0.0, 1200.0, 30)


def goal_from_parameters(name: str, targets: dict[str, float], weights: dict[str, float]) -> Goal:
    """A preset by name, or ``custom`` from the target_* parameters (NaN = unused)."""
    if name != 'custom':
        return goal_from_name(name)
    used = {k: v for k, v in targets.items() if not math.isnan(v)}
    if not used:
        raise ValueError("goal 'custom' needs at least one target_* parameter "
                         f'({", ".join("target_" + k for k in _TARGETS)})')
    return Goal('custom', used, {k: weights[k] for k in used})


def ga_config_from_parameters(p) -> GAConfig:
    """The GA settings: a profile (``fuel`` by default), then single-setting overrides.

    ``p`` is ``Node.declare_parameter``. An unset override (empty string, empty list,
    NaN or 0 for the counts) keeps the profile's value.
    """
    profile = str(p('profile', 'fuel').value)
    levels = list(p('dv_levels_mps', [0.0]).value)
    tol = float(p('goal_tolerance', math.nan).value)
    counts = {k: int(p(k, 0).value) for k in ('pop_size', 'elite', 'generations',
                                                'polish_rounds')}
    mutation = float(p('mutation_rate', math.nan).value)
    return ga_config(
        profile, frame=str(p('frame', '').value) or None,
        dv_levels_kms=parse_levels_mps(levels) if levels != [0.0] else None,
        directions=str(p('directions', '').value) or None,
        objective=str(p('objective', '').value) or None,
        goal_tolerance=None if math.isnan(tol) else tol,
        mutation_rate=None if math.isnan(mutation) else mutation,
        min_perigee_alt_km=float(p('min_perigee_alt_km', 200.0).value),
        **{k: (v or None) for k, v in counts.items()})


def propulsion_from_parameters(p, craft: str) -> Propulsion:
    """The spacecraft's propulsion: the bundled one for a bundled name, else sat1's class."""
    bundled = {s.name: s.propulsion for s in DEFAULT_SPACECRAFT}.get(craft, DEFAULT_PROPULSION)
    return Propulsion(float(p('dry_mass_kg', bundled.dry_mass_kg).value),
                      float(p('propellant_kg', bundled.propellant_kg).value),
                      float(p('isp_s', bundled.isp_s).value))


def grid_mismatch(override: dict, info: iface.MissionInfo) -> list[str]:
    """Human-readable differences between the planner's grid parameters and the simulator's."""
    sim = {'mission_start_s': info.start_time_s, 'slot_s': info.slot_s, 'n_slots': info.n_slots}
    return [f'{k} {override[k]:g} (simulator: {sim[k]:g})' for k in override
            if abs(override[k] - sim[k]) > 1e-9]


class PlannerNode(Node):
    """Plans and commands one spacecraft's slots (parameters in ``__init__``)."""

    def __init__(self, **kwargs) -> None:
        super().__init__('orbit_planner', **kwargs)
        # use_sim_time defaults to true for the planner, but only as a default: the
        # command line (-p use_sim_time:=false) and constructor overrides still win.
        # rclpy declares it before we can, so look at what was given.
        if 'use_sim_time' not in self._parameter_overrides:
            self.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, True)])
        p = self.declare_parameter
        ns = self.get_namespace().strip('/')
        self.craft = str(p('spacecraft', ns.split('/')[-1] if ns else '').value)
        if not self.craft:
            raise ValueError('orbit_planner needs a namespace (-r __ns:=/sat1) or the '
                             'spacecraft parameter')
        goal_name = str(p('goal', 'polar_circular').value)
        if goal_name not in ('custom', 'constellation') and goal_name not in PRESETS:
            raise ValueError(f'unknown goal {goal_name!r}; expected custom, constellation or '
                             f'one of {", ".join(sorted(PRESETS))}')
        targets = {k: float(p(f'target_{k}', math.nan).value) for k in _TARGETS}
        weights = {k: float(p(f'weight_{k}', 1.0).value) for k in _TARGETS}
        # constellation: the fleet negotiates the plane first (orbit_planner.fleet_link);
        # plane 0 stands in until then.
        self.constellation = (constellation_from_parameters(p) if goal_name == 'constellation'
                              else None)
        self.goal = (self.constellation.goal_for(0) if self.constellation is not None
                     else goal_from_parameters(goal_name, targets, weights))
        self.base_config = ga_config_from_parameters(p)
        self.propulsion = propulsion_from_parameters(p, self.craft)
        self.cycle_config = CycleConfig(
            replan=bool(p('replan', True).value),
            replan_when=str(p('replan_when', CycleConfig.replan_when).value),
            replan_generations=int(p('replan_generations', 40).value),
            plan_deadline_s=float(p('plan_deadline_s', 10.0).value),
            command_margin_s=float(p('command_margin_s', CycleConfig.command_margin_s).value),
            seed=int(p('seed', 0).value), backend=str(p('backend', 'auto').value))
        # The slot grid comes from the simulator's /mission; these parameters, when set,
        # override it (and a disagreement is reported as an ERROR).
        grid_params = {'mission_start_s': float(p('mission_start_s', math.nan).value),
                       'slot_s': float(p('slot_s', math.nan).value),
                       'n_slots': float(p('n_slots', 0).value)}
        self.grid_override = {k: v for k, v in grid_params.items()
                              if not (math.isnan(v) or (k == 'n_slots' and v == 0))}
        self.mission_wait_s = float(p('mission_wait_s', 2.0).value)
        if not (math.isfinite(self.mission_wait_s) and self.mission_wait_s >= 0):
            raise ValueError(f'mission_wait_s must be >= 0, not {self.mission_wait_s}')
        self.backend = self.cycle_config.backend
        # Fails now, with one sentence, for a bad grid override or backend.
        self._grid_from(None)
        PlanEvaluator(np.array([7000.0, 0.0, 0.0]), np.array([0.0, 7.6, 0.0]), self.goal,
                      self.base_config, backend=self.backend)

        self.plan_pub = self.create_publisher(MultiDOFJointTrajectory, iface.PLAN,
                                              iface.STATE_QOS)
        self.cmd_pub = self.create_publisher(Vector3Stamped, iface.COMMAND, iface.COMMAND_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, iface.DIAGNOSTICS_TOPIC,
                                              iface.STATE_QOS)
        self.create_subscription(Odometry, iface.STATE, self._on_state, iface.STATE_QOS)
        self.create_subscription(DiagnosticStatus, iface.MISSION_TOPIC, self._on_mission,
                                 iface.MISSION_QOS)
        self.fleet = (FleetLink(self, self.craft, self.constellation)
                      if self.constellation is not None else None)
        self._fleet_plane: int | None = None      # the agreed plane, once planned for

        self.mission: iface.MissionInfo | None = None
        self.grid: SlotGrid | None = None
        self.cycle: OnboardCycle | None = None
        self.grid_errors: list[str] = []
        self._pending: list[tuple] = []           # states that arrived before the grid
        self._pending_since: float | None = None
        self._jobs: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        self._handled: set[int] = set()
        self.busy = False
        self.ready = False                        # kernels warmed up
        self._last_progress = 0.0
        if len(self.grid_override) == 3:          # fully given: no need to wait for /mission
            self._set_grid(self._grid_from(None))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(0.1, self._check_mission_wait, clock=steady)
        self._worker = threading.Thread(target=self._work, name=f'ga-{self.craft}', daemon=True)
        self._worker.start()
        goal_text = (self.goal.name if self.constellation is None else
                     f'constellation ({self.constellation.describe()}; plane negotiated)')
        self.get_logger().info(f'planning {self.craft} for goal {goal_text} ('
                               f'{describe(self.base_config)}), replan '
                               f'{"on" if self.cycle_config.replan else "off"}, propellant '
                               f'{self.propulsion.propellant_kg:g} kg = '
                               f'{self.propulsion.dv_capacity_kms() * 1000:.0f} m/s')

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

    # ------------------------------------------------------------------ the slot grid
    def _grid_from(self, info: iface.MissionInfo | None) -> SlotGrid:
        base = DEFAULT_GRID if info is None else SlotGrid(info.start_time_s, info.slot_s,
                                                          info.n_slots)
        o = self.grid_override
        return SlotGrid(o.get('mission_start_s', base.start_time_s), o.get('slot_s', base.slot_s),
                        int(o.get('n_slots', base.n_slots)))

    def _set_grid(self, grid: SlotGrid) -> None:
        self.grid = grid
        self._make_cycle()
        pending, self._pending = self._pending, []
        for r, v, t in pending:
            self._route(r, v, t)

    def _make_cycle(self) -> None:
        self.cycle = OnboardCycle(
            self.goal, replace(self.base_config,
                               dv_budget_kms=float(self.propulsion.dv_capacity_kms())),
            self.grid, self.cycle_config, sim_now=self._sim_now,
            clock_holds=lambda: self.mission is not None and self.mission.lockstep,
            should_stop=self._stop.is_set, on_progress=self._on_progress)

    def _on_mission(self, msg: DiagnosticStatus) -> None:
        try:
            info = iface.msg_to_mission(msg)
        except ValueError as exc:
            self._grid_error(f'ignored the mission description: {exc}')
            return
        self.mission = info
        if self.craft not in info.spacecraft:
            self.get_logger().warning(f'the simulator does not fly {self.craft} '
                                      f'(it flies {", ".join(info.spacecraft)})')
        diff = grid_mismatch(self.grid_override, info)
        if self.grid is not None and not diff:
            sim_grid = SlotGrid(info.start_time_s, info.slot_s, info.n_slots)
            if sim_grid != self.grid:
                diff = [f'grid {self.grid} (simulator: {sim_grid})']
        if diff:
            self._grid_error('slot grid disagrees with the simulator: ' + '; '.join(diff)
                             + '; using the planner\'s parameters')
        if self.grid is None:
            self._set_grid(self._grid_from(info))

    def _check_mission_wait(self) -> None:
        """No /mission within mission_wait_s of the first state: fall back, with a warning."""
        if self.grid is None and self._pending_since is not None and \
                time.monotonic() - self._pending_since > self.mission_wait_s:
            grid = self._grid_from(None)
            self.get_logger().warning(f'no mission description on {iface.MISSION_TOPIC} within '
                                      f'{self.mission_wait_s:g} s; using the slot grid {grid}')
            self._set_grid(grid)

    def _grid_error(self, text: str) -> None:
        self.grid_errors.append(text)
        self.get_logger().error(text)
        self._publish(Report(-1, Level.ERROR, text))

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
        if self.grid is None:
            if self._pending_since is None:
                self._pending_since = time.monotonic()
            self._pending = (self._pending + [(r, v, t)])[-200:]
            return
        self._route(r, v, t)

    def _route(self, r, v, t) -> None:
        k = slot_index_at(t, self.grid.start_time_s, self.grid.slot_s)
        if k is None or not 0 <= k < self.grid.n_slots or k in self._handled:
            return
        self._handled.add(k)
        if self.fleet is not None:        # negotiate now, while the GA kernels warm up
            self.fleet.start(r, v, self.propulsion.dv_capacity_kms(), self._fleet_expected())
        self._jobs.put((k, r, v))

    def slot_time(self, k: int) -> float:
        return self.grid.time_s(k)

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
                if self.fleet is not None and not self._fleet_goal(k, r, v):
                    continue
                for out in self.cycle.handle_slot(k, r, v):
                    self._publish(out)
            except Exception as exc:  # keep the node alive; say what happened
                self.get_logger().error(f'planning for slot {k} failed: {exc!r}')
            finally:
                self.busy = False

    def _fleet_expected(self) -> tuple[str, ...]:
        return self.mission.spacecraft if self.mission is not None else ()

    def _fleet_goal(self, k: int, r, v) -> bool:
        """Constellation: negotiate at the first slot state, then plan for the agreed plane.

        False (the slot flies idle: zero commands, so a lockstep simulator does not wait)
        while the spacecraft has no plane.
        """
        # Waits only until the agreement (the executor joined at the first slot state).
        ag = self.fleet.negotiate(r, v, self.propulsion.dv_capacity_kms(),
                                  self._fleet_expected(), should_stop=self._stop.is_set)
        if ag is None and not self._stop.is_set():
            self._publish(Report(k, Level.ERROR, 'the fleet did not agree within 60 s; '
                                 'flying idle and waiting for it again at the next slot'))
        elif ag is not None and self._fleet_plane is None:    # once: plan for the plane
            self._fleet_plane = ag.plane_of(self.craft)
            if self._fleet_plane != UNASSIGNED:
                self.goal = self.constellation.goal_for(self._fleet_plane)
                self._make_cycle()
        if ag is None or ag.plane_of(self.craft) == UNASSIGNED:
            for j in (k, k + 1):
                if j < self.grid.n_slots and j not in self.cycle.commanded:
                    self.cycle.commanded[j] = np.zeros(3)
                    self._publish(Command(j, self.grid.time_s(j), np.zeros(3)))
            return False
        return True

    def _sim_now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # ------------------------------------------------------------------ output
    def _publish(self, out) -> None:
        if isinstance(out, Command):
            self.cmd_pub.publish(conv.dv_to_command(out.dv_kms, out.t_s))
        elif isinstance(out, PlanOut):
            self.plan_pub.publish(conv.plan_to_msg(self.craft, out.t_s, out.slot_s, out.dv_kms,
                                                   out.positions_km))
        elif isinstance(out, Report):
            if out.level == Level.ERROR:
                self.get_logger().error(out.message)
            elif out.level == Level.WARN:
                self.get_logger().warning(out.message)
            self._publish_diag(out)

    def _on_progress(self, rep: Report) -> None:
        if time.monotonic() - self._last_progress > 0.5:
            self._last_progress = time.monotonic()
            self._publish_diag(rep)

    def _publish_diag(self, rep: Report) -> None:
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        st = DiagnosticStatus(name=f'orbit_planner: {self.craft}', hardware_id=self.craft,
                              level=_LEVELS[rep.level], message=rep.message)
        st.values = [KeyValue(key='slot_index', value=str(rep.slot)),
                     KeyValue(key='goal', value=self.goal.name)]
        st.values += [KeyValue(key=key, value=f'{val:.6g}' if isinstance(val, float) else str(val))
                      for key, val in rep.values.items()]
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
