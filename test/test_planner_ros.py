"""The planner node's issue-#21 fixes, in-process: ~/replan beside the fleet timer, the goal
sources in order, nothing sent while inactive, the simulator's Δv limit and tank."""
import math
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from orbit_autonomy.fleet_mission import planner_parameters
from orbit_planner.fleet.constellation import BUNDLED_CONSTELLATION, CONSTELLATION_FLEET
from orbit_planner.fleet.negotiation import Agreement
from orbit_planner.flight.thrust import dv_used_kms
from orbit_planner.node.decisions import max_burn_kms, max_dv_warning, sim_tank_report
from orbit_planner.ros.planner_node import PlannerNode
from orbit_sim.ros import conversions as conv
from orbit_sim.ros import interface as iface

from rosutil import executor_with, ros_context, spin_until


def P(name, value):
    return Parameter(name, value=value)


#: Small GA budgets and a three-slot grid given in full (no simulator needed).
SMALL = [P('generations', 5), P('pop_size', 20), P('elite', 4), P('replan_generations', 2),
         P('polish_rounds', 2), P('plan_deadline_s', 5.0), P('n_slots', 3),
         P('slot_s', 1200.0), P('mission_start_s', 0.0)]


def _probe(ctx):
    from rclpy.node import Node
    return Node('planner_probe', context=ctx)


def _probe_with_publishers(ctx):
    """A probe node with node1's /mission and state publishers, as the simulator has."""
    probe = _probe(ctx)
    return (probe,
            probe.create_publisher(DiagnosticStatus, iface.MISSION_TOPIC, iface.MISSION_QOS),
            probe.create_publisher(Odometry, '/node1/state', iface.STATE_QOS))


def _mission(names, *, max_dv_mps=math.nan, with_max_dv=True) -> DiagnosticStatus:
    msg = iface.mission_to_msg(iface.MissionInfo(0.0, 1200.0, 3, tuple(names), True, 0.0,
                                                 max_dv_mps=max_dv_mps))
    if not with_max_dv:                     # as a simulator from before the field sends it
        msg.values = [kv for kv in msg.values if kv.key != 'max_dv_mps']
    return msg


def _state(name: str, t_s: float = 0.0) -> Odometry:
    craft = next(s for s in CONSTELLATION_FLEET if s.name == name)
    return conv.state_to_odometry(*craft.state_km(), t_s, name)


def _constellation_planner(ctx, name='node1', **extra):
    params = [*(P(k, v) for k, v in planner_parameters().items()), *SMALL,
              *(P(k, v) for k, v in extra.items())]
    return PlannerNode(context=ctx, namespace=f'/{name}', parameter_overrides=params)


# --------------------------------------------------------------------------- ~/replan

def test_a_replan_during_the_negotiation_does_not_stop_the_fleet_timer():
    """~/replan waits for the worker without holding the executor: node1's fleet heartbeats
    (every 0.2 s) go on while it negotiates, the negotiation closes (node2, expected from
    /mission, never speaks: dropped after the 3 s join timeout), then the slot is planned and
    the replan answered. A blocking ~/replan held the executor: no heartbeat, no agreement."""
    with ros_context() as ctx:
        planner = _constellation_planner(ctx, fleet_join_timeout_s=3.0)
        probe, mission, state = _probe_with_publishers(ctx)
        beats = []
        probe.create_subscription(
            DiagnosticStatus, iface.FLEET_TOPIC,
            lambda m: beats.append(time.monotonic()) if m.hardware_id == 'node1' else None,
            iface.FLEET_QOS)
        client = probe.create_client(Trigger, '/node1/orbit_planner/replan')
        with executor_with(ctx, planner, probe) as ex:
            mission.publish(_mission(['node1', 'node2']))
            assert spin_until(ex, lambda: planner.ready and planner.mission is not None
                              and state.get_subscription_count() > 0
                              and client.service_is_ready(), 60)
            state.publish(_state('node1'))
            assert spin_until(ex, lambda: beats and planner.busy, 10), 'no negotiation'
            asked = time.monotonic()
            answer = client.call_async(Trigger.Request())
            assert spin_until(ex, answer.done, 30), 'no answer to ~/replan'
            answered = time.monotonic()
            ag = planner.fleet.agreement
    during = [t for t in beats if asked <= t <= answered]
    gaps = [b - a for a, b in zip([asked, *during], [*during, answered])]
    print(f'answered after {answered - asked:.2f} s; {len(during)} heartbeats meanwhile, '
          f'longest gap {max(gaps):.2f} s')
    assert answer.result().success, answer.result().message
    assert answer.result().message.startswith('replanned slots 2..2'), answer.result().message
    assert ag is not None and ag.members == ('node1',) and ag.target_of('node1') >= 0
    # Measured: answered 3.0-3.5 s after the call, ~15 heartbeats, longest gap ~0.2-0.4 s.
    assert len(during) >= 5 and max(gaps) < 1.5, gaps


