"""Parameter tables and the reference page's copy, the Foxglove layout, the marker geometry."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from orbit_autonomy.docgen import generated_block
from orbit_autonomy.params import parameter_tables
from orbit_sim.dynamics import elements_from_state, propagate_kepler
from orbit_sim.markers import burn_arrows_km, fleet_markers, orbit_points_km, predicted_path_km
from orbit_sim.parameters import SIM_PARAMS, ParamSpec, check
from orbit_sim.scenario import DEFAULT_SPACECRAFT

ROOT = Path(__file__).resolve().parent.parent


def test_parameter_reference_page_holds_the_tables_the_nodes_declare():
    text = (ROOT / 'docs' / 'reference' / 'parameters.md').read_text()
    block = generated_block(text)
    assert block is not None, 'docs/reference/parameters.md lacks its generated block'
    assert block == parameter_tables(), \
        'parameter page differs from the code: run python -m orbit_autonomy.docgen'
    for node in ('orbit_sim', 'orbit_planner', 'orbit_markers', 'orbit_recorder', 'orbit_replay',
                 'orbit_foxglove_bridge'):
        assert f'\n## {node}\n' in '\n' + block


def test_check_ranges_sentinels_and_choices():
    s = ParamSpec('x_km', math.nan, 'x', 'km', (1.0, 2.0), unset=math.nan)
    assert check(s, math.nan) is None and check(s, 1.0) is None and check(s, 2.0) is None
    assert check(s, 2.5) == 'x_km = 2.5 is out of range: 1 to 2, or NaN = not set km'
    assert check(s, math.inf) == 'x_km must be a finite number, not inf'
    n = ParamSpec('n', 0, 'n', '', (4, 10), integer_range=True, unset=0)
    assert check(n, 0) is None and check(n, 3) and check(n, 11) and check(n, 4) is None
    c = ParamSpec('mode', '', 'm', choices=('a', 'b'), unset='')
    assert check(c, '') is None and check(c, 'a') is None
    assert check(c, 'z') == "mode must be one of a, b, not 'z'"
    # Every simulator default passes its own check (the table is consistent with itself).
    assert all(check(p, p.default) is None for p in SIM_PARAMS)


def test_the_shipped_foxglove_layout_is_built_from_the_fleet_and_holds_it_in_view():
    from orbit_autonomy.layout import LAYOUT_PATH, fleet_radius_m, layout_json
    assert LAYOUT_PATH.read_text() == layout_json(), 'run python -m orbit_autonomy.layout'
    doc = json.loads(LAYOUT_PATH.read_text())
    panels = []

    def walk(node):
        if node.get('type') == 'panel':
            panels.append(node)
        for item in node.get('items', []):
            walk(item['content'])
    walk(doc['content'])
    by_type = {}
    for p in panels:
        by_type.setdefault(p['panelType'], []).append(p)
    (three,) = by_type['ThreeDee']
    cam = three['config']['cameraState']
    assert three['config']['topics']['/orbits']['visible'] and three['config']['followTf'] == 'eci'
    # The largest bundled apoapsis (sat4: 24150 km) fits the vertical field of view, and
    # the far plane lies beyond the far side of the fleet.
    radius = fleet_radius_m()
    assert radius == pytest.approx(24150e3)
    assert cam['distance'] * math.sin(math.radians(cam['fovy'] / 2)) > 1.2 * radius
    assert cam['far'] > cam['distance'] + radius and cam['near'] < cam['distance'] - radius
    values = {s['value'] for p in by_type['Plot'] for s in p['config']['paths']}
    assert values == {f'/sat{k}/elements.data[{i}]' for k in range(1, 5) for i in (1, 2, 3)}
    assert by_type['DiagnosticsSummary'][0]['config']['topicToRender'] == '/diagnostics'


# --------------------------------------------------------------------------- markers core

def test_orbit_line_strip_lies_on_the_osculating_ellipse_and_closes():
    s = DEFAULT_SPACECRAFT[3]
    r, v = s.state_km()
    pts = orbit_points_km(r, v, 90)
    assert pts.shape == (91, 3) and np.array_equal(pts[0], pts[-1])
    el = elements_from_state(r, v)
    radii = np.linalg.norm(pts, axis=1)
    assert radii.min() == pytest.approx(s.a_km * (1 - s.e), rel=1e-9)
    assert radii.max() == pytest.approx(s.a_km * (1 + s.e), rel=1e-9)
    # All in the orbit plane: normal to the angular momentum.
    h = np.cross(r, v)
    assert np.max(np.abs(pts @ h / np.linalg.norm(h))) < 1e-6 * s.a_km
    assert el.e == pytest.approx(s.e)


def test_predicted_path_applies_the_plan_burns_at_their_slots():
    r, v = DEFAULT_SPACECRAFT[0].state_km()
    times = np.array([1200.0, 2400.0, 3600.0])
    dv = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.0, 0.0]])
    path = predicted_path_km(r, v, 600.0, times, dv, points_per_slot=4)
    # 600 s to slot 1 (4 points), 3 slots of 4 points each, plus the start.
    assert path.shape == (1 + 4 + 3 * 4, 3) and np.array_equal(path[0], r)
    r1, v1 = propagate_kepler(r, v, 600.0)
    r2, v2 = propagate_kepler(r1, v1, 1200.0)
    r3, _ = propagate_kepler(r2, v2 + dv[1], 1200.0)
    np.testing.assert_allclose(path[4], r1, atol=1e-6)
    np.testing.assert_allclose(path[8], r2, atol=1e-6)
    np.testing.assert_allclose(path[12], r3, atol=1e-6)   # after the burn at slot 2
    # A burn before the state's time is flown already: skipped. A state at a slot time is
    # the one before that slot's burn (as the simulator publishes it).
    late = predicted_path_km(r2, v2, 2400.0, times, np.vstack([[5.0, 0, 0], dv[1:]]),
                             points_per_slot=4)
    np.testing.assert_allclose(late[4], r3, atol=1e-6)


def test_fleet_markers_have_stable_ids_and_delete_idle_burns():
    r, v = DEFAULT_SPACECRAFT[0].state_km()
    dv = np.zeros((3, 3))
    dv[1] = [0.0, 0.05, 0.0]
    pos = np.array([r, r, r])
    assert [a is None for a in burn_arrows_km(pos, dv)] == [True, False, True]
    geoms = fleet_markers({'sat1': (r, v, 0.0)},
                          {'sat1': (2, np.array([2400.0, 3600.0, 4800.0]), dv, pos)}, n_slots=6)
    keys = [(g.ns, g.id, g.kind) for g in geoms]
    assert keys[:3] == [('earth', 0, 'sphere'), ('sat1/orbit', 0, 'line_strip'),
                        ('sat1/path', 0, 'line_strip')]
    burns = [(i, kind) for ns, i, kind in keys if ns == 'sat1/burns']
    assert burns == [(0, 'delete'), (1, 'delete'), (2, 'delete'), (3, 'arrow'), (4, 'delete'),
                     (5, 'delete')]
    arrow = next(g for g in geoms if g.kind == 'arrow')
    np.testing.assert_allclose(arrow.points_km[1] - arrow.points_km[0], [0, 200.0, 0])
    assert all(np.all(np.isfinite(g.points_km)) for g in geoms)
    assert geoms[0].scale_km[0] == pytest.approx(2 * 6378.137)
