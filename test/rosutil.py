"""Helpers for launch-free ROS tests: private contexts, in-process executors, processes."""
from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

VENV_BIN = Path(sys.executable).parent


@contextlib.contextmanager
def ros_context():
    """A private rclpy context, shut down afterwards."""
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)


@contextlib.contextmanager
def executor_with(ctx, *nodes):
    """A SingleThreadedExecutor on ``ctx`` holding ``nodes``; nodes destroyed afterwards."""
    ex = SingleThreadedExecutor(context=ctx)
    for n in nodes:
        ex.add_node(n)
    try:
        yield ex
    finally:
        ex.shutdown(timeout_sec=1.0)
        for n in nodes:
            n.destroy_node()


def spin_until(ex, predicate, timeout_s: float, step_s: float = 0.01) -> bool:
    """Spin ``ex`` until ``predicate()`` is true or ``timeout_s`` of wall time passes."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        ex.spin_once(timeout_sec=step_s)
    return predicate()


def shm_files() -> set[str]:
    """Fast DDS shared-memory entries in /dev/shm."""
    try:
        return {f for f in os.listdir('/dev/shm') if 'fastrtps' in f or 'fast_datasharing' in f}
    except FileNotFoundError:
        return set()


def clean_shm(before: set[str]) -> list[str]:
    """Remove Fast DDS segments that appeared since ``before`` (left by killed processes)."""
    removed = []
    for f in sorted(shm_files() - before):
        with contextlib.suppress(FileNotFoundError):
            os.unlink(os.path.join('/dev/shm', f))
            removed.append(f)
    return removed


def start_process(exe: str, *args: str, log: Path | None = None) -> subprocess.Popen:
    """A console script of this venv, started as a user would, in its own process group."""
    out = open(log, 'wb') if log else subprocess.DEVNULL
    return subprocess.Popen([str(VENV_BIN / exe), *args], stdout=out, stderr=subprocess.STDOUT,
                            env=os.environ.copy(), start_new_session=True)


def stop_process(proc: subprocess.Popen, timeout_s: float = 10.0) -> int:
    """SIGINT (what Ctrl-C sends), then SIGKILL if it does not exit."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=timeout_s)
    return proc.returncode


def collect_rosout(node, into: list) -> None:
    """Append every /rosout record (rcl_interfaces/Log) the graph publishes to ``into`` as
    ``(logger name, level, text)``: a log line is an event a test can wait for. Transient
    local, as /rosout is published: lines logged before the match are delivered too."""
    from rcl_interfaces.msg import Log
    from rclpy.qos import DurabilityPolicy, QoSProfile
    node.create_subscription(Log, '/rosout', lambda m: into.append((m.name, m.level, m.msg)),
                             QoSProfile(depth=1000,
                                        durability=DurabilityPolicy.TRANSIENT_LOCAL))
