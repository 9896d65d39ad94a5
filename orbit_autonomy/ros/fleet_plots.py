"""The constellation figures, from an MCAP recording: planes from above the pole, slots in u.

A polar orbit seen from above the north pole is a line through the centre
along its line of nodes, so the RAAN spacing of a polar Walker pattern is
visible at a glance. Matplotlib (Agg) is imported here only.
"""
from __future__ import annotations

import os
import textwrap
from pathlib import Path
from typing import Mapping

import numpy as np

from orbit_autonomy.ros.plots import _orbit_track, read_recording
from orbit_planner.fleet.constellation import Constellation
from orbit_planner.fleet.assignment import UNASSIGNED
from orbit_sim.dynamics import R_EARTH_KM

__all__ = ['FIGURE', 'SLOTS_FIGURE', 'constellation_figure', 'slots_figure', 'final_raan_u_deg']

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


SLOTS_FIGURE = 'constellation_slots.png'


def final_raan_u_deg(path) -> dict[str, tuple[float, float]]:
    """Each spacecraft's RAAN and argument of latitude u = ω + ν (degrees) at its last
    recorded state (the mission's final epoch)."""
    from orbit_sim.dynamics import elements_from_state
    from orbit_sim.goals import argument_of_latitude_rad
    out = {}
    for name, series in read_recording(path)['states'].items():
        if series:
            el = elements_from_state(series[-1][1], series[-1][2])
            out[name] = (float(np.degrees(el.raan_rad)) % 360.0,
                         float(np.degrees(argument_of_latitude_rad(el))) % 360.0)
    return out


def slots_figure(path, out_dir, constellation: Constellation,
                 assignment: Mapping[str, tuple[int, int]]) -> Path:
    """u against RAAN at the final epoch: the pattern's (plane, slot) targets as open
    squares, each spacecraft as a dot joined to its assigned target (``assignment``:
    name → (plane, slot), (-1, -1) for none)."""
    os.environ.setdefault('MPLBACKEND', 'Agg')
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    final = final_raan_u_deg(path)
    if not final:
        raise ValueError(f'{path} holds no /<spacecraft>/state messages to plot')
    c = constellation
    fig, ax = plt.subplots(figsize=(8.0, 6.0))
    for k, raan in enumerate(c.raans_deg()):
        us = [c.u_deg(k, j) for j in range(c.slots_per_plane)]
        ax.plot([raan] * len(us), us, 's', ms=14, mfc='none', color='grey',
                label='target (plane, slot)' if k == 0 else None)
        for j, u in enumerate(us):
            ax.annotate(f'{k}.{j}', (raan, u), xytext=(9, -3), textcoords='offset points',
                        fontsize=7, color='grey')
    for i, (name, (raan, u)) in enumerate(sorted(final.items())):
        plane, slot = assignment.get(name, (UNASSIGNED, UNASSIGNED))
        color = plt.cm.tab20(i % 20)           # twelve and more told apart
        if plane != UNASSIGNED:        # beside its target, the short way round (360° = 0°)
            t_raan, t_u = float(c.raans_deg()[plane]), c.u_deg(plane, slot)
            raan = t_raan + (raan - t_raan + 180.0) % 360.0 - 180.0
            u = t_u + (u - t_u + 180.0) % 360.0 - 180.0
            ax.plot([t_raan, raan], [t_u, u], '-', color=color, lw=0.8)
        ax.plot(raan, u, 'o', ms=5, color=color,
                label=f'{name} → {plane}.{slot}' if plane != UNASSIGNED else f'{name} (none)')
    ax.set_xlim(-20.0, 380.0)
    ax.set_ylim(-10.0, 370.0)
    ax.set_xticks(np.arange(0, 361, 60))
    ax.set_yticks(np.arange(0, 361, 45))
    ax.set_xlabel('RAAN [deg]')
    ax.set_ylabel('argument of latitude u = ω + ν [deg]')
    ax.set_title('At the final epoch: spacecraft (dots) and the pattern\'s slots (squares)\n'
                 + textwrap.fill(c.describe(), 80), fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(loc='center left', bbox_to_anchor=(1.01, 0.5), fontsize='x-small')
    fig.tight_layout()
    out = Path(out_dir) / SLOTS_FIGURE
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
