"""Public names and modules that moved still work from their old homes until 0.4.0.

0.2.0 moved the integrators out of ``orbit_sim.dynamics`` (its names warn when read);
0.3.0 moved ``orbit_sim.mission.execution_streams`` to ``orbit_sim.execution`` and
``orbit_planner``'s flat modules into sub-packages by job (each old module
imports with a warning naming its new home, and its 0.2.0 names are the new objects).
Other missing names are still AttributeError."""
import importlib
import subprocess
import sys
import warnings

import pytest

MOVED = [('orbit_sim.dynamics', name, 'orbit_sim.propagators', '0.2.0')
         for name in ('propagate', 'propagate_j2', 'integrate_cowell', 'two_body_acceleration',
                      'j2_acceleration')] + [('orbit_sim.mission', 'execution_streams',
                                              'orbit_sim.execution', '0.3.0')]

#: 0.2.0's orbit_planner modules, the public names each had (its ``__all__``), and their
#: first new home.
OLD_MODULES = {
    'autonomy': ('onboard.cycle', 'Level SlotGrid CycleConfig Command PlanOut Report '
                 'OnboardCycle fly_closed_loop ClosedLoopResult cycles_for'),
    'closed_loop': ('onboard.closed_loop', 'ClosedLoopResult fly_closed_loop cycles_for '
                    'reported_dv_used_kms'),
    'constellation': ('fleet.constellation', 'Constellation PATTERNS REACH_MARGIN '
                      'cost_row_kms BUNDLED_CONSTELLATION CONSTELLATION_FLEET'),
    'cycle_types': ('types', 'Level SlotGrid CycleConfig Command PlanOut Report REPLAN_WHEN '
                    'Output'),
    'encoding': ('flight.encoding', 'AXES DIAGONALS DIRECTION_SETS PlanEncoding '
                 'validate_genes'),
    'engine': ('flight.thrust', 'BURN_MODELS CAP_MARGIN ARC_EFFICIENCY PRIMER_MARGIN '
               'engine_of one_slot_dv_kms capped_levels_kms useful_dv_kms '
               'useful_slots_needed engine_shortfall primer_plan predict_plan engine_outputs '
               'engine_mismatch'),
    'evaluator': ('search.evaluator', 'N_GENE_VALUES DIRECTIONS INFEASIBLE OBJECTIVES '
                  'GAConfig PlanEvaluator Evaluation lex_best lex_better'),
    'ga': ('search.ga', 'N_GENE_VALUES DIRECTIONS INFEASIBLE OBJECTIVES GAConfig '
           'PlanEvaluator Evaluation GAResult Generation rank_probabilities select_parents '
           'mate immigrants random_genes random_population run_ga plan_report '
           'window_neighbours transfer_neighbours transfer_count polish'),
    'local_search': ('search.local_search', 'window_neighbours transfer_neighbours '
                     'transfer_count polish Polished'),
    'operators': ('search.operators', 'random_genes random_population rank_probabilities '
                  'select_parents mate immigrants'),
    'params': ('node.params', 'PLANNER_PARAMS TARGETS RUNTIME PlannerSettings settings_from '
               'goal_from_values ga_config_from_values propulsion_from_values '
               'constellation_from_values fleet_options_from_values planner_specs '
               'engine_from_values timeline_from_values'),
    'phase_scoring': ('search.phase_scoring', 'timeline_scores phase_fitness'),
    'planner_core': ('node.decisions', 'DEFAULT_GRID SIM_STATUS_PREFIX grid_mismatch '
                     'grid_from dv_used_kms sim_tank_report max_dv_warning replan_answer'),
    'profiles': ('search.profiles', 'PROFILES OBJECTIVE_SETTINGS REFINE_SETTINGS ga_config '
                 'parse_levels_mps describe settings_of'),
    'refine_kernel': ('refine.kernel', 'AVAILABLE TERM_CODES arcs_s flight_values SlsqpRows'),
    'refine_problem': ('refine.problem', 'RefineProblem plan_states plan_positions_km '
                       'primer_kms'),
    'refine_solve': ('refine.solve', 'RefineSettings accept_tolerance solve_slots '
                     'one_blas_thread one_blas_thread_for_process'),
    'slsqp_loop': ('refine.slsqp_loop', 'slsqp LEAN SlsqpOutcome'),
    'timeline': ('onboard.timeline', 'Phase Timeline parse_timeline ideal_end_elements '
                 'dv_reference_timeline_kms phase_result PHASE_RE'),
    'uncorrected_burns': ('refine.uncorrected_burns', 'FINAL_BURN_SIGMAS UNCORRECTED_SLOTS '
                          'exec_error_sigma uncorrected_burn_caps_kms keep_tolerance '
                          'within_caps cut_to_caps'),
}
#: 0.2.0 modules whose name is now a package: their names warn when read from it.
OLD_PACKAGES = {
    'refine': 'REFINE_MODES RefineSettings RefineResult RefineProblem refine_plan '
              'refine_evaluated_plan check_refined_tail refine_values solve_slots '
              'accept_tolerance plan_states plan_positions_km one_blas_thread steepest_burn',
    'fleet': 'FleetMessage Agreement FleetMember solve_assignment proposal_hash COLLECT '
             'CLOSED UNASSIGNED SimulatedBus negotiate_offline',
}


