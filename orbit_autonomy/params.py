"""Parameter tables of the recording, replay and live-view nodes (pure, no rclpy).

Like ``orbit_sim.parameters``: each node declares from its table, and
``parameter_tables`` renders every node's table for the parameter reference page
(docs/reference/parameters.md, written by ``python -m orbit_autonomy.docgen``; a test
checks that the page holds exactly this text).
"""
from __future__ import annotations

from orbit_autonomy.markdown import markdown_escape
from orbit_sim.parameters import (SIM_CRAFT_PARAMS, SIM_PARAMS, SIM_SENSOR_PARAMS,
                                  MARKERS_PARAMS, ParamSpec, markdown_table)

__all__ = ['RECORDER_PARAMS', 'REPLAY_PARAMS', 'BRIDGE_PARAMS', 'parameter_tables', 'main']

_RO = dict(read_only=True)
_FLEET = ['sat1', 'sat2', 'sat3', 'sat4']

RECORDER_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec('output', '', "the .mcap file to write ('' = recording_<date>_<time>.mcap); its "
              'folder must exist', doc_default="'' (recording_<stamp>.mcap)", **_RO),
    ParamSpec('spacecraft', _FLEET, 'spacecraft whose topics the default list names', **_RO),
    ParamSpec('topics', [''], "topics to record ([''] = /clock, /diagnostics, /mission, "
              '/orbits and each spacecraft\'s state, elements, plan, dv_command)', **_RO),
    ParamSpec('all_topics', False, 'record every topic in the graph instead', **_RO),
    ParamSpec('compression', 'zstd', 'chunk compression', choices=('zstd', 'lz4', 'none'),
              **_RO),
    ParamSpec('chunk_size', 256 * 1024, 'MCAP chunk size', 'bytes', (1024, 2**31 - 1),
              integer_range=True, **_RO),
    ParamSpec('flush_interval_s', 1.0, 'wall seconds between flushes of the open chunk (what a '
              'kill can lose)', 's', (0.01, 3600.0), **_RO),
    ParamSpec('drain_max', 1000, 'messages taken per callback from a subscription queue', '',
              (1, 10**7), integer_range=True, **_RO),
    ParamSpec('max_waiting_for_clock', 100000, 'messages held until the first /clock', '',
              (0, 10**9), integer_range=True, **_RO),
    ParamSpec('discovery_period_s', 0.5, 'wall seconds between graph scans for new topics', 's',
              (0.01, 3600.0), **_RO),
)

REPLAY_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec('file', '', 'the .mcap recording to play (required)', **_RO),
    ParamSpec('rate', 1.0, 'playback speed, × the recorded timing', '×', (1e-6, 1e6), **_RO),
    ParamSpec('start_offset_s', 0.0, 'log time skipped from the earliest message', 's',
              (0.0, 1e12), **_RO),
    ParamSpec('topics', [''], "topics to play ([''] = all)", **_RO),
    ParamSpec('loop', False, 'play again from the start until stopped', **_RO),
    ParamSpec('publish_clock', True, 'publish /clock from the log times (the recorded /clock '
              'is then not replayed)', **_RO),
    ParamSpec('clock_period_s', 0.05, 'wall seconds between /clock messages between '
              'recorded ones', 's', (0.001, 60.0), **_RO),
)

BRIDGE_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec('host', '127.0.0.1', 'address the Foxglove WebSocket server binds (another '
              'address exposes the mission to that network)', **_RO),
    ParamSpec('port', 8765, 'TCP port of the server (0 = any free port)', '', (0, 65535),
              integer_range=True, **_RO),
    ParamSpec('spacecraft', _FLEET, 'spacecraft whose topics the default list names', **_RO),
    ParamSpec('topics', [''], "topics to serve ([''] = what the recorder records by default)",
              **_RO),
    ParamSpec('all_topics', False, 'serve every topic in the graph instead', **_RO),
    ParamSpec('discovery_period_s', 0.5, 'wall seconds between graph scans for new topics', 's',
              (0.01, 3600.0), **_RO),
)


def _planner_params():
    from orbit_planner.node.params import PLANNER_PARAMS       # the layer above orbit_sim
    return PLANNER_PARAMS


def _nav_params():
    from orbit_nav.params import NAV_PARAMS                   # the navigation node's
    return NAV_PARAMS


def parameter_tables() -> str:
    """Every node's parameter table under a ``##`` heading, as the reference page holds it."""
    parts = []
    for title, specs in (('orbit_sim', SIM_PARAMS), ('orbit_sim, per spacecraft',
                                                     SIM_CRAFT_PARAMS),
                         ('orbit_sim, per spacecraft: true engine and GNSS receiver',
                          SIM_SENSOR_PARAMS),
                         ('orbit_planner', _planner_params()), ('orbit_nav', _nav_params()), ('orbit_markers', MARKERS_PARAMS),
                         ('orbit_recorder', RECORDER_PARAMS), ('orbit_replay', REPLAY_PARAMS),
                         ('orbit_foxglove_bridge', BRIDGE_PARAMS)):
        table = '\n'.join(markdown_escape(line, '*<>')
                          for line in markdown_table(specs).splitlines())
        parts.append(f'## {title}\n\n{table}\n')
    return '\n'.join(parts)


def main() -> None:
    """Print the tables (``python -m orbit_autonomy.params``); ``docgen`` writes them."""
    print(parameter_tables(), end='')


if __name__ == '__main__':
    main()
