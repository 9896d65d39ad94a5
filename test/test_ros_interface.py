"""What a ROS 2 user expects (issue #12): described and guarded parameters, a latched plan,
~/replan, the lifecycle autonomy switch, run-time retargeting, /orbits and the Foxglove bridge.

In-process nodes on private contexts; the standard services (set_parameters,
change_state, ~/replan) are called through clients, as ros2cli calls them.
"""
import json
import math
import struct
import time

import numpy as np
import pytest
from geometry_msgs.msg import Vector3Stamped
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from nav_msgs.msg import Odometry
from rcl_interfaces.srv import DescribeParameters, ListParameters, SetParameters
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from orbit_planner.search.profiles import ga_config
from orbit_planner.ros.planner_node import PlannerNode
from orbit_sim.ros import conversions as conv
from orbit_sim.ros import interface as iface
from orbit_sim.goals import fitness, goal_from_name
from orbit_sim.ros.sim_node import SimNode

from rosutil import executor_with, ros_context, spin_until


def P(name, value):
    return Parameter(name, value=value)


# Small GA budgets (fuel profile): cheap plans; the retarget test measured its margins.
SMALL = [P('generations', 15), P('pop_size', 20), P('elite', 4), P('replan_generations', 5),
         P('polish_rounds', 5), P('plan_deadline_s', 120.0), P('mission_wait_s', 30.0)]


def call(ex, client, request, timeout_s=30.0):
    """Call a service as ros2cli does and spin until the answer (a deadline, no sleeps)."""
    assert client.wait_for_service(timeout_sec=timeout_s)
    fut = client.call_async(request)
    assert spin_until(ex, fut.done, timeout_s), f'{client.srv_name}: no answer'
    return fut.result()


def set_param(ex, probe, node_name, name, value):
    cli = probe.create_client(SetParameters, f'{node_name}/set_parameters')
    req = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    return call(ex, cli, req).results[0]


# --------------------------------------------------------------------------- parameters

def _replay_file(tmp_path):
    from rclpy.serialization import serialize_message
    from orbit_autonomy.recording import mcap_io
    from orbit_sim.ros.interface import STATE_QOS
    path = tmp_path / 'one.mcap'
    w = mcap_io.McapRecorderWriter(str(path), flush_interval_s=10)
    w.add_topic('/x/state', 'nav_msgs/msg/Odometry', [STATE_QOS])
    w.write('/x/state', serialize_message(conv.state_to_odometry([7000.0, 0, 0], [0, 7.5, 0],
                                                                 0.0, 'x')), 1_000_000_000, 1)
    w.close()
    return str(path)


def test_every_parameter_of_every_node_has_a_descriptor_with_its_constraints(tmp_path):
    from orbit_autonomy.ros.foxglove_bridge import FoxgloveBridgeNode
    from orbit_autonomy.ros.recorder_node import RecorderNode
    from orbit_autonomy.ros.replay_node import ReplayNode
    from orbit_sim.ros.markers_node import MarkersNode
    with ros_context() as ctx:
        nodes = [SimNode(context=ctx, parameter_overrides=[P('autostart', False)]),
                 PlannerNode(context=ctx, namespace='/sat1'),
                 MarkersNode(context=ctx),
                 RecorderNode(context=ctx, parameter_overrides=[
                     P('output', str(tmp_path / 'r.mcap'))]),
                 ReplayNode(context=ctx, parameter_overrides=[P('file', _replay_file(tmp_path))]),
                 FoxgloveBridgeNode(context=ctx, parameter_overrides=[P('port', 0)])]
        probe = __import__('rclpy').create_node('probe', context=ctx)
        with executor_with(ctx, *nodes, probe) as ex:
            seen = {}
            for node in nodes:
                fq = node.get_fully_qualified_name()
                names = call(ex, probe.create_client(ListParameters, f'{fq}/list_parameters'),
                             ListParameters.Request()).result.names
                descs = call(ex, probe.create_client(DescribeParameters,
                                                     f'{fq}/describe_parameters'),
                             DescribeParameters.Request(names=names)).descriptors
                seen[fq] = {d.name: d for d in descs}
                missing = [d.name for d in descs if not d.description.strip()]
                assert not missing, f'{fq}: no description for {missing}'
    sim, planner = seen['/orbit_sim'], seen['/sat1/orbit_planner']
    g = planner['generations']
    # ros2 param describe shows the range (0 = the profile's value, in the range) and more.
    assert g.integer_range[0].from_value == 0 and g.integer_range[0].to_value == 100000
    assert '1 to 100000' in g.additional_constraints and not g.read_only
    assert planner['plan_deadline_s'].floating_point_range[0].from_value == pytest.approx(0.001)
    assert 'wall seconds' in planner['plan_deadline_s'].description
    assert "one of 'custom'" in planner['goal'].additional_constraints
    for ro in ('spacecraft', 'backend', 'slot_s', 'n_slots', 'propellant_kg', 'autostart'):
        assert planner[ro].read_only, ro
    for ro in ('spacecraft', 'truth_model', 'slot_s', 'n_slots', 'start_time_s', 'sat1.a_km'):
        assert sim[ro].read_only, ro
    assert not sim['lockstep_timeout_s'].read_only
    assert '[km]' in sim['sat1.a_km'].description and sim['sat1.a_km'].dynamic_typing
    assert sim['state_period_s'].floating_point_range[0].to_value == 1e6
    assert seen['/orbit_foxglove_bridge']['host'].read_only
    assert 'sim time' in planner['use_sim_time'].description


