"""Fleet negotiation over ROS: message conversion, and planner nodes agreeing in-process."""
import math
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.parameter import Parameter

from orbit_autonomy.fleet_mission import planner_parameters, sim_parameters
from orbit_planner.fleet.constellation import BUNDLED_CONSTELLATION
from orbit_planner.fleet.negotiation import FleetMessage
from orbit_planner.ros.fleet_link import fleet_to_msg, msg_to_fleet
from orbit_planner.ros.planner_node import PlannerNode
from orbit_sim.ros import interface as iface
from orbit_sim.ros.sim_node import SimNode

from rosutil import executor_with, ros_context, spin_until

NAMES = ('node1', 'node2', 'node3', 'node4')


def P(name, value):
    return Parameter(name, value=value)


def test_fleet_message_round_trips_exactly_through_named_values():
    m = FleetMessage('node1', 12.5, 3, BUNDLED_CONSTELLATION.key(), 'closed',
                     (1.5882961531, math.inf, 0.1 + 0.2), ('node1', 'node2'), 'abc123',
                     (0, -1), 1.5882961531)
    st = fleet_to_msg(m)
    keys = [kv.key for kv in st.values]
    assert keys == ['sender', 'stamp_s', 'round', 'config', 'phase', 'costs_kms', 'members',
                    'proposal', 'assignment', 'total_cost_kms']
    assert st.name == 'orbit_fleet: node1' and st.hardware_id == 'node1'
    back = msg_to_fleet(st)
    assert back == m                        # floats bit for bit (repr), inf kept


@pytest.mark.parametrize('values, word', [
    ({'sender': 'a'}, 'lacks the field'),
    ({'sender': 'a', 'stamp_s': 'x', 'round': '1', 'config': 'c', 'phase': 'collect',
      'costs_kms': '1.0', 'members': 'a', 'proposal': 'p', 'assignment': ''}, 'bad fleet'),
    ({'sender': 'a', 'stamp_s': '0', 'round': '1', 'config': 'c', 'phase': 'collect',
      'costs_kms': 'nan', 'members': 'a', 'proposal': 'p', 'assignment': ''}, 'bad cost row')])
def test_bad_fleet_messages_are_one_sentence(values, word):
    st = DiagnosticStatus(values=[KeyValue(key=k, value=v) for k, v in values.items()])
    with pytest.raises(ValueError, match=word):
        msg_to_fleet(st)


@pytest.mark.parametrize('param, value, word', [
    ('constellation_pattern', 'ring', 'pattern'), ('constellation_planes', 0, 'planes'),
    ('constellation_slots', 0, 'slots'), ('constellation_slots', 4, 'common semi-major axis'),
    ('constellation_phasing', 4, 'phasing F must be an integer in 0..3'),
    ('fleet_heartbeat_timeout_s', 0.1, 'longer than period_s'),
    ('fleet_join_timeout_s', -1.0, 'join_timeout_s')])
def test_bad_constellation_parameter_stops_start_up_with_one_sentence(param, value, word):
    with ros_context() as ctx:
        with pytest.raises(ValueError, match=word):
            PlannerNode(context=ctx, namespace='/node1', parameter_overrides=[
                P('goal', 'constellation'), P(param, value)])


@pytest.mark.parametrize('drop', [0.0, 0.3])
def test_planner_nodes_agree_on_the_optimum_over_the_fleet_topic(drop):
    """Four planner nodes and the simulator on one executor: agreement at the first slot,
    also with 30% of the received fleet messages dropped (the seeded test hook)."""
    fleet_msgs, diags = [], {}
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=[
            P(k, v) for k, v in sim_parameters().items()])
        planners = [PlannerNode(context=ctx, namespace=f'/{n}', parameter_overrides=[
            *(P(k, v) for k, v in planner_parameters().items()),
            P('fleet_test_drop_rate', drop), P('fleet_test_seed', 3)]) for n in NAMES]
        probe = rclpy_node(ctx)
        probe.create_subscription(DiagnosticStatus, iface.FLEET_TOPIC, fleet_msgs.append,
                                  iface.FLEET_QOS)

        def on_diag(arr: DiagnosticArray) -> None:
            for st in arr.status:
                if st.name.startswith('orbit_fleet: '):
                    diags[st.hardware_id] = {kv.key: kv.value for kv in st.values}
        probe.create_subscription(DiagnosticArray, iface.DIAGNOSTICS_TOPIC, on_diag,
                                  iface.STATE_QOS)
        with executor_with(ctx, sim, *planners, probe) as ex:
            t0 = time.monotonic()
            assert spin_until(ex, lambda: len(diags) == 4, 30.0), \
                f'no agreement within 30 s: {[p.fleet.agreement for p in planners]}'
            wall = time.monotonic() - t0
            # Measured 0.2-0.3 s from the nodes' creation. The planners negotiate from the
            # executor as the first slot state arrives, not after the GA kernels warm up in
            # the worker (which once took 38 s after a kernel change invalidated numba's cache).
            assert wall < 10.0
            ags = [p.fleet.agreement for p in planners]
            # Before the first maneuver: slot 0 flies idle (a finite burn there would ignite
            # before the start), and the lockstep simulator holds for slot 1's commands.
            assert sim.sim.next_slot <= 1
            assert all(sc.dv_total_kms == 0.0 for sc in sim.sim.craft.values())
    assert len({(a.members, a.assignment, a.proposal) for a in ags}) == 1
    assert ags[0].members == NAMES and ags[0].assignment == (0, 1, 2, 3)
    assert ags[0].total_cost_kms == pytest.approx(5.730, abs=0.002)   # the scipy optimum
    assert {d['hash'] for d in diags.values()} == {ags[0].proposal}
    assert [diags[n]['assigned_plane'] for n in NAMES] == ['0', '1', '2', '3']
    # Measured 0.06-0.4 s in the protocol, with and without the 30% drop (which cost a few
    # retransmissions: 20 messages against 17).
    assert all(p.fleet.wall_s < 3.0 for p in planners)
    assert (sum(p.fleet.dropped for p in planners) > 0) == (drop > 0)
    senders = {m.hardware_id for m in fleet_msgs}
    assert senders == set(NAMES)
    print(f'drop {drop}: agreement after {wall:.2f} s of wall time (spin), '
          f'{max(p.fleet.wall_s for p in planners):.2f} s in the protocol, '
          f'{len(fleet_msgs)} fleet messages')


