"""Test-wide environment: DDS stays on loopback and every run gets its own domain.

Set before anything imports rclpy: discovery is limited to localhost
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, so no DDS packet leaves loopback),
each pytest run takes its own ROS_DOMAIN_ID, and the ament index points at the
venv prefix where the wheels install the share/ folders.
"""
import os
import sys

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))
os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)
os.environ.setdefault('MPLBACKEND', 'Agg')
os.environ.setdefault('RCUTILS_LOGGING_BUFFERED_STREAM', '0')

import itertools  # noqa: E402

import pytest  # noqa: E402

#: Fast DDS accepts domain ids 0..232 with its default port mapping.
_MAX_DOMAIN = 232
_RUN_DOMAIN = int(os.environ['ROS_DOMAIN_ID'])
_NEXT = itertools.count()


@pytest.fixture(autouse=True)
def own_dds_domain(monkeypatch):
    """Each test on its own DDS domain (the run's id, then the next ones, cycling).

    A participant an earlier test left in the graph (a killed process, or a closed
    context whose endpoints a reader drops only when their lease runs out, ~20 s with
    Fast DDS) must not show in this test's graph: a full run once waited 30 s for a
    service client to see its server as ready, right after another test's nodes of the
    same names had gone, and never did. In-process contexts and the processes a test
    starts read ROS_DOMAIN_ID from the environment, so both get the test's domain.
    """
    domain = (_RUN_DOMAIN + next(_NEXT)) % (_MAX_DOMAIN + 1)
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
    yield domain