# --------------------------------------------------------------------------- goal sources

def test_a_parameter_set_before_the_agreement_leaves_the_plane_to_the_agreement():
    """A set before the agreement hands the cycle its settings but no goal (the plane-0
    stand-in used to go with it, and could land after the agreed plane's); the agreement
    then retargets to its plane, and a set after it keeps that plane."""
    with ros_context() as ctx:
        planner = _constellation_planner(ctx)
        cyc = planner.cycle
        assert cyc is not None and planner.set_parameters([P('generations', 7)])[0].successful
        assert 'goal' not in cyc._pending and cyc._pending['ga_config'].generations == 7
        ag = Agreement(('node1', 'node2'), (2, 0), 1.0, 'h', 0.0, 1, False)
        planner._adopt(ag)
        plane2 = BUNDLED_CONSTELLATION.goal_for(2)
        assert cyc._pending['goal'] == plane2 and planner.goal == plane2
        assert planner.set_parameters([P('generations', 8)])[0].successful
        assert cyc._pending['goal'] == plane2 and planner.goal == plane2
        assert cyc._take_pending() and cyc.goal == plane2 and cyc.ga_config.generations == 8
        planner.destroy_node()


# --------------------------------------------------------------------------- autonomy off

def test_an_inactive_planner_without_a_plane_sends_no_idle_commands():
    """Deactivated while it waits for the fleet: the negotiation is given up and nothing is
    commanded (the idle commands for a spacecraft without a plane used to skip the check)."""
    sent = []
    with ros_context() as ctx:
        planner = _constellation_planner(ctx, fleet_join_timeout_s=60.0)
        probe, mission, state = _probe_with_publishers(ctx)
        probe.create_subscription(Vector3Stamped, '/node1/dv_command', sent.append,
                                  iface.COMMAND_QOS)
        with executor_with(ctx, planner, probe) as ex:
            mission.publish(_mission(['node1', 'node2']))
            assert spin_until(ex, lambda: planner.ready and planner.mission is not None
                              and state.get_subscription_count() > 0, 60)
            state.publish(_state('node1'))
            assert spin_until(ex, lambda: planner.busy and planner.fleet.member is not None, 10)
            planner.trigger_deactivate()
            assert spin_until(ex, lambda: not planner.busy, 10), 'the worker kept waiting'
            assert planner.commanded == {} and 0 not in planner.worker.handled
            assert planner.fleet.agreement is None
    assert sent == []


# --------------------------------------------------------------------------- /mission max_dv

def test_levels_above_the_simulators_max_dv_give_one_start_up_warning():
    """/mission carries max_dv_mps: the fuel profile's 400 m/s level against a simulator that
    takes 300 m/s gives one WARN with both numbers (not one per /mission); a simulator that
    does not say (no field: unknown) and one that takes 1000 m/s give none."""
    assert iface.msg_to_mission(_mission(['sat1'], max_dv_mps=300.0)).max_dv_mps == 300.0
    assert math.isnan(iface.msg_to_mission(_mission(['sat1'], with_max_dv=False)).max_dv_mps)
    assert max_dv_warning((0.05, 0.4), 1000.0) is None
    assert max_dv_warning((0.05, 0.4), math.nan) is None
    with ros_context() as ctx:
        planner = PlannerNode(context=ctx, namespace='/sat1', parameter_overrides=SMALL)
        probe = _probe(ctx)
        pub = probe.create_publisher(DiagnosticStatus, iface.MISSION_TOPIC, iface.MISSION_QOS)
        with executor_with(ctx, planner, probe) as ex:
            # Each description names another fleet, so the planner is seen to take each one.
            for names, kw in ((['sat1'], {'max_dv_mps': 300.0}),
                              (['sat1', 'b'], {'max_dv_mps': 300.0}),     # again: no new WARN
                              (['sat1', 'c'], {'with_max_dv': False}),
                              (['sat1', 'd'], {'max_dv_mps': 1000.0})):
                pub.publish(_mission(names, **kw))
                assert spin_until(ex, lambda: planner.mission is not None
                                  and planner.mission.spacecraft == tuple(names), 30), names
            warnings = list(planner.config_warnings)
    assert len(warnings) == 1 and '400 m/s' in warnings[0] and 'at most 300 m/s' in warnings[0], \
        warnings


