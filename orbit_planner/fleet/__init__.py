"""The fleet: the negotiation of who flies to which target (``negotiation``, its assignment
``assignment``, without ROS ``offline``) and the Walker constellations it assigns
(``constellation``). 0.2.0's ``orbit_planner.fleet`` module was
this package's ``negotiation``; its names read from here warn until 0.4.0.
"""
from orbit_sim._moved import moved_names

__getattr__ = moved_names(__name__, {
    **dict.fromkeys(('FleetMessage', 'Agreement', 'FleetMember', 'COLLECT', 'CLOSED'),
                    'orbit_planner.fleet.negotiation'),
    **dict.fromkeys(('solve_assignment', 'proposal_hash', 'UNASSIGNED'),
                    'orbit_planner.fleet.assignment'),
    **dict.fromkeys(('SimulatedBus', 'negotiate_offline'), 'orbit_planner.fleet.offline')},
    moved_in='0.3.0', removed_in='0.4.0')