def test_a_bad_set_is_refused_with_the_reason_and_a_good_one_takes_effect():
    with ros_context() as ctx:
        planner = PlannerNode(context=ctx, namespace='/sat1')
        sim = SimNode(context=ctx, parameter_overrides=[P('autostart', False),
                                                        P('spacecraft', ['sat1'])])
        probe = __import__('rclpy').create_node('probe', context=ctx)
        with executor_with(ctx, planner, sim, probe) as ex:
            fq = '/sat1/orbit_planner'
            res = set_param(ex, probe, fq, 'generations', -5)      # ros2 param set … -5
            assert not res.successful
            # ROS checks the descriptor's range first, in its own words (as for nav2's).
            assert res.reason == 'Parameter generations out of range. Min: 0, Max: 100000, ' \
                'value: -5'
            res = set_param(ex, probe, fq, 'pop_size', 3)           # in ROS's range, not ours
            assert not res.successful and 'pop_size = 3 is out of range' in res.reason
            res = set_param(ex, probe, fq, 'elite', 500)            # inconsistent: >= pop_size
            assert not res.successful and res.reason == 'elite must be in [0, pop_size)'
            res = set_param(ex, probe, fq, 'goal', 'custom')        # no target_* given
            assert not res.successful and "goal 'custom' needs at least one target_*" in \
                res.reason
            res = set_param(ex, probe, fq, 'backend', 'numpy')      # read-only
            assert not res.successful and 'read-only' in res.reason
            res = set_param(ex, probe, fq, 'goal_tolerance', math.nan)   # NaN = unset: fine
            assert res.successful
            assert planner.get_parameter('generations').value == 0  # nothing changed
            assert planner.base_config.generations == ga_config('fuel').generations  # profile's
            res = set_param(ex, probe, fq, 'generations', 33)
            assert res.successful and planner.base_config.generations == 33
            res = set_param(ex, probe, fq, 'goal', 'raan_circular')
            assert res.successful and planner.goal.name == 'raan_circular'
            # The simulator: read-only grid, a dynamic hold timeout with its range.
            res = set_param(ex, probe, '/orbit_sim', 'n_slots', 10)
            assert not res.successful and 'read-only' in res.reason
            res = set_param(ex, probe, '/orbit_sim', 'lockstep_timeout_s', -1.0)
            assert not res.successful and 'out of range' in res.reason
            res = set_param(ex, probe, '/orbit_sim', 'lockstep_timeout_s', 5.0)
            assert res.successful and sim.lockstep_timeout_s == 5.0


# --------------------------------------------------------------------------- plan, ~/replan

