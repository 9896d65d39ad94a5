"""``orbit_autonomy demo``: the four-spacecraft mission in one process, recorded and plotted.

The simulator, one planner per spacecraft, the markers node and the MCAP
recorder (and with ``--foxglove`` the Foxglove bridge) are the same node
classes users run separately, composed on one in-process executor (a
private context; discovery on loopback). Sim time runs as fast
as the planners allow (lockstep).
"""
from __future__ import annotations

import json
import sys
import time
from copy import copy
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
from rclpy.parameter import Parameter

from orbit_autonomy import fleet_mission as fm
from orbit_autonomy.ros.demo_parameters import (check_flown_mission, craft_planner_parameters,
                                                engine_parameters, exec_error_parameters,
                                                flown_mission, navigation_parameters,
                                                planner_node_parameters,
                                                sim_node_parameters, with_thrust)
from orbit_autonomy.demo_table import format_result, spacecraft_row
from orbit_autonomy.ros.nav_report import add_navigation, navigation_figure
from orbit_autonomy.ros.demo_timeline import (add_phases, check_timeline, demo_timeline_figure,
                                              timeline_parameters, timeline_settings)
from orbit_planner.search.profiles import describe
from orbit_planner.refine.solve import one_blas_thread_for_process
from orbit_sim.ros.interface import FLEET_TOPIC
from orbit_sim.goals import PRESETS, goal_from_name
from orbit_sim.parameters import SIM_PARAMS



def _fresh_run_dir(parent: Path) -> Path:
    base = parent / datetime.now().strftime('run_%Y%m%d_%H%M%S')
    path, k = base, 1
    while path.exists():
        path = Path(f'{base}_{k}')
        k += 1
    path.mkdir(parents=True)
    return path


@dataclass
class _Mission:
    """The nodes of one demo mission and what was known of the spacecraft at the start."""

    sim: Any
    planners: list
    recorder: Any
    nodes: list
    wanted: set
    initial: dict = field(default_factory=dict)        # name -> initial elements
    initial_state: dict = field(default_factory=dict)  # name -> (r_km, v_kms) at the start
    sim_settings: dict = field(default_factory=dict)   # the simulator's parameters as set
    navs: list = field(default_factory=list)           # the orbit_nav nodes (gnss)

    @property
    def names(self) -> list[str]:
        return self.sim.sim.names