def test_the_simulators_max_dv_caps_the_refined_burns_and_the_warning_says_so():
    """/mission's max_dv_mps of 250: the planner's GA config then caps levels and refined
    burns at 250 m/s, and one WARN names the refinement's 1000 m/s cap it lowers."""
    text = max_dv_warning((0.05, 0.2), 250.0, 1.0)
    assert text == ('the simulator accepts at most 250 m/s per slot (max_dv_mps), but its '
                    'refinement would size burns up to 1000 m/s: the planner caps its levels '
                    'and refined burns at 250 m/s')
    assert max_dv_warning((0.05, 0.2), 250.0, None) is None       # no refinement, levels fit
    assert max_burn_kms(250.0, 1.0) == 0.25 and max_burn_kms(math.nan, 1.0) == 1.0
    assert max_burn_kms(2000.0, 1.0) == 1.0
    with ros_context() as ctx:
        planner = PlannerNode(context=ctx, namespace='/sat1', parameter_overrides=SMALL)
        probe = _probe(ctx)
        pub = probe.create_publisher(DiagnosticStatus, iface.MISSION_TOPIC, iface.MISSION_QOS)
        with executor_with(ctx, planner, probe) as ex:
            pub.publish(_mission(['sat1'], max_dv_mps=250.0))
            assert spin_until(ex, lambda: planner.mission is not None, 30)
            cfg = planner._cycle_ga_config()
            warnings = list(planner.config_warnings)
    assert cfg.max_burn_kms == 0.25 and max(cfg.encoding.levels_kms) == 0.25
    assert len(warnings) == 1 and 'refinement would size burns up to 1000 m/s' in warnings[0]


def test_refined_burns_within_the_simulators_max_dv_are_flown_not_rejected():
    """The issue's defect, ROS-free: the simulator takes 500 m/s a command. Refined with the
    1000 m/s cap, sat1's plan has burns the simulator rejects (5 here) and it misses the goal
    (0.374); capped at 500 m/s (what a planner node takes from /mission) nothing is rejected
    and it ends at 0.0033."""
    from dataclasses import replace

    from orbit_planner.types import SlotGrid
    from orbit_planner.onboard.closed_loop import cycles_for, fly_closed_loop
    from orbit_planner.node.params import planner_specs, settings_from
    from orbit_sim.goals import fitness
    from orbit_sim.mission import MissionSim
    from orbit_sim.scenario import DEFAULT_SPACECRAFT
    sc = DEFAULT_SPACECRAFT[0]
    st = settings_from({s.name: s.default for s in planner_specs('sat1')})
    out = {}
    for cap in (1.0, 0.5):
        cfg = replace(st.ga_config, dv_budget_kms=sc.propulsion.dv_capacity_kms(),
                      max_burn_kms=cap)
        sim = MissionSim([sc], max_dv_kms=0.5)
        fly_closed_loop(sim, cycles_for(['sat1'], st.goal, cfg, SlotGrid(0.0, 1200.0, 30),
                                        st.cycle_config))
        out[cap] = (sim.craft['sat1'].rejected, float(fitness(st.goal, sim.elements('sat1'))))
    assert out[1.0][0] >= 1 and out[1.0][1] > 0.1
    assert out[0.5][0] == 0 and out[0.5][1] < 0.01


# --------------------------------------------------------------------------- /diagnostics tank

def test_the_simulators_tank_report_is_the_planners_measured_budget():
    """The simulator's /diagnostics status for this spacecraft (its propellant left before
    the next slot) is the cycle's measured Δv used; other statuses are ignored."""
    values = {'slot_index': '3', 'propellant_left_kg': '100.000', 'dv_left_mps': '1.0'}
    assert sim_tank_report('sat1', 'orbit_sim: sat1', values) == (3, 100.0)
    assert sim_tank_report('sat1', 'orbit_sim: sat2', values) is None
    assert sim_tank_report('sat1', 'orbit_planner: sat1', values) is None
    with pytest.raises(ValueError, match='no valid slot_index'):
        sim_tank_report('sat1', 'orbit_sim: sat1', {'propellant_left_kg': 'x'})

    def status(name, left_kg, slot):
        return DiagnosticStatus(name=f'orbit_sim: {name}', hardware_id=name, values=[
            KeyValue(key='slot_index', value=str(slot)),
            KeyValue(key='propellant_left_kg', value=f'{left_kg:.3f}')])
    with ros_context() as ctx:
        planner = PlannerNode(context=ctx, namespace='/sat1', parameter_overrides=SMALL)
        probe = _probe(ctx)
        diag = probe.create_publisher(DiagnosticArray, iface.DIAGNOSTICS_TOPIC,
                                      iface.STATE_QOS)
        with executor_with(ctx, planner, probe) as ex:
            assert spin_until(ex, lambda: diag.get_subscription_count() > 0, 30)
            start = planner.cycle.dv_budget_kms(2)
            diag.publish(DiagnosticArray(status=[status('sat2', 1.0, 2), status('sat1', 100.0, 2)]))
            assert spin_until(ex, lambda: planner.cycle.measured is not None, 10)
            measured = planner.cycle.measured
            budget = planner.cycle.dv_budget_kms(2)
            planner_budget = planner.propulsion.dv_capacity_kms()
    assert measured == (2, dv_used_kms(planner.propulsion, 100.0))
    assert start == pytest.approx(planner_budget, rel=1e-12)
    assert budget == pytest.approx(planner_budget - measured[1], rel=1e-12)
    assert 0 < budget < start


