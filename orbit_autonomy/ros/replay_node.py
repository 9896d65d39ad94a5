"""``orbit_replay``: republishes a recording's bytes onto their topics, in order and timing.

Parameters: ``file`` (the .mcap), ``rate`` (×, default 1), ``start_offset_s``
(skip that much log time, counted from the earliest log time in the file),
``topics`` (filter; empty = all), ``loop`` (play again from the start until
stopped), and
``publish_clock`` (default true): /clock is then published from the log
times (every message, and every ``clock_period_s`` of wall time in between)
and the recorded /clock is not replayed, so nodes with ``use_sim_time``
follow the recording. Publishers use the QoS recorded in the file.

A damaged or cut file is replayed up to its last intact record, with a
warning that says how much was recovered.
"""
from __future__ import annotations

import sys
import threading
import time
from collections import deque
from typing import Callable

import yaml
from rclpy.node import Node
from rclpy.time import Time
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

from orbit_autonomy.recording import msgdefs
from orbit_autonomy.recording.mcap_io import NotMcapError, ScanResult, iter_messages, scan
from orbit_autonomy.params import REPLAY_PARAMS
from orbit_sim.ros.interface import CLOCK_QOS, CLOCK_TOPIC
from orbit_sim.ros.node_main import run_node
from orbit_sim.ros.node_params import declare, describe_builtin

#: How many of the latest per-message timing errors are kept.
TIMING_WINDOW = 10000



def qos_from_metadata(metadata: dict, warn: Callable[[str], None] | None = None
                      ) -> QoSProfile:
    """A publisher QoS from a channel's offered_qos_profiles (reliable, volatile by default);
    ``warn(sentence)`` is told when the profiles are not YAML and the default is used."""
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    try:
        profiles = yaml.safe_load(metadata.get('offered_qos_profiles', '') or '[]') or []
    except yaml.YAMLError as exc:
        if warn is not None:
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            warn(f'its offered_qos_profiles are not YAML ({first}); replaying it reliable '
                 'and volatile')
        return qos
    if profiles:
        first = profiles[0]
        rel = str(first.get('reliability', 'reliable')).lower()
        dur = str(first.get('durability', 'volatile')).lower()
        if rel in ('best_effort', '2'):
            qos.reliability = ReliabilityPolicy.BEST_EFFORT
        if dur in ('transient_local', '1'):
            qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
        depth = int(first.get('depth', 100) or 100)
        qos.depth = max(depth, 100)
    return qos


