"""Recorder throughput and replay timing for ``make bench`` (printed, never asserted)."""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np


def _publish_burst(n: int) -> None:
    """Child process: publish ``n`` serialized Odometry messages as fast as possible."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message

    rclpy.init()
    node = rclpy.create_node('bench_source')
    pub = node.create_publisher(Odometry, '/bench/state', QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=n, reliability=ReliabilityPolicy.RELIABLE))
    deadline = time.monotonic() + 30
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(0.5)
    payload = serialize_message(Odometry())
    for _ in range(n):
        pub.publish(payload)
    end = time.monotonic() + 10          # stay up for retransmissions
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.1)
    node.destroy_node()
    rclpy.try_shutdown()


def bench_recorder(n: int = 20000, repeats: int = 3) -> list[dict]:
    """Odometry messages/s the recorder writes for a burst of ``n`` from another process.

    The rate is counted from the first recorded message to the n-th; lost =
    published minus recorded after the burst (30 s at most).
    """
    import subprocess
    import sys

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from orbit_autonomy.ros.recorder_node import RecorderNode

    rows = []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            ctx = Context()
            rclpy.init(context=ctx, args=[])
            proc = None
            try:
                rec = RecorderNode(context=ctx, parameter_overrides=[
                    Parameter('output', value=str(Path(tmp) / 'b.mcap')),
                    Parameter('topics', value=['/bench/state']),
                    Parameter('discovery_period_s', value=0.05)])
                ex = SingleThreadedExecutor(context=ctx)
                ex.add_node(rec)
                proc = subprocess.Popen([sys.executable, '-m', 'orbit_autonomy.ros.bench_ros',
                                         '--publish', str(n)])
                first = None
                deadline = time.monotonic() + 60
                while rec.writer.message_count < n and time.monotonic() < deadline:
                    ex.spin_once(timeout_sec=0.01)
                    if first is None and rec.writer.message_count:
                        first = time.perf_counter()
                wall = time.perf_counter() - first if first else float('nan')
                got = rec.writer.message_count
                rec.destroy_node()
                ex.shutdown(timeout_sec=1.0)
            finally:
                if proc is not None:
                    proc.wait(timeout=60)
                rclpy.try_shutdown(context=ctx)
        rows.append({'messages': n, 'recorded': got, 'lost': n - got, 'wall_s': wall,
                     'msgs_per_s': got / wall})
    return rows


def bench_replay(n: int = 400, span_s: float = 4.0) -> dict:
    """How far replay's publish times are from the schedule (rate 1)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.serialization import serialize_message
    from nav_msgs.msg import Odometry

    from orbit_autonomy.recording.mcap_io import McapRecorderWriter
    from orbit_autonomy.ros.replay_node import ReplayNode

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / 'r.mcap'
        w = McapRecorderWriter(path)
        w.add_topic('/bench/state', 'nav_msgs/msg/Odometry')
        data = serialize_message(Odometry())
        for k in range(n):
            w.write('/bench/state', data, int(1e9 + k * span_s / n * 1e9), 0)
        w.close()
        ctx = Context()
        rclpy.init(context=ctx, args=[])
        try:
            node = ReplayNode(context=ctx, parameter_overrides=[Parameter('file', value=str(path))])
            ex = SingleThreadedExecutor(context=ctx)
            ex.add_node(node)
            node.start(delay_s=0.2)
            while not node.done.is_set():
                ex.spin_once(timeout_sec=0.05)
            err = np.abs(np.array(node.timing_errors_s)) * 1e3
            node.destroy_node()
            ex.shutdown(timeout_sec=1.0)
        finally:
            rclpy.try_shutdown(context=ctx)
    return {'messages': n, 'median_ms': float(np.median(err)),
            'p99_ms': float(np.percentile(err, 99)), 'max_ms': float(err.max())}


def main_bench_ros(args) -> None:
    """Print the recorder and replay figures."""
    print('== recorder: burst of small messages (nav_msgs/Odometry), goal >= 20000 msg/s, '
          'none lost')
    rows = bench_recorder(repeats=max(1, min(args.repeats, 3)))
    rates = [r['msgs_per_s'] for r in rows]
    for r in rows:
        print(f'  {r["messages"]} published, {r["recorded"]} recorded ({r["lost"]} lost) in '
              f'{r["wall_s"]:.2f} s: {r["msgs_per_s"]:.0f} msg/s')
    print(f'  median {np.median(rates):.0f} msg/s over {len(rows)} bursts')
    rep = bench_replay()
    print(f'== replay timing error at rate 1 ({rep["messages"]} messages over 4 s): median '
          f'{rep["median_ms"]:.3f} ms, p99 {rep["p99_ms"]:.3f} ms, max {rep["max_ms"]:.3f} ms')


if __name__ == '__main__':
    import sys
    if len(sys.argv) == 3 and sys.argv[1] == '--publish':
        _publish_burst(int(sys.argv[2]))