# --------------------------------------------------------------------------- the worker

def test_a_reconfigure_during_a_slow_warm_up_leaves_one_worker_driving_the_cycle(monkeypatch):
    """Issue #33: a cleanup whose worker is still warming up (a numba compile can take
    tens of seconds) must not let that thread take the next configuration's jobs. The
    first warm-up blocks until released; cleanup says the worker did not stop (one ERROR)
    and configure starts another; once released, the old thread ends without planning, and
    every slot of the new configuration is flown by the new thread alone."""
    import threading

    from orbit_planner.onboard.cycle import OnboardCycle
    release, warm_ups, drivers = threading.Event(), [], []
    real_warm_up, real_handle = PlannerNode.warm_up, OnboardCycle.handle_slot
    real_stop = PlannerNode._stop_worker

    def slow_warm_up(self):
        warm_ups.append(threading.current_thread())
        if len(warm_ups) == 1:
            release.wait(30.0)
        real_warm_up(self)

    def handle_slot(self, *args, **kwargs):
        drivers.append(threading.current_thread())
        return real_handle(self, *args, **kwargs)
    monkeypatch.setattr(PlannerNode, 'warm_up', slow_warm_up)
    monkeypatch.setattr(OnboardCycle, 'handle_slot', handle_slot)
    monkeypatch.setattr(PlannerNode, '_stop_worker',
                        lambda self, timeout_s=0.3: real_stop(self, timeout_s))
    errors = []
    with ros_context() as ctx:
        planner = PlannerNode(context=ctx, namespace='/sat1', parameter_overrides=SMALL)
        monkeypatch.setattr(planner, 'log_error', errors.append)
        logged = []
        real_logger = planner.get_logger()
        monkeypatch.setattr(planner, 'get_logger', lambda: type('L', (), {
            'error': lambda _s, t: logged.append(t), 'warning': real_logger.warning,
            'info': real_logger.info})())
        probe = _probe(ctx)
        pub = probe.create_publisher(Odometry, '/sat1/state', iface.STATE_QOS)
        with executor_with(ctx, planner, probe) as ex:
            old = planner.worker
            assert spin_until(ex, lambda: len(warm_ups) == 1, 10)
            planner.trigger_deactivate()
            planner.trigger_cleanup()
            assert old.alive and planner.worker is None
            assert logged == ['sat1: the GA worker did not stop within 0.3 s; it ends with its '
                              'current job and sends nothing more']
            planner.trigger_configure()
            planner.trigger_activate()
            new = planner.worker
            assert new is not old and spin_until(ex, lambda: planner.ready, 30)
            release.set()
            assert spin_until(ex, lambda: not old.alive, 10), 'the old worker lives on'
            assert spin_until(ex, lambda: pub.get_subscription_count() > 0, 10)
            pub.publish(conv.state_to_odometry(*CONSTELLATION_FLEET[0].state_km(), 0.0,
                                               'sat1'))
            assert spin_until(ex, lambda: planner.history, 30)
    assert drivers and all(t is new._thread for t in drivers)
    assert errors == []


def test_the_planners_main_puts_blas_on_one_thread_for_the_process(monkeypatch):
    """orbit_planner's console script sets one BLAS thread for its process before the node
    runs (refine_solve.one_blas_thread_for_process), as the demo does for its four."""
    from orbit_planner.ros import planner_node
    calls = []
    monkeypatch.setattr(planner_node, 'one_blas_thread_for_process', lambda: calls.append('blas'))
    monkeypatch.setattr(planner_node, 'run_node', lambda prog, cls, args: calls.append(prog) or 0)
    assert planner_node.main([]) == 0 and calls == ['blas', 'orbit_planner']
