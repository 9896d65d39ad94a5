"""ament_python package orbit_autonomy: also a plain pip-installable distribution."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'orbit_autonomy'

setup(
    name=PACKAGE,
    version='0.2.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/config', glob('config/*.yaml') + glob('config/*.json')),
    ],
    python_requires='>=3.10',
    # numba: compiles the GA's fused plan-evaluation loop (orbit_sim/_jit.py); the
    # numpy path stays the reference and the fallback (ORBIT_AUTONOMY_NO_JIT=1).
    # dask[distributed]: the campaigns' engine (LocalCluster or an existing scheduler);
    # tqdm: their progress bar with run rate and ETA.
    # foxglove-sdk: the Foxglove WebSocket server of orbit_foxglove_bridge and the layout
    # builder (no foxglove_bridge package is installable here).
    # scipy: SLSQP, the solver of the continuous plan refinement (orbit_planner/refine.py,
    # the fuel profile's default) and of reproduce --baseline slsqp; threadpoolctl: runs
    # those tiny QPs on one BLAS thread (threaded BLAS made them ~100x slower here).
    install_requires=['setuptools', 'numpy>=1.24', 'numba>=0.60', 'mcap>=1.1', 'pyyaml',
                      'zstandard', 'lz4', 'dask[distributed]>=2024.1', 'tqdm',
                      'foxglove-sdk>=0.30', 'scipy>=1.11', 'threadpoolctl>=3.1'],
    extras_require={
        # ROS 2 Jazzy from PyPI wheels; on a full ROS install these come from apt instead.
        'ros': ['ros-jazzy-rclpy', 'ros-jazzy-common-interfaces', 'ros-jazzy-rmw-fastrtps-cpp'],
        'plot': ['matplotlib'],
        # rosbags: independent MCAP reader; scipy: independent ODE integrator oracle;
        # hypothesis: property tests over the whole elliptic domain (test_dynamics.py);
        # websockets: the Foxglove client of the bridge test.
        'test': ['pytest', 'rosbags', 'scipy', 'hypothesis', 'websockets'],
        # filterpy: the UKF orbit_autonomy nav-peer runs beside orbit_nav's on the same
        # recorded fixes (a well-kept reference implementation of the textbook filters).
        'peers': ['filterpy==2.0.0'],
        # The documentation site (make docs, test/test_docs.py): Sphinx with MyST Markdown,
        # as rosdoc2 builds ROS 2 package docs.
        'docs': ['sphinx>=7', 'myst-parser>=3'],
    },
    zip_safe=True,
    maintainer='orbit_autonomy developers',
    description='GA orbit-change planner, orbit simulator and MCAP recording on ROS 2 Jazzy.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'orbit_sim = orbit_sim.ros.sim_node:main',
            'orbit_planner = orbit_planner.ros.planner_node:main',
            'orbit_nav = orbit_nav.ros.nav_node:main',
            'orbit_recorder = orbit_autonomy.ros.recorder_node:main',
            'orbit_replay = orbit_autonomy.ros.replay_node:main',
            'orbit_markers = orbit_sim.ros.markers_node:main',
            'orbit_foxglove_bridge = orbit_autonomy.ros.foxglove_bridge:main',
            'orbit_autonomy = orbit_autonomy.cli:main',
        ],
    },
)
