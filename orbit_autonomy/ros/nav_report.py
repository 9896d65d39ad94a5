"""The navigation of a recorded mission (issue #32): each spacecraft's estimate
(``/<sc>/odometry/filtered``) beside the truth (``/<sc>/state``) at the stamps both have.

* ``read_navigation``: per spacecraft, the truth by stamp and the estimates with their
  position and velocity covariance blocks, from an MCAP recording;
* ``navigation_columns``: the demo table's columns (error RMS, the NEES fraction in its
  band, rejected fixes, the thrust-scale estimate), from a navigation node's full
  covariances (``orbit_nav.metrics.summarise``) against the recorded truth;
* ``navigation_figure``: ``navigation_errors.png``, estimate − truth per ECI axis with the
  ±3σ of each, as orbit-determination tools draw it, from the recording alone.

Matplotlib (Agg) is imported in the figure only.
"""
from __future__ import annotations

import os
from collections import defaultdict
from pathlib import Path

import numpy as np
from rclpy.serialization import deserialize_message

from orbit_autonomy.recording import msgdefs
from orbit_autonomy.recording.mcap_io import ScanResult, iter_messages
from orbit_nav.metrics import summarise
from orbit_sim.ros import conversions as conv

__all__ = ['read_navigation', 'navigation_columns', 'navigation_figure', 'add_navigation',
           'FIGURE']

FIGURE = 'navigation_errors.png'


def read_navigation(path) -> dict:
    """{name: {'truth': {t: (r, v)}, 'estimates': [(t, r, v, cov)]}} of a recording (km,
    km/s; cov the (6, 6) blocks Odometry carries)."""
    out = defaultdict(lambda: {'truth': {}, 'estimates': []})
    classes = {}
    for ch, msg in iter_messages(path, ScanResult(Path(path), Path(path).stat().st_size)):
        parts = ch.topic.strip('/').split('/')
        kind = '/'.join(parts[1:])
        if kind not in ('state', 'odometry/filtered'):
            continue
        cls = classes.get(ch.type_name) or classes.setdefault(
            ch.type_name, msgdefs.message_class(ch.type_name))
        m = deserialize_message(msg.data, cls)
        r, v, t = conv.odometry_to_state(m)
        if kind == 'state':
            out[parts[0]]['truth'][t] = (r, v)
        else:
            cov = conv.odometry_covariance(m)
            out[parts[0]]['estimates'].append((t, r, v, cov))
    return dict(out)


def navigation_columns(nav_node, truth: dict, burn_times_s, start_time_s: float) -> dict:
    """A spacecraft's navigation columns: its node's estimates (full covariance) at the
    stamps of the recorded truth, after 30 min and outside 10 min after each burn
    (``orbit_nav.metrics.summarise``), its rejected fixes and final thrust-scale estimate."""
    t, err, cov = [], [], []
    for est in nav_node.estimates:
        state = truth.get(est.t_s)
        if state is not None:
            t.append(est.t_s)
            err.append(np.concatenate([est.r_km - state[0], est.v_kms - state[1]]))
            cov.append(est.cov)
    s = summarise(t, err, cov, burn_times_s=burn_times_s, start_time_s=start_time_s)
    f = nav_node.navigator.filter if nav_node.navigator is not None else None
    return {'nav_position_rms_m': s.position_rms_m, 'nav_velocity_rms_mmps':
            s.velocity_rms_mmps, 'nav_nees_in_band': s.nees_in_band, 'nav_nees_mean': s.nees_mean,
            'nav_epochs': s.epochs,
            'nav_rejected_fixes': f.rejected if f else 0,
            'thrust_scale_estimate': f.thrust_scale if f else float('nan')}


def navigation_figure(path, out_dir) -> Path:
    """``navigation_errors.png``: per spacecraft, position (m) and velocity (mm/s) error per
    ECI axis and its ±3σ, against sim time (h), from the recording at ``path``."""
    os.environ.setdefault('MPLBACKEND', 'Agg')
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    data = {n: d for n, d in sorted(read_navigation(path).items()) if d['estimates']}
    if not data:
        raise ValueError(f'{path} holds no /<spacecraft>/odometry/filtered to draw')
    fig, axes = plt.subplots(len(data), 2, figsize=(11, 2.6 * len(data)), squeeze=False,
                             sharex=True)
    colours = ('tab:red', 'tab:green', 'tab:blue')
    for row, (name, d) in zip(axes, data.items()):
        pts = [(t, r - d['truth'][t][0], v - d['truth'][t][1], c)
               for t, r, v, c in d['estimates'] if t in d['truth'] and c is not None]
        if not pts:
            continue
        t = np.array([p[0] for p in pts]) / 3600.0
        for col, (ax, scale, unit, off) in enumerate(zip(row, (1e3, 1e6), ('m', 'mm/s'),
                                                         (0, 3))):
            for i, axis in enumerate('xyz'):
                e = np.array([p[1 + col][i] for p in pts]) * scale
                sig = np.sqrt([p[3][off + i, off + i] for p in pts]) * scale
                ax.plot(t, e, color=colours[i], lw=0.8, label=f'{axis} error')
                ax.plot(t, 3 * sig, color=colours[i], lw=0.6, ls='--')
                ax.plot(t, -3 * sig, color=colours[i], lw=0.6, ls='--')
            ax.set_ylabel(f'{name} {"position" if col == 0 else "velocity"} [{unit}]')
            ax.grid(True, alpha=0.3)
    axes[0][0].legend(loc='upper right', fontsize=7)
    axes[0][0].set_title('estimate − truth (ECI), dashed ±3σ')
    axes[0][1].set_title('estimate − truth (ECI), dashed ±3σ')
    for ax in axes[-1]:
        ax.set_xlabel('sim time [h]')
    fig.tight_layout()
    out = Path(out_dir) / FIGURE
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def add_navigation(rows: list[dict], m, mcap_path) -> None:
    """The navigation columns of each row (``navigation_columns``) and the true thrust
    scale, from the demo mission ``m`` (its orbit_nav nodes and planners) and its
    recording's truth."""
    data = read_navigation(mcap_path)
    sim = m.sim.sim
    for row, nav, planner in zip(rows, m.navs, m.planners):
        burns = [sim.slot_time(k) for k, dv in planner.commanded.items() if np.any(dv)]
        truth = data.get(row['name'], {}).get('truth', {})
        row.update(navigation_columns(nav, truth, burns, sim.start_time_s))
        row['thrust_scale_true'] = sim.craft[row['name']].thrust_scale
