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
