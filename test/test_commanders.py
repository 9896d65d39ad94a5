"""Who a lockstep hold waits for (orbit_sim/commanders.py), with explicit wall times."""
import pytest

from orbit_sim.commanders import CommanderWatch


def test_a_spacecraft_never_commanded_is_always_waited_for():
    w = CommanderWatch(grace_s=1.0)
    for t in (0.0, 5.0, 1e6):                        # planners may start later
        assert w.hold(['sat1'], lambda n: 0, t).waiting == ['sat1']
    assert not w.departed


def test_a_commander_that_left_is_waited_for_during_the_grace_then_not():
    w = CommanderWatch(grace_s=1.0)
    pubs = {'sat1': 1, 'sat2': 1}
    assert w.hold(['sat1', 'sat2'], pubs.get, 0.0).waiting == ['sat1', 'sat2']
    pubs['sat1'] = 0                                 # sat1's planner exits
    h = w.hold(['sat1', 'sat2'], pubs.get, 10.0)      # first seen without a publisher
    assert h.waiting == ['sat1', 'sat2'] and not h.departed
    assert w.hold(['sat1', 'sat2'], pubs.get, 10.999).waiting == ['sat1', 'sat2']
    h = w.hold(['sat1', 'sat2'], pubs.get, 11.0)      # the 1 s grace is over
    assert (h.waiting, h.departed, w.departed) == (['sat2'], ['sat1'], {'sat1'})
    h = w.hold(['sat1'], pubs.get, 20.0)              # reported once, then not waited for
    assert (h.waiting, h.departed) == ([], [])


def test_a_publisher_or_a_command_brings_a_departed_commander_back():
    w = CommanderWatch(grace_s=0.5)
    w.command_received('sat1')                       # a command before the graph shows it
    h = w.hold(['sat1'], lambda n: 0, 0.0)
    assert h.waiting == ['sat1']                     # the grace covers the graph's lag
    assert w.hold(['sat1'], lambda n: 0, 0.6).departed == ['sat1']
    h = w.hold(['sat1'], lambda n: 2, 1.0)            # a publisher again
    assert (h.waiting, h.back, w.departed) == (['sat1'], ['sat1'], set())
    w.hold(['sat1'], lambda n: 0, 2.0)
    w.hold(['sat1'], lambda n: 0, 3.0)
    assert w.departed == {'sat1'}
    # Back by its command alone: one that commands ahead is never missing at a hold.
    assert w.command_received('sat1') and not w.departed
    assert not w.command_received('sat1')            # already back: nothing to report
    # The grace starts again from the next time it has no publisher.
    assert w.hold(['sat1'], lambda n: 0, 10.0).waiting == ['sat1']


def test_a_negative_grace_is_one_sentence():
    with pytest.raises(ValueError, match='grace_s must be >= 0'):
        CommanderWatch(grace_s=-1.0)


def test_a_spacecraft_never_commanded_is_not_waited_for_after_a_hold_timed_out():
    """Issue #21: one planner never started must not hold every slot for the timeout."""
    w = CommanderWatch(grace_s=1.0)
    pubs = {'sat1': 1, 'sat2': 0}                    # sat2's planner was never started
    assert w.hold(['sat1', 'sat2'], pubs.get, 0.0).waiting == ['sat1', 'sat2']
    assert w.hold(['sat2'], pubs.get, 29.9).waiting == ['sat2']     # slot 0: still held
    # The simulator's hold times out (30 s) waiting for sat2: it is absent from now on.
    assert w.hold_timed_out(['sat2']) == ['sat2'] and w.absent == {'sat2'}
    assert w.hold_timed_out(['sat2']) == []                         # reported once
    h = w.hold(['sat1', 'sat2'], pubs.get, 30.0)                    # slot 1: not held for it
    assert (h.waiting, h.departed, h.back) == (['sat1'], [], [])
    assert w.hold(['sat2'], pubs.get, 1e6).waiting == [] and not w.departed
    pubs['sat2'] = 1                                 # its planner starts, late
    h = w.hold(['sat2'], pubs.get, 1e6 + 1.0)
    assert (h.waiting, h.back, w.absent) == (['sat2'], ['sat2'], set())


def test_a_timed_out_hold_for_a_commander_that_is_there_keeps_waiting_for_it():
    """A deactivated planner keeps its publisher: each slot waits for it (up to the timeout),
    so a quick autonomy off/on loses no slot. A command brings an absent one back too."""
    w = CommanderWatch(grace_s=1.0)
    pubs = {'sat1': 1, 'sat2': 0}
    w.hold(['sat1', 'sat2'], pubs.get, 0.0)
    assert w.hold_timed_out(['sat1', 'sat2']) == ['sat2']           # sat1 has a publisher
    assert w.hold(['sat1', 'sat2'], pubs.get, 30.0).waiting == ['sat1']
    assert w.command_received('sat2') and not w.absent               # a command: back
    assert not w.command_received('sat2')
    pubs['sat2'] = 0                                 # seen once: the grace applies, as before
    assert w.hold(['sat2'], pubs.get, 40.0).waiting == ['sat2']
    assert w.hold(['sat2'], pubs.get, 41.0).departed == ['sat2']
    assert w.hold_timed_out(['sat2']) == [] and not w.absent