def test_a_late_subscriber_gets_the_latched_plan_and_replan_answers_with_the_fitness():
    with ros_context() as ctx:
        planner = PlannerNode(context=ctx, namespace='/sat1', parameter_overrides=[
            *SMALL, P('n_slots', 30), P('slot_s', 1200.0), P('mission_start_s', 0.0)])
        probe = __import__('rclpy').create_node('probe', context=ctx)
        pub = probe.create_publisher(Odometry, '/sat1/state', iface.STATE_QOS)
        with executor_with(ctx, planner, probe) as ex:
            assert spin_until(ex, lambda: pub.get_subscription_count() > 0 and planner.ready,
                              30)
            r, v = np.array([10000.0, 0, 0]), np.array([0, 6.0, 1.5])
            pub.publish(conv.state_to_odometry(r, v, 0.0, 'sat1'))
            # One plan, of slots 1.. (slot 0 flies idle: a finite burn there would ignite
            # before the state was measured).
            assert spin_until(ex, lambda: len(planner.history) >= 1 and not planner.busy, 60)
            # Joins after the plan went out (as `ros2 topic echo` started later would).
            late = []
            probe.create_subscription(MultiDOFJointTrajectory, '/sat1/plan', late.append,
                                      iface.PLAN_QOS)
            assert spin_until(ex, lambda: late, 10), 'the late subscriber got no plan'
            t0, _, _, _ = conv.msg_to_plan(late[0])
            assert t0 == 1200.0                   # the current plan (from slot 1), not slot 0's
            # ~/replan: from the latest state (slot 0's), after the last command (slot 1).
            ans = call(ex, probe.create_client(Trigger, '/sat1/orbit_planner/replan'),
                       Trigger.Request(), timeout_s=60)
            h = planner.history[-1]
            assert ans.success and h['slot'] == 2
            assert f'fitness {h["fitness"]:.6g}' in ans.message
            assert ans.message.startswith('replanned slots 2..29 from the state at t = 0 s')
            # And it is published. Depth 1: the late subscriber got exactly one latched plan
            # before it (one publisher, delivered in order), so the replan's is the second.
            assert spin_until(ex, lambda: any(conv.msg_to_plan(m)[0] == 2400.0 for m in late),
                              10)
            assert [conv.msg_to_plan(m)[0] for m in late] == [1200.0, 2400.0]


# --------------------------------------------------------------------------- lifecycle

def test_deactivate_stops_commands_and_activate_replans_from_the_next_slot():
    """The autonomy-off switch through the standard change_state service."""
    # Room after the first off/on: a planner that keeps its plans commands a slot in ms, so
    # the sim can fly several slots while a service call round-trips.
    N_SLOTS = 16
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=[
            P('spacecraft', ['sat2']), P('n_slots', N_SLOTS), P('lockstep_timeout_s', 60.0),
            P('autostart', False)])
        # Replanning every slot keeps the GA busy at each hold (kept plans take ms).
        planner = PlannerNode(context=ctx, namespace='/sat2', parameter_overrides=[
            *SMALL, P('replan_when', 'every_slot')])
        probe = __import__('rclpy').create_node('probe', context=ctx)
        sent = []                                     # (slot, wall time)
        probe.create_subscription(
            Vector3Stamped, '/sat2/dv_command',
            lambda m: sent.append((round(conv.time_s(m.header.stamp) / 1200.0),
                                   time.monotonic())), iface.COMMAND_QOS)
        change = probe.create_client(ChangeState, '/sat2/orbit_planner/change_state')
        get = probe.create_client(GetState, '/sat2/orbit_planner/get_state')

        def transition(tid):
            assert call(ex, change, ChangeState.Request(transition=Transition(id=tid))).success
            return call(ex, get, GetState.Request()).current_state.label

        with executor_with(ctx, sim, planner, probe) as ex:
            assert call(ex, get, GetState.Request()).current_state.label == 'active'
            # The probe hears every command: start once it and the sim are matched.
            assert spin_until(ex, lambda: planner.cmd_pub.get_subscription_count() >= 2, 20)
            sim.start()
            # 1. Off while the GA computes the command the (patient) sim holds for, then on
            # again at once: that slot is planned again and commanded, not lost.
            assert spin_until(ex, lambda: sim.sim.next_slot >= 1 and planner.busy, 60)
            k_hold = sim.sim.next_slot
            assert transition(Transition.TRANSITION_DEACTIVATE) == 'inactive'
            assert spin_until(ex, lambda: not planner.busy, 20)   # the GA stopped
            assert transition(Transition.TRANSITION_ACTIVATE) == 'active'
            assert spin_until(ex, lambda: sim.sim.next_slot > k_hold, 30)
            assert sim.sim.craft['sat2'].missed_slots == 0
            # 2. Off, then an impatient sim (0.3 s holds, set at run time): slots fly idle.
            # Off first: the (still patient) sim then holds at the first slot not commanded.
            assert transition(Transition.TRANSITION_DEACTIVATE) == 'inactive'
            t_off = time.monotonic()
            assert set_param(ex, probe, '/orbit_sim', 'lockstep_timeout_s', 0.3).successful
            k_off = sim.sim.next_slot
            assert k_off + 3 < N_SLOTS, k_off
            assert spin_until(ex, lambda: sim.sim.next_slot >= k_off + 3, 30)
            # No command was sent after the transition returned (0.1 s allows for one in
            # flight in DDS, ms; the sim's three 0.3 s timeouts come later).
            late = [k for k, t in sent if t > t_off + 0.1]
            assert not late, late
            idle = sim.sim.craft['sat2'].missed_slots
            assert idle >= 2
            # Back to a patient hold, then autonomy on: it plans from the next slot state.
            assert set_param(ex, probe, '/orbit_sim', 'lockstep_timeout_s', 60.0).successful
            assert transition(Transition.TRANSITION_ACTIVATE) == 'active'
            k_on = sim.sim.next_slot
            assert spin_until(ex, lambda: sim.finished, 120)
            # The sim took the last slot's command first; the probe's copy may still be queued.
            spin_until(ex, lambda: any(k == N_SLOTS - 1 for k, _ in sent), 5)
    # Active again: commands for every slot from the one it was activated at, planned anew.
    after = sorted({k for k, t in sent if t > t_off + 0.1})
    assert after and after[0] <= k_on + 1 and after[-1] == N_SLOTS - 1
    assert [h for h in planner.history if h['slot'] >= k_on]
    # Slots flown idle while off are not retried: the grid moved on.
    assert sim.sim.craft['sat2'].missed_slots <= idle + 1