class ReplayNode(Node):
    """Plays one MCAP recording in a worker thread; ``done`` is set when it ends."""

    def __init__(self, **kwargs) -> None:
        super().__init__('orbit_replay', **kwargs)
        describe_builtin(self)
        v = declare(self, REPLAY_PARAMS)
        self.file = v['file']
        self.rate = v['rate']
        self.start_offset_s = v['start_offset_s']
        self.topic_filter = [t for t in v['topics'] if t]
        self.loop = v['loop']
        self.publish_clock = v['publish_clock']
        self.clock_period_s = v['clock_period_s']
        if not self.file:
            raise ValueError('orbit_replay needs the file parameter (-p file:=RUN.mcap)')
        if not (self.rate > 0):
            raise ValueError(f'rate must be positive, got {self.rate}')
        if self.start_offset_s < 0:
            raise ValueError('start_offset_s must be >= 0')
        self.summary: ScanResult = scan(self.file)   # raises NotMcapError / FileNotFoundError
        if not self.summary.complete:
            self.get_logger().warning(
                f'{self.file} is incomplete ({self.summary.error or "no footer"}): replaying the '
                f'{self.summary.message_count} messages recovered up to its last intact record.')
        self._pubs = {}
        for ch in self.summary.channels.values():
            if self.topic_filter and ch.topic not in self.topic_filter:
                continue
            if self.publish_clock and ch.topic == CLOCK_TOPIC:
                continue
            try:
                cls = msgdefs.message_class(ch.type_name)
            except msgdefs.MessageDefinitionError as exc:
                self.get_logger().warning(f'not replaying {ch.topic}: {exc}.')
                continue
            qos = qos_from_metadata(ch.metadata, lambda text, t=ch.topic:
                                    self.get_logger().warning(f'{t}: {text}.'))
            self._pubs[ch.id] = self.create_publisher(cls, ch.topic, qos)
        self.clock_pub = self.create_publisher(ClockMsg, CLOCK_TOPIC, CLOCK_QOS) \
            if self.publish_clock else None
        self.published = 0
        self.passes = 0
        self.error: Exception | None = None        # what stopped the replay thread, if any
        self.last_clock_ns: int | None = None     # the latest /clock published
        self.done = threading.Event()
        self._stop = threading.Event()
        #: The latest ``TIMING_WINDOW`` lateness values (s), bounded on a long or looping
        #: replay; ``timing_count`` and ``timing_max_s`` cover the whole run.
        self.timing_errors_s: deque[float] = deque(maxlen=TIMING_WINDOW)
        self.timing_count = 0
        self.timing_max_s = 0.0
        self._thread = threading.Thread(target=self._play, name='replay', daemon=True)
        self.get_logger().info(f'replaying {self.file}: {len(self._pubs)} topics, '
                               f'{self.summary.duration_s:.1f} s at ×{self.rate:g}')

    def start(self, delay_s: float = 0.0) -> None:
        """Begin playback (after ``delay_s`` wall seconds, to let subscribers match)."""
        self._delay_s = delay_s
        self._thread.start()

    def _publish_clock_at(self, ns: int) -> None:
        if self.clock_pub is not None:
            self.last_clock_ns = int(ns)
            self.clock_pub.publish(ClockMsg(clock=Time(nanoseconds=int(ns)).to_msg()))

    def _play(self) -> None:
        try:
            if self._stop.wait(getattr(self, '_delay_s', 0.0)):
                return
            while not self._stop.is_set():
                self._play_once()
                self.passes += 1
                if not self.loop:
                    break
        except Exception as exc:  # say what happened; the node stays up
            self.error = exc
            self.get_logger().error(f'run-time failure, replay stopped: {type(exc).__name__}: '
                                    f'{exc}')
        finally:
            self.done.set()

    def _play_once(self) -> None:
        wall0 = None
        last_ns = -1
        # The offset counts from the earliest log time in the file, which need not be
        # the first message in file order (the summary scan found it).
        t_start = (self.summary.start_ns or 0) + int(self.start_offset_s * 1e9)
        try:
            for ch, msg in iter_messages(self.file):
                if self._stop.is_set():
                    return
                if msg.log_time < t_start:
                    continue
                pub = self._pubs.get(ch.id)
                if pub is None:
                    continue
                if wall0 is None:
                    wall0 = time.monotonic()
                    t0 = msg.log_time
                target = wall0 + (msg.log_time - t0) * 1e-9 / self.rate
                # Sleep to the message's time, keeping /clock moving through long gaps.
                while True:
                    now = time.monotonic()
                    if now >= target or self._stop.is_set():
                        break
                    nap = min(target - now, self.clock_period_s)
                    time.sleep(nap)
                    sim_ns = t0 + int((time.monotonic() - wall0) * self.rate * 1e9)
                    if self.clock_pub is not None and sim_ns > last_ns:
                        last_ns = min(sim_ns, msg.log_time)
                        self._publish_clock_at(last_ns)
                late_s = time.monotonic() - target
                self.timing_errors_s.append(late_s)
                self.timing_count += 1
                self.timing_max_s = max(self.timing_max_s, late_s)
                if msg.log_time > last_ns:
                    self._publish_clock_at(msg.log_time)
                    last_ns = msg.log_time
                pub.publish(msg.data)
                self.published += 1
        except NotMcapError as exc:  # pragma: no cover - checked at start
            self.get_logger().error(str(exc))

    def destroy_node(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        super().destroy_node()


def _play_to_end(node: ReplayNode, executor, running) -> int:
    """Spin until the replay ends; exit code 1 if its thread failed (already logged)."""
    node.start(delay_s=1.0)
    while running() and not node.done.is_set():
        executor.spin_once(timeout_sec=0.1)
    node.get_logger().info(f'replayed {node.published} messages')
    return 1 if node.error is not None else 0


def main(args: list[str] | None = None) -> int:
    return run_node('orbit_replay', ReplayNode, args, user_errors=(OSError, NotMcapError),
                    spin=_play_to_end)


if __name__ == '__main__':
    sys.exit(main())
