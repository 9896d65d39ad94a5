"""``orbit_autonomy``: demo, reproduce, tradeoff, campaign, bench, info, plot, nav-peer.

Argument wiring only; each verb's work lives in its own module and is
imported lazily, so ``orbit_autonomy info`` does not load matplotlib and
``reproduce`` does not load rclpy. User errors come back as one sentence on
stderr and exit code 2, never a traceback.
"""
from __future__ import annotations

import argparse
import sys

from orbit_autonomy.arg_types import n_slots_arg, thrust_arg, thrust_scale_arg


class UserError(Exception):
    """A problem with the user's input: printed as one sentence, exit code 2."""


def add_plan_options(p: argparse.ArgumentParser, default_profile: str) -> None:
    """The planner settings shared by demo, reproduce and tradeoff (see orbit_planner.search.profiles)."""
    p.add_argument('--profile', choices=('paper', 'fuel'), default=None,
                   help=f'bundled planner settings (default: {default_profile})')
    p.add_argument('--frame', choices=('eci', 'vnb'), default=None,
                   help="impulse frame: eci (the paper's) or vnb (local orbital frame)")
    p.add_argument('--dv-levels', default=None, metavar='M_S,...',
                   help='impulse magnitudes in m/s, comma-separated (the paper: 200)')
    p.add_argument('--directions', choices=('axes', 'diagonal'), default=None,
                   help='impulse directions: the 6 axes, or also the 12 diagonals')
    p.add_argument('--objective', choices=('paper', 'fuel'), default=None,
                   help='paper: goal fitness alone; fuel: reach --tolerance with least dv')
    p.add_argument('--tolerance', type=float, default=None,
                   help='fuel objective: the fitness to reach (default 0.01)')
    p.add_argument('--refine', default=None, metavar='MODE',
                   help="continuous: refine the GA's plan as free burns (the fuel profile's "
                        "default); none: the GA's discrete plan")
    p.add_argument('--generations', type=int, default=None, help='GA generations per plan')
    p.add_argument('--pop-size', type=int, default=None, help='plans per GA population')


def _add_demo(sub) -> None:
    """The ``demo`` verb's options."""
    d = sub.add_parser('demo', help='fly the four-spacecraft mission in one process, '
                                    'record it to MCAP and draw the figures')
    d.add_argument('--goal', default=None,
                   help="polar_circular (default, or the --scenario file's orbit_sim goal), "
                        'sma_circular, raan_circular, or '
                        'constellation (the bundled fleet of four negotiates the planes of a '
                        'Walker constellation, the bundled polar star unless designed with the '
                        '--constellation-* options, then flies them)')
    d.add_argument('--timeline', default=None, metavar='SPEC',
                   help="the mission as phases 'goal@slot, goal@slot' (for example "
                        "'sma_circular@15, polar_circular@30'): each goal met at its deadline "
                        'slot; replaces --goal')
    truth = d.add_mutually_exclusive_group()
    truth.add_argument('--j2', action='store_true', help='simulate J2 as the truth model')
    truth.add_argument('--no-j2', action='store_true',
                       help="two-body truth (the default unless the --scenario file's "
                            'truth_model says j2)')
    d.add_argument('--exec-error', action='store_true',
                   help='Δv execution errors (2%% magnitude, 1° pointing, 1σ, seeded), over '
                        "the --scenario file's")
    d.add_argument('--no-replan', action='store_true', help='fly the first plan open loop')
    d.add_argument('--seed', type=int, default=None,
                   help="the simulator's and the planners' seed (default: the --scenario "
                        "file's orbit_sim seed, else 0)")
    d.add_argument('--thrust-n', type=thrust_arg, default=None, metavar='N',
                   help="every spacecraft's engine thrust in N (inf = impulses; default: the "
                        'bundled 400 N)')
    d.add_argument('--navigation', choices=('truth', 'gnss'), default='gnss',
                   help="what the planners fly on: gnss (default: each spacecraft's GNSS "
                        'fixes through its orbit_nav filter, which also calibrates the '
                        "engine) or truth (the simulator's state)")
    d.add_argument('--thrust-scale', type=thrust_scale_arg, default=None, metavar='X',
                   help="every engine's true thrust over its datasheet's (default 1; the "
                        'planners are not told: with --navigation gnss the filter estimates '
                        'it)')
    d.add_argument('--scenario', default=None, metavar='FILE',
                   help="a parameters file like config/mission.yaml (as campaign's "
                        "--scenario): its orbit_sim section's spacecraft (elements, tank, "
                        'engine) and every simulator setting (slot grid, truth model, '
                        'execution errors, max_dv_mps, ...; an option given wins over the '
                        'file; default: the bundled mission)')
    d.add_argument('--n-slots', type=n_slots_arg, default=None, metavar='N',
                   help="number of slots (default: the scenario's, bundled 30)")
    d.add_argument('--out', default='runs', help='parent folder of the fresh run folder')
    add_plan_options(d, 'fuel')
    from orbit_autonomy.campaign.args import add_constellation_arguments
    add_constellation_arguments(d)
    d.add_argument('--no-plots', action='store_true', help='skip the PNG figures')
    d.add_argument('--json', action='store_true', help='print the result as one JSON object')
    d.add_argument('--foxglove', action='store_true',
                   help='serve the mission live to Foxglove (WebSocket on 127.0.0.1)')
    d.add_argument('--foxglove-port', type=int, default=8765,
                   help='port of the Foxglove WebSocket server (default 8765; 0 = any)')
    d.add_argument('--foxglove-host', default='127.0.0.1',
                   help='address to bind (default 127.0.0.1; another address exposes the '
                        'mission to that network)')


