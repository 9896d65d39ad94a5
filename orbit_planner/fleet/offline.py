"""The negotiation without ROS: members on a simulated bus, seeded loss, and a one-call
negotiation (``negotiate_offline``) for the ROS-free constellation mission and the tests.
Pure numpy, no rclpy.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from orbit_planner.fleet.negotiation import Agreement, FleetMember, FleetMessage

__all__ = ['SimulatedBus', 'negotiate_offline']


class SimulatedBus:
    """Members exchanging messages in simulated time, with seeded loss: the test hook.

    Every ``step`` ticks each live member and delivers what was sent one step
    earlier to every other live member, dropping each (message, receiver) pair
    with probability ``loss``. A killed member stops sending and receiving (it
    dies); a member added later is a late joiner. The ROS-free mission uses it
    without loss, so the same protocol decides the assignment there as on ROS.
    """

    def __init__(self, *, loss: float = 0.0, rng: np.random.Generator | None = None,
                 dt_s: float = 0.05) -> None:
        if not 0.0 <= loss < 1.0:
            raise ValueError(f'loss must be in [0, 1), not {loss}')
        if loss > 0 and rng is None:
            raise ValueError('a lossy bus needs a numpy Generator (seeded)')
        self.loss, self.rng, self.dt_s = loss, rng, dt_s
        self.members: dict[str, FleetMember] = {}
        self.dead: set[str] = set()
        self.in_flight: list[FleetMessage] = []
        self.log: list[FleetMessage] = []
        self.dropped = 0

    def add(self, member: FleetMember) -> None:
        self.members[member.name] = member

    def kill(self, name: str) -> None:
        self.dead.add(name)

    def live(self) -> list[FleetMember]:
        return [m for n, m in self.members.items() if n not in self.dead]

    def step(self, now_s: float) -> None:
        arriving, self.in_flight = self.in_flight, []
        for msg in arriving:
            for m in self.live():
                if m.name == msg.sender:
                    continue
                if self.loss and self.rng.random() < self.loss:
                    self.dropped += 1
                    continue
                self._send(m.receive(msg, now_s))
        for m in self.live():
            self._send(m.tick(now_s))

    def _send(self, msgs: list[FleetMessage]) -> None:
        self.in_flight += msgs
        self.log += msgs

    def run(self, start_s: float, end_s: float, until=None) -> float:
        """Step from ``start_s`` until ``until()`` (default: every live member closed) or
        ``end_s``; returns the time reached."""
        until = until or (lambda: all(m.closed for m in self.live()))
        k = 0
        now = start_s
        while now <= end_s + 1e-9:
            self.step(now)
            if until():
                return now
            k += 1
            now = start_s + k * self.dt_s
        return now


def negotiate_offline(rows: dict[str, Sequence[float]], config: str, *, start_s: float = 0.0,
                      timeout_s: float = 30.0, **member_kw) -> tuple[dict[str, Agreement], dict]:
    """Run the protocol for ``rows`` (name → cost row) on a lossless simulated bus.

    Returns each member's agreement and the exchange's figures (simulated
    seconds, messages, the largest round). For the ROS-free mission.
    """
    bus = SimulatedBus()
    for name, row in rows.items():
        bus.add(FleetMember(name, config, row, rows, start_s, **member_kw))
    end = bus.run(start_s, start_s + timeout_s)
    open_ = [m.name for m in bus.live() if not m.closed]
    if open_:
        raise RuntimeError(f'the negotiation did not close within {timeout_s:g} s: '
                           f'{", ".join(open_)} still open')
    ags = {n: m.agreement for n, m in bus.members.items()}
    return ags, {'sim_s': end - start_s, 'messages': len(bus.log),
                 'rounds': max(a.rounds for a in ags.values())}

