"""The simulator's safety and propellant through the nodes: diagnostics, reentry, tanks."""
import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry

from orbit_planner.ros.planner_node import PlannerNode
from orbit_sim.ros import conversions as conv
from orbit_sim.ros.sim_node import COMMAND_QOS, STATE_QOS, SimNode

from rosutil import (executor_with, ros_context, spin_until, start_process,
                     stop_process)

from nodeutil import FAST_GA, P


DOOMED_ELEMENTS = {'a_km': 7000.0, 'e': 1.0 - 6428.0 / 7000.0, 'i_deg': 51.6,
                   'raan_deg': 10.0, 'argp_deg': 30.0, 'nu_deg': 180.0}
LEO_ELEMENTS = {'a_km': 7000.0, 'e': 0.05, 'i_deg': 51.6, 'raan_deg': 10.0, 'argp_deg': 30.0,
                'nu_deg': 180.0}


def _element_params(name, elements):
    return [P(f'{name}.{k}', v) for k, v in elements.items()]


def _descent_oracle_s(r, v, t_max, r_min):
    """Independent check: DOP853 with a terminal event at |r| = r_min (two-body)."""
    from scipy.integrate import solve_ivp
    from orbit_sim.dynamics import MU_EARTH_KM3_S2 as mu

    def rhs(_t, y):
        return np.concatenate([y[3:], -mu * y[:3] / np.linalg.norm(y[:3]) ** 3])

    def event(_t, y):
        return np.linalg.norm(y[:3]) - r_min
    event.terminal, event.direction = True, -1
    sol = solve_ivp(rhs, (0, t_max), np.concatenate([r, v]), method='DOP853', rtol=1e-12,
                    atol=1e-10, events=event)
    return float(sol.t_events[0][0])


def test_sim_diagnostics_carry_mass_propellant_refusals_and_loss():
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=[
            P('spacecraft', ['sat1', 'doomed']), *_element_params('doomed', DOOMED_ELEMENTS),
            P('sat1.propellant_kg', 1), P('lockstep', False), P('autostart', False),
            P('goal', 'polar_circular')])
        probe = __import__('rclpy').create_node('probe', context=ctx)
        pub = probe.create_publisher(Vector3Stamped, '/sat1/dv_command', COMMAND_QOS)
        diags, doomed_states = [], []
        probe.create_subscription(DiagnosticArray, '/diagnostics', diags.append, STATE_QOS)
        probe.create_subscription(Odometry, '/doomed/state', doomed_states.append, STATE_QOS)
        published = _PublishCount(sim.state_pubs['doomed'])
        sim.state_pubs['doomed'] = published        # counts what the simulator sends
        with executor_with(ctx, sim, probe) as ex:
            # 1 kg cannot give the goal's 2.04 km/s: known at start-up, before any slot.
            assert set(sim._capacity_short) == {'sat1', 'doomed'}
            assert spin_until(ex, lambda: pub.get_subscription_count() > 0, 20)
            pub.publish(conv.dv_to_command([0.2, 0.0, 0.0], 0.0))   # 200 m/s needs 9.6 kg
            assert spin_until(ex, lambda: 0 in sim.sim.craft['sat1'].commands, 20)
            sim.start()
            assert spin_until(ex, lambda: sim.finished, 60)

            def last_status(name):
                return [st for d in diags for st in d.status
                        if st.name == f'orbit_sim: {name}'][-1]
            assert spin_until(ex, lambda: diags and last_status('sat1').message ==
                              'mission complete', 10)
            s1, sd = last_status('sat1'), last_status('doomed')
            v1 = {kv.key: kv.value for kv in s1.values}
            vd = {kv.key: kv.value for kv in sd.values}
            t_lost = sim.sim.craft['doomed'].lost_time_s
            # The simulator has finished: every state it sent has arrived once this many have.
            assert spin_until(ex, lambda: len(doomed_states) == published.count, 10), \
                (len(doomed_states), published.count)
    from diagnostic_msgs.msg import DiagnosticStatus
    assert s1.level == DiagnosticStatus.WARN
    assert v1['refused_burns'] == '1' and v1['lost'] == 'false'
    assert v1['propellant_left_kg'] == '1.000' and v1['propellant_used_kg'] == '0.000'
    assert v1['mass_kg'] == '151.000' and v1['dv_total_mps'] == '0.000'
    assert sd.level == DiagnosticStatus.ERROR and sd.message.startswith('lost at t = 2554.0 s')
    assert vd['lost'] == 'true' and float(vd['lost_time_s']) == pytest.approx(2554.0, abs=0.01)
    assert 'minimum altitude of 100 km' in vd['lost_reason']
    # Its state is no longer published after the loss: the last one is the crossing point.
    stamps = [conv.time_s(m.header.stamp) for m in doomed_states]
    assert stamps[-1] == pytest.approx(t_lost, abs=1e-6)
    assert max(stamps) == stamps[-1] and len(stamps) == 2554 // 60 + 2   # every 60 s, + loss
    assert published.count == len(stamps)


class _PublishCount:
    """A publisher that counts what goes through it (the sender's side of a delivery)."""

    def __init__(self, pub) -> None:
        self.pub, self.count = pub, 0

    def publish(self, msg) -> None:
        self.count += 1
        self.pub.publish(msg)


