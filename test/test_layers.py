"""The folder tree is the layer map: modules under a ``ros/`` folder are the ROS adapters,
every other module is ROS-free and imports numpy and the standard library (and its own
numerical or file-format libraries), never rclpy or a message package."""
import ast
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ('orbit_sim', 'orbit_planner', 'orbit_autonomy')
ROS_ROOTS = ("rclpy", "rosidl_runtime_py", "nav_msgs", "geometry_msgs", "diagnostic_msgs",
             "std_msgs", "trajectory_msgs", "rosgraph_msgs", "visualization_msgs")


def _modules():
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob('*.py')):
            rel = path.relative_to(ROOT).with_suffix('')
            parts = rel.parts[:-1] if rel.name == '__init__' else rel.parts
            yield '.'.join(parts), 'ros' in parts


ALL = list(_modules())
CORES = [m for m, ros in ALL if not ros]
ADAPTERS = [m for m, ros in ALL if ros and not m.endswith('.ros')]


def _imported(module, roots):
    code = (f'import sys, {module}; '
            f'bad = sorted(m for m in sys.modules if m.split(".")[0] in {roots!r}); '
            'print(",".join(bad))')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, f'{module} does not import: {out.stderr}'
    return out.stdout.strip()


def test_the_tree_has_both_layers():
    """The walk finds the modules (a typo in PACKAGES would make every test below vacuous)."""
    assert {'orbit_sim.dynamics', 'orbit_planner.search.ga', 'orbit_autonomy.cli'} <= set(CORES)
    assert {'orbit_sim.ros.sim_node', 'orbit_planner.ros.planner_node',
            'orbit_autonomy.ros.recorder_node'} <= set(ADAPTERS)
    assert len(CORES) >= 30 and len(ADAPTERS) >= 10, (len(CORES), len(ADAPTERS))


@pytest.mark.parametrize('module', CORES)
def test_core_module_does_not_import_ros(module):
    assert _imported(module, ROS_ROOTS) == '', f'{module} is outside ros/ but pulls in ROS'


@pytest.mark.parametrize('module', ADAPTERS)
def test_adapter_module_is_a_ros_module(module):
    """A module under ros/ that uses no ROS (directly or through an adapter) belongs outside.

    Read from the source: some adapters (the ROS bench, the demo) import rclpy lazily.
    """
    text = (ROOT / (module.replace('.', '/') + '.py')).read_text()
    uses = [root for root in ROS_ROOTS if f'import {root}' in text or f'from {root}' in text]
    uses += [line for line in text.splitlines() if line.lstrip().startswith('from orbit_')
             and '.ros.' in line]          # or builds on another adapter
    assert uses, f'{module} is under ros/ but imports no ROS package nor adapter'


@pytest.mark.parametrize('module', ['orbit_autonomy.recording.mcap_io',
                                    'orbit_autonomy.recording.msgdefs'])
def test_mcap_code_knows_nothing_about_orbits(module):
    assert _imported(module, ('orbit_sim', 'orbit_planner')) == '', module


@pytest.mark.parametrize('module', ['orbit_sim.ros.sim_node', 'orbit_planner.ros.planner_node',
                                    'orbit_autonomy.ros.recorder_node',
                                    'orbit_autonomy.ros.replay_node'])
def test_nodes_do_not_import_matplotlib(module):
    assert _imported(module, ('matplotlib',)) == '', f'{module} imports matplotlib'


def test_no_import_cycle_between_the_propagators():
    """dynamics ← _jit and dynamics ← propagators; neither imports back (constants shared):
    no import statement of dynamics or constants names them, and importing either in a
    fresh interpreter loads neither. (dynamics' deprecated aliases of the names 0.2.0 moved
    to propagators import it when one is read, test_deprecations.py.)"""
    for module, forbidden in [('orbit_sim.dynamics', ('_jit', 'propagators')),
                              ('orbit_sim.constants', ('dynamics', '_jit', 'propagators'))]:
        tree = ast.parse((ROOT / (module.replace('.', '/') + '.py')).read_text())
        imported = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                imported |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                imported |= {node.module or '', *(f'{node.module}.{a.name}' for a in node.names)}
        assert 'orbit_sim.constants' in imported or module == 'orbit_sim.constants', imported
        loaded = set(_imported(module, ('orbit_sim',)).split(','))
        assert module in loaded, loaded
        for name in forbidden:
            assert f'orbit_sim.{name}' not in imported, (module, name)
            assert f'orbit_sim.{name}' not in loaded, (module, name, loaded)