def _build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='orbit_autonomy', description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest='verb', required=True)

    _add_demo(sub)

    r = sub.add_parser('reproduce', help="the paper's results table: 4 orbits x 3 goals x N seeds")
    r.add_argument('--seeds', type=int, default=5)
    r.add_argument('--orbits', nargs='+', default=None, help='subset of sat1..sat4')
    r.add_argument('--goals', nargs='+', default=None, help='subset of the goal presets')
    add_plan_options(r, 'paper')
    r.add_argument('--thrust-n', type=thrust_arg, default=None, metavar='N',
                   help="every spacecraft's engine thrust in N, with --profile fuel: levels "
                        'capped to one slot\'s burn and each plan also flown with finite burns '
                        "(default: impulses, the paper's model)")
    r.add_argument('--baseline', choices=('slsqp',), default=None,
                   help='also run multi-start SLSQP on the same problem (no GA) per pair')
    r.add_argument('--baseline-starts', type=int, default=4, help='random starts per pair (4)')
    r.add_argument('--json', action='store_true', help='print the runs as one JSON object')

    t = sub.add_parser('tradeoff', help='final fitness against dv as the goal tolerance is '
                                        'swept, per orbit (a table and a figure)')
    t.add_argument('--goal', default='polar_circular',
                   help='polar_circular (default), sma_circular or raan_circular')
    t.add_argument('--tolerances', type=float, nargs='+', default=None,
                   help='goal tolerances to sweep (default 0.1 0.05 0.02 0.01 0.005)')
    t.add_argument('--seeds', type=int, default=1)
    t.add_argument('--orbits', nargs='+', default=None, help='subset of sat1..sat4')
    t.add_argument('--out', default='runs', help='folder for tradeoff.png')
    t.add_argument('--no-plots', action='store_true', help='skip the figure')
    t.add_argument('--json', action='store_true', help='print the points as one JSON object')
    add_plan_options(t, 'fuel')

    b = sub.add_parser('bench', help='speed figures (printed, never asserted)')
    b.add_argument('--repeats', type=int, default=5)
    b.add_argument('--skip-ros', action='store_true', help='skip recorder/replay figures')
    b.add_argument('--skip-campaign', action='store_true', help='skip the campaign figures')
    b.add_argument('--skip-walker', action='store_true', help='skip the twelve-spacecraft '
                   'Walker mission')
    b.add_argument('--campaign-runs', type=int, default=4, help='runs per worker count (4)')

    i = sub.add_parser('info', help='summarise an MCAP recording, like ros2 bag info')
    i.add_argument('mcap', help='path to a .mcap file')
    i.add_argument('--json', action='store_true')

    c = sub.add_parser('campaign', help='Monte Carlo campaign of dispersed closed-loop missions '
                                        '(ROS-free loop, in-process or on Dask)')
    from orbit_autonomy.campaign.args import add_arguments
    add_arguments(c)

    n = sub.add_parser('nav-peer', help="orbit_nav's filter and filterpy's UKF on a "
                                        "recording's GNSS fixes and burns, side by side")
    n.add_argument('mcap', help='a recording of a mission flown with --navigation gnss')
    n.add_argument('--spacecraft', nargs='+', default=None,
                   help='whose fixes (default: every spacecraft of its /mission)')
    n.add_argument('--dynamics', choices=('two_body', 'j2'), default='j2',
                   help="both filters' force model: give the recording's truth model "
                        "(default j2; the demo's default truth is two_body)")
    n.add_argument('--exec-error-magnitude', type=float, default=0.0,
                   help="the burns' 1-σ magnitude error the filters are told (default 0)")
    n.add_argument('--exec-error-pointing-deg', type=float, default=0.0,
                   help="the burns' 1-σ pointing error in degrees (default 0)")
    n.add_argument('--json', action='store_true')

    pl = sub.add_parser('plot', help="draw the paper's figures from an MCAP recording")
    pl.add_argument('mcap', help='path to a .mcap file')
    pl.add_argument('--out', default=None, help='folder for the PNGs (default: beside the file)')
    return p


def main(argv: list[str] | None = None) -> int:
    args = _build_parser().parse_args(argv)
    try:
        if args.verb == 'reproduce':
            if args.seeds < 1 or args.baseline_starts < 1:
                raise UserError('--seeds and --baseline-starts must be at least 1')
            from orbit_autonomy.reproduce import main_reproduce
            return main_reproduce(args)
        if args.verb == 'tradeoff':
            if args.seeds < 1:
                raise UserError('--seeds must be at least 1')
            from orbit_autonomy.tradeoff import DEFAULT_TOLERANCES, main_tradeoff
            args.tolerances = args.tolerances or list(DEFAULT_TOLERANCES)
            return main_tradeoff(args)
        if args.verb == 'bench':
            from orbit_autonomy.bench import main_bench
            return main_bench(args)
        if args.verb == 'info':
            from orbit_autonomy.ros.recording_info import main_info
            return main_info(args)
        if args.verb == 'plot':
            from orbit_autonomy.ros.plots import main_plot
            return main_plot(args)
        if args.verb == 'campaign':
            from orbit_autonomy.campaign import main_campaign
            return main_campaign(args)
        if args.verb == 'demo':
            from orbit_autonomy.ros.demo import main_demo
            return main_demo(args)
        if args.verb == 'nav-peer':
            from orbit_autonomy.ros.nav_peer import main_nav_peer
            return main_nav_peer(args)
    except (UserError, ValueError) as exc:
        print(f'orbit_autonomy {args.verb}: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return 2


if __name__ == '__main__':
    sys.exit(main())
