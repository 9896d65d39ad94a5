"""``orbit_recorder``: records topics to MCAP, serialized bytes untouched.

Subscribes with ``raw=True``, so the CDR bytes a publisher sent are written
as they came. QoS follows what the publishers offer (reliable when all of
them are, else best effort; transient local when all of them are), with
KEEP_ALL history on reliable topics so a burst is not dropped. Topics are
subscribed as they appear in the graph (checked every
``discovery_period_s``); when a publisher appears later whose QoS the
subscription cannot match (best effort, or volatile against transient
local), the topic is re-subscribed with a QoS that matches all of them.
One type per topic: a publisher of a second type is warned about, not
recorded. The channel's type hash is the publishers' (from the graph),
cross-checked with the installed type description.

Log time is the receive time on the node's clock. With ``use_sim_time``,
messages that arrive before the first /clock are held and written with
that first clock time, never with 0 (if no /clock ever arrives, with
system time at shutdown, and a warning).
"""
from __future__ import annotations

import sys
import time
from datetime import datetime

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

from orbit_autonomy.recording import msgdefs
from orbit_autonomy.recording.mcap_io import McapRecorderWriter
from orbit_autonomy.params import RECORDER_PARAMS
from orbit_sim.ros import interface as iface
from orbit_sim.ros.node_main import run_node
from orbit_sim.ros.node_params import declare, describe_builtin
from orbit_sim.topics import (calibration_topic, gnss_fix_topic, gnss_velocity_topic,
                              odometry_topic)

DEFAULT_SPACECRAFT = ['sat1', 'sat2', 'sat3', 'sat4']
#: The subscription to /clock: best effort matches every publisher of it (interface's
#: CLOCK_QOS is the publishers' profile); a depth of 10 keeps a burst of clock messages
#: the executor has not taken yet, where a publisher needs only the latest.
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.BEST_EFFORT)


def default_topics(spacecraft) -> list[str]:
    """/clock, /diagnostics, /mission, /orbits and every spacecraft's state, elements, plan
    and command, its GNSS fix and velocity, navigation estimate and engine calibration."""
    out = [iface.CLOCK_TOPIC, iface.DIAGNOSTICS_TOPIC, iface.MISSION_TOPIC, iface.ORBITS_TOPIC]
    for sc in spacecraft:
        out += [iface.state_topic(sc), iface.elements_topic(sc), iface.plan_topic(sc),
                iface.command_topic(sc), gnss_fix_topic(sc), gnss_velocity_topic(sc),
                odometry_topic(sc), calibration_topic(sc)]
    return out


def subscription_qos(offered: list) -> QoSProfile:
    """A QoS that matches every offered profile and drops nothing that can be kept."""
    reliable = bool(offered) and all(q.reliability == ReliabilityPolicy.RELIABLE
                                     for q in offered)
    transient = bool(offered) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                      for q in offered)
    if reliable:
        qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1000,
                         reliability=ReliabilityPolicy.RELIABLE)
    else:
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                         reliability=ReliabilityPolicy.BEST_EFFORT)
    qos.durability = DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE
    return qos


