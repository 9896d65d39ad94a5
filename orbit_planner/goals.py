"""The planner's goals: re-exported from ``orbit_sim.goals``, where the simulator uses them too."""
from orbit_sim.goals import (PRESETS, TERM_KEYS, TERM_NAMES, Goal,  # noqa: F401
                             dv_reference_from_elements, dv_reference_kms, fitness,
                             goal_from_name, goal_terms)

__all__ = ['Goal', 'PRESETS', 'goal_from_name', 'goal_terms', 'fitness', 'dv_reference_kms',
           'dv_reference_from_elements', 'TERM_NAMES', 'TERM_KEYS']
