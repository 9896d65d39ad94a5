"""The ROS interface every node shares: QoS profiles, the mission description, topic names.

The names themselves live in the ROS-free ``orbit_sim.topics`` (tools that only write
layouts or read recordings need them without rclpy); they are re-exported here.

One module so that a publisher and its subscribers cannot drift apart (before,
the planner imported its QoS from ``sim_node``). Message ↔ array conversions
of the per-slot data stay in ``orbit_sim.ros.conversions``; the mission
description, which only exists on the wire, is converted here.

``/mission`` (diagnostic_msgs/DiagnosticStatus, latched: reliable,
TRANSIENT_LOCAL, depth 1) is published once by the simulator. Its ``values``
are named fields: ``start_time_s``, ``slot_s``, ``n_slots`` (the slot grid,
slot k at start_time_s + k·slot_s), ``spacecraft`` (comma-separated names),
``lockstep`` (``true`` when the clock holds at a slot until every command
arrives) and ``real_time_factor``. Planners learn the grid from it. ``<sc>.engine``
(optional) is ``thrust_n,isp_s,mass_kg`` of spacecraft ``<sc>`` (thrust ``inf``: impulses;
mass at the start) and ``<sc>.steering`` (``inertial`` or ``vnb``: how its finite burns
point); a missing one reads as unknown. ``epoch_utc`` (ISO 8601) is the UTC of sim time
``start_time_s``: the navigation turns GNSS fixes from ECEF at its sidereal angle.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from orbit_sim.topics import (CLOCK_TOPIC, DIAGNOSTICS_TOPIC, FLEET_TOPIC, MISSION_TOPIC,  # noqa: F401
                              ORBITS_TOPIC, command_topic, elements_topic, plan_topic,
                              state_topic)
from orbit_sim.topics import COMMAND, ELEMENTS, PLAN, STATE  # noqa: F401

__all__ = ['STATE_QOS', 'NAV_QOS', 'COMMAND_QOS', 'CLOCK_QOS', 'MISSION_QOS', 'PLAN_QOS', 'ORBITS_QOS',
           'MISSION_TOPIC', 'DIAGNOSTICS_TOPIC', 'CLOCK_TOPIC', 'ORBITS_TOPIC', 'state_topic',
           'elements_topic', 'plan_topic', 'command_topic', 'MissionInfo', 'mission_to_msg',
           'msg_to_mission', 'FLEET_TOPIC', 'FLEET_QOS']

def _qos(depth: int, *, reliable: bool = True, latched: bool = False) -> QoSProfile:
    """Keep-last ``depth``; reliable or best effort; latched (transient local) or volatile."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


#: Reliable, deep enough that nothing is dropped at the demo's rates.
STATE_QOS = _qos(100)
#: The GNSS fixes and the navigation estimate: reliable and deep, so that a lockstep
#: mission at full speed (a fix every 30 sim seconds, 1200 in a few wall seconds) loses
#: none of them (at depth 100 a reader of the same executor missed 5 %).
NAV_QOS = _qos(2000)
COMMAND_QOS = _qos(50)
#: /clock as rosgraph publishes it: best effort, latest only.
CLOCK_QOS = _qos(1, reliable=False)
#: Latched: a node that starts later still gets the one mission description.
MISSION_QOS = _qos(1, latched=True)

#: The plan is latched (as nav2 latches its maps): a viewer, ``ros2 topic echo`` or the
#: recorder that joins late gets the current plan at once.
PLAN_QOS = _qos(1, latched=True)
#: Markers are latched too: a viewer that opens late draws the fleet at once.
ORBITS_QOS = _qos(1, latched=True)

#: The fleet negotiation: reliable and deep, so a recorder keeps every message; the
#: protocol itself survives loss (it retransmits on every heartbeat).
FLEET_QOS = _qos(100)

_MISSION_NAME = 'orbit_sim: mission'


