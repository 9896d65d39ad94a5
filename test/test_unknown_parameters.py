"""A parameter a node does not have gets one WARN naming the closest one (issue #21).

ROS accepts undeclared overrides and ignores them; ``run_node`` (the one
``main()`` of every node) warns about each, so a mistyped ``-p`` is seen.
"""
from pathlib import Path

import pytest
import rclpy
from rcl_interfaces.msg import Log
from rclpy.context import Context

from orbit_autonomy.ros.recorder_node import RecorderNode
from orbit_planner.ros.planner_node import PlannerNode
from orbit_sim.ros.markers_node import MarkersNode
from orbit_sim.ros.node_params import unknown_overrides, warn_unknown_overrides
from orbit_sim.ros.sim_node import SimNode

from rosutil import (collect_rosout, executor_with, ros_context, spin_until, start_process,
                     stop_process)

WARN = Log.WARN       # 30
CONFIG = Path(__file__).resolve().parents[1] / 'config'


def test_unknown_names_come_with_the_closest_known_one():
    known = ['generations', 'replan_generations', 'pop_size', 'seed']
    assert unknown_overrides(['generatons', 'seed', 'popsize', 'zzz'], known) == [
        ('generatons', 'generations'), ('popsize', 'pop_size'), ('zzz', '')]
    assert unknown_overrides(['seed', 'pop_size'], known) == []


def _node_with_args(make, args):
    """The node ``make(ctx)`` builds in a private context initialised with ``args`` (as the
    command line would): what ``warn_unknown_overrides`` finds on it, and how many overrides
    it was given."""
    ctx = Context()
    rclpy.init(args=['--ros-args', *args], context=ctx)
    try:
        node = make(ctx)
        try:
            return warn_unknown_overrides(node), len(node._parameter_overrides)
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize('config', ['mission.yaml', 'constellation.yaml', 'mission_22n.yaml'])
def test_the_bundled_parameter_files_name_only_parameters_the_nodes_have(config):
    params = ['--params-file', str(CONFIG / config)]
    unknown, given = _node_with_args(lambda c: SimNode(context=c), params)
    assert unknown == [] and given > 20                 # the file's orbits, tanks and grid
    unknown, given = _node_with_args(lambda c: PlannerNode(context=c, namespace='/node1'),
                                     params)
    assert unknown == [] and given >= 1


@pytest.mark.parametrize('make, args, unknown', [
    (lambda c: SimNode(context=c), ['-p', 'lockstep_timout_s:=3.0', '-p', 'seed:=1'],
     ['lockstep_timout_s']),
    (lambda c: PlannerNode(context=c, namespace='/sat1'),
     ['-p', 'generatons:=10', '-p', 'pop_size:=20', '-p', 'elite:=4'], ['generatons']),
    (lambda c: RecorderNode(context=c), ['-p', 'output:=/dev/null', '-p', 'topic:=[/a]'],
     ['topic']),
    (lambda c: MarkersNode(context=c), ['-p', 'spacecraft:=[sat1]', '-p', 'spacecaft:=[x]'],
     ['spacecaft']),
])
def test_each_node_finds_exactly_the_unknown_overrides(make, args, unknown):
    assert _node_with_args(make, args) == (unknown, len(args) // 2)


def test_planner_and_simulator_processes_warn_about_a_mistyped_parameter(tmp_path):
    """As a user runs them: the WARN names the unknown parameter and the closest known one."""
    procs = [start_process('orbit_sim', '--ros-args', '-p', 'spacecraft:=[sat1]',
                           '-p', 'lockstep_timout_s:=3.0', log=tmp_path / 'sim.log'),
             start_process('orbit_planner', '--ros-args', '-r', '__ns:=/sat1',
                           '-p', 'generatons:=10', log=tmp_path / 'planner.log')]
    expected = {
        'orbit_sim': "unknown parameter 'lockstep_timout_s' ignored: /orbit_sim has no such "
                     "parameter; did you mean 'lockstep_timeout_s'?",
        'sat1.orbit_planner': "unknown parameter 'generatons' ignored: /sat1/orbit_planner "
                              "has no such parameter; did you mean 'generations'?"}
    logs = []
    try:
        with ros_context() as ctx:
            probe = rclpy.create_node('probe', context=ctx)
            collect_rosout(probe, logs)

            def warned():
                return {name for name, level, text in logs
                        if level == WARN and 'unknown parameter' in text}
            with executor_with(ctx, probe) as ex:
                ok = spin_until(ex, lambda: warned() == set(expected), 60, step_s=0.05)
    finally:
        codes = [stop_process(p) for p in procs]
    files = {f.name: f.read_text()[-1500:] for f in tmp_path.glob('*.log')}
    assert ok, (logs, files)
    got = [(name, text) for name, _, text in logs if 'unknown parameter' in text]
    assert sorted(got) == sorted(expected.items())            # one WARN each
    assert codes == [0, 0], (codes, files)
