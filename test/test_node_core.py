"""The planner node's core (orbit_planner.node.core) and decisions, without ROS: the /mission
checks, the parameter sets' retargets, the fleet's agreement, the states before the grid."""
import math
from types import SimpleNamespace

import pytest

from orbit_planner.fleet.assignment import UNASSIGNED
from orbit_planner.fleet.constellation import BUNDLED_CONSTELLATION
from orbit_planner.node.core import GOAL_KEYS, NodeCore
from orbit_planner.node.decisions import craft_name, grid_override_from, report_values
from orbit_planner.node.params import planner_specs
from orbit_planner.types import Level, Report, SlotGrid
from orbit_sim.goals import goal_from_name


class Host:
    """What the node is to its core: it keeps what the core says."""

    def __init__(self, configured=True):
        self.configured, self.out, self.logs = configured, [], []

    def publish(self, out):
        self.out.append(out)

    def log_info(self, text):
        self.logs.append(('info', text))

    def log_warning(self, text):
        self.logs.append(('warning', text))

    def log_error(self, text):
        self.logs.append(('error', text))


def _values(**kw):
    values = {s.name: s.default for s in planner_specs('sat1')}
    values.update({'spacecraft': 'sat1', 'generations': 3, 'pop_size': 8, 'elite': 2,
                   'backend': 'numpy', **kw})
    return values


def _mission(**kw):
    info = dict(start_time_s=0.0, slot_s=1200.0, n_slots=30, spacecraft=('sat1',),
                lockstep=True, real_time_factor=1.0, engines=(), max_dv_mps=math.nan,
                steerings=())
    return SimpleNamespace(**{**info, **kw})


def _core(host=None, **kw):
    return NodeCore('sat1', _values(**kw), host or Host())


def _with_cycle(core, grid=SlotGrid()):
    return core.set_grid(grid, sim_now=lambda: 0.0, should_stop=lambda: False,
                         on_progress=lambda rep: None)


def test_the_craft_comes_from_the_parameter_else_the_namespace():
    assert craft_name('sat3', '/fleet/sat1') == 'sat3'
    assert craft_name('', '/fleet/sat1/') == 'sat1'
    with pytest.raises(ValueError, match='needs a namespace'):
        craft_name('', '/')


def test_only_the_grid_parameters_that_are_set_override_the_mission():
    assert grid_override_from(_values()) == {}
    assert grid_override_from(_values(slot_s=900.0, n_slots=6)) == {'slot_s': 900.0,
                                                                     'n_slots': 6.0}


def test_the_diagnostics_values_name_the_slot_goal_and_autonomy():
    rep = Report(4, Level.OK, 'planned', {'fitness': 0.0123456789, 'generations': 7})
    assert report_values(rep, 'polar_circular', False) == [
        ('slot_index', '4'), ('goal', 'polar_circular'), ('active', 'false'),
        ('fitness', '0.0123457'), ('generations', '7')]


def test_a_bad_parameter_fails_the_core_at_once_with_one_sentence():
    with pytest.raises(ValueError, match='backend'):
        _core(backend='cuda')
    with pytest.raises(ValueError):
        _core(slot_s=-5.0)


def test_the_mission_gives_the_grid_and_the_grid_parameters_win_with_one_error():
    host = Host()
    core = _core(host, slot_s=900.0)
    assert core.take_mission(_mission()) == SlotGrid(0.0, 900.0, 30)
    assert len(core.grid_errors) == 1 and 'slot_s 900 (simulator: 1200)' in core.grid_errors[0]
    assert host.out == [Report(-1, Level.ERROR, core.grid_errors[0])]
    assert ('error', core.grid_errors[0]) in host.logs
    _with_cycle(core, SlotGrid(0.0, 900.0, 30))
    assert core.take_mission(_mission()) is None                 # a grid is in force
    assert core.lockstep()


def test_a_mission_without_this_craft_or_with_another_engine_is_said_once():
    host = Host()
    core = _core(host)
    info = _mission(spacecraft=('sat2',), engines=(('sat1', 22.0, 300.0, 500.0),))
    core.take_mission(info)
    core.take_mission(info)
    warns = [r for r in host.out if r.level == Level.WARN]
    assert len(warns) == 1 and 'the simulator flies thrust 22 N' in warns[0].message
    assert core.config_warnings == [warns[0].message]
    assert ('warning', 'the simulator does not fly sat1 (it flies sat2)') in host.logs
    assert core.grid_errors == [] and core.expected_fleet() == ('sat2',)


