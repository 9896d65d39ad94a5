"""Who a lockstep simulator waits for: a spacecraft's commander, not one that has left.

Pure Python, no rclpy: the simulator node feeds it the publisher count of each
``/<sc>/dv_command`` it would wait for (a graph query) and the commands it
receives, and it answers which spacecraft the hold waits for.

A spacecraft is waited for unless its commander has left: its command topic had
a publisher, or a command came, and has had no publisher for ``grace_s``
(the planner shut down, was cleaned up or died; DDS reports a killed process
only after its participant lease, about 20 s with Fast DDS). The grace covers
graph updates that lag a command already received. One whose planner has not
appeared yet is waited for: planners may start after the simulator. But once a
hold has timed out for it (``hold_timed_out``) and no commander has ever
appeared, it is *absent*: it is no longer waited for, so one planner that was
never started does not stall every slot for the hold timeout. A publisher or a
command brings a departed or absent commander back.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterable

__all__ = ['CommanderWatch', 'Hold']


@dataclass
class Hold:
    """The spacecraft a hold waits for, and the commanders that left or came back now
    (``back``: a departed or absent one with a publisher again)."""

    waiting: list[str] = field(default_factory=list)
    departed: list[str] = field(default_factory=list)
    back: list[str] = field(default_factory=list)


class CommanderWatch:
    """Tracks, per spacecraft, whether someone commands it (see the module docstring)."""

    def __init__(self, grace_s: float = 1.0) -> None:
        if not grace_s >= 0:
            raise ValueError(f'grace_s must be >= 0, not {grace_s}')
        self.grace_s = float(grace_s)
        self.departed: set[str] = set()
        self.absent: set[str] = set()               # never commanded, a hold timed out
        self._seen: set[str] = set()                # had a publisher or sent a command
        self._no_publisher_since: dict[str, float] = {}

    def command_received(self, name: str) -> bool:
        """A command from ``name``'s commander; True if that brings a departed or absent one
        back."""
        self._seen.add(name)
        self._no_publisher_since.pop(name, None)
        if name in self.departed or name in self.absent:
            self.departed.discard(name)
            self.absent.discard(name)
            return True
        return False

    def hold_timed_out(self, waiting: Iterable[str]) -> list[str]:
        """A hold that waited for ``waiting`` ran out of time: those of them that never had a
        commander become absent (not waited for until one appears). Returns the newly
        absent ones, to be reported once; one that had a commander is waited for again."""
        out = [n for n in waiting if n not in self._seen and n not in self.absent]
        self.absent.update(out)
        return out

    def hold(self, missing: Iterable[str], publishers: Callable[[str], int],
             now_s: float) -> Hold:
        """Which of ``missing`` (no command for the slot yet) the hold waits for at wall time
        ``now_s``; ``publishers(name)`` is the publisher count of its command topic."""
        out = Hold()
        for name in missing:
            if publishers(name) > 0:
                self._seen.add(name)
                self._no_publisher_since.pop(name, None)
                if name in self.departed or name in self.absent:
                    self.departed.discard(name)
                    self.absent.discard(name)
                    out.back.append(name)
                out.waiting.append(name)
            elif name in self.absent:
                pass
            elif name not in self._seen:
                out.waiting.append(name)
            elif name not in self.departed:
                since = self._no_publisher_since.setdefault(name, now_s)
                if now_s - since < self.grace_s:
                    out.waiting.append(name)
                else:
                    self.departed.add(name)
                    out.departed.append(name)
        return out
