"""The simulator's clock: real-time factor, free running with stalls, autostart, lockstep holds."""

import math

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry

from orbit_planner.ros.planner_node import PlannerNode
from orbit_sim.ros import conversions as conv
from orbit_sim.ros.sim_node import COMMAND_QOS, STATE_QOS, SimNode

from rosutil import (executor_with, ros_context, spin_until, start_process,
                     stop_process)

from nodeutil import BIG_TANKS, FAST_GA, P, PAPER_PLANNER


@pytest.mark.parametrize('margin', [None])     # 0.0 (the old default): 1-16 rejected here
def test_free_running_real_time_factor_mode(margin):
    """No lockstep: sim time runs at real_time_factor × wall time; commands go a slot ahead."""
    rtf = 3000.0                      # a 1200 s slot every 0.4 s of wall time
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=[
            P('spacecraft', ['sat2']), P('lockstep', False), P('real_time_factor', rtf),
            P('goal', 'polar_circular'), P('autostart', False), *BIG_TANKS[1:2]])
        # The paper's profile: this test is about timing in real time, and its cheaper
        # plans leave the most slack at 0.4 s of wall time per slot.
        planner = PlannerNode(context=ctx, namespace='/sat2', parameter_overrides=[
            *FAST_GA, *PAPER_PLANNER, P('generations', 60), P('replan_generations', 5),
            P('polish_rounds', 2),
            *([] if margin is None else [P('command_margin_s', margin)])])
        with executor_with(ctx, sim, planner) as ex:
            # Start once the planner's kernels are loaded (~1 s = 2.5 slots at this factor).
            assert spin_until(ex, lambda: planner.ready, 30)
            sim.start()
            t_wall0 = __import__('time').monotonic()
            assert spin_until(ex, lambda: sim.sim.t_s >= 6000.0, 30)
            ratio = sim.sim.t_s / (__import__('time').monotonic() - t_wall0)
            assert spin_until(ex, lambda: sim.finished, 60)
    sc = sim.sim.craft['sat2']
    # Sim time ran at about the requested factor (loose: the machine is shared).
    assert 0.5 * rtf < ratio < 1.2 * rtf
    # The first plan cannot beat slot 0 in real time (the sim does not wait); after that,
    # commands arrive a slot ahead. One more slot of slack for a slow first plan.
    assert sc.missed_slots <= 3, sc.missed_slots
    assert sc.dv_total_kms > 1.0
    # The default command margin stops each plan early enough that its command arrives
    # before its slot: none is rejected as past-slot over the whole mission.
    assert sc.rejected == 0, sc.rejected


# --------------------------------------------------------------------------- propellant, safety

# Unbundled test spacecraft given by parameters. 'doomed': perigee 50 km altitude, from
# apoapsis, descends through 100 km at t = 2554 s (between slots 2 and 3). 'leo': perigee
# 272 km, safe until commanded.
def _fly_free_running_with_stalls(rtf, stall_s, every_s, state_period_s, timeout_s=60.0):
    """A free-running sim sharing its executor with a callback that blocks ``stall_s``.

    Returns (wall seconds from start to mission end, [(wall since start, sim time)]).
    A stall is what a slow callback or a GA thread holding the GIL does to the executor;
    catching up on it takes more than one tick's 50 ms budget at these settings.
    """
    import time
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=[
            P('spacecraft', ['sat1']), P('lockstep', False), P('real_time_factor', rtf),
            P('state_period_s', state_period_s), P('autostart', False)])
        hog = __import__('rclpy').create_node('hog', context=ctx)
        hog.create_timer(every_s, lambda: time.sleep(stall_s))
        samples = []
        with executor_with(ctx, sim, hog) as ex:
            sim.start()
            wall0 = time.monotonic()
            end = wall0 + timeout_s
            while not sim.finished and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.01)
                samples.append((time.monotonic() - wall0, sim.sim.t_s))
            assert sim.finished, f'not finished within {timeout_s} s: t = {sim.sim.t_s}'
            return samples[-1][0], samples


def test_free_running_sim_time_is_factor_times_wall_time_despite_stalls():
    """Wall time a tick cannot catch up with in its budget is made up later, not lost.

    rtf 9000 with the default 60 s state period, and a 0.5 s stall every 1.0 s: catching
    up on a stall is 75 state steps of ~2 ms here, 3x the 50 ms budget of one tick.
    """
    rtf, tick_s, stall_s = 9000.0, 0.005, 0.5
    wall_s, samples = _fly_free_running_with_stalls(rtf, stall_s=stall_s, every_s=1.0,
                                                    state_period_s=60.0)
    ideal_s = 36000.0 / rtf
    # Measured here: ends 4.0-4.7 s after start (ideal 4.0 s; late when the last stall
    # falls at the end); with the anchor reset every tick (the old drift) 6.0 s. Bound:
    # one stall, its catch-up (~0.15 s) and some load, and never early.
    assert ideal_s - tick_s <= wall_s <= ideal_s + stall_s + 0.5, wall_s
    # Never ahead of factor x wall time (the sample is taken after the tick ran).
    assert all(t <= rtf * w + 1e-6 for w, t in samples)


