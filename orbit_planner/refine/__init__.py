"""The continuous refinement of a GA plan: free ECI burns at its slots, the least Σ|Δv|
within the goal tolerance (scipy's SLSQP).

``search`` is the refinement around the solves (moves, the capped second solve),
``solve`` one SLSQP solve, ``problem`` the flights and checks of a Δv plan, ``kernel`` their
compiled constraint rows, ``slsqp_loop`` the solver's loop, ``uncorrected_burns`` the sizing
of the last slots' burns for execution errors. 0.2.0's ``orbit_planner.refine`` module was
this package's ``search``; its names read from here warn until 0.4.0.
"""
from orbit_sim._moved import moved_names

__getattr__ = moved_names(__name__, {
    **dict.fromkeys(('RefineResult', 'refine_plan', 'refine_evaluated_plan',
                     'check_refined_tail', 'refine_values', 'steepest_burn'),
                    'orbit_planner.refine.search'),
    **dict.fromkeys(('RefineSettings', 'solve_slots', 'accept_tolerance', 'one_blas_thread'),
                    'orbit_planner.refine.solve'),
    **dict.fromkeys(('RefineProblem', 'plan_states', 'plan_positions_km'),
                    'orbit_planner.refine.problem'),
    'REFINE_MODES': 'orbit_planner.types'}, moved_in='0.3.0', removed_in='0.4.0')
