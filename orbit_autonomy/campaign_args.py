"""The ``campaign`` verb's options: light (argparse only), so building the CLI loads no numba.

The dispersion defaults live here and ``orbit_autonomy.campaign.Dispersions``
takes them, so the help text and the code cannot disagree.
"""
from __future__ import annotations

#: 1-σ dispersions of the initial orbit (km, -, degrees, degrees, degrees, degrees).
SIGMA_DEFAULTS = {'a_km': 100.0, 'e': 0.01, 'i_deg': 1.0, 'raan_deg': 1.0, 'argp_deg': 5.0,
                  'nu_deg': 5.0}


#: The constellation design's options: the orbit_planner parameters of the same names.
CONSTELLATION_OPTIONS = ('planes', 'pattern', 'raan0_deg', 'i_deg', 'a_km')


def add_constellation_arguments(c) -> None:
    """``--constellation-planes`` … : a design of one's own for ``--goal constellation``
    (default: the bundled polar Walker star, or the planner section of ``--scenario FILE``)."""
    g = c.add_argument_group('constellation design (--goal constellation; as the planner '
                             'parameters constellation_*)')
    g.add_argument('--constellation-planes', type=int, default=None,
                   help='number of planes N (1-64; bundled: 4)')
    g.add_argument('--constellation-pattern', choices=('star', 'delta'), default=None,
                   help='Walker pattern: star spreads the planes over 180°, delta over 360°')
    g.add_argument('--constellation-raan0-deg', type=float, default=None,
                   help='RAAN of plane 0 in degrees (bundled: 0)')
    g.add_argument('--constellation-i-deg', type=float, default=None,
                   help='inclination of every plane in degrees (bundled: 90)')
    g.add_argument('--constellation-a-km', type=float, default=None,
                   help='common semi-major axis in km (bundled: none, circularise at apoapsis)')


def constellation_overrides(args) -> dict:
    """The constellation options given on the command line, as planner parameter values."""
    return {f'constellation_{k}': getattr(args, f'constellation_{k}')
            for k in CONSTELLATION_OPTIONS if getattr(args, f'constellation_{k}', None) is not None}


def add_arguments(c) -> None:
    """The ``campaign`` verb's options (wired in ``orbit_autonomy.cli``)."""
    c.add_argument('--runs', type=int, default=None,
                   help='missions to fly (default 100; with --resume, the file\'s count)')
    c.add_argument('--seed', type=int, default=0, help='campaign seed: run i uses (seed, i)')
    c.add_argument('--out', default='runs/campaign', help='folder of results.jsonl and figures')
    c.add_argument('--resume', action='store_true', help='continue the results file in --out')
    c.add_argument('--workers', type=int, default=None,
                   help='Dask LocalCluster worker processes (default: one per core; 0 = in '
                        'this process, no Dask)')
    c.add_argument('--scheduler', default=None, help='tcp://HOST:PORT of an existing Dask '
                                                     'scheduler')
    c.add_argument('--threads', type=int, default=1, help='numba threads per worker (1)')
    c.add_argument('--scenario', default=None,
                   help="'paper' (the four bundled orbits; the default), 'constellation' (the "
                        "bundled constellation fleet; the default with --goal constellation) "
                        'or a parameters file like config/mission.yaml')
    c.add_argument('--spacecraft', nargs='+', default=None, help='subset of the scenario')
    c.add_argument('--goal', default='polar_circular',
                   help='a goal preset, or constellation: the fleet negotiates the planes of '
                        'a Walker constellation (the bundled polar star unless designed with '
                        'the --constellation-* options), then each flies its own')
    add_constellation_arguments(c)
    c.add_argument('--no-j2', action='store_true', help='two-body truth (J2 is the default)')
    c.add_argument('--exec-error-magnitude', type=float, default=0.02, help='1-σ fraction')
    c.add_argument('--exec-error-pointing-deg', type=float, default=1.0, help='1-σ degrees')
    for k, sigma in SIGMA_DEFAULTS.items():
        c.add_argument(f'--sigma-{k.replace("_", "-")}', dest=f'sigma_{k}', type=float,
                       default=sigma, help=f'1-σ dispersion of {k} (default {sigma:g})')
    c.add_argument('--no-replan', action='store_true', help='fly every first plan open loop')
    c.add_argument('--replan-when', choices=('auto', 'needed', 'every_slot'), default='auto',
                   help="replan only when the plan's prediction leaves the goal tolerance "
                        "('needed'), at every slot, or 'auto': needed for the fuel objective")
    c.add_argument('--compare-open-loop', action='store_true',
                   help='also fly every run open loop (same dispersions and errors)')
    c.add_argument('--tolerance', type=float, default=0.01,
                   help='success = true final fitness at or below this (0.01)')
    c.add_argument('--profile', choices=('paper', 'fuel'), default=None,
                   help='planner settings (default: fuel, as the demo)')
    c.add_argument('--frame', choices=('eci', 'vnb'), default=None)
    c.add_argument('--dv-levels', default=None, metavar='M_S,...',
                   help='impulse magnitudes in m/s, comma-separated')
    c.add_argument('--directions', choices=('axes', 'diagonal'), default=None)
    c.add_argument('--objective', choices=('paper', 'fuel'), default=None)
    c.add_argument('--refine', default=None, metavar='MODE',
                   help="continuous (the fuel profile's) or none: the GA's discrete plans")
    c.add_argument('--goal-tolerance', type=float, default=None,
                   help="the fitness the planner's fuel objective aims for (0.01)")
    c.add_argument('--generations', type=int, default=None)
    c.add_argument('--replan-generations', type=int, default=None)
    c.add_argument('--pop-size', type=int, default=None)
    c.add_argument('--polish-rounds', type=int, default=None)
    c.add_argument('--no-plots', action='store_true')
    c.add_argument('--no-progress', action='store_true')
    c.add_argument('--json', action='store_true', help='print the summary as JSON')