def run_demo(*, goal: str = 'polar_circular', j2: bool = False, exec_error: bool = False,
             replan: bool = True, seed: int = 0, out: str | Path = 'runs',
             generations: int | None = None, pop_size: int | None = None,
             planner: dict | None = None, plots: bool = True, progress=None,
             timeout_s: float = 600.0, foxglove_port: int | None = None,
             foxglove_host: str = '127.0.0.1', on_foxglove=None,
             constellation=None, thrust_n: float | None = None,
             spacecraft: tuple | None = None, mission: dict | None = None,
             timeline: str | dict | None = None, navigation: str = 'gnss',
             thrust_scale: float | None = None) -> dict:
    """Fly the mission; return the result table as a dict (see ``--json``).

    ``planner``: planner node parameters for the plan encoding and objective
    (``profile``, ``frame``, ``dv_levels_mps``, ``directions``, ``objective``,
    ``goal_tolerance``); the planner's own defaults (the ``fuel`` profile) otherwise.
    ``constellation``: the design for ``goal='constellation'`` (default: the bundled one).
    ``foxglove_port``: also serve the mission live to Foxglove on that port (0 = any
    free one); ``on_foxglove(bridge)`` is called once the server listens.
    ``thrust_n``: every spacecraft's engine thrust (N; inf = impulses; None = bundled).
    ``spacecraft``: the ``Spacecraft`` to fly (elements, tank and engine; None = the bundled
    four, or the constellation fleet), each planner given its own tank and engine.
    ``mission``: simulator settings over the bundled ones, any orbit_sim parameter but
    ``spacecraft`` (as ``--scenario`` gives them, ``campaign.args.sim_settings``; its
    ``seed`` seeds the simulator, ``seed`` the planners); ``j2`` and ``exec_error`` win over
    it, and its execution errors go to every planner too. ``autostart`` false, or a
    ``goal`` other than the one the simulator scores (``goal``, or the timeline's last):
    ValueError, one sentence, before any node starts.
    ``timeline``: every planner's phases ``'goal@slot, ...'`` or ``{name: spec}``
    (``orbit_autonomy.ros.demo_timeline``): rows get ``phases``, a figure is drawn.
    ``navigation``: ``gnss`` (an ``orbit_nav`` node per spacecraft filters its GNSS fixes
    and the planner flies on its estimate; rows get the navigation columns, a figure of its
    errors is drawn) or ``truth`` (the planners read the simulator's state; no GNSS).
    ``thrust_scale``: every engine's true thrust over its datasheet's (None: 1).
    """
    fleet = _check_arguments(goal, constellation, generations, pop_size, navigation)
    mission = flown_mission(mission, j2=j2, exec_error=exec_error)
    tls = check_timeline(timeline, fleet, mission.get('n_slots', 30), spacecraft)
    goal = next(iter(tls.values())).phases[-1].goal.name if tls else goal   # the sim's
    check_flown_mission(mission, goal, fleet, navigation)
    if spacecraft is not None and thrust_n is not None:
        spacecraft = with_thrust(spacecraft, thrust_n)
    run_dir = _fresh_run_dir(Path(out))
    mcap_path = run_dir / 'mission.mcap'
    t_wall0 = time.monotonic()
    # The planners refine in threads at once: BLAS on one thread for all of them, so a
    # plan does not depend on which other planner is solving (refine_solve).
    one_blas_thread_for_process()
    m, rows, negotiation, wall_s = _fly_demo(
        dict(goal=goal, fleet=fleet, mission=mission, seed=seed, planner=planner,
             constellation=constellation, replan=replan, generations=generations,
             pop_size=pop_size, mcap_path=mcap_path,
             thrust_n=None if spacecraft is not None else thrust_n,
             spacecraft=spacecraft, timelines=tls, navigation=navigation,
             thrust_scale=thrust_scale),
        None if foxglove_port is None else (foxglove_port, foxglove_host, on_foxglove),
        timeout_s=timeout_s, progress=progress, t_wall0=t_wall0)
    settings = _settings(m, goal, tls, replan=replan, seed=seed, planner=planner)
    settings['navigation'] = navigation
    if m.navs:
        add_navigation(rows, m, mcap_path)          # orbit_autonomy.ros.nav_report
    return _result(m, rows, negotiation, wall_s, settings, run_dir=run_dir,
                   mcap_path=mcap_path, plots=plots, fleet=fleet, tls=tls)


def _fly_demo(node_options: dict, foxglove: tuple | None, *, timeout_s: float, progress,
              t_wall0: float) -> tuple[_Mission, list[dict], dict | None, float]:
    """Build the nodes (``_make_nodes(**node_options)``; ``foxglove``: the bridge's port,
    host and callback) in a private context, fly the mission, tabulate it, close the
    recording and destroy the nodes: (the mission, its rows, the fleet's negotiation or
    None, the wall seconds from ``t_wall0`` to the mission's end)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    fleet, tls = node_options['fleet'], node_options['timelines']
    g = None if fleet else goal_from_name(node_options['goal'])
    ctx = Context()
    rclpy.init(context=ctx, args=[])
    nodes = []
    try:
        m = _make_nodes(ctx, nodes, **node_options)
        if foxglove is not None:
            _add_foxglove_bridge(ctx, m, *foxglove)
        ex = SingleThreadedExecutor(context=ctx)
        for n in nodes:
            ex.add_node(n)
        _fly(ex, m, timeout_s=timeout_s, progress=progress, t_wall0=t_wall0)
        wall_s = time.monotonic() - t_wall0
        rows = [spacecraft_row(m, n, p, g, fleet) for n, p in zip(m.names, m.planners)]
        add_phases(rows, m, tls)            # orbit_autonomy.ros.demo_timeline
        negotiation = fm.negotiation_of(m.planners) if fleet else None
        _close_recording(ex, m, nodes)
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return m, rows, negotiation, wall_s


def _close_recording(ex, m: _Mission, nodes: list) -> None:
    """Destroy the recorder first (it closes the MCAP file for the figures), then stop the
    executor; the other nodes are the caller's to destroy."""
    m.recorder.destroy_node()
    nodes.remove(m.recorder)
    ex.shutdown(timeout_sec=1.0)


def _settings(m: _Mission, goal: str, tls: dict, *, replan: bool, seed: int,
              planner: dict | None) -> dict:
    """The result's ``settings``: what was flown, as the simulator and the planners had it
    (``sim``: every simulator parameter but the spacecraft and autostart)."""
    sim = m.sim.sim
    return {'goal': goal, **timeline_settings(tls), 'j2': sim.truth_model == 'j2',
            'truth_model': sim.truth_model, 'slot_s': sim.slot_s, 'n_slots': sim.n_slots,
            'exec_error': sim.execution_error.active, 'replan': replan, 'seed': seed,
            'planner': describe(m.planners[0].base_config),
            'planner_parameters': dict(planner or {}), 'sim': dict(m.sim_settings)}


