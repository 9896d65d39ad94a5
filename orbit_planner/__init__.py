"""The planner: a GA search, its continuous refinement, the onboard cycle, the fleet's
negotiation and the planner node's ROS-free parts; ``ros/`` holds the adapters.

The modules of 0.2.0 moved into sub-packages by job in 0.3.0 (CHANGELOG); their old
names import, with a ``DeprecationWarning``, until 0.4.0.
"""
from orbit_sim._moved import alias_modules

_P = 'orbit_planner.'
alias_modules({_P + old: tuple(h if h.startswith('orbit_sim') else _P + h for h in homes)
               for old, homes in {
    'autonomy': ('onboard.cycle', 'onboard.closed_loop', 'types'),
    'closed_loop': ('onboard.closed_loop',),
    'constellation': ('fleet.constellation',),
    'cycle_types': ('types',),
    'encoding': ('flight.encoding',),
    'engine': ('flight.thrust', 'onboard.weak_engine', 'search.primer', 'flight.reference',
               'node.decisions', 'types'),
    'evaluator': ('search.evaluator', 'types'),
    'ga': ('search.ga', 'search.evaluator', 'search.local_search', 'search.operators',
           'types'),
    'local_search': ('search.local_search',),
    'operators': ('search.operators',),
    'params': ('node.params',),
    'phase_scoring': ('search.phase_scoring',),
    'planner_core': ('node.decisions', 'flight.thrust'),
    'profiles': ('search.profiles',),
    'refine_kernel': ('refine.kernel',),
    'refine_problem': ('refine.problem',),
    'refine_solve': ('refine.solve',),
    'slsqp_loop': ('refine.slsqp_loop',),
    'timeline': ('onboard.timeline', 'orbit_sim.goals'),
    'uncorrected_burns': ('refine.uncorrected_burns',),
}.items()} | {'orbit_planner.goals': ('orbit_sim.goals',)}, moved_in='0.3.0', removed_in='0.4.0')
