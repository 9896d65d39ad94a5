"""A campaign's navigation (issue #32): ``--navigation truth|gnss``, the GNSS receiver's
noise, outages and outliers, and the engines' true thrust scale; and each run's navigators
and the rows' navigation columns.

With ``gnss`` each spacecraft flies on its ``orbit_nav`` filter's estimate of its GNSS
fixes, as in the demo: the fixes' noise is drawn per run from its own stream (one more
child of the run's seed, so the orbit dispersions and execution errors of a run are those
of the truth-navigation campaign on the same seeds: a paired comparison). The standard
library at import (the CLI builds its options from here).
"""
from __future__ import annotations

__all__ = ['add_navigation_arguments', 'navigation_settings', 'navigators',
           'navigation_columns', 'gnss_seed']


def add_navigation_arguments(c) -> None:
    """The campaign's navigation options."""
    from orbit_autonomy.arg_types import thrust_scale_arg
    c.add_argument('--navigation', choices=('truth', 'gnss'), default='truth',
                   help="what the planners fly on: truth (default: the simulator's state, as "
                        "campaigns always did) or gnss (each spacecraft's orbit_nav filter on "
                        'its GNSS fixes, seeded per run)')
    c.add_argument('--gnss-sigma-m', type=float, default=10.0,
                   help='GNSS fix: 1-σ position error per axis in m (default 10)')
    c.add_argument('--gnss-sigma-mps', type=float, default=0.05,
                   help='GNSS fix: 1-σ velocity error per axis in m/s (default 0.05)')
    c.add_argument('--gnss-period-s', type=float, default=30.0,
                   help='sim seconds between GNSS fixes (default 30)')
    c.add_argument('--gnss-outage', type=float, nargs=2, action='append', default=None,
                   metavar=('START_S', 'END_S'), help='a GNSS outage window in sim seconds '
                   '(no fix inside; may be given more than once)')
    c.add_argument('--gnss-outlier-prob', type=float, default=0.0,
                   help='chance that a GNSS fix is an outlier (default 0)')
    c.add_argument('--gnss-outlier-m', type=float, default=1000.0,
                   help="how far off an outlier's position is, m (default 1000)")
    c.add_argument('--thrust-scale', type=thrust_scale_arg, default=1.0, metavar='X',
                   help="every engine's true thrust over its datasheet's (default 1; the "
                        'planners are not told)')


def navigation_settings(args, settings: dict | None = None) -> dict:
    """The ``CampaignConfig`` fields of the navigation options (checked there); a scenario
    file's orbit_sim ``gnss: false`` (no receivers) cannot fly ``--navigation gnss`` (one
    sentence)."""
    from orbit_sim.gnss import GnssConfig
    if (settings or {}).get('gnss') is False and args.navigation == 'gnss':
        raise ValueError("the scenario file's orbit_sim gnss is false (no GNSS receivers), "
                         'so --navigation gnss cannot be flown')
    outages = tuple(tuple(w) for w in (args.gnss_outage or ()))
    try:
        gnss = GnssConfig(args.gnss_sigma_m, args.gnss_sigma_mps, args.gnss_period_s, outages,
                          args.gnss_outlier_prob, args.gnss_outlier_m)
    except ValueError as exc:                # the sentence, with the option's name
        text = str(exc)
        for key, option in _OPTIONS.items():
            text = text.replace(key, option)
        raise ValueError(text) from None
    return {'navigation': args.navigation, 'thrust_scale': float(args.thrust_scale),
            'gnss': gnss}


_OPTIONS = {'gnss_position_sigma_m=': '--gnss-sigma-m ', 'gnss_velocity_sigma_mps=':
            '--gnss-sigma-mps ', 'gnss_period_s=': '--gnss-period-s ',
            'gnss_outlier_prob=': '--gnss-outlier-prob ', 'gnss_outlier_m=': '--gnss-outlier-m ',
            'the GNSS outage': '--gnss-outage'}


def gnss_seed(seed: int, i: int) -> int:
    """Run ``i``'s GNSS noise seed: the fourth child of the run's seed sequence (the first
    three are its dispersions, execution errors and planners', unchanged)."""
    import numpy as np
    return int(np.random.SeedSequence([seed, i]).spawn(4)[3].generate_state(1)[0])


def navigators(cfg, sim) -> dict:
    """One ``orbit_nav`` navigator per spacecraft of ``sim`` (told the execution errors'
    1σ, as the planners are), or none with truth navigation."""
    if cfg.navigation != 'gnss':
        return {}
    from orbit_nav.navigator import navigators_for
    return navigators_for(sim, magnitude_sigma=cfg.exec_error_magnitude,
                          pointing_sigma_deg=cfg.exec_error_pointing_deg)


def navigation_columns(cfg, name: str, sim, navs: dict, result, commands: dict) -> dict:
    """A row's navigation columns (``orbit_nav.metrics.summarise`` of the estimates beside
    the truth), and the engine's true and estimated thrust scale; {} with truth navigation."""
    if name not in navs:
        return {}
    import numpy as np

    from orbit_nav.metrics import summarise
    recs = [r for r in result.navigation.get(name, []) if r.slot is None]
    burns = [sim.slot_time(k) for k, dv in commands.items() if np.any(dv)]
    s = summarise([r.t_s for r in recs], [r.error for r in recs], [r.cov for r in recs],
                  burn_times_s=burns, start_time_s=sim.start_time_s)
    f = navs[name].filter
    return {'nav_position_rms_m': s.position_rms_m, 'nav_velocity_rms_mmps':
            s.velocity_rms_mmps, 'nav_nees_mean': s.nees_mean,
            'nav_nees_in_band': s.nees_in_band, 'nav_rejected_fixes': int(f.rejected),
            'nav_filter_resets': int(f.resets), 'thrust_scale_estimate': float(f.thrust_scale),
            'thrust_scale_true': float(sim.craft[name].thrust_scale)}
