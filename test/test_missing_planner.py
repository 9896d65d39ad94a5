"""A planner that never starts does not stall the lockstep mission (issue #21), as processes.

``orbit_sim`` and the planners of ``config/constellation.yaml`` are started as a
user would. With node3's planner never started, the simulator holds slot 0 for
``lockstep_timeout_s``, then flies node3 idle without holding for it again: the
mission's wall time stays within a few seconds of the same mission with all four.
"""
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node

from orbit_sim.ros import interface as iface

from rosutil import (clean_shm, executor_with, ros_context, shm_files, spin_until,
                     start_process, stop_process)

PARAMS = str(Path(__file__).resolve().parents[1] / 'config' / 'constellation.yaml')
NAMES = ('node1', 'node2', 'node3', 'node4')
HOLD_S = 15.0         # lockstep_timeout_s: slot 0's hold for the planner that never comes
# The GA alone (refine none): this test times the simulator's holds, not the plans.
PLANNER_ARGS = ('-p', 'generations:=5', '-p', 'replan_generations:=2', '-p', 'restarts:=1',
                '-p', 'polish_rounds:=2', '-p', 'fleet_join_timeout_s:=2.0',
                '-p', 'refine:=none')


def _mission(tmp_path: Path, live: tuple[str, ...], timeout_s: float) -> tuple[float, dict]:
    """Start the simulator and ``live``'s planners; wall seconds until /diagnostics says the
    mission is complete for every spacecraft (None if not within ``timeout_s``), and the
    last diagnostics per spacecraft."""
    tag = '-'.join(live)
    procs = [start_process('orbit_sim', '--ros-args', '--params-file', PARAMS,
                           '-p', f'lockstep_timeout_s:={HOLD_S}',
                           log=tmp_path / f'sim.{tag}.log')]
    t0 = time.monotonic()
    procs += [start_process('orbit_planner', '--ros-args', '-r', f'__ns:=/{n}',
                            '--params-file', PARAMS, *PLANNER_ARGS,
                            log=tmp_path / f'{n}.{tag}.log') for n in live]
    diags: dict[str, dict] = {}
    wall_s = None
    try:
        with ros_context() as ctx:
            probe = Node('missing_planner_probe', context=ctx)

            def on_diag(arr: DiagnosticArray) -> None:
                for st in arr.status:
                    if st.name.startswith('orbit_sim: '):
                        diags[st.hardware_id] = {'message': st.message,
                                                 **{kv.key: kv.value for kv in st.values}}
            probe.create_subscription(DiagnosticArray, iface.DIAGNOSTICS_TOPIC, on_diag,
                                      iface.STATE_QOS)
            with executor_with(ctx, probe) as ex:
                if spin_until(ex, lambda: len(diags) == len(NAMES) and all(
                        d['message'] == 'mission complete' for d in diags.values()),
                        timeout_s, step_s=0.05):
                    wall_s = time.monotonic() - t0
    finally:
        codes = [stop_process(p) for p in procs]
    logs = {f.name: f.read_text()[-1500:] for f in tmp_path.glob(f'*.{tag}.log')}
    assert codes == [0] * len(procs), (codes, logs)
    return wall_s, diags


def _warm_kernels() -> None:
    """Compile (or load) the GA's numba kernels here first: with a cold cache the planner
    processes of the first mission compiled them in parallel (80 s more here)."""
    import dataclasses

    import numpy as np

    from orbit_planner.search.evaluator import PlanEvaluator
    from orbit_planner.search.ga import run_ga
    from orbit_planner.search.profiles import ga_config
    from orbit_sim.goals import goal_from_name
    from orbit_sim.scenario import DEFAULT_SPACECRAFT
    r, v = DEFAULT_SPACECRAFT[0].state_km()
    cfg = dataclasses.replace(ga_config('fuel'), generations=2, pop_size=8, elite=2,
                              restarts=1, polish_rounds=1)
    run_ga(PlanEvaluator(r, v, goal_from_name('polar_circular'), cfg),
              np.random.default_rng(0))


def test_a_planner_never_started_costs_one_hold_not_one_per_slot(tmp_path):
    _warm_kernels()
    before = shm_files()
    try:
        full_s, _ = _mission(tmp_path, NAMES, 180.0)
        assert full_s is not None, 'the mission with all four planners did not complete'
        # Slot 0 holds HOLD_S for node3; every later slot must not. Before the fix each of
        # the 30 slots held HOLD_S (about 180 s more): the deadline says so at once.
        margin_s = 8.0
        short_s, diags = _mission(tmp_path, ('node1', 'node2', 'node4'),
                                  full_s + HOLD_S + 2 * margin_s)
    finally:
        clean_shm(before)
    assert not shm_files() - before
    print(f'mission wall time: all four planners {full_s:.1f} s, node3 never started '
          f'{short_s if short_s is None else round(short_s, 1)} s (hold {HOLD_S:g} s)')
    assert short_s is not None, f'stalled: {diags}'
    assert short_s <= full_s + HOLD_S + margin_s, (short_s, full_s)
    assert diags['node3']['missed_slots'] == '30' and diags['node3']['dv_total_mps'] == '0.000'
    assert all(diags[n]['missed_slots'] == '0' for n in ('node1', 'node2', 'node4')), diags
    sim_log = (tmp_path / 'sim.node1-node2-node4.log').read_text()
    # One WARN that it is no longer held for, and one slot that timed out (slot 0).
    assert sim_log.count('no node has ever published /node3/dv_command') == 1, sim_log[-2000:]
    assert sim_log.count('no command from node3 within') == 1, sim_log[-2000:]
