"""``orbit_autonomy demo``: the four-spacecraft mission in one process, recorded and plotted.

The simulator, one planner per spacecraft, the markers node and the MCAP
recorder (and with ``--foxglove`` the Foxglove bridge) are the same node
classes users run separately, composed on one in-process executor (a
private context; discovery on loopback). Sim time runs as fast
as the planners allow (lockstep).
"""
from __future__ import annotations

import json
import math
import sys
import time
from datetime import datetime
from pathlib import Path

import numpy as np
from rclpy.parameter import Parameter

from orbit_autonomy import fleet_mission as fm
from orbit_planner.profiles import describe
from orbit_sim.ros.interface import FLEET_TOPIC
from orbit_sim.goals import PRESETS, dv_reference_kms, fitness, goal_from_name

_DEG = 180.0 / math.pi


def _fresh_run_dir(parent: Path) -> Path:
    base = parent / datetime.now().strftime('run_%Y%m%d_%H%M%S')
    path, k = base, 1
    while path.exists():
        path = Path(f'{base}_{k}')
        k += 1
    path.mkdir(parents=True)
    return path


def _el_dict(el) -> dict:
    return {'a_km': float(el.a_km), 'e': float(el.e), 'i_deg': float(el.i_rad) * _DEG,
            'raan_deg': float(el.raan_rad) * _DEG}