def test_autostart_false_waits_unconfigured_for_the_transitions():
    with ros_context() as ctx:
        planner = PlannerNode(context=ctx, namespace='/sat1',
                              parameter_overrides=[P('autostart', False)])
        probe = __import__('rclpy').create_node('probe', context=ctx)
        change = probe.create_client(ChangeState, '/sat1/orbit_planner/change_state')
        get = probe.create_client(GetState, '/sat1/orbit_planner/get_state')
        with executor_with(ctx, planner, probe) as ex:
            assert call(ex, get, GetState.Request()).current_state.label == 'unconfigured'
            # Nothing is offered before configure: no plan topic, no ~/replan, no worker.
            assert probe.count_publishers('/sat1/plan') == 0 and planner.worker is None
            for tid, label in ((Transition.TRANSITION_CONFIGURE, 'inactive'),
                               (Transition.TRANSITION_ACTIVATE, 'active'),
                               (Transition.TRANSITION_DEACTIVATE, 'inactive'),
                               (Transition.TRANSITION_CLEANUP, 'unconfigured')):
                req = ChangeState.Request(transition=Transition(id=tid))
                assert call(ex, change, req).success
                assert call(ex, get, GetState.Request()).current_state.label == label
                if label == 'inactive' and tid == Transition.TRANSITION_CONFIGURE:
                    assert spin_until(ex, lambda: probe.count_publishers('/sat1/plan') == 1, 10)
                    ans = call(ex, probe.create_client(Trigger, '/sat1/orbit_planner/replan'),
                               Trigger.Request())
                    assert not ans.success and ans.message == \
                        'cannot replan: the planner is not active'
            assert planner.worker is None and not planner.active


# --------------------------------------------------------------------------- retarget

