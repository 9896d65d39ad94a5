"""The Foxglove layout shipped as ``config/foxglove_layout.json``, built with foxglove-sdk.

``python -m orbit_autonomy.layout`` writes it; a test checks that the shipped
file is what ``layout_json()`` builds (so it cannot drift from the fleet or the
topics) and that the camera holds the whole fleet. The layout: a 3D panel on
``/orbits`` in frame ``eci`` with the camera far enough out that the largest
bundled apoapsis fits the view with a margin; plots of i, e and a of every
spacecraft from ``/<sc>/elements`` (``data`` = [t_s, a_m, e, i_rad, raan_rad,
argp_rad, nu_rad]); the diagnostics summary of ``/diagnostics``.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

from orbit_sim.topics import DIAGNOSTICS_TOPIC, ORBITS_TOPIC, elements_topic
from orbit_sim.scenario import DEFAULT_SPACECRAFT

__all__ = ['fleet_radius_m', 'camera_distance_m', 'build_layout', 'layout_json', 'LAYOUT_PATH',
           'FOVY_DEG']

LAYOUT_PATH = Path(__file__).resolve().parent.parent / 'config' / 'foxglove_layout.json'
FOVY_DEG = 45.0
#: Element fields plotted: label, index in /<sc>/elements data, unit.
PLOTTED = (('i', 3, 'rad'), ('e', 2, ''), ('a', 1, 'm'))
_COLORS = ('#f2593f', '#40a6f2', '#59d959', '#f2cc33')


def fleet_radius_m() -> float:
    """The largest apoapsis radius of the bundled fleet (m): what the view must hold."""
    return max(s.a_km * (1 + s.e) for s in DEFAULT_SPACECRAFT) * 1000.0


def camera_distance_m(radius_m: float, fovy_deg: float = FOVY_DEG, margin: float = 1.3) -> float:
    """Distance at which a sphere of ``radius_m`` about the origin fits the vertical view."""
    return margin * radius_m / math.sin(math.radians(fovy_deg) / 2)


def build_layout():
    """The layout as a ``foxglove.layouts.Layout``."""
    import foxglove.layouts as fl
    names = [s.name for s in DEFAULT_SPACECRAFT]
    distance = camera_distance_m(fleet_radius_m())
    three_d = fl.ThreeDeePanel(title='Orbits (eci, m)', config=fl.ThreeDeeConfig(
        follow_tf='eci', fixed_frame='eci', follow_mode='follow-none',
        camera_state=fl.ThreeDeeCameraState(
            distance=round(distance, -5), perspective=True, phi=60.0, theta_offset=45.0,
            target_offset=(0.0, 0.0, 0.0), fovy=FOVY_DEG, near=1.0e4,
            far=round(4 * distance, -6)),
        topics={ORBITS_TOPIC: fl.BaseRendererRosMarkerTopicSettings(visible=True)}))
    plots = []
    for label, index, unit in PLOTTED:
        series = [fl.PlotSeries(value=f'{elements_topic(n)}.data[{index}]', enabled=True,
                                label=f'{n} {label}' + (f' [{unit}]' if unit else ''),
                                color=_COLORS[k % len(_COLORS)],
                                timestamp_method='receiveTime')
                  for k, n in enumerate(names)]
        plots.append(fl.SplitItem(content=fl.PlotPanel(
            title=f'{label}' + (f' [{unit}]' if unit else '') + ' per spacecraft',
            config=fl.PlotConfig(paths=series, show_legend=True))))
    diag = fl.SplitItem(content=fl.DiagnosticsSummaryPanel(
        title='Diagnostics', config=fl.DiagnosticsSummaryConfig(
            topic_to_render=DIAGNOSTICS_TOPIC, sort_by_level=True)))
    return fl.Layout(content=fl.SplitContainer(direction='row', items=[
        fl.SplitItem(proportion=3, content=three_d),
        fl.SplitItem(proportion=2, content=fl.SplitContainer(
            direction='column', items=[*plots, diag]))]))


def layout_json() -> str:
    """The layout file's text (indented JSON, one trailing newline)."""
    import json
    return json.dumps(json.loads(build_layout().to_json()), indent=2) + '\n'


def main(argv: list[str] | None = None) -> int:
    """Write the layout to ``config/foxglove_layout.json`` (or the path given)."""
    path = Path((argv or sys.argv[1:] or [str(LAYOUT_PATH)])[0])
    path.write_text(layout_json())
    print(path)
    return 0


if __name__ == '__main__':
    sys.exit(main())
