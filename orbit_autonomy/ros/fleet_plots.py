"""The constellation figure, from an MCAP recording: the planes seen from above the pole.

A polar orbit seen from above the north pole is a line through the centre
along its line of nodes, so the RAAN spacing of a polar Walker pattern is
visible at a glance. Matplotlib (Agg) is imported here only.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Mapping

import numpy as np

from orbit_autonomy.ros.plots import _orbit_track, read_recording
from orbit_planner.constellation import Constellation
from orbit_planner.fleet import UNASSIGNED
from orbit_sim.dynamics import R_EARTH_KM

__all__ = ['FIGURE', 'constellation_figure']

FIGURE = 'constellation_planes.png'


def constellation_figure(path, out_dir, constellation: Constellation,
                         assignment: Mapping[str, int]) -> Path:
    """Initial (dashed) and final (solid) orbits projected on the equator; planes dotted."""
    os.environ.setdefault('MPLBACKEND', 'Agg')
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    states = {k: v for k, v in read_recording(path)['states'].items() if v}
    if not states:
        raise ValueError(f'{path} holds no /<spacecraft>/state messages to plot')
    fig, ax = plt.subplots(figsize=(7.5, 7.5))
    extent = R_EARTH_KM
    tracks = {}
    for name, series in sorted(states.items()):
        tracks[name] = (_orbit_track(*series[0][1:]), _orbit_track(*series[-1][1:]))
        extent = max(extent, *(float(np.max(np.abs(t[:, :2]))) for t in tracks[name]))
    reach = 1.08 * extent
    for k, raan in enumerate(constellation.raans_deg()):
        u = np.array([np.cos(np.radians(raan)), np.sin(np.radians(raan))])
        ax.plot([-reach * u[0], reach * u[0]], [-reach * u[1], reach * u[1]], ':', color='grey',
                lw=1)
        ax.annotate(f'plane {k}\nΩ={raan:g}°', 1.09 * reach * u, fontsize=8, color='grey',
                    ha='center', va='center')
    for j, (name, (first, last)) in enumerate(tracks.items()):
        color = f'C{j}'
        k = assignment.get(name, UNASSIGNED)
        label = f'{name} → plane {k}' if k != UNASSIGNED else f'{name} (no plane)'
        ax.plot(first[:, 0], first[:, 1], '--', color=color, lw=0.8, alpha=0.6)
        ax.plot(last[:, 0], last[:, 1], '-', color=color, lw=1.8, label=label)
    ax.add_patch(plt.Circle((0, 0), R_EARTH_KM, color='tab:blue', alpha=0.3))
    ax.set_aspect('equal')
    ax.set_xlim(-1.15 * reach, 1.15 * reach)
    ax.set_ylim(-1.15 * reach, 1.15 * reach)
    ax.set_xlabel('x ECI [km]')
    ax.set_ylabel('y ECI [km]')
    ax.set_title(f'Seen from above the north pole: initial (dashed) and final orbits\n'
                 f'{constellation.describe()}', fontsize=10)
    ax.grid(True, alpha=0.2)
    ax.legend(loc='lower left', fontsize='small')
    fig.tight_layout()
    out = Path(out_dir) / FIGURE
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