def _result(m: _Mission, rows: list[dict], negotiation: dict | None, wall_s: float,
            settings: dict, *, run_dir: Path, mcap_path: Path, plots: bool, fleet: bool,
            tls: dict) -> dict:
    """The result table (``--json``): the rows, the recording, the figures drawn from it
    (``plots``) and the settings; the constellation and negotiation for the fleet."""
    constellation = m.planners[0].constellation
    figures = _figures(mcap_path, run_dir, rows, constellation, fleet) if plots else []
    if plots and tls:
        figures.append(demo_timeline_figure(mcap_path, run_dir, m, tls))
    if plots and m.navs:
        figures.append(str(navigation_figure(mcap_path, run_dir)))
    extra = {'negotiation': negotiation, 'constellation': constellation.describe()} \
        if fleet else {}
    return {**extra, 'spacecraft': rows, 'mcap': str(mcap_path), 'figures': figures,
            'run_dir': str(run_dir), 'wall_s': wall_s, 'settings': settings}


def _check_arguments(goal: str, constellation, generations: int | None,
                     pop_size: int | None, navigation: str = 'gnss') -> bool:
    """One sentence (ValueError) for a bad argument; True for the fleet (constellation) goal."""
    fleet = goal == 'constellation'        # the fleet negotiates its planes (issue #11)
    if navigation not in ('truth', 'gnss'):
        raise ValueError(f'unknown navigation {navigation!r}; expected truth or gnss')
    if not fleet and goal not in PRESETS:
        raise ValueError(f'unknown goal {goal!r}; expected constellation or one of '
                         f'{", ".join(sorted(PRESETS))}')
    if constellation is not None and not fleet:
        raise ValueError('a constellation design is for --goal constellation only')
    if generations is not None and generations < 1:
        raise ValueError('--generations must be at least 1')
    if pop_size is not None and pop_size < 4:
        raise ValueError('--pop-size must be at least 4')
    return fleet


def _make_nodes(ctx, nodes: list, *, goal: str, fleet: bool, mission: dict,
                seed: int, planner: dict | None, constellation, replan: bool,
                generations: int | None, pop_size: int | None, mcap_path: Path,
                thrust_n: float | None = None, spacecraft: tuple | None = None,
                timelines: dict | None = None, navigation: str = 'gnss',
                thrust_scale: float | None = None) -> _Mission:
    """The simulator, one planner per spacecraft, the markers node and the recorder, in
    ``ctx``; once all are built they are added to ``nodes`` (destroyed by the caller).
    ``mission``: the simulator's settings (``flown_mission``); its execution errors go to
    every planner too."""
    from orbit_autonomy.ros.recorder_node import RecorderNode, default_topics
    from orbit_nav.ros.nav_node import NavNode
    from orbit_planner.ros.planner_node import PlannerNode
    from orbit_sim.ros.markers_node import MarkersNode
    from orbit_sim.ros.sim_node import SimNode

    sim_params = sim_node_parameters(goal, fleet, seed, mission, spacecraft)
    sim_engine, planner_engine = engine_parameters(thrust_n, sim_params)
    sim_nav = navigation_parameters(navigation, thrust_scale, sim_params, mission)
    sim = SimNode(context=ctx, parameter_overrides=sim_params + sim_engine + sim_nav)
    sim_settings = {s.name: sim.get_parameter(s.name).value for s in SIM_PARAMS
                    if s.name not in ('spacecraft', 'autostart')}
    names = sim.sim.names
    initial = {n: sim.sim.elements(n) for n in names}
    initial_state = {n: (sim.sim.craft[n].r_km.copy(), sim.sim.craft[n].v_kms.copy())
                     for n in names}
    ga = planner_node_parameters(goal, fleet, planner=planner, constellation=constellation,
                                 seed=seed, replan=replan, generations=generations,
                                 pop_size=pop_size) + planner_engine
    ga += exec_error_parameters(mission) + [Parameter('navigation', value=navigation)]
    own = craft_planner_parameters(spacecraft)
    planners = [PlannerNode(context=ctx, namespace=f'/{n}',
                            parameter_overrides=ga + own.get(n, [])
                            + timeline_parameters(timelines, n)) for n in names]
    navs = [] if navigation == 'truth' else [
        NavNode(context=ctx, namespace=f'/{n}', parameter_overrides=[
            Parameter('dynamics', value=sim.sim.truth_model),
            *exec_error_parameters(mission)]) for n in names]
    wanted = set(default_topics(names)) | ({FLEET_TOPIC} if fleet else set())
    recorder = RecorderNode(context=ctx, parameter_overrides=[
        Parameter('output', value=str(mcap_path)), Parameter('spacecraft', value=names),
        Parameter('topics', value=sorted(wanted)),
        Parameter('use_sim_time', value=True), Parameter('discovery_period_s', value=0.1)])
    markers = MarkersNode(context=ctx, parameter_overrides=[
        Parameter('spacecraft', value=names)])
    nodes.extend([sim, *navs, *planners, markers, recorder])
    return _Mission(sim, planners, recorder, nodes, wanted, initial, initial_state,
                    sim_settings, navs)


