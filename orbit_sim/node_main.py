"""The one ``main()`` every node of this package uses (the ros2/demos pattern).

``rclpy.init``, build the node, spin (or run a custom loop), and on the way
out destroy the node and shut down. A bad parameter or input is one sentence
on stderr and exit code 2, never a traceback; Ctrl-C exits 0.
"""
from __future__ import annotations

import sys
from typing import Callable

import rclpy
import rclpy.exceptions
from rclpy.executors import ExternalShutdownException


#: Python's GIL switch interval for processes that run GA threads (default 5 ms). Each
#: GA thread releases the GIL in every compiled kernel call and must get it back from
#: the executor thread; at 5 ms that wait dominated (the demo took 35-52 s, at 0.1 ms
#: 21 s, same results).
GIL_SWITCH_INTERVAL_S = 1e-4


def run_node(prog: str, make_node: Callable, args: list[str] | None = None, *,
             user_errors: tuple = (), spin: Callable | None = None) -> int:
    """Run one node until shutdown; ``spin(node)`` replaces ``rclpy.spin`` if given."""
    rclpy.init(args=args)
    node = None
    try:
        node = make_node()
        (spin or rclpy.spin)(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, rclpy.exceptions.ParameterException, *user_errors) as exc:
        print(f'{prog}: {exc}', file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
