"""Timelines through the planner node and the command line (issue #20): bad input refused with
one sentence, a goal set replaces the rest of the timeline, each phase on /diagnostics."""
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

from orbit_autonomy import cli
from orbit_planner.ros.planner_node import PlannerNode
from orbit_planner.onboard.timeline import Timeline, parse_timeline
from orbit_sim.goals import PRESETS
from orbit_sim.ros.sim_node import STATE_QOS, SimNode

from nodeutil import FAST_GA, P
from rosutil import executor_with, ros_context, spin_until

GRID = [P('n_slots', 4), P('slot_s', 1200.0), P('mission_start_s', 0.0)]


@pytest.mark.parametrize('verb', ['demo', 'campaign'])
@pytest.mark.parametrize('spec, words', [
    ('sma_circular@15, polar_circular@10', 'must increase'),
    ('sma_circular@3, bogus@9', "unknown goal 'bogus'"),
    ('sma_circular@15, polar_circular@31', "beyond the mission's n_slots 30"),
])
def test_a_bad_timeline_is_one_sentence_and_exit_2(tmp_path, capsys, verb, spec, words):
    extra = ['--workers', '0', '--runs', '1'] if verb == 'campaign' else []
    assert cli.main([verb, '--timeline', spec, '--out', str(tmp_path), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and len(err.splitlines()) == 1, err


def test_the_node_refuses_a_bad_timeline_at_start_up_and_at_run_time():
    with ros_context() as ctx:
        with pytest.raises(ValueError, match='must increase'):
            PlannerNode(context=ctx, namespace='/sat1', parameter_overrides=[
                P('timeline', 'polar_circular@3, sma_circular@2')])
        planner = PlannerNode(context=ctx, namespace='/sat1', parameter_overrides=[
            *GRID, P('timeline', 'sma_circular@2, polar_circular@4')])
        try:
            cyc = planner.cycle
            assert cyc.timeline == parse_timeline('sma_circular@2, polar_circular@4')
            res = planner.set_parameters([P('timeline', 'sma_circular@5')])[0]
            assert not res.successful and "beyond the mission's n_slots 4" in res.reason
            res = planner.set_parameters([P('timeline', 'nope@2')])[0]
            assert not res.successful and "unknown goal 'nope'" in res.reason
            # A timeline set replaces the timeline; an unrelated set keeps it.
            assert planner.set_parameters([P('timeline', 'raan_circular@3')])[0].successful
            assert cyc._pending['timeline'] == parse_timeline('raan_circular@3')
            assert cyc._take_pending() and cyc.timeline.describe() == 'raan_circular@3'
            assert planner.set_parameters([P('generations', 7)])[0].successful
            assert 'timeline' not in cyc._pending and 'goal' not in cyc._pending
            # A goal set replaces the rest of the timeline with the goal alone.
            assert planner.set_parameters([P('goal', 'sma_circular')])[0].successful
            assert cyc._take_pending() and cyc.timeline == Timeline.single(
                PRESETS['sma_circular'], 4)
            assert planner.timeline is None
        finally:
            planner.destroy_node()


def test_each_phase_is_reported_on_diagnostics_at_its_deadline():
    """Four slots: phase 1 due at slot 2 (a state the planner handles), phase 2 at the end
    (the simulator's final state). The levels say met or missed; the values give the
    numbers."""
    statuses = []
    with ros_context() as ctx:
        sim = SimNode(context=ctx, parameter_overrides=[
            P('spacecraft', ['sat2']), P('n_slots', 4), P('goal', 'polar_circular')])
        planner = PlannerNode(context=ctx, namespace='/sat2', parameter_overrides=[
            *FAST_GA, P('timeline', 'sma_circular@2, polar_circular@4'), P('refine', 'none')])
        probe = __import__('rclpy').create_node('probe', context=ctx)
        probe.create_subscription(
            DiagnosticArray, '/diagnostics',
            lambda m: statuses.extend(s for s in m.status
                                      if any(kv.key == 'phase_index' for kv in s.values)),
            STATE_QOS)
        with executor_with(ctx, sim, planner, probe) as ex:
            assert spin_until(ex, lambda: sim.finished and len(statuses) >= 2, 120)
        results = planner.cycle.phase_results
    vals = [{kv.key: kv.value for kv in s.values} for s in statuses]
    assert [(v['phase_goal'], v['phase_deadline_slot']) for v in vals] == [
        ('sma_circular', '2'), ('polar_circular', '4')]
    assert [r['deadline_slot'] for r in results] == [2, 4]
    for s, v, r in zip(statuses, vals, results):
        assert float(v['phase_fitness']) == pytest.approx(r['fitness'], rel=1e-5)
        assert s.level == (DiagnosticStatus.OK if r['met'] else DiagnosticStatus.ERROR)
        assert ('missed' in s.message) == (not r['met'])
        assert v['goal'] in ('sma_circular', 'polar_circular')


def test_a_phase_the_planner_never_reported_is_null_unless_due_at_the_end():
    """--json phases: an earlier phase with no report has no state to score (null, not met),
    not the final state's fitness; one due at the mission's end is scored on the final
    state."""
    from types import SimpleNamespace

    from orbit_autonomy.ros.demo_timeline import _unreported
    from orbit_planner.onboard.timeline import Phase
    from orbit_sim.dynamics import state_from_elements
    polar = PRESETS['polar_circular']
    r_km, v_kms = state_from_elements(7000.0, 0.0, 1.5707963, 0.0, 0.0, 0.0)   # polar circle
    sc = SimpleNamespace(r_km=r_km, v_kms=v_kms)
    early = _unreported(Phase(polar, 10), sc, 0.01, 30)
    assert early == {'goal': 'polar_circular', 'deadline_slot': 10, 'fitness': None,
                     'met': False}
    end = _unreported(Phase(polar, 30), sc, 0.01, 30)
    assert end['met'] and end['fitness'] == pytest.approx(0.0, abs=1e-6)


def test_a_timeline_the_missions_grid_cannot_hold_is_an_error_and_the_goal_flies_alone():
    """Issue #33: 'sma_circular@10, custom@20' with a u target passes the start-up checks
    (the grid is not known yet); /mission then says 30 slots, where a last phase with a u
    target must be due at the end. The planner says so once (ERROR, one sentence), flies its
    goal alone, and its worker lives on (it used to raise in the subscription callback)."""
    from orbit_sim.ros import interface as iface
    with ros_context() as ctx:
        planner = PlannerNode(context=ctx, namespace='/sat1', parameter_overrides=[
            *FAST_GA, P('timeline', 'sma_circular@10, custom@20'),
            P('target_a_km', 15000.0), P('target_u_deg', 40.0)])
        probe = __import__('rclpy').create_node('probe', context=ctx)
        pub = probe.create_publisher(DiagnosticStatus, iface.MISSION_TOPIC, iface.MISSION_QOS)
        with executor_with(ctx, planner, probe) as ex:
            pub.publish(iface.mission_to_msg(iface.MissionInfo(0.0, 1200.0, 30, ('sat1',),
                                                               True, 0.0)))
            assert spin_until(ex, lambda: planner.cycle is not None, 30)
            errors = list(planner.grid_errors)
            assert planner.timeline is None and not planner.cycle.report_phases
            assert planner.worker.alive
    assert len(errors) == 1, errors
    assert errors[0] == (
        "the timeline sma_circular@10, custom@20 does not fit the mission's 30 slots (the "
        "timeline's last phase custom@20 has a u_deg target, so it must be due at n_slots 30 "
        "(its goal is kept to the end of the horizon) or be followed by another phase); "
        'flying goal polar_circular alone')
