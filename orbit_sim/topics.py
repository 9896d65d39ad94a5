"""Topic names of the project (ROS-free): one source for publishers, subscribers and tools.

QoS profiles and message conversions are in ``orbit_sim.ros.interface``.
"""
from __future__ import annotations

__all__ = ['CLOCK_TOPIC', 'DIAGNOSTICS_TOPIC', 'MISSION_TOPIC', 'ORBITS_TOPIC', 'FLEET_TOPIC',
           'state_topic', 'elements_topic', 'plan_topic', 'command_topic', 'gnss_fix_topic',
           'gnss_velocity_topic', 'odometry_topic', 'calibration_topic']

CLOCK_TOPIC = '/clock'
DIAGNOSTICS_TOPIC = '/diagnostics'
MISSION_TOPIC = '/mission'
#: visualization_msgs/MarkerArray of the whole fleet (orbit_markers), frame ``eci``, metres.
ORBITS_TOPIC = '/orbits'
#: Relative names, resolved in the planner's namespace (/<sc>/state, …).
STATE = 'state'
ELEMENTS = 'elements'
PLAN = 'plan'
COMMAND = 'dv_command'
#: The GNSS receiver's fix and velocity (the simulator), the navigation estimate and the
#: engine calibration (orbit_nav).
GNSS_FIX = 'gnss/fix'
GNSS_VELOCITY = 'gnss/velocity'
ODOMETRY = 'odometry/filtered'
CALIBRATION = 'engine/calibration'


def state_topic(name: str) -> str:
    return f'/{name}/{STATE}'


def elements_topic(name: str) -> str:
    return f'/{name}/{ELEMENTS}'


def plan_topic(name: str) -> str:
    return f'/{name}/{PLAN}'


def command_topic(name: str) -> str:
    return f'/{name}/{COMMAND}'


def gnss_fix_topic(name: str) -> str:
    return f'/{name}/{GNSS_FIX}'


def gnss_velocity_topic(name: str) -> str:
    return f'/{name}/{GNSS_VELOCITY}'


def odometry_topic(name: str) -> str:
    return f'/{name}/{ODOMETRY}'


def calibration_topic(name: str) -> str:
    return f'/{name}/{CALIBRATION}'


#: The fleet negotiation (orbit_planner.ros.fleet_link): diagnostic_msgs/DiagnosticStatus
#: with named values, published and subscribed by every planner.
FLEET_TOPIC = '/fleet'
