"""ROS adapter of the fleet negotiation: the fleet topic, a timer, diagnostics.

``FleetLink`` is handed a node. It makes the publisher and subscription on
``/fleet`` (``orbit_sim.ros.interface.FLEET_TOPIC``), converts messages, and ticks
the protocol (``orbit_planner.fleet.negotiation.FleetMember``) from a steady-clock timer:
callbacks are short and never wait. The planner's worker thread calls
``negotiate``, which starts the member and waits (on an Event, in the worker
only) until it has closed.

**Message type**: diagnostic_msgs/DiagnosticStatus, with ``name`` =
``orbit_fleet: <sender>``, ``hardware_id`` = sender and named ``values``:
``sender``, ``stamp_s`` (the sender's steady clock), ``round``, ``config``
(hash of the constellation design), ``phase`` (collect | closed), ``costs_kms``
(the sender's row over the targets, comma-separated, ``inf`` unreachable),
``members`` (comma-separated), ``proposal`` (hash of the matrix),
``assignment`` (target per member, -1 none; a target is a plane, or a (plane,
slot) of a phased pattern, plane-major) and ``total_cost_kms``. A standard type because custom
``.msg`` cannot be built here (no rosidl/colcon); DiagnosticStatus is what
``/mission`` already uses, every field is named, and Foxglove and
``ros2 topic echo`` show it as a table. Floats are written with ``repr``,
which round-trips exactly: the hash of a row is the same on every receiver.

The outcome goes to ``/diagnostics`` as ``orbit_fleet: <sc>``: the plane,
its RAAN, the slot and its u at the mission's end (a phased pattern), the whole
assignment (targets) and its hash, the rounds and the wall time.
"""
from __future__ import annotations

import math
import threading
import time
from typing import Callable, Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType

from orbit_planner.fleet.constellation import Constellation, cost_row_kms
from orbit_planner.fleet.assignment import UNASSIGNED
from orbit_planner.fleet.negotiation import Agreement, FleetMember, FleetMessage
from orbit_sim.ros import interface as iface

__all__ = ['FleetLink', 'fleet_to_msg', 'msg_to_fleet']

_PREFIX = 'orbit_fleet: '


def _floats(xs) -> str:
    return ','.join(repr(float(x)) for x in xs)


def fleet_to_msg(m: FleetMessage) -> DiagnosticStatus:
    """The fleet message as a DiagnosticStatus with named values."""
    values = {'sender': m.sender, 'stamp_s': repr(float(m.stamp_s)), 'round': str(m.round),
              'config': m.config, 'phase': m.phase, 'costs_kms': _floats(m.costs_kms),
              'members': ','.join(m.members), 'proposal': m.proposal,
              'assignment': ','.join(str(k) for k in m.assignment),
              'total_cost_kms': repr(float(m.total_cost_kms))}
    text = (f'{m.phase}: {len(m.members)} members, proposal {m.proposal}' if m.phase == 'collect'
            else 'closed: ' + ', '.join(f'{n}->{k}' for n, k in zip(m.members, m.assignment)))
    return DiagnosticStatus(level=DiagnosticStatus.OK, name=_PREFIX + m.sender,
                            hardware_id=m.sender, message=text,
                            values=[KeyValue(key=k, value=v) for k, v in values.items()])


def msg_to_fleet(msg: DiagnosticStatus) -> FleetMessage:
    """A FleetMessage from the wire; ValueError with one sentence for a bad one."""
    vals = {kv.key: kv.value for kv in msg.values}
    try:
        def split(key):
            return [x for x in vals[key].split(',') if x]
        return FleetMessage(
            sender=vals['sender'], stamp_s=float(vals['stamp_s']), round=int(vals['round']),
            config=vals['config'], phase=vals['phase'],
            costs_kms=tuple(float(x) for x in split('costs_kms')),
            members=tuple(split('members')), proposal=vals['proposal'],
            assignment=tuple(int(x) for x in split('assignment')),
            total_cost_kms=float(vals.get('total_cost_kms', 'nan')))
    except KeyError as exc:
        raise ValueError(f'fleet message lacks the field {exc.args[0]}') from None
    except ValueError as exc:
        raise ValueError(f'bad fleet message: {exc}') from None