def rclpy_node(ctx):
    from rclpy.node import Node
    return Node('fleet_probe', context=ctx)


def test_separate_processes_agree_without_a_silent_member(tmp_path):
    """orbit_sim and three of the four planners as processes, from config/constellation.yaml.

    node3's planner never starts: the other three drop it after the join timeout (5 s)
    and agree among themselves; its plane stays vacant. No process is a coordinator.
    """
    from pathlib import Path

    from rosutil import start_process, stop_process
    params = str(Path(__file__).resolve().parents[1] / 'config' / 'constellation.yaml')
    live = ['node1', 'node2', 'node4']
    procs = [start_process('orbit_sim', '--ros-args', '--params-file', params,
                           log=tmp_path / 'sim.log')]
    procs += [start_process('orbit_planner', '--ros-args', '-r', f'__ns:=/{n}',
                            '--params-file', params, '-p', 'generations:=5',
                            log=tmp_path / f'{n}.log') for n in live]
    diags = {}
    try:
        with ros_context() as ctx:
            probe = rclpy_node(ctx)

            def on_diag(arr):
                for st in arr.status:
                    if st.name.startswith('orbit_fleet: '):
                        diags[st.hardware_id] = {kv.key: kv.value for kv in st.values}
            probe.create_subscription(DiagnosticArray, iface.DIAGNOSTICS_TOPIC, on_diag,
                                      iface.STATE_QOS)
            with executor_with(ctx, probe) as ex:
                ok = spin_until(ex, lambda: len(diags) == 3, 60.0, step_s=0.1)
    finally:
        codes = [stop_process(p) for p in procs]
    logs = {f.name: f.read_text()[-1500:] for f in tmp_path.glob('*.log')}
    assert ok, f'no agreement over DDS: {diags} {logs}'
    assert {d['hash'] for d in diags.values()} == {diags['node1']['hash']}
    assert diags['node1']['assignment'] == 'node1:0,node2:1,node4:3'     # plane 2 vacant
    assert [d['dropped'] for d in diags.values()] == ['node3'] * 3
    # The first to close waited the join timeout (5 s; measured 5.0-5.3 s from its first slot
    # state); a planner that started later may adopt its closed assignment sooner.
    walls = [float(d['wall_s']) for d in diags.values()]
    assert 5.0 <= max(walls) < 8.0, walls
    assert codes == [0, 0, 0, 0], (codes, logs)


def test_a_spacecraft_without_a_plane_flies_idle_and_the_mission_goes_on():
    """One plane, two spacecraft: node2 (2.107 km/s against node1's 1.588) gets none."""
    diags = {}
    with ros_context() as ctx:
        sim_params = {k: v for k, v in sim_parameters().items()
                      if k.split('.')[0] in ('node1', 'node2')}
        sim_params['spacecraft'] = ['node1', 'node2']
        sim = SimNode(context=ctx, parameter_overrides=[P(k, v) for k, v in sim_params.items()])
        planners = [PlannerNode(context=ctx, namespace=f'/{n}', parameter_overrides=[
            *(P(k, v) for k, v in planner_parameters().items()), P('constellation_planes', 1),
            P('generations', 5), P('replan_generations', 2)]) for n in ('node1', 'node2')]
        probe = rclpy_node(ctx)

        def on_diag(arr):
            for st in arr.status:
                if st.name.startswith('orbit_fleet: '):
                    diags[st.hardware_id] = (st.level, st.message)
        probe.create_subscription(DiagnosticArray, iface.DIAGNOSTICS_TOPIC, on_diag,
                                  iface.STATE_QOS)
        with executor_with(ctx, sim, *planners, probe) as ex:
            # Slot 2 is reached only if both spacecraft's commands for slots 0 and 1 came.
            assert spin_until(ex, lambda: sim.sim.next_slot >= 2 and len(diags) == 2, 60.0), \
                (sim.sim.next_slot, diags)
            idle = dict(planners[1].commanded)
            dv2 = sim.sim.craft['node2'].dv_total_kms
    assert [planners[0].fleet.agreement.target_of(n) for n in ('node1', 'node2')] == [0, -1]
    assert set(idle) >= {0, 1} and all(not v.any() for v in idle.values())
    assert dv2 == 0.0 and sim.sim.craft['node2'].missed_slots == 0
    assert diags['node2'][0] == DiagnosticStatus.WARN and 'no plane' in diags['node2'][1]
    assert diags['node1'][0] == DiagnosticStatus.OK
