"""``orbit_autonomy nav-peer FILE``: the project's filter and filterpy's on the same data:
one spacecraft's recorded GNSS fixes and commanded burns (``/<sc>/gnss/*``,
``/<sc>/dv_command``, its engine and epoch from ``/mission``), filtered by both
(``orbit_autonomy.nav_compare``) and scored against the recorded truth (``/<sc>/state``).
filterpy is in the ``peers`` extra."""
from __future__ import annotations

from pathlib import Path

from orbit_autonomy.nav_compare import format_compare, run_filterpy, run_orbit_nav
from orbit_sim.earth import gmst_rad, parse_epoch
from orbit_sim.mission import slot_index_at

__all__ = ['recorded_inputs', 'compare', 'main_nav_peer']


def recorded_inputs(path, name: str) -> dict:
    """One spacecraft's fixes, commands (slot → ECI km/s), truth and mission from a
    recording; ValueError, one sentence, when it has none of its fixes."""
    from rclpy.serialization import deserialize_message

    from orbit_autonomy.recording import msgdefs
    from orbit_autonomy.recording.mcap_io import ScanResult, iter_messages
    from orbit_sim.ros import conversions as conv
    from orbit_sim.ros.interface import msg_to_mission
    wanted = {f'/{name}/gnss/fix', f'/{name}/gnss/velocity', f'/{name}/dv_command',
              f'/{name}/state', '/mission'}
    fixes, vels, commands, truth, mission = {}, {}, {}, {}, None
    classes = {}
    for ch, msg in iter_messages(path, ScanResult(Path(path), Path(path).stat().st_size)):
        if ch.topic not in wanted:
            continue
        cls = classes.get(ch.type_name) or classes.setdefault(
            ch.type_name, msgdefs.message_class(ch.type_name))
        m = deserialize_message(msg.data, cls)
        kind = ch.topic.rsplit('/', 1)[-1]
        if ch.topic == '/mission':
            mission = msg_to_mission(m)
        elif kind == 'fix' and m.status.status >= 0:
            fixes[conv.time_s(m.header.stamp)] = m
        elif kind == 'velocity':
            vels[conv.time_s(m.header.stamp)] = m
        elif kind == 'dv_command':
            dv, t, _ = conv.command_to_dv(m)
            commands[t] = dv                      # the last one for a slot is flown
        elif kind == 'state':
            r, v, t = conv.odometry_to_state(m)
            truth[t] = (r, v)
    pairs = sorted(t for t in fixes if t in vels)
    if not pairs or mission is None:
        raise ValueError(f'{path} holds no GNSS fixes of {name} (or no /mission): record a '
                         'mission flown with --navigation gnss')
    engine = {e[0]: e[1:] for e in mission.engines}[name]
    return {'fixes': [conv.msgs_to_fix(fixes[t], vels[t]) for t in pairs],
            'commands': {slot_index_at(t, mission.start_time_s, mission.slot_s): dv
                         for t, dv in commands.items()},
            'truth': truth, 'mission': mission, 'engine': engine,
            'steering': dict(mission.steerings).get(name, 'inertial'),
            'theta0_rad': gmst_rad(parse_epoch(mission.epoch_utc))}


def compare(path, name: str, *, model: str, magnitude_sigma: float = 0.0,
            pointing_sigma_deg: float = 0.0) -> dict:
    """Both filters on spacecraft ``name`` of the recording: their summaries and times."""
    inputs = recorded_inputs(path, name)
    kw = dict(model=model, magnitude_sigma=magnitude_sigma,
              pointing_sigma_deg=pointing_sigma_deg)
    ours, ours_s = run_orbit_nav(inputs, **kw)
    peer, peer_s = run_filterpy(inputs, **kw)
    return {'spacecraft': name, 'fixes': len(inputs['fixes']),
            'orbit_nav': {**ours._asdict(), 'wall_s_per_fix': ours_s},
            'filterpy': {**peer._asdict(), 'wall_s_per_fix': peer_s}}


def main_nav_peer(args) -> int:
    """``orbit_autonomy nav-peer``: the table (or ``--json``); one sentence and exit 2 for a
    file that is not a recording of GNSS navigation, or without filterpy."""
    import json
    import sys
    import importlib.util
    if importlib.util.find_spec('filterpy') is None:
        raise ValueError('filterpy is not installed: pip install filterpy==2.0.0 (the '
                         "project's peers extra)")
    from orbit_autonomy.recording.mcap_io import NotMcapError
    try:
        names = args.spacecraft or list(recorded_inputs_names(args.mcap))
        rows = [compare(args.mcap, n, model=args.dynamics,
                        magnitude_sigma=args.exec_error_magnitude,
                        pointing_sigma_deg=args.exec_error_pointing_deg) for n in names]
    except (NotMcapError, FileNotFoundError) as exc:
        raise ValueError(str(exc)) from None
    if args.json:
        json.dump(rows, sys.stdout)
        print()
    else:
        print(format_compare(rows))
    return 0


def recorded_inputs_names(path) -> tuple[str, ...]:
    """The spacecraft a recording's /mission names."""
    from rclpy.serialization import deserialize_message

    from orbit_autonomy.recording import msgdefs
    from orbit_autonomy.recording.mcap_io import ScanResult, iter_messages
    from orbit_sim.ros.interface import msg_to_mission
    for ch, msg in iter_messages(path, ScanResult(Path(path), Path(path).stat().st_size)):
        if ch.topic == '/mission':
            return msg_to_mission(deserialize_message(
                msg.data, msgdefs.message_class(ch.type_name))).spacecraft
    raise ValueError(f'{path} holds no /mission')