@pytest.mark.parametrize('old, name, new, version', MOVED)
def test_a_moved_name_warns_and_is_the_new_object(old, name, new, version):
    module = importlib.import_module(old)
    with pytest.warns(DeprecationWarning) as record:
        got = getattr(module, name)
    assert got is getattr(importlib.import_module(new), name)
    assert len(record) == 1
    assert str(record[0].message) == (f'{old}.{name} moved to {new}.{name} in {version}; '
                                      'the alias goes in 0.4.0.')
    assert record[0].filename == __file__          # the caller's line, not the alias's


def test_the_users_spelling_of_0_1_0_still_propagates():
    """``from orbit_sim import dynamics; dynamics.propagate(r, v, dt)`` (an AttributeError
    in 0.2.0) and ``from orbit_sim.dynamics import propagate`` give propagators' result."""
    from orbit_sim import dynamics, propagators
    r, v = dynamics.state_from_elements(7000.0, 0.01, 1.0, 0.5, 0.2, 0.1)
    with pytest.warns(DeprecationWarning, match='orbit_sim.propagators.propagate'):
        old = dynamics.propagate(r, v, 600.0)
    with pytest.warns(DeprecationWarning, match='orbit_sim.propagators.propagate'):
        from orbit_sim.dynamics import propagate
    assert propagate is propagators.propagate
    new = propagators.propagate(r, v, 600.0)
    assert old[0].tolist() == new[0].tolist() and old[1].tolist() == new[1].tolist()




@pytest.mark.parametrize('old', sorted(OLD_MODULES))
def test_a_moved_module_imports_with_one_warning_and_its_names_are_the_new_objects(old):
    """In a fresh interpreter: importing the 0.2.0 module warns once, naming its new home;
    every name of its 0.2.0 ``__all__`` is an object of today's tree."""
    home, names = OLD_MODULES[old]
    code = (f'import warnings, importlib\n'
            f'with warnings.catch_warnings(record=True) as w:\n'
            f'    warnings.simplefilter("always")\n'
            f'    m = importlib.import_module("orbit_planner.{old}")\n'
            f'print([str(x.message) for x in w if x.category is DeprecationWarning])\n'
            f'for n in {names.split()!r}:\n'
            f'    obj = getattr(m, n)\n'
            f'    assert not getattr(obj, "__module__", "").startswith("orbit_planner.{old}"), n\n'
            f'print("ok")\n')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split('\n')[:2] == [
        f"['module orbit_planner.{old} moved to orbit_planner.{home} in 0.3.0; the alias goes "
        "in 0.4.0.']", 'ok'], out.stdout


@pytest.mark.parametrize('package', sorted(OLD_PACKAGES))
def test_a_module_that_became_a_package_serves_its_old_names_with_a_warning(package):
    pkg = importlib.import_module(f'orbit_planner.{package}')
    for name in OLD_PACKAGES[package].split():
        with pytest.warns(DeprecationWarning, match=f'orbit_planner.{package}.{name} moved to'):
            obj = getattr(pkg, name)
        assert obj is not None
    with pytest.raises(AttributeError):
        pkg.no_such_name


def test_the_goals_shim_is_gone_but_its_import_still_works_for_a_release():
    import orbit_sim.goals
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        import orbit_planner.goals as old
    assert old.fitness is orbit_sim.goals.fitness and old.PRESETS is orbit_sim.goals.PRESETS


@pytest.mark.parametrize('old', ['orbit_sim.dynamics', 'orbit_planner.refine'])
def test_an_unknown_name_is_still_an_attribute_error(old, recwarn):
    module = importlib.import_module(old)
    with pytest.raises(AttributeError, match=f"^module '{old}' has no attribute 'propagat'$"):
        module.propagat
    assert not hasattr(module, '__wrapped__')      # what inspect and autodoc probe for
    with pytest.raises(ImportError):
        exec('from orbit_sim.dynamics import no_such_name', {})
    assert [w for w in recwarn if issubclass(w.category, DeprecationWarning)] == []


def test_a_module_that_exists_is_never_shadowed_by_an_alias():
    """The finder comes after the import system's own: today's modules import as they are."""
    from orbit_planner.onboard import cycle
    assert cycle.__file__.endswith('orbit_planner/onboard/cycle.py')
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module('orbit_planner.no_such_module')


def test_importing_the_old_modules_imports_the_new_ones_only_when_an_alias_is_read():
    """No import circle: dynamics is imported without propagators, which the first read of
    an alias loads."""
    code = ('import sys, warnings; warnings.simplefilter("ignore"); '
            'import orbit_sim.dynamics as d; '
            'a = "orbit_sim.propagators" in sys.modules; d.propagate; '
            'b = "orbit_sim.propagators" in sys.modules; print(a, b)')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ['False', 'True']