def run_demo(*, goal: str = 'polar_circular', j2: bool = False, exec_error: bool = False,
             replan: bool = True, seed: int = 0, out: str | Path = 'runs',
             generations: int | None = None, pop_size: int | None = None,
             planner: dict | None = None, plots: bool = True, progress=None,
             timeout_s: float = 600.0, foxglove_port: int | None = None,
             foxglove_host: str = '127.0.0.1', on_foxglove=None,
             constellation=None) -> dict:
    """Fly the mission; return the result table as a dict (see ``--json``).

    ``planner``: planner node parameters for the plan encoding and objective
    (``profile``, ``frame``, ``dv_levels_mps``, ``directions``, ``objective``,
    ``goal_tolerance``); the planner's own defaults (the ``fuel`` profile) otherwise.
    ``constellation``: the design for ``goal='constellation'`` (default: the bundled one).
    ``foxglove_port``: also serve the mission live to Foxglove on that port (0 = any
    free one); ``on_foxglove(bridge)`` is called once the server listens.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from orbit_autonomy.ros.recorder_node import RecorderNode, default_topics
    from orbit_planner.ros.planner_node import PlannerNode
    from orbit_sim.ros.markers_node import MarkersNode
    from orbit_sim.ros.sim_node import SimNode

    fleet = goal == 'constellation'        # the fleet negotiates its planes (issue #11)
    if not fleet and goal not in PRESETS:
        raise ValueError(f'unknown goal {goal!r}; expected constellation or one of '
                         f'{", ".join(sorted(PRESETS))}')
    if constellation is not None and not fleet:
        raise ValueError('a constellation design is for --goal constellation only')
    g = None if fleet else goal_from_name(goal)
    if generations is not None and generations < 1:
        raise ValueError('--generations must be at least 1')
    if pop_size is not None and pop_size < 4:
        raise ValueError('--pop-size must be at least 4')
    run_dir = _fresh_run_dir(Path(out))
    mcap_path = run_dir / 'mission.mcap'
    t_wall0 = time.monotonic()
    ctx = Context()
    rclpy.init(context=ctx, args=[])
    nodes = []
    try:
        sim_params = [] if fleet else [Parameter('goal', value=goal)]
        if fleet:
            sim_params += [Parameter(k, value=v) for k, v in fm.sim_parameters().items()]
        sim_params += [Parameter('seed', value=seed),
                      Parameter('autostart', value=False),
                      Parameter('truth_model', value='j2' if j2 else 'two_body')]
        if exec_error:
            sim_params += [Parameter('exec_error_magnitude', value=0.02),
                           Parameter('exec_error_pointing_deg', value=1.0)]
        sim = SimNode(context=ctx, parameter_overrides=sim_params)
        names = sim.sim.names
        initial = {n: sim.sim.elements(n) for n in names}
        initial_state = {n: (sim.sim.craft[n].r_km.copy(), sim.sim.craft[n].v_kms.copy())
                         for n in names}
        ga = [Parameter(k, value=v) for k, v in (planner or {}).items()]
        ga += [Parameter(k, value=v) for k, v in
               (fm.planner_parameters(constellation or fm.BUNDLED_CONSTELLATION) if fleet
                else {'goal': goal}).items()]
        ga += [Parameter('seed', value=seed), Parameter('replan', value=replan)]
        if generations is not None:
            ga.append(Parameter('generations', value=generations))
        if pop_size is not None:
            ga += [Parameter('pop_size', value=pop_size),
                   Parameter('elite', value=max(1, pop_size // 5))]
        planners = [PlannerNode(context=ctx, namespace=f'/{n}', parameter_overrides=ga)
                    for n in names]
        planners_config = planners[0].base_config
        planners_constellation = planners[0].constellation
        wanted = set(default_topics(names)) | ({FLEET_TOPIC} if fleet else set())
        recorder = RecorderNode(context=ctx, parameter_overrides=[
            Parameter('output', value=str(mcap_path)), Parameter('spacecraft', value=names),
            Parameter('topics', value=sorted(wanted)),
            Parameter('use_sim_time', value=True), Parameter('discovery_period_s', value=0.1)])
        markers = MarkersNode(context=ctx, parameter_overrides=[
            Parameter('spacecraft', value=names)])
        nodes = [sim, *planners, markers, recorder]
        if foxglove_port is not None:
            from orbit_autonomy.ros.foxglove_bridge import FoxgloveBridgeNode
            bridge = FoxgloveBridgeNode(context=ctx, parameter_overrides=[
                Parameter('port', value=int(foxglove_port)),
                Parameter('host', value=foxglove_host),
                Parameter('spacecraft', value=names), Parameter('discovery_period_s', value=0.1)])
            nodes.append(bridge)
            if on_foxglove is not None:
                on_foxglove(bridge)
        ex = SingleThreadedExecutor(context=ctx)
        for n in nodes:
            ex.add_node(n)
        t_end = time.monotonic() + 10.0
        while set(recorder.subscribed) != wanted and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.02)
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
                parts = []
                for p in planners:
                    h = p.history[-1] if p.history else None
                    parts.append(f'{p.craft} ' + (f'f={h["fitness"]:.4f} g{h["generations"]}'
                                                  if h else 'planning…'))
                progress(f'slot {min(sim.sim.next_slot, 30):2d}/{sim.sim.n_slots} | '
                         + ' | '.join(parts) + f' | {now - t_wall0:5.1f} s')
        # Let the last messages reach the recorder: spin until nothing new arrives.
        count, quiet_since, t_stop = -1, time.monotonic(), time.monotonic() + 10.0
        while time.monotonic() - quiet_since < 0.5 and time.monotonic() < t_stop:
            ex.spin_once(timeout_sec=0.01)
            if recorder.writer.message_count != count:
                count, quiet_since = recorder.writer.message_count, time.monotonic()
        wall_s = time.monotonic() - t_wall0
        rows = []
        for n, p in zip(names, planners):
            final = sim.sim.elements(n)
            if fleet:
                ag = p.fleet.agreement
                plane = ag.plane_of(n) if ag is not None else fm.UNASSIGNED
                g = p.goal
            bound = dv_reference_kms(g, *initial_state[n])
            extra = fm.spacecraft_row(p.constellation, n, plane, final,
                                      dv_used_kms=sim.sim.craft[n].dv_total_kms,
                                      dv_ref_kms=bound) if fleet else {}
            rows.append({
                'name': n,
                'fitness': float(fitness(g, final)),
                'dv_used_kms': sim.sim.craft[n].dv_total_kms,
                'dv_bound_kms': bound,
                'dv_ratio': sim.sim.craft[n].dv_total_kms / bound if bound > 0 else math.nan,
                'plan_wall_s': float(sum(h['wall_s'] for h in p.history)),
                'plans': len(p.history),
                'initial': _el_dict(initial[n]),
                'final': _el_dict(final),
                'rejected_commands': sim.sim.craft[n].rejected,
                'missed_slots': sim.sim.craft[n].missed_slots,
                'propellant_used_kg': sim.sim.craft[n].propellant_used_kg,
                'propellant_left_kg': sim.sim.craft[n].propellant_left_kg,
                'refused_burns': sim.sim.craft[n].refused_burns,
                'lost': sim.sim.craft[n].lost,
                'lost_time_s': (sim.sim.craft[n].lost_time_s if sim.sim.craft[n].lost
                                else None),
            })
            rows[-1].update(extra)
        negotiation = fm.negotiation_of(planners) if fleet else None
        recorder.destroy_node()
        nodes.remove(recorder)
        ex.shutdown(timeout_sec=1.0)
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)
    figures = []
    if plots:
        from orbit_autonomy.ros.plots import make_figures
        figures = [str(p) for p in make_figures(mcap_path, run_dir)]
        if fleet:
            from orbit_autonomy.ros.fleet_plots import constellation_figure
            figures.append(str(constellation_figure(
                mcap_path, run_dir, planners_constellation,
                {r['name']: r['assigned_plane'] for r in rows})))
    extra = {'negotiation': negotiation,
             'constellation': planners_constellation.describe()} if fleet else {}
    return {**extra, 'spacecraft': rows, 'mcap': str(mcap_path), 'figures': figures,
            'run_dir': str(run_dir), 'wall_s': wall_s,
            'settings': {'goal': goal, 'j2': j2, 'exec_error': exec_error, 'replan': replan,
                         'seed': seed, 'planner': describe(planners_config),
                         'planner_parameters': dict(planner or {})}}


def format_result(res: dict) -> str:
    if res.get('negotiation') is not None:
        return fm.format_constellation(res)
    lines = [f'{"":5s} {"initial a [km]":>14s} {"e":>6s} {"i [deg]":>8s} {"RAAN":>7s} | '
             f'{"final a [km]":>12s} {"e":>7s} {"i [deg]":>8s} {"RAAN":>7s} | {"fitness":>8s} '
             f'{"dv used":>7s} {"dv ref":>6s} {"ratio":>5s} {"plan s":>6s} | {"prop kg":>7s} '
             f'{"left kg":>7s}']
    for r in res['spacecraft']:
        i, f = r['initial'], r['final']
        lines.append(f'{r["name"]:5s} {i["a_km"]:14.1f} {i["e"]:6.3f} {i["i_deg"]:8.2f} '
                     f'{i["raan_deg"]:7.2f} | {f["a_km"]:12.1f} {f["e"]:7.4f} {f["i_deg"]:8.2f} '
                     f'{f["raan_deg"]:7.2f} | {r["fitness"]:8.4f} {r["dv_used_kms"]:7.2f} '
                     f'{r["dv_bound_kms"]:6.2f} {r["dv_ratio"]:5.2f} {r["plan_wall_s"]:6.2f} | '
                     f'{r["propellant_used_kg"]:7.1f} {r["propellant_left_kg"]:7.1f}'
                     + (f' LOST at t = {r["lost_time_s"]:.0f} s' if r['lost'] else '')
                     + (f' ({r["refused_burns"]} burns refused)' if r['refused_burns'] else ''))
    worst = max(r['fitness'] for r in res['spacecraft'])
    ratio = max(r['dv_ratio'] for r in res['spacecraft'])
    lines.append(f'goal {res["settings"]["goal"]}: worst true final fitness {worst:.4f} '
                 f'({"all below" if worst < 0.1 else "NOT all below"} the paper\'s 0.1); '
                 f'worst dv/dv_ref {ratio:.2f}; dv in km/s; whole run {res["wall_s"]:.1f} s')
    lines.append(f'planner: {res["settings"]["planner"]}')
    lost = [r['name'] for r in res['spacecraft'] if r['lost']]
    if lost:
        lines.append(f'lost (reached the minimum altitude): {", ".join(lost)}')
    lines.append(f'recording: {res["mcap"]}')
    for fpath in res['figures']:
        lines.append(f'figure:    {fpath}')
    return '\n'.join(lines)


def planner_parameters(args) -> dict:
    """Planner node parameters from the shared --profile/--frame/... options, checked first
    (one sentence for a bad value, before any node starts)."""
    from orbit_autonomy.reproduce import config_from_args
    config_from_args(args, 'fuel')
    out = {'profile': args.profile or 'fuel'}
    if args.frame:
        out['frame'] = args.frame
    if args.dv_levels is not None:
        from orbit_planner.profiles import parse_levels_mps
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


def main_demo(args) -> int:
    from orbit_sim.ros.node_main import GIL_SWITCH_INTERVAL_S
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)

    def progress(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    from orbit_autonomy.campaign import constellation_from_args
    res = run_demo(goal=args.goal, j2=args.j2, exec_error=args.exec_error,
                   constellation=constellation_from_args(args),
                   replan=not args.no_replan, seed=args.seed, out=args.out,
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
