"""Fleet negotiation without a coordinator: share cost rows, all solve the same assignment.

Pure (numpy and the standard library), deterministic, no threads and no
rclpy: ``FleetMember`` is a state machine that takes ``FleetMessage`` values
and the time (``now_s``, passed in) and returns the messages to broadcast.
The ROS adapter (``orbit_planner.ros.fleet_link``) only moves them over a topic.

**Protocol** (every spacecraft runs the same code):

1. Every member broadcasts, every ``period_s``, a heartbeat carrying its own
   cost row (Δv to each target: each plane, or each (plane, slot) of a phased
   pattern, ``orbit_planner.fleet.constellation``), the member set
   it currently sees, and ``proposal``: a hash of (design, members, their rows).
2. A member's view is itself plus every sender heard within
   ``heartbeat_timeout_s`` (judged at the last message it heard when it has heard no
   one for longer: a deaf member does not drop everyone, ``FleetMember.members``); a
   member expected (``expected``, from ``/mission``) but never heard holds the
   negotiation open until ``join_timeout_s`` after the start, then is dropped as silent.
3. A member **closes** when nothing is pending and every other member in its
   view has sent the same proposal hash as its own: equal hashes mean equal
   member sets and equal rows, hence the same matrix, and ``solve_assignment``
   is deterministic, so all get the same assignment. It then broadcasts
   ``phase = closed`` with the assignment (every ``closed_period_s``) and never
   changes it.
4. A member that receives a closed message adopts it (closed results are
   final; it is unassigned if it is not in the closed member set). So no two
   members close on different assignments unless the fleet is partitioned for
   longer than the heartbeat timeout (then both sides see the other as dead);
   the hash on every message and on ``/diagnostics`` shows the disagreement.

A column is a **target**, whatever it stands for: a plane (one slot per
plane) or a (plane, slot) of a phased Walker pattern, numbered plane-major
(``Constellation.plane_slot``). The protocol only sees rows of equal length.

**Rules**: an unreachable target has an infinite cost and is never assigned
while an assignment with more reachable pairs exists; a dropped (silent or
dead) member's target stays vacant: the others take the optimum over the
same targets (the operator's design is not re-spread); with more members than
targets the extra ones are unassigned; a late joiner, heard after closing,
does not reopen the negotiation: it adopts the closed assignment, in which it
has no target.

**Guarantees**, with all messages eventually delivered: agreement (all members
close with the same assignment) and optimality (the least total estimated Δv,
lexicographically after the number of reachable pairs; checked against
``scipy.optimize.linear_sum_assignment``). With loss, the periodic heartbeats
retransmit: agreement comes once every member has had one message from
every other after the views settled.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np
from numpy.typing import NDArray

from orbit_planner.fleet.assignment import UNASSIGNED, proposal_hash, solve_assignment

__all__ = ['FleetMessage', 'Agreement', 'FleetMember', 'COLLECT', 'CLOSED']

COLLECT = 'collect'
CLOSED = 'closed'


# --------------------------------------------------------------------------- assignment

# --------------------------------------------------------------------------- messages

@dataclass(frozen=True)
class FleetMessage:
    """One broadcast on the fleet topic (``orbit_sim.ros.interface.FLEET_TOPIC``).

    ``costs_kms`` is the sender's own row (inf: unreachable); ``members`` the
    member set it sees (sorted); ``proposal`` the hash of the matrix it would
    solve (or, closed, the one it solved); ``assignment`` the target of each of
    ``members`` once closed (empty before); ``total_cost_kms`` its total
    (targets: the plane when there is one slot per plane).
    """

    sender: str
    stamp_s: float
    round: int
    config: str
    phase: str
    costs_kms: tuple[float, ...]
    members: tuple[str, ...]
    proposal: str
    assignment: tuple[int, ...] = ()
    total_cost_kms: float = math.nan

    def __post_init__(self) -> None:
        if self.phase not in (COLLECT, CLOSED):
            raise ValueError(f'fleet message phase must be collect or closed, not {self.phase!r}')
        if not self.sender:
            raise ValueError('fleet message without a sender')
        if self.phase == CLOSED and len(self.assignment) != len(self.members):
            raise ValueError(f'closed fleet message from {self.sender} has '
                             f'{len(self.assignment)} targets for {len(self.members)} members')
        if any(not (x >= 0) for x in self.costs_kms):   # NaN or negative
            raise ValueError(f'fleet message from {self.sender} has a bad cost row')


@dataclass(frozen=True)
class Agreement:
    """A closed negotiation: who flies to which target, and how it was reached."""

    members: tuple[str, ...]
    assignment: tuple[int, ...]        # target per member, UNASSIGNED for none
    total_cost_kms: float
    proposal: str
    closed_at_s: float
    rounds: int                        # this member's broadcasts until it closed
    adopted: bool                      # taken from another member's closed message

    def target_of(self, name: str) -> int:
        return self.assignment[self.members.index(name)] if name in self.members else UNASSIGNED


@dataclass
class _Peer:
    row: tuple[float, ...]
    last_heard_s: float
    proposal: str
    phase: str


@dataclass
class FleetMember:
    """One spacecraft's side of the negotiation (see the module docstring).

    ``costs_kms`` is this member's row; ``expected`` the names the fleet should
    have (this member included or not); ``now_s`` the start time.
    """

    name: str
    config: str
    costs_kms: Sequence[float]
    expected: Iterable[str]
    now_s: float
    period_s: float = 0.2
    heartbeat_timeout_s: float = 2.0
    join_timeout_s: float = 5.0
    closed_period_s: float = 1.0
    deaf_timeout_s: float = math.nan       # NaN: 15 heartbeat timeouts, at least 30 s
    peers: dict[str, _Peer] = field(default_factory=dict)
    agreement: Agreement | None = None
    late_joiners: set[str] = field(default_factory=set)
    disagreements: list[str] = field(default_factory=list)
    rejected: list[str] = field(default_factory=list)
    sent: int = 0
    received: int = 0

    def __post_init__(self) -> None:
        self.costs_kms = tuple(float(x) + 0.0 for x in self.costs_kms)   # + 0.0: no -0.0
        if math.isnan(self.deaf_timeout_s):
            self.deaf_timeout_s = max(30.0, 15.0 * float(self.heartbeat_timeout_s))
        if not self.costs_kms or any(not (x >= 0) for x in self.costs_kms):
            raise ValueError(f'{self.name}: the cost row must be non-empty, >= 0 or inf')
        for key in ('period_s', 'heartbeat_timeout_s', 'join_timeout_s', 'closed_period_s',
                    'deaf_timeout_s'):
            val = getattr(self, key)
            if not (math.isfinite(val) and val > 0):
                raise ValueError(f'{key} must be a positive number of seconds, not {val}')
        if self.heartbeat_timeout_s <= self.period_s:
            raise ValueError('heartbeat_timeout_s must be longer than period_s')
        if self.deaf_timeout_s <= self.heartbeat_timeout_s:
            raise ValueError('deaf_timeout_s must be longer than heartbeat_timeout_s')
        self.last_received_s = -math.inf      # the last valid message from any peer
        self.expected = frozenset(self.expected) - {self.name}
        self.start_s = float(self.now_s)
        self._next_send_s = self.start_s
        self._last_proposal = ''
        self._hash_key: tuple = ()
        self._hash = ''

    # ------------------------------------------------------------------ the view
    @property
    def closed(self) -> bool:
        return self.agreement is not None

    def members(self, now_s: float) -> tuple[str, ...]:
        """Self plus every peer heard within the heartbeat timeout, sorted.

        The silence is judged at ``now_s``, unless this member has heard no peer at all
        for longer than the heartbeat timeout (but not ``deaf_timeout_s``): then it is
        more likely deaf itself (a stalled executor: twelve planners on one, in the demo)
        than every peer dead at once, so silence is judged at the last message it heard,
        and the view keeps who was alive then. Past ``deaf_timeout_s`` it is alone.
        """
        quiet_s = now_s - self.last_received_s
        judged_s = (self.last_received_s if self.heartbeat_timeout_s < quiet_s
                    <= self.deaf_timeout_s else now_s)
        alive = {n for n, p in self.peers.items()
                 if judged_s - p.last_heard_s <= self.heartbeat_timeout_s}
        return tuple(sorted(alive | {self.name}))

    def pending(self, now_s: float) -> tuple[str, ...]:
        """Expected members never heard while the join timeout has not passed."""
        if now_s - self.start_s > self.join_timeout_s:
            return ()
        return tuple(sorted(n for n in self.expected if n not in self.peers))

    def dropped(self, now_s: float) -> tuple[str, ...]:
        """Expected or heard members not in the view: silent, dead, or not yet timed in."""
        return tuple(sorted((set(self.expected) | set(self.peers)) - set(self.members(now_s))
                            - set(self.pending(now_s))))

    def left_out(self) -> tuple[str, ...]:
        """Closed: the expected or heard members the agreement does not hold (not late joiners)."""
        if not self.closed:
            return ()
        return tuple(sorted((set(self.expected) | set(self.peers)) - set(self.agreement.members)
                            - self.late_joiners))

    def row_of(self, name: str) -> tuple[float, ...]:
        return self.costs_kms if name == self.name else self.peers[name].row

    def matrix(self, members: Sequence[str]) -> NDArray[np.float64]:
        return np.array([self.row_of(n) for n in members], dtype=np.float64)

    def proposal(self, now_s: float) -> str:
        members = self.members(now_s)
        key = tuple((n, self.row_of(n)) for n in members)
        if key != self._hash_key:          # the view rarely changes: hash it once per view
            self._hash_key = key
            self._hash = proposal_hash(self.config, members, [row for _, row in key])
        return self._hash

    # ------------------------------------------------------------------ input and time
    def receive(self, msg: FleetMessage, now_s: float) -> list[FleetMessage]:
        """Take one message; returns what to broadcast now (a proposal that changed)."""
        self.received += 1
        if msg.sender == self.name:
            return []
        if msg.config != self.config:
            self._reject(f'{msg.sender} negotiates another constellation design '
                         f'({msg.config}, ours {self.config})')
            return []
        if len(msg.costs_kms) != len(self.costs_kms):
            self._reject(f'{msg.sender} sent {len(msg.costs_kms)} costs for '
                         f'{len(self.costs_kms)} targets')
            return []
        self.last_received_s = max(self.last_received_s, float(now_s))
        if self.closed:
            if msg.sender not in self.agreement.members:
                self.late_joiners.add(msg.sender)
            elif msg.phase == CLOSED and msg.proposal != self.agreement.proposal:
                self.disagreements.append(f'{msg.sender} closed on {msg.proposal}, '
                                          f'we on {self.agreement.proposal}')
            self._heard(msg, now_s)
            return []
        self._heard(msg, now_s)
        if msg.phase == CLOSED:
            self._adopt(msg, now_s)
            return [self._message(now_s)]
        return self._step(now_s)

    def tick(self, now_s: float) -> list[FleetMessage]:
        """Advance time: drop silent members, close if agreed, broadcast when due."""
        out = [] if self.closed else self._step(now_s)
        if not out and now_s >= self._next_send_s - 1e-9:
            out = [self._message(now_s)]
        return out

    def _heard(self, msg: FleetMessage, now_s: float) -> None:
        self.peers[msg.sender] = _Peer(tuple(float(x) + 0.0 for x in msg.costs_kms), now_s,
                                       msg.proposal, msg.phase)

    def _reject(self, text: str) -> None:
        if text not in self.rejected:
            self.rejected.append(text)

    def _step(self, now_s: float) -> list[FleetMessage]:
        """Close if every member sent our proposal; broadcast at once if ours changed."""
        mine = self.proposal(now_s)
        members = self.members(now_s)
        if not self.pending(now_s) and all(self.peers[n].proposal == mine
                                           for n in members if n != self.name):
            plan, total = solve_assignment(self.matrix(members))
            self.agreement = Agreement(members, plan, total, mine, now_s, self.sent + 1, False)
            return [self._message(now_s)]
        if mine != self._last_proposal:
            return [self._message(now_s)]
        return []

    def _adopt(self, msg: FleetMessage, now_s: float) -> None:
        self.agreement = Agreement(tuple(msg.members), tuple(int(k) for k in msg.assignment),
                                   float(msg.total_cost_kms), msg.proposal, now_s,
                                   self.sent + 1, True)
        if self.name not in msg.members:
            self.late_joiners.add(self.name)

    def _message(self, now_s: float) -> FleetMessage:
        self.sent += 1
        if self.closed:
            ag = self.agreement
            self._next_send_s = now_s + self.closed_period_s
            return FleetMessage(self.name, now_s, self.sent, self.config, CLOSED, self.costs_kms,
                                ag.members, ag.proposal, ag.assignment, ag.total_cost_kms)
        self._next_send_s = now_s + self.period_s
        self._last_proposal = self.proposal(now_s)
        return FleetMessage(self.name, now_s, self.sent, self.config, COLLECT, self.costs_kms,
                            self.members(now_s), self._last_proposal)
