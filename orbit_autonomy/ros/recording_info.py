"""``orbit_autonomy info``: a recording's summary (``recording.mcap_io``) and its burns.

The MCAP summary knows nothing about orbits; the burns are what the simulator reported on
``/diagnostics`` (``orbit_sim.burns``: each spacecraft's last burn, ``burn_slot``,
``burn_start_s``, ``burn_end_s``, ``burn_duration_s``, ``burn_dv_mps``), collected once per
slot, so this module decodes messages (rclpy) and lives with the adapters.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from rclpy.serialization import deserialize_message

from orbit_autonomy.recording import msgdefs
from orbit_autonomy.recording.mcap_io import (NotMcapError, ScanResult, format_info, info_dict,
                                              iter_messages, scan)

__all__ = ['burns_in_recording', 'format_burns', 'main_info']

_SIM_STATUS = 'orbit_sim: '
_FIELDS = ('burn_start_s', 'burn_end_s', 'burn_duration_s', 'burn_dv_mps')


def burns_in_recording(path) -> dict[str, list[dict]]:
    """Per spacecraft, every burn the simulator reported: ``{slot, start_s, end_s,
    duration_s, dv_mps}`` in slot order (sim seconds, m/s delivered). Impulses have none."""
    burns: dict[str, dict[int, dict]] = {}
    cls = None
    res = ScanResult(Path(path), Path(path).stat().st_size)
    for ch, msg in iter_messages(path, res):
        if ch.topic != '/diagnostics':
            continue
        cls = cls or msgdefs.message_class(ch.type_name)
        for st in deserialize_message(msg.data, cls).status:
            if not st.name.startswith(_SIM_STATUS):
                continue
            vals = {kv.key: kv.value for kv in st.values}
            if 'burn_slot' not in vals:
                continue
            slot = int(vals['burn_slot'])
            burns.setdefault(st.hardware_id, {})[slot] = {
                'slot': slot, **{k.removeprefix('burn_'): float(vals[k]) for k in _FIELDS}}
    return {sc: [b[k] for k in sorted(b)] for sc, b in sorted(burns.items())}


def format_burns(burns: dict[str, list[dict]]) -> str:
    """The burns as a table: one line per burn."""
    if not burns:
        return 'burns: none reported (impulses, or no finite burn flown)'
    lines = [f'burns: {"spacecraft":10s} {"slot":>4s} {"start [s]":>10s} {"end [s]":>10s} '
             f'{"duration [s]":>12s} {"dv [m/s]":>9s}']
    for sc, rows in burns.items():
        for b in rows:
            lines.append(f'       {sc:10s} {b["slot"]:4d} {b["start_s"]:10.1f} '
                         f'{b["end_s"]:10.1f} {b["duration_s"]:12.1f} {b["dv_mps"]:9.2f}')
    return '\n'.join(lines)


def main_info(args) -> int:
    """``orbit_autonomy info FILE [--json]``: 0 for a complete file, 1 for a recovered one,
    2 for a file that is not MCAP (one sentence)."""
    try:
        res = scan(args.mcap)
    except (NotMcapError, FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        print(f'orbit_autonomy info: {exc}', file=sys.stderr)
        return 2
    burns = burns_in_recording(args.mcap)
    if args.json:
        json.dump({**info_dict(res), 'burns': burns}, sys.stdout)
        print()
    else:
        print(format_info(res))
        print(format_burns(burns))
    return 0 if res.complete else 1
