"""orbit_replay: a recording played back with its order, bytes, clock, rate, offset and loop."""
import time

import numpy as np
import pytest
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock as ClockMsg

from orbit_autonomy.recording import mcap_io
from orbit_autonomy.ros.replay_node import ReplayNode
from orbit_sim.ros import conversions as conv

from mcaputil import DEEP, _cmd, _odom, _p
from rosutil import (executor_with, ros_context, spin_until)



def _write_replay_fixture(path, n=40, dt_ns=50_000_000):
    w = mcap_io.McapRecorderWriter(path, flush_interval_s=10)
    w.add_topic('/r/state', 'nav_msgs/msg/Odometry', [DEEP])
    w.add_topic('/r/dv_command', 'geometry_msgs/msg/Vector3Stamped', [DEEP])
    w.add_topic('/clock', 'rosgraph_msgs/msg/Clock', [DEEP])
    t0 = 5_000_000_000
    sent = []
    for k in range(n):
        topic = '/r/state' if k % 2 == 0 else '/r/dv_command'
        data = serialize_message(_odom(k) if k % 2 == 0 else _cmd(k))
        w.write(topic, data, t0 + k * dt_ns, 1)
        w.write('/clock', serialize_message(ClockMsg(clock=conv.time_msg(0.0))), t0 + k * dt_ns,
                1)
        sent.append((topic, data, t0 + k * dt_ns))
    w.close()
    return sent


def _replay(path, rate, topics=(), extra=(), until=None):
    """Replay ``path`` into a sink; ``until(node)`` ends it (default: the replay is done)."""
    with ros_context() as ctx:
        node = ReplayNode(context=ctx, parameter_overrides=[
            _p('file', str(path)), _p('rate', rate), *extra] + (
                [_p('topics', list(topics))] if topics else []))
        sink = __import__('rclpy').create_node('sink', context=ctx)
        got, clocks = [], []
        for t, cls in (('/r/state', Odometry), ('/r/dv_command', Vector3Stamped)):
            sink.create_subscription(cls, t, lambda d, t=t: got.append((t, d, time.monotonic())),
                                     DEEP, raw=True)
        sink.create_subscription(ClockMsg, '/clock',
                                 lambda m: clocks.append(conv.time_s(m.clock)),
                                 QoSProfile(depth=1000,
                                            reliability=ReliabilityPolicy.BEST_EFFORT))
        with executor_with(ctx, node, sink) as ex:
            assert spin_until(ex, lambda: all(p.get_subscription_count()
                                              for p in node._pubs.values()), 20)
            node.start(delay_s=0.2)
            stop = until or (lambda n: n.done.is_set())
            assert spin_until(ex, lambda: stop(node), 60)
            node._stop.set()
            assert spin_until(ex, lambda: node.done.is_set(), 10)
            n_pub = node.published
            # Every published message arrives (reliable, on loopback) within a few ms, and
            # the last /clock (best effort, but on loopback and not dropped at these rates).
            assert spin_until(ex, lambda: len(got) >= n_pub, 5)
            if node.last_clock_ns is not None:
                spin_until(ex, lambda: clocks and clocks[-1] >= node.last_clock_ns * 1e-9, 2)
        return got, clocks, node


def test_replay_reproduces_topics_order_bytes_and_clock(tmp_path):
    path = tmp_path / 'fixture.mcap'
    sent = _write_replay_fixture(path)
    got, clocks, _ = _replay(path, rate=1.0)
    assert [(t, d) for t, d, _ in got] == [(t, d) for t, d, _ in sent]
    # /clock follows the log times (the recorded /clock, all zeros, is not replayed).
    assert clocks == sorted(clocks) and clocks[-1] == pytest.approx(sent[-1][2] * 1e-9)
    assert clocks[0] >= sent[0][2] * 1e-9 - 1e-9
    only = _replay(path, rate=4.0, topics=['/r/state'])[0]
    assert {t for t, _, _ in only} == {'/r/state'} and len(only) == 20


def test_replay_rate_multiplier_changes_wall_time(tmp_path):
    path = tmp_path / 'fixture.mcap'
    sent = _write_replay_fixture(path, n=30, dt_ns=100_000_000)   # 2.9 s of log time
    span = {}
    for rate in (1.0, 4.0):
        got, _, _ = _replay(path, rate=rate)
        span[rate] = got[-1][2] - got[0][2]
    log_span = (sent[-1][2] - sent[0][2]) * 1e-9
    assert span[1.0] == pytest.approx(log_span, rel=0.25)
    assert span[4.0] == pytest.approx(log_span / 4, rel=0.35)
    assert np.isfinite(span[1.0] / span[4.0])


def test_replay_start_offset_counts_from_the_earliest_log_time(tmp_path):
    """The first message in file order is not the earliest: the offset is from the earliest."""
    path = tmp_path / 'order.mcap'
    w = mcap_io.McapRecorderWriter(path, flush_interval_s=10)
    w.add_topic('/r/state', 'nav_msgs/msg/Odometry', [DEEP])
    times_s = [7.0] + [5.0 + 0.1 * k for k in range(40)]        # 5.0 .. 8.9 after a 7.0
    sent = []
    for k, t in enumerate(times_s):
        data = serialize_message(_odom(k))
        w.write('/r/state', data, int(t * 1e9), 1)
        sent.append((data, t))
    w.close()
    got, _, node = _replay(path, rate=4.0, extra=[_p('start_offset_s', 1.5)])
    # From 6.5 s: the 7.0 s one first (file order), then 6.5 .. 8.9 s: 26 messages.
    expected = [d for d, t in sent if t >= 5.0 + 1.5 - 1e-9]
    assert [d for _, d, _ in got] == expected and len(expected) == 26
    assert node.published == 26


def test_replay_loop_plays_again_and_keeps_timing_stats_bounded(tmp_path, monkeypatch):
    from orbit_autonomy.ros import replay_node
    monkeypatch.setattr(replay_node, 'TIMING_WINDOW', 50)
    path = tmp_path / 'fixture.mcap'
    sent = _write_replay_fixture(path, n=40, dt_ns=5_000_000)   # 0.2 s of log time
    got, _, node = _replay(path, rate=2.0, extra=[_p('loop', True)],
                           until=lambda n: n.passes >= 3)
    assert node.passes >= 3
    # Per topic: whole passes in order, then possibly part of one more (stopped mid-pass).
    # (Across the two topics the sink's executor may take two close messages either way.)
    for topic in ('/r/state', '/r/dv_command'):
        one = [d for t, d, _ in sent if t == topic]
        theirs = [d for t, d, _ in got if t == topic]
        assert theirs[:3 * len(one)] == one * 3
    assert node.published == len(got) and node.timing_count == node.published
    assert len(node.timing_errors_s) == 50                  # bounded, the latest 50
    assert node.timing_max_s >= max(node.timing_errors_s)