def _add_foxglove_bridge(ctx, m: _Mission, port: int, host: str, on_foxglove) -> None:
    """Serve every recorded topic live to Foxglove; ``on_foxglove(bridge)`` once it listens."""
    from orbit_autonomy.ros.foxglove_bridge import FoxgloveBridgeNode
    bridge = FoxgloveBridgeNode(context=ctx, parameter_overrides=[
        Parameter('port', value=int(port)), Parameter('host', value=host),
        Parameter('spacecraft', value=m.names), Parameter('discovery_period_s', value=0.1)])
    m.nodes.append(bridge)
    if on_foxglove is not None:
        on_foxglove(bridge)


def _fly(ex, m: _Mission, *, timeout_s: float, progress, t_wall0: float) -> None:
    """Start the simulator once the recorder listens, spin until the mission is complete
    (TimeoutError after ``timeout_s``), then until the recorder has the last messages."""
    t_end = time.monotonic() + 10.0
    while set(m.recorder.subscribed) != m.wanted and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.02)
    sim = m.sim
    sim.start()
    last_slot, last_print = -1, 0.0
    deadline = time.monotonic() + timeout_s
    while not sim.finished:
        if time.monotonic() > deadline:
            raise TimeoutError(f'the mission did not finish within {timeout_s:g} s '
                               f'(at slot {sim.sim.next_slot})')
        ex.spin_once(timeout_sec=0.01)
        now = time.monotonic()
        if progress and (sim.sim.next_slot != last_slot or now - last_print > 2.0):
            last_slot, last_print = sim.sim.next_slot, now
            progress(_progress_line(m, now - t_wall0))
    # Let the last messages reach the recorder: spin until nothing new arrives.
    count, quiet_since, t_stop = -1, time.monotonic(), time.monotonic() + 10.0
    while time.monotonic() - quiet_since < 0.5 and time.monotonic() < t_stop:
        ex.spin_once(timeout_sec=0.01)
        if m.recorder.writer.message_count != count:
            count, quiet_since = m.recorder.writer.message_count, time.monotonic()


def _progress_line(m: _Mission, elapsed_s: float) -> str:
    """'slot k/N | sat1 f=… g… | … | t s': the latest plan of each planner."""
    parts = []
    for p in m.planners:
        h = p.history[-1] if p.history else None
        parts.append(f'{p.craft} ' + (f'f={h["fitness"]:.4f} g{h["generations"]}'
                                      if h else 'planning…'))
    return (f'slot {min(m.sim.sim.next_slot, m.sim.sim.n_slots):2d}/{m.sim.sim.n_slots} | '
            + ' | '.join(parts) + f' | {elapsed_s:5.1f} s')


def _figures(mcap_path: Path, run_dir: Path, rows: list[dict], constellation,
             fleet: bool) -> list[str]:
    """The figures drawn from the recording (and the constellation's, for the fleet)."""
    from orbit_autonomy.ros.plots import make_figures
    figures = [str(p) for p in make_figures(mcap_path, run_dir)]
    if fleet:
        from orbit_autonomy.ros.fleet_plots import constellation_figure
        figures.append(str(constellation_figure(
            mcap_path, run_dir, constellation,
            {r['name']: r['assigned_plane'] for r in rows})))
        if constellation.phased:       # slots too: u against RAAN at the final epoch
            from orbit_autonomy.ros.fleet_plots import slots_figure
            figures.append(str(slots_figure(
                mcap_path, run_dir, constellation,
                {r['name']: (r['assigned_plane'], r['assigned_slot']) for r in rows})))
    return figures