@pytest.mark.parametrize('configured', [True, False])
def test_max_dv_caps_the_commands_and_is_one_warn(configured):
    host = Host(configured)
    core = _core(host, dv_levels_mps=[200.0])
    assert core.cycle_ga_config().max_burn_kms == core.base_config.max_burn_kms
    core.take_mission(_mission(max_dv_mps=100.0))
    core.check_max_dv()
    assert core.cycle_ga_config().max_burn_kms == pytest.approx(0.1)
    assert len(core.config_warnings) == 1 and 'at most 100 m/s' in core.config_warnings[0]
    said = [r.message for r in host.out] if configured else \
        [t for kind, t in host.logs if kind == 'warning']
    assert said == core.config_warnings          # on /diagnostics once configured


def test_a_goal_set_retargets_and_drops_the_timeline_another_set_keeps_the_goal():
    core = _core(timeline='sma_circular@15, polar_circular@30')
    cyc = _with_cycle(core)
    assert core.timeline is not None and 'goal' in GOAL_KEYS
    core.apply_set({'generations': 5}, _values(generations=5,
                                               timeline='sma_circular@15, polar_circular@30'))
    assert 'goal' not in cyc._pending and cyc._pending['ga_config'].generations == 5
    assert core.timeline is not None
    core.apply_set({'goal': 'raan_circular'}, _values(goal='raan_circular',
                                                      timeline='sma_circular@15, polar_circular@30'))
    assert core.goal == goal_from_name('raan_circular') == cyc._pending['goal']
    assert core.timeline is None
    core.apply_set({'timeline': 'sma_circular@20'}, _values(goal='raan_circular',
                                                            timeline='sma_circular@20'))
    assert core.timeline.describe() == 'sma_circular@20' == cyc._pending['timeline'].describe()


def test_a_timeline_the_grid_cannot_hold_is_an_error_and_the_goal_flies_alone():
    host = Host()
    core = _core(host, timeline='sma_circular@15, polar_circular@30')
    cyc = _with_cycle(core, SlotGrid(0.0, 1200.0, 10))
    assert core.timeline is None and not cyc.report_phases
    assert len(core.grid_errors) == 1
    assert 'flying goal polar_circular alone' in core.grid_errors[0]
    with pytest.raises(ValueError):
        core.check_set(_values(timeline='sma_circular@12'))       # beyond the 10 slots


def test_the_agreement_is_the_one_source_of_a_constellation_goal():
    core = _core(goal='constellation')
    cyc = _with_cycle(core)
    core.apply_set({'generations': 7}, _values(goal='constellation', generations=7))
    assert 'goal' not in cyc._pending                             # before the agreement
    core.adopt(2)
    plane2 = BUNDLED_CONSTELLATION.goal_of_target(2)
    assert core.goal == plane2 == cyc._pending['goal'] and core.fleet_target == 2
    core.adopt(1)                                                 # once
    assert core.goal == plane2
    core.apply_set({'generations': 8}, _values(goal='constellation', generations=8))
    assert cyc._pending['goal'] == plane2


def test_an_unassigned_craft_keeps_its_stand_in_goal_and_constellation_is_start_up_only():
    core = _core(goal='constellation')
    before = core.goal
    core.adopt(UNASSIGNED)
    assert core.goal == before and core.fleet_target == UNASSIGNED
    with pytest.raises(ValueError, match='only be set at start-up'):
        _core().check_set(_values(goal='constellation'))


def test_states_before_the_grid_are_held_and_the_mission_wait_starts_with_the_first():
    core = _core(mission_wait_s=2.0)
    assert not core.mission_overdue(100.0)                        # no state yet
    for k in range(205):
        core.hold([k, 0, 0], [0, 7.5, 0], float(k), 10.0 + k * 1e-3)
    assert not core.mission_overdue(12.0) and core.mission_overdue(12.5)
    held = core.take_pending()
    assert len(held) == 200 and held[0][2] == 5.0 and held[-1][2] == 204.0
    assert core.take_pending() == []
    _with_cycle(core)
    assert not core.mission_overdue(1e9)                          # a grid is in force


def test_the_tank_measured_before_the_grid_reaches_the_cycle():
    core = _core()
    core.measure_tank(3, 100.0)
    cyc = _with_cycle(core)
    assert cyc.measured is not None and cyc.measured[0] == 3
    assert core.history == [] and core.commanded == {} and core.plan is None
