"""The planner's flight model: one home per formula and per backend.

``thrust`` holds the engine's window (what a slot's burn delivers, the levels' cap);
``reference`` the numpy flights a plan is predicted with (coasts, impulses, finite arcs
through the truth's own core, the Δv reference of a timeline), and ``compiled`` their numba
twins (the Kepler step, the impulse in its frame, the perigee, the goal terms with their
angle wrapping, the Δv still to go). The GA's kernel, the refinement's constraints, the
cycle's prediction, the primer and the published plan states all fly through these.
"""