def test_closed_loop_a_spacecraft_commanded_into_reentry_is_lost_while_others_fly_on():
    """A real planner flies sat2; a probe commands 'leo' retrograde into the atmosphere."""
    n_slots = 6
    retro_kms = 0.15
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=[
            P('spacecraft', ['sat2', 'leo']), *_element_params('leo', LEO_ELEMENTS),
            P('leo.thrust_n', math.inf),        # an impulse: the oracle below is impulsive
            P('n_slots', n_slots), P('goal', 'polar_circular'), P('lockstep_timeout_s', 60.0)])
        planner = PlannerNode(context=ctx, namespace='/sat2', parameter_overrides=[
            P('goal', 'polar_circular'), *FAST_GA, P('n_slots', n_slots)])
        probe = __import__('rclpy').create_node('probe', context=ctx)
        pub = probe.create_publisher(Vector3Stamped, '/leo/dv_command', COMMAND_QOS)
        sent = set()
        leo0 = {}

        def on_sat2_state(msg):
            # At every slot state, command 'leo' for that slot: retrograde at slot 0, then
            # idle (still a command: refused once it is lost).
            t = conv.time_s(msg.header.stamp)
            k = round(t / 1200.0)
            if abs(k * 1200.0 - t) > 1e-6 or k in sent:
                return
            sent.add(k)
            sc = sim.sim.craft['leo']
            if k == 0:
                leo0['r'], leo0['v'] = sc.r_km.copy(), sc.v_kms.copy()
            u = sc.v_kms / np.linalg.norm(sc.v_kms)
            dv = -retro_kms * u if k == 0 else 0.0 * u
            pub.publish(conv.dv_to_command(dv, t))
        probe.create_subscription(Odometry, '/sat2/state', on_sat2_state, STATE_QOS)
        with executor_with(ctx, sim, planner, probe) as ex:
            assert spin_until(ex, lambda: sim.finished, 120), sim.sim.next_slot
            commanded = dict(planner.commanded)
    leo, sat2 = sim.sim.craft['leo'], sim.sim.craft['sat2']
    r_min = 6378.137 + 100.0
    t_oracle = _descent_oracle_s(leo0['r'], leo0['v'] - retro_kms * leo0['v'] /
                                 np.linalg.norm(leo0['v']), 6000.0, r_min)
    # Measured within 1e-8 s of the oracle; 1 ms margin.
    assert leo.lost and leo.lost_time_s == pytest.approx(t_oracle, abs=1e-3)
    assert 1200.0 < leo.lost_time_s < 3600.0           # between slot times
    assert leo.rejected >= 1                            # commands after the loss refused
    assert np.linalg.norm(leo.r_km) == pytest.approx(r_min, abs=1e-5)   # frozen there
    # sat2 flew every slot its planner commanded, without waiting for the lost spacecraft.
    assert not sat2.lost and sat2.missed_slots == 0 and sat2.rejected == 0
    assert len(commanded) == n_slots and sat2.dv_total_kms > 0
    assert sim.sim.complete


def test_bad_propulsion_parameters_as_a_process_exit_2_and_a_short_tank_warns(tmp_path):
    import time
    for i, (arg, text) in enumerate([
            ('sat1.isp_s:=-3', 'orbit_sim: sat1.isp_s=-3.0 must be a finite positive number'),
            ('sat2.propellant_kg:=nan',
             'orbit_sim: sat2.propellant_kg=nan must be a finite number >= 0'),
            ('sat1.a_km:=nan', 'orbit_sim: sat1.a_km=nan is not a finite number')]):
        log = tmp_path / f'bad{i}.log'
        proc = start_process('orbit_sim', '--ros-args', '-p', arg, log=log)
        assert proc.wait(timeout=60) == 2
        out = log.read_text()
        assert text in out and 'Traceback' not in out and 'not bundled' not in out, out
        assert len(out.strip().splitlines()) == 1, out
    # A tank that cannot cover the goal's textbook Δv: a WARN with the numbers at start-up.
    log = tmp_path / 'short.log'
    proc = start_process('orbit_sim', '--ros-args', '-p', 'spacecraft:=[sat1]', '-p',
                         'sat1.propellant_kg:=10', '-p', 'goal:=polar_circular', log=log)
    try:
        end = time.monotonic() + 30
        while 'textbook' not in log.read_text() and time.monotonic() < end:
            time.sleep(0.1)            # polling a log file written by another process
    finally:
        assert stop_process(proc) == 0
    assert ('[WARN]' in log.read_text() and 'sat1: 10 kg of propellant (dry 150 kg, Isp 310 s) '
            'give 196 m/s, less than the textbook 2040 m/s of goal polar_circular'
            in log.read_text()), log.read_text()




def test_each_spacecraft_of_the_simulator_node_has_its_own_execution_error_stream():
    """Issue #21: one stream for the fleet made sat2's burns shift sat1's errors. The node
    gives each spacecraft its own stream from ``seed``, so sat1 flies the same Δv whether
    or not sat2 burns."""
    def sat1_delivered(sat2_burns):
        with ros_context() as ctx:
            node = SimNode(context=ctx, parameter_overrides=[
                P('spacecraft', ['sat1', 'sat2']), P('seed', 7), P('autostart', False),
                P('exec_error_magnitude', 0.02), P('exec_error_pointing_deg', 1.0),
                P('sat1.thrust_n', math.inf), P('sat2.thrust_n', math.inf)])
            sim, out = node.sim, []
            for k in range(3):
                sim.submit_command('sat1', np.array([0.0, 0.05, 0.0]), sim.slot_time(k), 'eci')
                if sat2_burns:
                    sim.submit_command('sat2', np.array([0.05, 0.0, 0.0]), sim.slot_time(k),
                                       'eci')
                before = sim.craft['sat1'].dv_total_kms
                sim.advance_to(sim.slot_time(k))
                sim.apply_slot()
                out.append(sim.craft['sat1'].dv_total_kms - before)
            node.destroy_node()
            return out
    with_sat2, alone = sat1_delivered(True), sat1_delivered(False)
    assert with_sat2 == alone
    # The errors are there (2 % of 50 m/s is about 1 m/s), so equality is not trivial.
    assert all(abs(d - 0.05) > 1e-6 for d in alone), alone