def test_sim_with_autostart_false_starts_through_its_start_service(tmp_path):
    """orbit_sim as a process with autostart:=false waits; ~/start (std_srvs/Trigger) starts it."""
    from rosgraph_msgs.msg import Clock as ClockMsg
    from std_srvs.srv import Trigger
    from orbit_sim.ros.sim_node import CLOCK_QOS
    proc = start_process('orbit_sim', '--ros-args', '-p', 'spacecraft:=[sat1]',
                         '-p', 'autostart:=false', log=tmp_path / 'sim.log')
    try:
        with ros_context() as ctx:
            probe = __import__('rclpy').create_node('probe', context=ctx)
            clocks = []
            probe.create_subscription(ClockMsg, '/clock', clocks.append, CLOCK_QOS)
            client = probe.create_client(Trigger, '/orbit_sim/start')
            with executor_with(ctx, probe) as ex:
                assert spin_until(ex, lambda: client.service_is_ready()
                                  and probe.count_publishers('/clock') > 0, 30)

                def call():
                    future = client.call_async(Trigger.Request())
                    assert spin_until(ex, future.done, 10)
                    return future.result()
                # Not started: a running sim publishes /clock at least every 0.1 s of wall
                # time (even while it holds), so 1.5 s without one means it waits.
                spin_until(ex, lambda: bool(clocks), 1.5)
                assert clocks == []
                first = call()
                assert first.success and first.message == 'mission started at sim time 0 s'
                assert spin_until(ex, lambda: len(clocks) >= 3, 10)
                second = call()
                assert not second.success and second.message == 'the mission is already running'
    finally:
        code = stop_process(proc)
    assert code == 0, (tmp_path / 'sim.log').read_text()


def test_lockstep_timeout_flies_the_slot_idle_and_reports_it():
    """No planner for sat1: the sim holds slot 0 for lockstep_timeout_s of wall time, then
    idles; as no commander has ever appeared for sat1, slot 1 is not held for it (issue #21:
    one planner never started must not stall every slot)."""
    import time
    timeout_s = 0.6
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=[
            P('spacecraft', ['sat1', 'sat2']), P('lockstep_timeout_s', timeout_s),
            P('autostart', False),
            # Impulses: the first finite burn of a process loads the compiled burn loop
            # (~0.6 s), which would read as a hold here; this test times the holds only.
            P('sat1.thrust_n', math.inf), P('sat2.thrust_n', math.inf)])
        probe = __import__('rclpy').create_node('probe', context=ctx)
        diags = []
        probe.create_subscription(DiagnosticArray, '/diagnostics', diags.append, STATE_QOS)
        pub = probe.create_publisher(Vector3Stamped, '/sat2/dv_command', COMMAND_QOS)
        applied = {}                      # slot -> wall time it was applied
        apply_slot = sim.sim.apply_slot   # timed where it happens: slots 0 and 1 may both
                                          # fly within one spin (slot 1 holds for nobody)

        def timed_apply_slot():
            applied[sim.sim.next_slot] = time.monotonic()
            return apply_slot()
        sim.sim.apply_slot = timed_apply_slot
        with executor_with(ctx, sim, probe) as ex:
            assert spin_until(ex, lambda: pub.get_subscription_count() > 0, 20)
            # sat2 commands slots 0 and 1; sat1 never does.
            pub.publish(conv.dv_to_command([0.0, 0.2, 0.0], 0.0))
            pub.publish(conv.dv_to_command([0.0, 0.0, 0.2], 1200.0))
            assert spin_until(ex, lambda: len(sim.sim.craft['sat2'].commands) == 2, 10)
            sim.start()
            t0 = time.monotonic()
            end = t0 + 20
            while sim.sim.next_slot < 2 and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.005)
            assert sim.sim.next_slot == 2
            assert spin_until(ex, lambda: any(
                st.hardware_id == 'sat1' and st.values and
                {kv.key: kv.value for kv in st.values}['missed_slots'] == '2'
                for d in diags for st in d.status), 10)
    # Slot 0 waited the timeout for sat1 (measured ~0.61 s), not longer than 0.5 s more;
    # slot 1 (sat2's command already there) did not hold (measured 0.00x s).
    waits = [applied[0] - t0, applied[1] - applied[0]]
    assert timeout_s <= waits[0] < timeout_s + 0.5 and waits[1] < timeout_s / 2, waits
    s1, s2 = sim.sim.craft['sat1'], sim.sim.craft['sat2']
    assert s1.missed_slots == 2 and s1.dv_total_kms == 0.0      # flown idle
    assert s2.missed_slots == 0 and s2.dv_total_kms == pytest.approx(0.4)
    warn = [st for d in diags for st in d.status if st.hardware_id == 'sat1'][-1]
    assert warn.level == DiagnosticStatus.WARN


