"""The pure cores import numpy and the standard library only: never rclpy."""
import subprocess
import sys

import pytest

CORES = ['orbit_sim.dynamics', 'orbit_sim.scenario', 'orbit_sim._jit',
         'orbit_sim.goals', 'orbit_sim.mission', 'orbit_sim.frames', 'orbit_sim.spacecraft',
         'orbit_sim.safety', 'orbit_sim.commanders', 'orbit_planner.goals', 'orbit_planner.ga',
         'orbit_planner.encoding', 'orbit_planner._kernel', 'orbit_planner.profiles',
         # The parameter tables and the marker geometry (issue #12): data and numpy only.
         'orbit_sim.parameters', 'orbit_sim.markers', 'orbit_planner.params',
         'orbit_autonomy.params',
         # Not cores, but the ROS-free closed loop: campaigns run where no ROS is installed.
         'orbit_planner.autonomy', 'orbit_autonomy.campaign']


@pytest.mark.parametrize('module', CORES)
def test_core_module_does_not_import_rclpy(module):
    code = (f'import sys, {module}; '
            'bad = sorted(m for m in sys.modules if m.split(".")[0] in '
            '("rclpy", "rosidl_runtime_py", "nav_msgs", "geometry_msgs", "diagnostic_msgs")); '
            'print(",".join(bad)); sys.exit(1 if bad else 0)')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, f'{module} pulls in ROS modules: {out.stdout} {out.stderr}'


@pytest.mark.parametrize('module', ['orbit_autonomy.mcap_io', 'orbit_autonomy.msgdefs'])
def test_mcap_code_knows_nothing_about_orbits(module):
    code = (f'import sys, {module}; '
            'bad = sorted(m for m in sys.modules if m.split(".")[0] in '
            '("orbit_sim", "orbit_planner")); print(",".join(bad)); sys.exit(1 if bad else 0)')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, f'{module} imports orbit code: {out.stdout} {out.stderr}'


@pytest.mark.parametrize('module', ['orbit_sim.sim_node', 'orbit_planner.planner_node',
                                    'orbit_autonomy.recorder_node',
                                    'orbit_autonomy.replay_node'])
def test_nodes_do_not_import_matplotlib(module):
    code = (f'import sys, {module}; '
            'sys.exit(1 if "matplotlib" in sys.modules else 0)')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, f'{module} imports matplotlib: {out.stderr}'
