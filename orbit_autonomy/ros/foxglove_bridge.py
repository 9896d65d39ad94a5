"""``orbit_foxglove_bridge``: the live mission in Foxglove, over its WebSocket protocol.

No ``foxglove_bridge`` package is installable on these machines; ``foxglove-sdk``
(PyPI) serves the protocol. This node advertises every topic the recorder
records by default (or ``topics``, or ``all_topics``) as a channel with encoding
``cdr`` and the type's full ``ros2msg`` schema (``orbit_autonomy.recording.msgdefs``, the
text the MCAP recordings carry), subscribes with ``raw=True`` and passes the
CDR bytes through untouched, stamped with the node's clock (sim time). Every
``/clock`` is broadcast as the server time, so Foxglove's timeline follows the
simulator. Binds 127.0.0.1 unless ``host`` says otherwise. Knows topics and
schemas, not orbits.
"""
from __future__ import annotations

import sys

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg

from orbit_autonomy.recording import msgdefs
from orbit_autonomy.params import BRIDGE_PARAMS
from orbit_autonomy.ros.recorder_node import CLOCK_QOS, default_topics, subscription_qos
from orbit_sim.ros.interface import CLOCK_TOPIC
from orbit_sim.ros.node_main import run_node
from orbit_sim.ros.node_params import declare, default_sim_time

__all__ = ['FoxgloveBridgeNode', 'BridgeError', 'main']


class BridgeError(ValueError):
    """The server cannot start (port taken, address not available): bad start-up input."""


class FoxgloveBridgeNode(Node):
    """Serves the listed topics to Foxglove clients (see the module docstring)."""

    def __init__(self, **kwargs) -> None:
        super().__init__('orbit_foxglove_bridge', **kwargs)
        default_sim_time(self)
        v = declare(self, BRIDGE_PARAMS)
        import foxglove
        from foxglove.websocket import Capability
        self._fox = foxglove
        self.topics = [t for t in v['topics'] if t] or default_topics(v['spacecraft'])
        self.all_topics = v['all_topics']
        self.fox_context = foxglove.Context()
        try:
            self.server = foxglove.start_server(
                name='orbit_autonomy', host=v['host'], port=v['port'],
                capabilities=[Capability.Time], supported_encodings=['cdr'],
                context=self.fox_context)
        except Exception as exc:      # the SDK raises its own error type for a bind failure
            Node.destroy_node(self)
            raise BridgeError(f'cannot serve Foxglove on {v["host"]}:{v["port"]}: {exc}') \
                from None
        self.host, self.port = v['host'], self.server.port
        self.channels: dict[str, object] = {}
        self.types: dict[str, str] = {}
        self.forwarded = 0
        self._subs = {}
        self.create_subscription(ClockMsg, CLOCK_TOPIC, self._on_clock, CLOCK_QOS)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._discover()
        self.create_timer(v['discovery_period_s'], self._discover, clock=steady)
        self.get_logger().info(f'Foxglove WebSocket on ws://{self.host}:{self.port} '
                               f'({"all topics" if self.all_topics else len(self.topics)})')

    def _discover(self) -> None:
        wanted = None if self.all_topics else set(self.topics)
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or (wanted is not None and topic not in wanted):
                continue
            if wanted is None and (topic.startswith('/rosout') or topic == '/parameter_events'):
                continue
            type_name = types[0]
            pubs = [i for i in self.get_publishers_info_by_topic(topic)
                    if i.topic_type == type_name]
            if not pubs:
                continue
            try:
                cls = msgdefs.message_class(type_name)
                schema = msgdefs.message_definition(type_name)
            except msgdefs.MessageDefinitionError as exc:
                self.get_logger().warning(f'not serving {topic}: {exc}.')
                self._subs[topic] = None
                continue
            self.channels[topic] = self._fox.Channel(
                topic, message_encoding='cdr', context=self.fox_context,
                schema=self._fox.Schema(name=type_name, encoding='ros2msg',
                                        data=schema.encode()))
            self.types[topic] = type_name
            self._subs[topic] = self.create_subscription(
                cls, topic, lambda data, t=topic: self._on_message(t, data),
                subscription_qos([i.qos_profile for i in pubs]), raw=True)

    def _on_message(self, topic: str, data: bytes) -> None:
        self.channels[topic].log(bytes(data), log_time=self.get_clock().now().nanoseconds)
        self.forwarded += 1

    def _on_clock(self, msg: ClockMsg) -> None:
        self.server.broadcast_time(msg.clock.sec * 1_000_000_000 + msg.clock.nanosec)

    def destroy_node(self) -> None:
        server = getattr(self, 'server', None)
        if server is not None:
            server.stop()
            self.server = None
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node('orbit_foxglove_bridge', FoxgloveBridgeNode, args,
                    user_errors=(BridgeError,))


if __name__ == '__main__':
    sys.exit(main())
