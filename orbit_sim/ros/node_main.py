"""The one ``main()`` every node of this package uses (the ros2/demos pattern).

``rclpy.init``, build the node, spin (or run a custom loop), and on the way
out destroy the node and shut down. The exit code says what happened:

* 0: the node ran until SIGINT/SIGTERM (Ctrl-C, ``ros2 run`` forwarding it,
  ``kill``) or until its own loop ended;
* 2: bad start-up input (a malformed ``--ros-args``, a bad parameter, an
  unwritable output): one sentence on stderr, never a traceback;
  a parameter the node does not have (``-p generatons:=10``) is not an error,
  as in ROS, but gets one WARN naming the closest parameter it does have;
* 1: a failure while running: logged as a run-time failure with the
  exception and where it was raised, one line.

Signals are handled here rather than by rclpy: rclpy's handler shuts the
context down from inside the signal, so a spin that is building its wait set
fails with "the given context is not valid", and a second Ctrl-C during
clean-up raises ``KeyboardInterrupt`` in the middle of closing a recording.
Here the first signal only asks the spin loop to stop; any further signal
while shutting down is ignored; the node (and with it a recording) is always
destroyed before the context is shut down.
"""
from __future__ import annotations

import contextlib
import os
import re
import signal
import sys
import tempfile
import traceback
from typing import Callable

import rclpy
import rclpy.exceptions
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.signals import SignalHandlerOptions

from orbit_sim.ros.node_params import warn_unknown_overrides

__all__ = ['GIL_SWITCH_INTERVAL_S', 'run_node', 'ros_args_error', 'destroy_configured']

#: Python's GIL switch interval for processes that run GA threads (default 5 ms). Each
#: GA thread releases the GIL in every compiled kernel call and must get it back from
#: the executor thread; at 5 ms that wait dominated (the demo took 35-52 s, at 0.1 ms
#: 21 s, same results).
GIL_SWITCH_INTERVAL_S = 1e-4

#: How long one spin step may block (s): the longest a stop request waits to be seen.
SPIN_STEP_S = 0.1

#: Exceptions that mean bad start-up input (exit 2) when raised while building the node.
STARTUP_ERRORS = (ValueError, rclpy.exceptions.ParameterException,
                  rclpy.exceptions.NameValidationException)

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def ros_args_error(exc: BaseException) -> str:
    """rcl's argument-parsing error as one sentence, without its C source locations."""
    text = str(exc).replace('failed to initialize rcl: ', '')
    text = re.sub(r',? at [^,]+\.c:\d+', '', text).strip().rstrip('.,')
    return f'cannot parse the --ros-args: {text}'


def _where(exc: BaseException) -> str:
    """'file.py:line in function' of the innermost frame that raised ``exc``."""
    frames = traceback.extract_tb(exc.__traceback__)
    if not frames:
        return 'unknown location'
    f = frames[-1]
    return f'{os.path.basename(f.filename)}:{f.lineno} in {f.name}'


class _Held:
    text = ''


@contextlib.contextmanager
def _rcl_stderr_held():
    """Hold what rcl writes to fd 2 (its own 'Failed to parse global arguments' line).

    On failure the caller prints one sentence instead; on success the held
    text is written out unchanged.
    """
    held = _Held()
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield held
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            text = tmp.read().decode(errors='replace')
            held.text = '\n'.join(line for line in text.splitlines(keepends=False)
                                  if 'Failed to parse global arguments' not in line)
            if held.text:
                held.text += '\n'


class _StopRequest:
    """Counts SIGINT/SIGTERM; the first asks the spin loop to stop, later ones are ignored."""

    def __init__(self) -> None:
        self.count = 0

    def __call__(self, signum, _frame) -> None:
        self.count += 1

    @property
    def requested(self) -> bool:
        return self.count > 0


def _spin(node, executor, running: Callable[[], bool]) -> None:
    while running():
        executor.spin_once(timeout_sec=SPIN_STEP_S)


def run_node(prog: str, make_node: Callable, args: list[str] | None = None, *,
             user_errors: tuple = (), spin: Callable | None = None) -> int:
    """Run one node until a signal (or its own loop) ends it; returns the exit code.

    ``make_node()`` builds the node: ``ValueError``, rclpy's parameter and
    name errors and ``user_errors`` raised there are bad input (exit 2).
    ``spin(node, executor, running)`` replaces the default loop if given; it
    must return soon after ``running()`` turns false, and may return a non-zero
    exit code for a failure it has already logged (e.g. in a worker thread).
    """
    stop = _StopRequest()
    previous = {s: signal.signal(s, stop) for s in _SIGNALS}
    node = executor = None
    code = 0
    try:
        try:
            with _rcl_stderr_held() as held:
                rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        except _rclpy.RCLError as exc:
            print(f'{prog}: {ros_args_error(exc)}', file=sys.stderr)
            return 2
        sys.stderr.write(held.text)
        try:
            node = make_node()
        except (*STARTUP_ERRORS, *user_errors) as exc:
            print(f'{prog}: {exc}', file=sys.stderr)
            return 2
        warn_unknown_overrides(node)      # a mistyped -p name=value deserves a WARN
        if stop.requested:
            return 0
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        try:
            result = (spin or _spin)(node, executor,
                                     lambda: not stop.requested and rclpy.ok())
            code = result if isinstance(result, int) else 0
        except ExternalShutdownException:
            pass
        except Exception as exc:  # a failure while running: not a configuration error
            code = 1
            msg = f'run-time failure, stopping: {type(exc).__name__}: {exc} (at {_where(exc)})'
            try:
                node.get_logger().error(msg)
            except Exception:  # the logger itself is gone: stderr still works
                print(f'{prog}: {msg}', file=sys.stderr)
    finally:
        # Signals stay caught (and ignored) until everything is closed.
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        if node is not None:
            try:
                node.destroy_node()
            except Exception as exc:
                print(f'{prog}: error while shutting down: {type(exc).__name__}: {exc} '
                      f'(at {_where(exc)})', file=sys.stderr)
                code = code or 1
        rclpy.try_shutdown()
        for s, handler in previous.items():
            # After a stop request the process is ending: one more signal before the
            # interpreter has exited is ignored (Python resets its own handlers to the
            # default, which kills, during finalization; SIG_IGN survives that).
            signal.signal(s, signal.SIG_IGN if stop.requested else handler)
    return code


def destroy_configured(node, entities: list, lifecycle_publishers=(), publishers=()) -> None:
    """Destroy what a managed node's configure created: ``entities`` (subscriptions,
    timers, services, guard conditions; the list is emptied) and the attributes named in
    ``lifecycle_publishers`` and ``publishers`` that it has (each removed)."""
    for e in entities:
        {'Subscription': node.destroy_subscription, 'Timer': node.destroy_timer,
         'Service': node.destroy_service,
         'GuardCondition': node.destroy_guard_condition}[type(e).__name__](e)
    entities.clear()
    for names, destroy in ((lifecycle_publishers, node.destroy_lifecycle_publisher),
                           (publishers, node.destroy_publisher)):
        for name in names:
            if hasattr(node, name):
                destroy(getattr(node, name))
                delattr(node, name)
