"""The names and defaults a campaign's modules share: the constellation goal, the element
names, the initial-orbit dispersions.

A leaf (no import): ``orbit_autonomy.campaign.args`` gives the defaults in its help text,
``orbit_autonomy.campaign.config.Dispersions`` takes them as its fields' defaults and
``orbit_autonomy.campaign.runs`` disperses the elements, so none of them imports another
for these.
"""

__all__ = ['CONSTELLATION', 'ELEMENTS', 'SIGMA_DEFAULTS']

#: The goal under which the fleet negotiates the planes of the bundled constellation first
#: (orbit_planner.fleet.negotiation, issue #11); the default scenario is then its fleet.
CONSTELLATION = 'constellation'
#: A spacecraft's initial classical elements (km, -, degrees), as orbit_sim's parameters.
ELEMENTS = ('a_km', 'e', 'i_deg', 'raan_deg', 'argp_deg', 'nu_deg')

#: 1-σ dispersions of the initial orbit (km, -, degrees, degrees, degrees, degrees).
SIGMA_DEFAULTS = {'a_km': 100.0, 'e': 0.01, 'i_deg': 1.0, 'raan_deg': 1.0, 'argp_deg': 5.0,
                  'nu_deg': 5.0}
