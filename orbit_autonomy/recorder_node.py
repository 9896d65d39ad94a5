"""``orbit_recorder``: records topics to MCAP, serialized bytes untouched.

Subscribes with ``raw=True``, so the CDR bytes a publisher sent are written
as they came. QoS follows what the publishers offer (reliable when all of
them are, else best effort; transient local when all of them are), with
KEEP_ALL history on reliable topics so a burst is not dropped. Topics are
subscribed as they appear in the graph (checked every
``discovery_period_s``).
"""
from __future__ import annotations

import sys
from datetime import datetime

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from orbit_autonomy import msgdefs
from orbit_autonomy.mcap_io import McapRecorderWriter
from orbit_sim.node_main import run_node

DEFAULT_SPACECRAFT = ['sat1', 'sat2', 'sat3', 'sat4']


def default_topics(spacecraft) -> list[str]:
    """/clock, /diagnostics and every spacecraft's state, elements, plan and command."""
    out = ['/clock', '/diagnostics', '/mission']
    for sc in spacecraft:
        out += [f'/{sc}/{t}' for t in ('state', 'elements', 'plan', 'dv_command')]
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
        p = self.declare_parameter
        stamp = datetime.now().strftime('%Y%m%d_%H%M%S')
        self.output = str(p('output', f'recording_{stamp}.mcap').value)
        spacecraft = list(p('spacecraft', DEFAULT_SPACECRAFT).value)
        topics = list(p('topics', ['']).value)
        self.topics = [t for t in topics if t] or default_topics(spacecraft)
        self.all_topics = bool(p('all_topics', False).value)
        self.writer = McapRecorderWriter(
            self.output, compression=str(p('compression', 'zstd').value),
            chunk_size=int(p('chunk_size', 256 * 1024).value),
            flush_interval_s=float(p('flush_interval_s', 1.0).value))
        self._subs = {}
        self.drain_max = int(p('drain_max', 1000).value)
        self.dropped_types: set[str] = set()
        self._discover()
        self.create_timer(float(p('discovery_period_s', 0.5).value), self._discover)
        self.create_timer(min(0.25, self.writer.flush_interval_s / 2), self.writer.maybe_flush)
        self.get_logger().info(f'recording {"all topics" if self.all_topics else len(self.topics)}'
                               f' to {self.output} ({self.writer.compression})')

    def _discover(self) -> None:
        wanted = None if self.all_topics else set(self.topics)
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or (wanted is not None and topic not in wanted):
                continue
            if wanted is None and (topic.startswith('/rosout') or topic == '/parameter_events'):
                continue                               # all_topics skips ROS's own plumbing
            type_name = types[0]
            try:
                cls = msgdefs.message_class(type_name)
                offered = [i.qos_profile for i in self.get_publishers_info_by_topic(topic)]
                if not offered:
                    continue                          # wait until a publisher is seen
                self.writer.add_topic(topic, type_name, offered)
            except msgdefs.MessageDefinitionError as exc:
                if type_name not in self.dropped_types:
                    self.dropped_types.add(type_name)
                    self.get_logger().warning(f'not recording {topic}: {exc}.')
                continue
            self._subs[topic] = self.create_subscription(
                cls, topic, lambda data, info, t=topic: self._on_message(t, data, info),
                subscription_qos(offered), raw=True)
            self.get_logger().debug(f'recording {topic} ({type_name})')

    @property
    def subscribed(self) -> list[str]:
        return list(self._subs)

    def _on_message(self, topic: str, data: bytes, info) -> None:
        """Write one message, then drain what else is queued on that subscription.

        One executor callback costs ~0.3 ms in rclpy; taking the rest of a burst
        here (the same ``take_message`` call the executor makes) keeps up with
        far higher rates, and the reader's queue does not overflow.
        """
        self._write(topic, data, info)
        sub = self._subs.get(topic)
        if sub is None:
            return
        for _ in range(self.drain_max):
            with sub.handle:
                taken = sub.handle.take_message(sub.msg_type, True)
            if taken is None:
                break
            self._write(topic, taken[0], taken[1] if len(taken) > 1 else None)

    def _write(self, topic: str, data: bytes, info) -> None:
        log_ns = self.get_clock().now().nanoseconds
        pub_ns = int(info.get('source_timestamp', log_ns)) if isinstance(info, dict) else log_ns
        self.writer.write(topic, data, log_ns, pub_ns)

    def destroy_node(self) -> None:
        self.writer.close()
        self.get_logger().info(f'wrote {self.writer.message_count} messages to {self.output}')
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node('orbit_recorder', RecorderNode, args, user_errors=(OSError,))


if __name__ == '__main__':
    sys.exit(main())