class FleetLink:
    """The fleet topic for one planner node (see the module docstring).

    ``period_s``, ``heartbeat_timeout_s`` and ``join_timeout_s`` go to the protocol (the
    planner's ``fleet_*`` parameters); ``drop_rate`` and ``drop_seed`` are the test hook.
    """

    def __init__(self, node, craft: str, constellation: Constellation, *,
                 period_s: float = 0.2, heartbeat_timeout_s: float = 2.0,
                 join_timeout_s: float = 5.0, drop_rate: float = 0.0,
                 drop_seed: int = 0) -> None:
        self.node, self.craft, self.constellation = node, craft, constellation
        self.timing = {'period_s': period_s, 'heartbeat_timeout_s': heartbeat_timeout_s,
                       'join_timeout_s': join_timeout_s}
        # Test hook: drop this fraction of received fleet messages at random (seeded), to
        # show the protocol's retransmission over the real topic. 0 in operation.
        if not 0.0 <= drop_rate < 1.0:
            raise ValueError(f'fleet_test_drop_rate must be in [0, 1), not {drop_rate}')
        self.drop_rate = float(drop_rate)
        self._drop_rng = np.random.default_rng([int(drop_seed), *craft.encode()])
        self.dropped = 0
        FleetMember(craft, constellation.key(), [0.0], (), 0.0, **self.timing)  # checks timing
        self.member: FleetMember | None = None
        self.costs_kms: np.ndarray | None = None
        self._lock = threading.Lock()
        self._closed = threading.Event()
        self._early: dict[str, FleetMessage] = {}   # latest per sender, before we started
        self._t_start = math.nan
        self.wall_s = math.nan
        self.bad_messages = 0
        self._last_diag = -math.inf
        self.pub = node.create_publisher(DiagnosticStatus, iface.FLEET_TOPIC, iface.FLEET_QOS)
        self.diag_pub = node.create_publisher(DiagnosticArray, iface.DIAGNOSTICS_TOPIC,
                                              iface.STATE_QOS)
        node.create_subscription(DiagnosticStatus, iface.FLEET_TOPIC, self._on_msg,
                                 iface.FLEET_QOS)
        node.create_timer(0.05, self._tick, clock=Clock(clock_type=ClockType.STEADY_TIME))

    @property
    def agreement(self) -> Agreement | None:
        return self.member.agreement if self.member is not None else None

    # ------------------------------------------------------------------ worker side
    def start(self, r_km, v_kms, dv_capacity_kms: float, expected: Sequence[str], *,
              time_s: float = math.nan) -> None:
        """Join the negotiation with this state's cost row; no-op once started. Quick
        (microseconds), so the executor may call it when the first slot state arrives.
        ``time_s``: sim seconds left to the mission's end (a phased pattern's epoch)."""
        if self.member is not None:
            return
        row = cost_row_kms(self.constellation, r_km, v_kms, dv_capacity_kms, time_s=time_s)
        now = time.monotonic()
        with self._lock:
            if self.member is not None:
                return
            self.costs_kms = row
            self._t_start = now
            self.member = FleetMember(self.craft, self.constellation.key(), row, expected, now,
                                      **self.timing)
            out = []
            for msg in self._early.values():
                out += self.member.receive(msg, now)
            out += self.member.tick(now)
        self._publish(out)

    def negotiate(self, r_km, v_kms, dv_capacity_kms: float, expected: Sequence[str], *,
                  should_stop: Callable[[], bool], timeout_s: float = 60.0,
                  time_s: float = math.nan) -> Agreement | None:
        """``start`` (if not yet), then wait (worker thread) until agreement.

        Returns None if ``should_stop`` turns true or ``timeout_s`` passes.
        """
        self.start(r_km, v_kms, dv_capacity_kms, expected, time_s=time_s)
        end = time.monotonic() + timeout_s
        while not self._closed.wait(0.05):
            if should_stop() or time.monotonic() > end:
                return None
        return self.agreement

    # ------------------------------------------------------------------ executor side
    def _on_msg(self, msg: DiagnosticStatus) -> None:
        try:
            fm = msg_to_fleet(msg)
        except ValueError as exc:
            self.bad_messages += 1
            self.node.get_logger().error(f'ignored a fleet message: {exc}')
            return
        if fm.sender == self.craft:
            return
        if self.drop_rate and self._drop_rng.random() < self.drop_rate:
            self.dropped += 1
            return
        now = time.monotonic()
        with self._lock:
            if self.member is None:
                self._early[fm.sender] = fm
                return
            n_rejected = len(self.member.rejected)
            out = self.member.receive(fm, now)
            new = self.member.rejected[n_rejected:]
        for text in new:
            self.node.get_logger().warning(f'ignored a fleet member: {text}')
        self._publish(out)

    def _tick(self) -> None:
        if self.member is None:
            return
        now = time.monotonic()
        with self._lock:
            out = self.member.tick(now)
            ag = self.member.agreement
        self._publish(out)
        if ag is not None:
            if not self._closed.is_set():
                self.wall_s = ag.closed_at_s - self._t_start
                self._closed.set()
                self._log_agreement(ag)
            if now - self._last_diag > 5.0:
                self._last_diag = now
                self._publish_diag(ag)

    def _publish(self, out: list[FleetMessage]) -> None:
        for m in out:
            self.pub.publish(fleet_to_msg(m))

    def _where(self, target: int) -> str:
        return (self.constellation.target_text(target) if target != UNASSIGNED
                else 'no plane (unassigned)')

    def _log_agreement(self, ag: Agreement) -> None:
        where = self._where(ag.target_of(self.craft))
        self.node.get_logger().info(
            f'fleet agreed in {self.wall_s:.2f} s, {ag.rounds} rounds'
            f'{" (adopted)" if ag.adopted else ""}: {self.craft} flies to {where}; '
            f'assignment {dict(zip(ag.members, ag.assignment))}, total {ag.total_cost_kms:.3f}'
            f' km/s, hash {ag.proposal}')

    def _publish_diag(self, ag: Agreement) -> None:
        k = ag.target_of(self.craft)
        c, m = self.constellation, self.member
        plane, slot = c.plane_slot(k) if k != UNASSIGNED else (UNASSIGNED, UNASSIGNED)
        values = {'assigned_plane': str(plane),
                  'assigned_raan_deg': f'{c.raans_deg()[plane]:g}' if k != UNASSIGNED else '',
                  'assigned_slot': str(slot),
                  'assigned_u_deg': (f'{c.u_deg(plane, slot):g}' if k != UNASSIGNED
                                     and c.phased else ''),
                  'assignment': ','.join(f'{n}:{p}' for n, p in zip(ag.members, ag.assignment)),
                  'hash': ag.proposal, 'total_cost_kms': f'{ag.total_cost_kms:.6g}',
                  'rounds': str(ag.rounds), 'wall_s': f'{self.wall_s:.3f}',
                  'adopted': str(ag.adopted).lower(),
                  'late_joiners': ','.join(sorted(m.late_joiners)),
                  'dropped': ','.join(m.left_out()),
                  'design': self.constellation.describe()}
        level = DiagnosticStatus.WARN if m.disagreements or k == UNASSIGNED \
            else DiagnosticStatus.OK
        if m.disagreements:
            level = DiagnosticStatus.ERROR
        arr = DiagnosticArray()
        arr.header.stamp = self.node.get_clock().now().to_msg()
        arr.status.append(DiagnosticStatus(
            level=level, name=_PREFIX + self.craft, hardware_id=self.craft,
            message=(f'flies to {self._where(k)}' if k != UNASSIGNED
                     else 'no plane: holds its orbit')
            + f' (assignment {ag.proposal})',
            values=[KeyValue(key=a, value=b) for a, b in values.items()]))
        self.diag_pub.publish(arr)