def test_a_goal_set_at_run_time_retargets_and_the_true_orbit_meets_it():
    """polar_circular, then at slot 15 `ros2 param set … goal sma_circular`: met at the end."""
    budget = [P('generations', 25), P('pop_size', 24), P('elite', 4),
              P('replan_generations', 10), P('plan_deadline_s', 120.0), P('mission_wait_s', 30.0)]
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=[P('spacecraft', ['sat2']),
                                                        P('goal', 'polar_circular'),
                                                        P('lockstep_timeout_s', 120.0)])
        planner = PlannerNode(context=ctx, namespace='/sat2', parameter_overrides=budget)
        probe = __import__('rclpy').create_node('probe', context=ctx)
        with executor_with(ctx, sim, planner, probe) as ex:
            assert spin_until(ex, lambda: sim.sim.next_slot >= 15, 120)
            dv_at_switch = sim.sim.craft['sat2'].dv_total_kms
            first_plans = list(planner.history)
            res = set_param(ex, probe, '/sat2/orbit_planner', 'goal', 'sma_circular')
            assert res.successful
            set_param(ex, probe, '/orbit_sim', 'goal', 'sma_circular')   # scored as such
            assert spin_until(ex, lambda: sim.finished, 180)
    el = sim.sim.elements('sat2')
    sc = sim.sim.craft['sat2']
    f_new = float(fitness(goal_from_name('sma_circular'), el))
    # Measured: fitness 0.0050, a 15034 km, e 0.0028, i 83.7° at the end, Δv 1.6 km/s (the
    # ROS-free loop with this budget: the same fitness to 1e-14). The goal's tolerance (0.01)
    # is the bound.
    assert f_new < 0.01, (f_new, el)
    assert abs(el.a_km - 15000.0) < 150.0
    # The first half flew a polar plan (its predicted fitness within the tolerance; measured
    # 0.0024 for 1.64 km/s, of which 0.20 km/s before slot 15: the refined plan turns the
    # plane late, where it is cheapest, so i at the switch is no measure), then the plan
    # changed goal.
    assert first_plans and first_plans[0]['fitness'] <= 0.01 and dv_at_switch > 0.05
    assert any(h['slot'] >= 15 for h in planner.history)
    assert sc.refused_burns == 0 and sc.rejected == 0


# --------------------------------------------------------------------------- /orbits

def test_orbits_markers_are_finite_in_eci_with_stable_ids():
    from orbit_sim.ros.markers_node import MarkersNode
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=[P('spacecraft', ['sat1', 'sat3']),
                                                        P('n_slots', 3)])
        planners = [PlannerNode(context=ctx, namespace=f'/{n}', parameter_overrides=SMALL)
                    for n in ('sat1', 'sat3')]
        markers = MarkersNode(context=ctx)
        probe = __import__('rclpy').create_node('probe', context=ctx)
        got = []
        probe.create_subscription(MarkerArray, '/orbits', got.append, iface.ORBITS_QOS)
        with executor_with(ctx, sim, *planners, markers, probe) as ex:
            assert spin_until(ex, lambda: sim.finished and markers.plans.keys() ==
                              {'sat1', 'sat3'}, 120)
            # The last publication has arrived (its stamp is the node's last one).
            assert spin_until(ex, lambda: got and len(got[-1].markers) > 1 and
                              conv.time_s(got[-1].markers[0].header.stamp) ==
                              pytest.approx(markers._last_t, abs=1e-6), 10)
    keys = [(m.ns, m.id) for m in got[-1].markers]
    assert len(keys) == len(set(keys))
    assert ('earth', 0) in keys and ('sat1/orbit', 0) in keys and ('sat3/path', 0) in keys
    # Every update names the same ns/ids (a viewer replaces rather than accumulates).
    full = [a for a in got if len(a.markers) == len(got[-1].markers)]
    assert all([(m.ns, m.id) for m in a.markers] == keys for a in full)
    assert {k for k in keys if k[0].endswith('/burns')} == \
        {(f'{n}/burns', k) for n in ('sat1', 'sat3') for k in range(3)}
    for arr in got:
        for m in arr.markers:
            assert m.header.frame_id == 'eci'
            pts = np.array([[p.x, p.y, p.z] for p in m.points] or np.zeros((0, 3)))
            assert np.all(np.isfinite(pts))
            if m.ns == 'earth':
                assert m.type == Marker.SPHERE and m.scale.x == pytest.approx(2 * 6378137.0)
    # The orbit line strip in metres: the points lie between sat3's perigee and apogee.
    orbit = next(m for m in got[-1].markers if m.ns == 'sat3/orbit')
    radii = np.linalg.norm([[p.x, p.y, p.z] for p in orbit.points], axis=1) / 1000.0
    from orbit_sim.dynamics import elements_from_state
    r3, v3, _ = markers.drawn['sat3']                   # the state it drew last (a newer
    # one within markers' period is not drawn: comparing with it failed once on CI)
    el = elements_from_state(r3, v3)
    assert radii.min() == pytest.approx(el.a_km * (1 - el.e), rel=1e-3)
    assert radii.max() == pytest.approx(el.a_km * (1 + el.e), rel=1e-3)


# --------------------------------------------------------------------------- Foxglove

