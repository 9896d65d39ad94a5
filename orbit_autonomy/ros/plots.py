"""The paper's figures, drawn from an MCAP recording (never from in-memory state).

* ``initial_orbits.png``: each spacecraft's first recorded state, its orbit
  propagated over one period (the paper's Figure 1), Earth to scale;
* ``final_orbits.png``: the same from the last recorded state (Figure 2);
* ``fitness_by_generation.png``: best fitness per GA generation of each
  planner's first plan (from the planners' ``/diagnostics``);
* ``elements.png``: i, e and a against sim time from ``/<sc>/elements``.

Matplotlib (Agg) is imported here only, never on a node's import path.
"""
from __future__ import annotations

import os
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
from rclpy.serialization import deserialize_message

from orbit_autonomy.recording import msgdefs
from orbit_autonomy.recording.mcap_io import NotMcapError, ScanResult, iter_messages
from orbit_sim.ros import conversions as conv
from orbit_sim.dynamics import R_EARTH_KM, elements_from_state, propagate_kepler

FIGURES = ('initial_orbits.png', 'final_orbits.png', 'fitness_by_generation.png',
           'elements.png')


def read_recording(path) -> dict:
    """Per spacecraft: states (t, r, v), elements (t, …); per planner: first-plan curves."""
    states = defaultdict(list)
    elements = defaultdict(list)
    curves = {}
    classes = {}
    res = ScanResult(Path(path), Path(path).stat().st_size)
    for ch, msg in iter_messages(path, res):
        topic = ch.topic
        parts = topic.strip('/').split('/')
        if len(parts) == 2 and parts[1] in ('state', 'elements') or topic == '/diagnostics':
            cls = classes.get(ch.type_name) or classes.setdefault(
                ch.type_name, msgdefs.message_class(ch.type_name))
            m = deserialize_message(msg.data, cls)
        else:
            continue
        if topic == '/diagnostics':
            for st in m.status:
                if not st.name.startswith('orbit_planner: '):
                    continue
                vals = {kv.key: kv.value for kv in st.values}
                if 'fitness_by_generation' in vals and st.hardware_id not in curves:
                    curves[st.hardware_id] = [float(x) for x in
                                              vals['fitness_by_generation'].split(',') if x]
        elif parts[1] == 'state':
            r, v, t = conv.odometry_to_state(m)
            states[parts[0]].append((t, r, v))
        else:
            t, el = conv.msg_to_elements(m)
            elements[parts[0]].append((t, el))
    return {'states': dict(states), 'elements': dict(elements), 'curves': curves,
            'scan': res}


def _orbit_track(r_km, v_kms, n: int = 240) -> np.ndarray:
    el = elements_from_state(r_km, v_kms)
    if not (el.a_km > 0 and el.e < 1):
        return np.asarray(r_km)[None, :]
    period = 2 * np.pi * np.sqrt(el.a_km**3 / 398600.4418)
    dts = np.linspace(0.0, period, n)
    rr, _ = propagate_kepler(np.repeat(np.asarray(r_km)[None], n, 0),
                             np.repeat(np.asarray(v_kms)[None], n, 0), dts)
    return rr


def _earth(ax) -> None:
    u, w = np.mgrid[0:2 * np.pi:40j, 0:np.pi:20j]
    ax.plot_surface(R_EARTH_KM * np.cos(u) * np.sin(w), R_EARTH_KM * np.sin(u) * np.sin(w),
                    R_EARTH_KM * np.cos(w), color='tab:blue', alpha=0.35, linewidth=0)


def _orbits_figure(plt, states: dict, which: int, title: str, out: Path) -> None:
    fig = plt.figure(figsize=(7.5, 7))
    ax = fig.add_subplot(projection='3d')
    _earth(ax)
    extent = R_EARTH_KM
    for name, series in sorted(states.items()):
        t, r, v = series[which]
        track = _orbit_track(r, v)
        ax.plot(track[:, 0], track[:, 1], track[:, 2], label=name)
        ax.scatter(*r, s=12)
        extent = max(extent, float(np.max(np.abs(track))))
    for setter in (ax.set_xlim, ax.set_ylim, ax.set_zlim):
        setter(-extent, extent)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel('x ECI [km]')
    ax.set_ylabel('y ECI [km]')
    ax.set_zlabel('z ECI [km]')
    ax.set_title(title)
    ax.view_init(elev=25, azim=-60)
    ax.legend(loc='upper left')
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def make_figures(path, out_dir=None) -> list[Path]:
    """Draw the four figures from the recording at ``path``; returns the PNG paths."""
    os.environ.setdefault('MPLBACKEND', 'Agg')
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    data = read_recording(path)
    out = Path(out_dir) if out_dir else Path(path).resolve().parent
    out.mkdir(parents=True, exist_ok=True)
    states = {k: v for k, v in data['states'].items() if v}
    if not states:
        raise ValueError(f'{path} holds no /<spacecraft>/state messages to plot')
    paths = [out / f for f in FIGURES]
    _orbits_figure(plt, states, 0, 'Initial orbits (paper Fig. 1)', paths[0])
    _orbits_figure(plt, states, -1, 'Final orbits (paper Fig. 2)', paths[1])

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name, curve in sorted(data['curves'].items()):
        ax.semilogy(np.arange(1, len(curve) + 1), curve, label=name)
    ax.set_xlabel('generation')
    ax.set_ylabel('best fitness (|i − i*| rad + e, or the goal\'s terms) [–]')
    ax.set_title('GA convergence, first plan of each planner')
    ax.grid(True, which='both', alpha=0.3)
    if data['curves']:
        ax.legend()
    fig.tight_layout()
    fig.savefig(paths[2], dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(3, 1, figsize=(7.5, 8), sharex=True)
    for name, series in sorted(data['elements'].items()):
        t = np.array([s[0] for s in series]) / 3600.0
        axes[0].plot(t, [np.degrees(s[1].i_rad) for s in series], label=name)
        axes[1].plot(t, [s[1].e for s in series], label=name)
        axes[2].plot(t, [s[1].a_km for s in series], label=name)
    axes[0].set_ylabel('inclination i [deg]')
    axes[1].set_ylabel('eccentricity e [–]')
    axes[2].set_ylabel('semi-major axis a [km]')
    axes[2].set_xlabel('sim time [h] (one maneuver slot every 20 min)')
    for a in axes:
        a.grid(True, alpha=0.3)
    axes[0].legend(ncol=4, fontsize='small')
    axes[0].set_title('Osculating elements across the 30 slots')
    fig.tight_layout()
    fig.savefig(paths[3], dpi=110)
    plt.close(fig)
    return paths


def main_plot(args) -> int:
    try:
        paths = make_figures(args.mcap, args.out)
    except (NotMcapError, FileNotFoundError, ValueError) as exc:
        print(f'orbit_autonomy plot: {exc}', file=sys.stderr)
        return 2
    for p in paths:
        print(p)
    return 0