def planner_parameters(args) -> dict:
    """Planner node parameters from the shared --profile/--frame/... options, checked first
    (one sentence for a bad value, before any node starts)."""
    from orbit_autonomy.reproduce import config_from_args
    config_from_args(args, 'fuel')
    out = {'profile': args.profile or 'fuel'}
    if args.frame:
        out['frame'] = args.frame
    if args.dv_levels is not None:
        from orbit_planner.search.profiles import parse_levels_mps
        out['dv_levels_mps'] = [x * 1000.0 for x in parse_levels_mps(args.dv_levels)]
    if args.directions:
        out['directions'] = args.directions
    if args.objective:
        out['objective'] = args.objective
    if getattr(args, 'refine', None):
        out['refine'] = args.refine
    if args.tolerance is not None:
        out['goal_tolerance'] = float(args.tolerance)
    return out


def scenario_of(args) -> tuple[tuple | None, dict]:
    """The spacecraft and simulator settings ``--scenario FILE`` gives (every orbit_sim
    setting of its file, ``orbit_autonomy.campaign.args.sim_settings``; one sentence on a
    bad file), with the options given over them: ``--n-slots``, ``--seed`` (the
    simulator's and the planners'), ``--no-j2``; ``--j2`` and ``--exec-error`` win in
    ``run_demo``."""
    spacecraft, mission = None, {}
    if getattr(args, 'scenario', None) is not None:
        from orbit_autonomy.campaign.args import load_mission_file
        spacecraft, mission = load_mission_file(args.scenario)
    if getattr(args, 'n_slots', None) is not None:
        mission['n_slots'] = int(args.n_slots)
    if getattr(args, 'seed', None) is not None:
        mission['seed'] = int(args.seed)
    if getattr(args, 'no_j2', False):
        mission['truth_model'] = 'two_body'
    return spacecraft, mission


def demo_goal(args, mission: dict) -> str:
    """``--goal``, else the scenario file's orbit_sim goal, else polar_circular."""
    return args.goal or mission.get('goal') or 'polar_circular'


def demo_timeout_s(mission: dict) -> float:
    """Wall seconds the demo gives its mission: 600 per 30 slots, and with a real-time
    factor the mission's sim time at that pace on top."""
    n_slots = mission.get('n_slots', 30)
    factor = mission.get('real_time_factor', 0.0)
    paced_s = n_slots * mission.get('slot_s', 1200.0) / factor if factor > 0 else 0.0
    return 600.0 * max(1.0, n_slots / 30) + paced_s


def timelines_of_demo(args, spacecraft) -> dict | str | None:
    """``--timeline SPEC`` for every spacecraft, else a ``--scenario`` file's planner
    sections (``timeline``, per spacecraft or for all), else None."""
    if getattr(args, 'timeline', None):
        return args.timeline
    if getattr(args, 'scenario', None) is None or spacecraft is None:
        return None
    from orbit_autonomy.campaign.args import planner_timelines
    return planner_timelines(args.scenario, [s.name for s in spacecraft]) or None


def main_demo(args) -> int:
    from orbit_sim.ros.node_main import GIL_SWITCH_INTERVAL_S
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)

    def progress(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    from orbit_autonomy.campaign import constellation_from_args
    spacecraft, mission = scenario_of(args)
    args = copy(args)
    args.goal = demo_goal(args, mission)
    res = run_demo(goal=args.goal, j2=args.j2, exec_error=args.exec_error,
                   constellation=constellation_from_args(args),
                   thrust_n=getattr(args, 'thrust_n', None),
                   timeline=timelines_of_demo(args, spacecraft),
                   spacecraft=spacecraft, mission=mission, navigation=args.navigation,
                   thrust_scale=args.thrust_scale,
                   timeout_s=demo_timeout_s(mission),
                   replan=not args.no_replan, seed=mission.get('seed', 0), out=args.out,
                   generations=args.generations, pop_size=args.pop_size,
                   planner=planner_parameters(args), plots=not args.no_plots,
                   progress=progress,
                   foxglove_port=args.foxglove_port if args.foxglove else None,
                   foxglove_host=args.foxglove_host,
                   on_foxglove=lambda b: progress(
                       f'foxglove: open ws://{b.host}:{b.port} in Foxglove (Open connection > '
                       'Foxglove WebSocket), layout config/foxglove_layout.json'))
    if args.json:
        json.dump(res, sys.stdout)
        print()
    else:
        print(format_result(res))
    return 0 if all(np.isfinite(r['fitness']) for r in res['spacecraft']) else 1