def test_foxglove_bridge_advertises_schemas_and_passes_cdr_through():
    from rclpy.serialization import deserialize_message
    from websockets.sync.client import connect

    from orbit_autonomy.recording import msgdefs
    from orbit_autonomy.ros.foxglove_bridge import FoxgloveBridgeNode
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=[P('spacecraft', ['sat1']),
                                                        P('autostart', False)])
        bridge = FoxgloveBridgeNode(context=ctx, parameter_overrides=[
            P('port', 0), P('spacecraft', ['sat1']), P('discovery_period_s', 0.1)])
        with executor_with(ctx, sim, bridge) as ex:
            assert bridge.host == '127.0.0.1' and bridge.port > 0
            assert spin_until(ex, lambda: '/sat1/state' in bridge.channels, 10)
            with connect(f'ws://127.0.0.1:{bridge.port}',
                         subprotocols=['foxglove.sdk.v1', 'foxglove.websocket.v1']) as ws:
                channels, data, times, info = {}, [], [], {}
                subscribed = False
                sim.start()
                deadline = time.monotonic() + 20
                while time.monotonic() < deadline and not (data and times):
                    ex.spin_once(timeout_sec=0.01)
                    try:
                        frame = ws.recv(timeout=0.01)
                    except TimeoutError:
                        continue
                    if isinstance(frame, str):
                        msg = json.loads(frame)
                        if msg['op'] == 'serverInfo':
                            info = msg
                        elif msg['op'] == 'advertise':
                            channels.update({c['topic']: c for c in msg['channels']})
                        if '/sat1/state' in channels and not subscribed:
                            ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
                                {'id': 7, 'channelId': channels['/sat1/state']['id']}]}))
                            subscribed = True
                    elif frame[0] == 0x01:        # message data
                        data.append(frame)
                    elif frame[0] == 0x02:        # server time
                        times.append(struct.unpack('<Q', frame[1:9])[0])
    assert 'time' in info['capabilities']
    st = channels['/sat1/state']
    assert st['encoding'] == 'cdr' and st['schemaEncoding'] == 'ros2msg'
    assert st['schemaName'] == 'nav_msgs/msg/Odometry'
    assert st['schema'] == msgdefs.message_definition('nav_msgs/msg/Odometry')
    assert {'/clock', '/diagnostics', '/mission', '/sat1/elements'} <= set(channels)
    sub_id, log_ns = struct.unpack('<IQ', data[0][1:13])
    odom = deserialize_message(data[0][13:], Odometry)       # the CDR bytes, untouched
    assert sub_id == 7 and odom.header.frame_id == 'eci' and odom.child_frame_id == 'sat1'
    r, _, t = conv.odometry_to_state(odom)
    assert 8799.0 < np.linalg.norm(r) < 11201.0               # sat1: a 10000 km, e 0.12
    assert log_ns == pytest.approx(t * 1e9, abs=60e9)         # sim time, within a state period
    assert times and all(b >= a for a, b in zip(times, times[1:]))


def test_foxglove_bridge_port_taken_is_one_sentence():
    from orbit_autonomy.ros.foxglove_bridge import BridgeError, FoxgloveBridgeNode
    with ros_context() as ctx:
        a = FoxgloveBridgeNode(context=ctx, parameter_overrides=[P('port', 0)])
        try:
            with pytest.raises(BridgeError) as info:
                FoxgloveBridgeNode(context=ctx, parameter_overrides=[P('port', a.port)])
            assert str(info.value).startswith(f'cannot serve Foxglove on 127.0.0.1:{a.port}')
            assert '\n' not in str(info.value)
        finally:
            a.destroy_node()


def test_bridge_and_markers_as_processes_refuse_bad_parameters_in_one_sentence(tmp_path):
    """As `ros2 run` starts them (module form: the console scripts may not be installed)."""
    import subprocess
    import sys
    for module, args, text in [
            ('orbit_autonomy.ros.foxglove_bridge', ['-p', 'port:=70000'],
             'orbit_foxglove_bridge: port = 70000 is out of range: 0 to 65535'),
            ('orbit_sim.ros.markers_node', ['-p', 'orbit_points:=3'],
             'orbit_markers: orbit_points = 3 is out of range: 8 to 100000')]:
        proc = subprocess.run([sys.executable, '-m', module, '--ros-args', *args],
                              capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2, proc.stderr
        assert text in proc.stderr and 'Traceback' not in proc.stderr, proc.stderr