@dataclass(frozen=True)
class MissionInfo:
    """The simulator's mission description: the slot grid and how its clock runs."""

    start_time_s: float
    slot_s: float
    n_slots: int
    spacecraft: tuple[str, ...]
    lockstep: bool
    real_time_factor: float
    #: (name, thrust N, Isp s, mass kg) per spacecraft; () = unknown (an older simulator).
    engines: tuple[tuple[str, float, float, float], ...] = ()
    #: The largest |Δv| the simulator accepts per command (m/s); NaN: not said (older sims).
    max_dv_mps: float = math.nan
    #: (name, steering) per spacecraft; () = unknown (an older simulator).
    steerings: tuple[tuple[str, str], ...] = ()
    #: UTC of sim time start_time_s (ISO 8601); '' = not said (an older simulator).
    epoch_utc: str = ''


def mission_to_msg(info: MissionInfo) -> DiagnosticStatus:
    """The /mission message: named values, times exact in ``repr`` (round-trip floats)."""
    values = {'start_time_s': repr(float(info.start_time_s)), 'slot_s': repr(float(info.slot_s)),
              'n_slots': str(int(info.n_slots)), 'spacecraft': ','.join(info.spacecraft),
              'lockstep': 'true' if info.lockstep else 'false',
              'real_time_factor': repr(float(info.real_time_factor)),
              'max_dv_mps': repr(float(info.max_dv_mps)),
              **{f'{e[0]}.engine': ','.join(repr(float(x)) for x in e[1:]) for e in info.engines},
              **{f'{n}.steering': st for n, st in info.steerings},
              **({'epoch_utc': info.epoch_utc} if info.epoch_utc else {})}
    return DiagnosticStatus(level=DiagnosticStatus.OK, name=_MISSION_NAME, hardware_id='',
                            message=f'{info.n_slots} slots of {info.slot_s:g} s from '
                                    f'{info.start_time_s:g} s',
                            values=[KeyValue(key=k, value=v) for k, v in values.items()])


def _engines(vals: dict[str, str]) -> tuple[tuple[str, float, float, float], ...]:
    """The ``<sc>.engine`` fields: (name, thrust N, Isp s, mass kg); ValueError if bad."""
    out = []
    for key, value in vals.items():
        if key.endswith('.engine'):
            parts = [float(x) for x in value.split(',')]
            if len(parts) != 3:
                raise ValueError(f'{key}={value!r} is not thrust_n,isp_s,mass_kg')
            out.append((key[:-len('.engine')], *parts))
    return tuple(out)


def msg_to_mission(msg: DiagnosticStatus) -> MissionInfo:
    """MissionInfo from a /mission message; ValueError naming the bad or missing field."""
    vals = {kv.key: kv.value for kv in msg.values}
    try:
        info = MissionInfo(float(vals['start_time_s']), float(vals['slot_s']),
                           int(vals['n_slots']),
                           tuple(n for n in vals.get('spacecraft', '').split(',') if n),
                           vals.get('lockstep', 'false') == 'true',
                           float(vals.get('real_time_factor', 'nan')), _engines(vals),
                           max_dv_mps=float(vals.get('max_dv_mps', 'nan')),
                           steerings=tuple((k[:-len('.steering')], v) for k, v in vals.items()
                                           if k.endswith('.steering')),
                           epoch_utc=vals.get('epoch_utc', ''))
    except KeyError as exc:
        raise ValueError(f'mission description lacks the field {exc.args[0]}') from None
    except ValueError as exc:
        raise ValueError(f'mission description has a bad value: {exc}') from None
    if not (math.isfinite(info.start_time_s) and math.isfinite(info.slot_s)
            and info.slot_s > 0 and info.n_slots >= 1):
        raise ValueError(f'mission description has an invalid slot grid: {info.n_slots} slots '
                         f'of {info.slot_s} s from {info.start_time_s} s')
    return info