def test_lockstep_stops_waiting_for_a_commander_that_left_and_waits_again_when_one_is_back():
    """A planner that shuts down must not stall the mission by lockstep_timeout_s per slot:
    once sat1's command topic has had a publisher and has had none for the 1 s grace, the
    clock no longer holds for sat1 (sat2's commander, present, still paces the slots). A
    commander that is back, seen in the graph or by its command, is waited for again."""
    import time
    with ros_context() as ctx:
        # Impulses: the clock holds at the slot times, where the slot's state is sent again
        # (finite engines are held for half a slot earlier: test_late_commands).
        sim = SimNode(context=ctx, parameter_overrides=[
            P('spacecraft', ['sat1', 'sat2']), P('n_slots', 8), P('lockstep_timeout_s', 30.0),
            P('autostart', False), P('sat1.thrust_n', math.inf), P('sat2.thrust_n', math.inf)])
        probe = __import__('rclpy').create_node('probe', context=ctx)
        diags = []
        probe.create_subscription(DiagnosticArray, '/diagnostics', diags.append, STATE_QOS)
        sat2_stamps = []
        probe.create_subscription(Odometry, '/sat2/state',
                                  lambda m: sat2_stamps.append(conv.time_s(m.header.stamp)),
                                  STATE_QOS)
        pubs = {}

        def join(name):
            pubs[name] = probe.create_publisher(Vector3Stamped, f'/{name}/dv_command',
                                                COMMAND_QOS)
            assert spin_until(ex, lambda: pubs[name].get_subscription_count() > 0, 10)

        def command(name, k):
            pubs[name].publish(conv.dv_to_command([0.0, 0.01, 0.0], k * 1200.0))

        def holds(k):
            """True if the clock holds at slot k: while it holds, the simulator sends the
            slot's state again every second of wall time (the timeout is 30 s)."""
            return spin_until(ex, lambda: sat2_stamps.count(k * 1200.0) >= 2, 5) and \
                sim.sim.next_slot == k

        with executor_with(ctx, sim, probe) as ex:
            join('sat1')
            join('sat2')
            command('sat1', 0)
            command('sat2', 0)
            sim.start()
            assert spin_until(ex, lambda: sim.sim.next_slot >= 1, 10)
            command('sat2', 1)
            assert holds(1) and not sim.departed          # sat1's commander is there, silent
            # It leaves: slot 1 flies after the 1 s grace, not after the 30 s timeout.
            probe.destroy_publisher(pubs.pop('sat1'))
            t0 = time.monotonic()
            assert spin_until(ex, lambda: sim.sim.next_slot == 2, 10)
            assert 1.0 <= time.monotonic() - t0 < 5.0 and sim.departed == {'sat1'}
            command('sat2', 2)                             # sat2 alone paces slot 2
            assert spin_until(ex, lambda: sim.sim.next_slot == 3, 5)
            # Back in the graph, silent: slot 3 waits for it again.
            join('sat1')
            command('sat2', 3)
            assert holds(3) and not sim.departed
            probe.destroy_publisher(pubs.pop('sat1'))     # gone again: slot 3 flies idle
            assert spin_until(ex, lambda: sim.sim.next_slot == 4, 10) and sim.departed
            # Back with a command before its slot's hold: the command alone brings it back.
            join('sat1')
            command('sat1', 4)
            assert spin_until(ex, lambda: 4 in sim.sim.craft['sat1'].commands, 10)
            assert not sim.departed
            command('sat2', 4)
            assert spin_until(ex, lambda: sim.sim.next_slot == 5, 10)
            for p in list(pubs.values()):                 # both leave: the rest flies idle
                probe.destroy_publisher(p)
            assert spin_until(ex, lambda: sim.finished, 20)
            # The probe's copies of the last statuses may still be queued behind the sim.
            assert spin_until(ex, lambda: _commander_left(diags, 'sat1').get(8), 5)
    s1, s2 = sim.sim.craft['sat1'], sim.sim.craft['sat2']
    assert (s1.missed_slots, s2.missed_slots) == (6, 3)
    assert s1.dv_total_kms == pytest.approx(0.02) and s2.dv_total_kms == pytest.approx(0.05)
    # /diagnostics after each slot: commander_left for slots flown without sat1's commander.
    left = _commander_left(diags, 'sat1')
    assert (left[2], left[4], left[5], left[8]) == ('true', 'true', 'false', 'true'), left


def _commander_left(diags, name):
    """{slot_index: commander_left} of ``name``'s simulator statuses in ``diags``."""
    left = {}
    for d in diags:
        for st in d.status:
            v = {kv.key: kv.value for kv in st.values}
            if st.hardware_id == name and 'commander_left' in v:
                left[int(v['slot_index'])] = v['commander_left']
    return left


# --------------------------------------------------------------------------- planner side