class RecorderNode(Node):
    """Writes the listed (or all discovered) topics to one MCAP file."""

    def __init__(self, **kwargs) -> None:
        super().__init__('orbit_recorder', **kwargs)
        describe_builtin(self)
        v = declare(self, RECORDER_PARAMS)
        self.output = v['output'] or datetime.now().strftime('recording_%Y%m%d_%H%M%S.mcap')
        self.topics = [t for t in v['topics'] if t] or default_topics(v['spacecraft'])
        self.all_topics = v['all_topics']
        try:
            self.writer = McapRecorderWriter(
                self.output, compression=v['compression'], chunk_size=v['chunk_size'],
                flush_interval_s=v['flush_interval_s'])
        except ValueError:
            Node.destroy_node(self)     # no half-built node left behind to block the exit
            raise
        self._subs = {}
        self._sub_qos: dict[str, QoSProfile] = {}
        self._types: dict[str, str] = {}
        self._type_conflicts: set[str] = set()
        self.drain_max = v['drain_max']
        self.dropped_types: set[str] = set()
        # With use_sim_time, messages that arrive before the first /clock wait for it.
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        self._clock_ns: int | None = None
        self._waiting: list[tuple[str, bytes, int | None]] = []
        self.max_waiting = v['max_waiting_for_clock']
        self._warned_waiting = False
        if self._sim_time:
            self.create_subscription(ClockMsg, iface.CLOCK_TOPIC, self._on_clock, CLOCK_QOS)
        self._discover()
        # Both on wall time: with use_sim_time a ROS-time timer would not fire before the
        # first /clock (nothing would be discovered) and would fire per sim second after.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(v['discovery_period_s'], self._discover,
                          clock=steady)
        self.create_timer(min(0.25, self.writer.flush_interval_s / 2), self.writer.maybe_flush,
                          clock=steady)
        self.get_logger().info(f'recording {"all topics" if self.all_topics else len(self.topics)}'
                               f' to {self.output} ({self.writer.compression})')

    def _discover(self) -> None:
        wanted = None if self.all_topics else set(self.topics)
        for topic, types in self.get_topic_names_and_types():
            if wanted is not None and topic not in wanted:
                continue
            if wanted is None and (topic.startswith('/rosout') or topic == '/parameter_events'):
                continue                               # all_topics skips ROS's own plumbing
            if topic in self._subs:
                self._check_late_publishers(topic, types)
                continue
            type_name = types[0]
            try:
                cls = msgdefs.message_class(type_name)
                pubs = [i for i in self.get_publishers_info_by_topic(topic)
                        if i.topic_type == type_name]
                if not pubs:
                    continue                          # wait until a publisher is seen
                self.writer.add_topic(topic, type_name, [i.qos_profile for i in pubs],
                                      type_hash=self._graph_type_hash(topic, type_name, pubs))
            except msgdefs.MessageDefinitionError as exc:
                if type_name not in self.dropped_types:
                    self.dropped_types.add(type_name)
                    self.get_logger().warning(f'not recording {topic}: {exc}.')
                continue
            self._types[topic] = type_name
            self._subscribe(topic, cls, subscription_qos([i.qos_profile for i in pubs]))
            self._check_late_publishers(topic, types)
            self.get_logger().debug(f'recording {topic} ({type_name})')

    def _subscribe(self, topic: str, cls, qos: QoSProfile) -> None:
        self._subs[topic] = self.create_subscription(
            cls, topic, lambda data, info, t=topic: self._on_message(t, data, info), qos,
            raw=True)
        self._sub_qos[topic] = qos

    def _graph_type_hash(self, topic: str, type_name: str, pubs) -> str:
        """The publishers' type hash (what the data is), cross-checked with the installed one."""
        graph = {str(i.topic_type_hash) for i in pubs} - {'INVALID', ''}
        installed = msgdefs.type_hash(type_name)
        if not graph:
            return installed
        thash = sorted(graph)[0]
        if len(graph) > 1 or (installed and thash != installed):
            self.get_logger().warning(
                f'{topic}: publishers of {type_name} carry type hash(es) '
                f'{", ".join(sorted(graph))} but the installed definition has '
                f'{installed or "none"}; the schema written is the installed one.')
        return thash

    def _check_late_publishers(self, topic: str, types: list[str]) -> None:
        """Warn on a second type; re-subscribe when a new publisher's QoS does not match."""
        ours = self._types[topic]
        others = sorted(set(types) - {ours})
        if others and topic not in self._type_conflicts:
            self._type_conflicts.add(topic)
            self.get_logger().warning(
                f'{topic} has publishers of {", ".join(others)} besides {ours}: only {ours} '
                'is recorded (one type per channel).')
        offered = [i.qos_profile for i in self.get_publishers_info_by_topic(topic)
                   if i.topic_type == ours]
        qos = self._sub_qos[topic]
        best_effort = any(q.reliability == ReliabilityPolicy.BEST_EFFORT for q in offered)
        volatile = any(q.durability == DurabilityPolicy.VOLATILE for q in offered)
        if not ((qos.reliability == ReliabilityPolicy.RELIABLE and best_effort) or
                (qos.durability == DurabilityPolicy.TRANSIENT_LOCAL and volatile)):
            return
        # A late publisher this subscription cannot match: take what the old one holds,
        # then subscribe with a QoS that matches every publisher now in the graph.
        old = self._subs.pop(topic)
        self._drain(topic, old)
        self.destroy_subscription(old)
        new_qos = subscription_qos(offered)
        self._subscribe(topic, old.msg_type, new_qos)
        self.get_logger().info(
            f'{topic}: a new publisher offers {"best effort" if best_effort else "volatile"}'
            f' QoS; re-subscribed {new_qos.reliability.name.lower()}, '
            f'{new_qos.durability.name.lower()} to record it too.')

    @property
    def subscribed(self) -> list[str]:
        return list(self._subs)

    @property
    def waiting_for_clock(self) -> int:
        """Messages held until the first /clock makes sim time valid."""
        return len(self._waiting)

    def _on_message(self, topic: str, data: bytes, info) -> None:
        """Write one message, then drain what else is queued on that subscription.

        One executor callback costs ~0.3 ms in rclpy; taking the rest of a burst
        here (the same ``take_message`` call the executor makes) keeps up with
        far higher rates, and the reader's queue does not overflow.
        """
        self._write(topic, data, info)
        sub = self._subs.get(topic)
        if sub is not None:
            self._drain(topic, sub)

    def _drain(self, topic: str, sub) -> None:
        for _ in range(self.drain_max):
            with sub.handle:
                taken = sub.handle.take_message(sub.msg_type, True)
            if taken is None:
                break
            self._write(topic, taken[0], taken[1] if len(taken) > 1 else None)

    def _on_clock(self, msg: ClockMsg) -> None:
        """The first /clock makes sim time valid: write what waited for it, stamped with it."""
        ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
        if self._clock_ns is None:
            self._clock_ns = ns
            waiting, self._waiting = self._waiting, []
            for topic, data, pub_ns in waiting:
                self.writer.write(topic, data, ns, pub_ns if pub_ns is not None else ns)
            if waiting:
                self.get_logger().info(f'sim time is valid ({ns * 1e-9:g} s): wrote the '
                                       f'{len(waiting)} messages received before it')
        self._clock_ns = max(self._clock_ns, ns)

    def _write(self, topic: str, data: bytes, info) -> None:
        pub_ns = int(info['source_timestamp']) if isinstance(info, dict) and \
            info.get('source_timestamp') else None
        if self._sim_time:
            # Log time on sim time is the latest /clock (what the node clock reads), but
            # before the first /clock arrives it is unknown, not 0: hold the message.
            if self._clock_ns is None:
                if len(self._waiting) < self.max_waiting:
                    self._waiting.append((topic, bytes(data), pub_ns))
                elif not self._warned_waiting:
                    self._warned_waiting = True
                    self.get_logger().warning(
                        f'no /clock yet and {self.max_waiting} messages are waiting for it; '
                        'dropping further messages until sim time is valid.')
                return
            log_ns = max(self._clock_ns, self.get_clock().now().nanoseconds)
        else:
            log_ns = self.get_clock().now().nanoseconds
        self.writer.write(topic, data, log_ns, pub_ns if pub_ns is not None else log_ns)

    def destroy_node(self) -> None:
        if self._waiting:
            # Sim time never became valid: system time is the only honest stamp left.
            now_ns = time.time_ns()
            self.get_logger().warning(
                f'no /clock arrived: the {len(self._waiting)} messages recorded are stamped '
                'with system time.')
            for topic, data, pub_ns in self._waiting:
                self.writer.write(topic, data, now_ns, pub_ns if pub_ns is not None else now_ns)
            self._waiting = []
        self.writer.close()
        self.get_logger().info(f'wrote {self.writer.message_count} messages to {self.output}')
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node('orbit_recorder', RecorderNode, args, user_errors=(OSError,))


if __name__ == '__main__':
    sys.exit(main())
