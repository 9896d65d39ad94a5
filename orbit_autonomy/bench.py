"""``make bench``: speed figures printed, never asserted. Medians over repeats, one run."""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from orbit_sim.goals import dv_ratio
from orbit_sim import _jit
from orbit_sim import dynamics as dyn
from orbit_sim import propagators as prop


def _median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def bench_propagation(batches=(1, 200, 400, 2000), steps: int = 100, repeats: int = 7) -> list:
    """ns per (impulse + 1200 s Kepler step), per orbit, for each backend and batch size."""
    rows = []
    rng = np.random.default_rng(0)
    for n in batches:
        r, v = dyn.state_from_elements(rng.uniform(7000, 30000, n), rng.uniform(0, 0.5, n),
                                       rng.uniform(0, np.pi, n), 1.0, 2.0,
                                       rng.uniform(0, 6, n))
        r, v = np.atleast_2d(r), np.atleast_2d(v)
        dv = rng.normal(0, 1e-3, (n, 3))
        r3, v3, dv3 = r.T.copy(), v.T.copy(), dv.T.copy()

        def numpy_public():
            rr, vv = r, v
            for _ in range(steps):
                rr, vv = prop.propagate(rr, vv + dv, 1200.0)

        def numpy_soa():
            rr, vv = r3, v3
            for _ in range(steps):
                rr, vv, _, _ = dyn.kepler_step_soa(rr, vv + dv3, 1200.0, dyn.MU_EARTH_KM3_S2)

        cases = [('numpy propagate() (N,3)', numpy_public), ('numpy SoA kernel', numpy_soa)]
        if _jit.AVAILABLE:
            def numba_batch():
                rr, vv = r, v
                for _ in range(steps):
                    rr, vv = _jit.kepler_step_batch(rr, vv + dv, 1200.0, dyn.MU_EARTH_KM3_S2)
            numba_batch()  # compile / load the cache outside the timing
            cases.append(('numba kernel', numba_batch))
        for name, fn in cases:
            t = _median_time(fn, repeats)
            rows.append({'backend': name, 'batch': n, 'ns_per_step': t / steps / n * 1e9})
    return rows


#: (backend, profile, polish rounds[, refine]) of ``bench_ga``; None: the profile's. The fuel
#: profile without its refinement (three evolutions) is the scale of the refined plan's goal
#: (issue #19: at most twice its wall time).
GA_CASES = (('numba', 'paper', 0), ('numba', 'paper', 20), ('numba', 'fuel', None, 'none'),
            ('numba', 'fuel', None),
            ('numpy', 'paper', 0), ('numpy', 'paper', 20))


def bench_ga(repeats: int = 5, *, spacecraft=None, cases=GA_CASES, **overrides) -> list:
    """Wall time of one paper-scale plan (2 × 100, 30 slots, the profile's generations ×
    evolutions: paper 200 × 1, fuel 67 × 3, fuel refined 30 × 1), per profile.

    ``spacecraft`` (default sat2) plans for polar_circular; ``overrides`` go to
    ``ga_config`` (tests use a small budget).
    """
    from orbit_planner.search.evaluator import PlanEvaluator
    from orbit_planner.search.ga import run_ga
    from orbit_sim.goals import PRESETS, dv_reference_kms
    from orbit_planner.search.profiles import ga_config
    from orbit_sim.scenario import DEFAULT_SPACECRAFT

    r0, v0 = (spacecraft or DEFAULT_SPACECRAFT[1]).state_km()
    rows = []
    for backend, profile, polish, *refine in cases:
        if backend == 'numba' and not _jit.AVAILABLE:
            continue
        cfg = ga_config(profile, polish_rounds=polish, refine=(refine or [None])[0],
                        **overrides)
        walls, steps, fits, ratios = [], [], [], []
        for seed in range(repeats if backend == 'numba' else max(1, repeats // 2)):
            ev = PlanEvaluator(r0, v0, PRESETS['polar_circular'], cfg, backend=backend)
            res = run_ga(ev, np.random.default_rng(seed))
            walls.append(res.wall_s)
            steps.append(res.evaluations * cfg.n_slots)
            fits.append(res.fitness)
            ratio = dv_ratio(res.dv_kms,      # the flown (refined) plan
                              dv_reference_kms(ev.goal, r0, v0, cfg.mu,
                                               time_s=cfg.n_slots * cfg.slot_s))
            if ratio is not None:                    # None: already on the goal
                ratios.append(ratio)
        w = float(np.median(walls))
        rows.append({'backend': backend, 'profile': profile, 'polish_rounds': cfg.polish_rounds,
                     'refine': cfg.refine, 'generations': cfg.generations,
                     'restarts': cfg.restarts, 'median_wall_s': w,
                     'steps_per_s': float(np.median(steps)) / w,
                     'median_fitness': float(np.median(fits)),
                     'median_dv_ratio': float(np.median(ratios)) if ratios else None,
                     'runs': len(walls)})
    return rows


def bench_campaign(runs: int = 4, worker_counts=(1, 2), missions: int = 7) -> dict:
    """ROS-free four-spacecraft missions, then campaign throughput on Dask LocalClusters.

    The missions: campaign runs 1..``missions`` (each its own dispersion, the
    demo's settings: fuel profile, replanning when needed, J2 truth, execution
    errors), one after the other in this process with one numba thread (as a
    campaign worker runs them), after run 0 has loaded the compiled kernels.
    Throughput: ``runs`` dispersed missions per worker count, wall time from
    submission to the last row on disk (cluster start-up excluded).
    """
    import tempfile

    from orbit_autonomy.campaign import CampaignConfig, dask_client, run_campaign, run_one
    cfg = CampaignConfig(runs=runs)
    out = time_missions(cfg, missions)
    rates = {}
    for k in worker_counts:
        client, cluster = dask_client(k, None, 1)
        try:
            client.run(run_one, CampaignConfig(runs=1), 0)     # warm every worker
            with tempfile.TemporaryDirectory() as tmp:
                res = run_campaign(cfg, tmp, client=client)
            rates[k] = res['runs_this_session'] / res['wall_s'] * 60.0
        finally:
            client.close()
            cluster.close()
    return {**out, 'runs_per_min': rates, 'runs': runs}


def time_missions(cfg, missions: int) -> dict:
    """Campaign runs 1..``missions`` of ``cfg`` in this process, after run 0 (which loads the
    compiled kernels): the median mission's wall and CPU time and its summed plan wall per
    spacecraft, and every mission's wall time."""
    from orbit_autonomy.campaign import run_one
    if missions < 1:
        raise ValueError(f'missions must be at least 1, not {missions}')
    run_one(cfg, 0)
    walls, cpus, plan_walls = [], [], []
    for i in range(1, missions + 1):
        t0, c0 = time.perf_counter(), time.process_time()
        rows = run_one(cfg, i)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        plan_walls.append([r['plan_wall_s'] for r in rows])
    median = int(np.argsort(walls)[len(walls) // 2])
    return {'mission_s': walls[median], 'mission_cpu_s': cpus[median], 'mission_walls_s': walls,
            'plan_wall_s': plan_walls[median], 'median_mission': median + 1}


def format_campaign_bench(b: dict, cores: int = 64) -> list[str]:
    r1 = b['runs_per_min'].get(1)
    walls = b.get('mission_walls_s', [b['mission_s']])
    lines = [f'  ROS-free 4-spacecraft mission (fuel profile, J2, exec errors, replanning when '
             f'needed, 1 thread): median {b["mission_s"]:.2f} s wall over {len(walls)} missions '
             f'(goal <= 2 s; {min(walls):.2f}-{max(walls):.2f} s), {b["mission_cpu_s"]:.2f} s of '
             'CPU; the median one\'s summed plan wall per spacecraft '
             + ', '.join(f'{w:.2f}' for w in b['plan_wall_s']) + ' s']
    for k, rate in b['runs_per_min'].items():
        lines.append(f'  {k} worker{"s" if k > 1 else " "}: {rate:6.2f} runs/min over {b["runs"]} '
                     f'runs' + (f' (scaling efficiency {rate / (k * r1):.0%})' if r1 and k > 1
                                else ''))
    if r1:
        eff = min(1.0, b['runs_per_min'].get(2, 2 * r1) / (2 * r1))
        lines.append(f'  projected {cores} cores: {cores * r1 * eff:.0f} runs/min = {cores} '
                     f'workers x {r1:.2f} runs/min x {eff:.0%} efficiency (assumes one '
                     'single-threaded worker per core, each as fast as one here, the 2-worker '
                     'efficiency holding, Dask overhead negligible against seconds per run)')
    lines.append(f'  projected {cores} idle cores from CPU time: '
                 f'{cores * 60 / b["mission_cpu_s"]:.0f} runs/min '
                 f'({b["mission_cpu_s"]:.1f} CPU s per run; no other load)')
    return lines


def bench_walker(repeats: int = 3) -> dict:
    """The ROS-free twelve-spacecraft Walker 12/3/1 mission (``config/walker12.yaml``: two-body
    truth, no execution errors, the fuel profile over the file's 72 slots), after a short
    one that loads the compiled kernels: the median wall time, that mission's planning
    time, worst u error and Δv over the summed references."""
    from orbit_autonomy.fleet_mission import fly_constellation, load_constellation_scenario
    from orbit_planner.search.profiles import ga_config
    fleet, design, mission = load_constellation_scenario()
    ga = ga_config('fuel', n_slots=mission['n_slots'], slot_s=mission['slot_s'])
    fly_constellation(fleet[:1], design, ga=replace(ga, n_slots=2))       # load the kernels
    walls, results = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        results.append(fly_constellation(fleet, design, ga=ga))
        walls.append(time.perf_counter() - t0)
    median = int(np.argsort(walls)[len(walls) // 2])
    rows = results[median]['spacecraft']
    return {'mission_s': walls[median], 'walls_s': walls,
            'plan_wall_s': sum(r['plan_wall_s'] for r in rows),
            'worst_u_error_deg': max(r['u_error_deg'] for r in rows),
            'dv_ratio': (sum(r['dv_used_kms'] for r in rows)
                         / sum(r['dv_ref_kms'] for r in rows))}


def bench_navigation(model: str = 'two_body', err: float = 0.0, seed: int = 0) -> list:
    """The bundled four flown ROS-free on GNSS navigation (``model`` truth, execution errors
    ``err`` and 50·``err`` degrees), their fixes, commands and truth then filtered by
    orbit_nav and by filterpy (``orbit_autonomy.nav_compare``): per spacecraft, both filters'
    errors and median time per fix; [] without filterpy."""
    import importlib.util
    from types import SimpleNamespace

    from orbit_autonomy.nav_compare import run_filterpy, run_orbit_nav
    from orbit_nav.navigator import navigators_for
    from orbit_planner.node.params import planner_specs, settings_from
    from orbit_planner.onboard.closed_loop import cycles_for, fly_closed_loop
    from orbit_planner.types import SlotGrid
    from orbit_sim.execution import ExecutionError, execution_streams
    from orbit_sim.gnss import GnssConfig
    from orbit_sim.mission import MissionSim
    from orbit_sim.scenario import DEFAULT_SPACECRAFT
    if importlib.util.find_spec('filterpy') is None:
        return []
    names = [s.name for s in DEFAULT_SPACECRAFT]
    sim = MissionSim(DEFAULT_SPACECRAFT, truth_model=model,
                     execution_error=ExecutionError(err, 50 * err),
                     rng=execution_streams(seed, names), gnss={n: GnssConfig() for n in names},
                     gnss_seed=seed)
    cycles = {}
    for sc in DEFAULT_SPACECRAFT:
        values = {p.name: p.default for p in planner_specs(sc.name)}
        values.update(exec_error_magnitude=err, exec_error_pointing_deg=50 * err)
        st = settings_from(values)
        cfg = replace(st.ga_config, dv_budget_kms=sc.propulsion.dv_capacity_kms())
        cycles.update(cycles_for([sc.name], st.goal, cfg, SlotGrid(0, 1200, 30),
                                 st.cycle_config))
    navs = navigators_for(sim, magnitude_sigma=err, pointing_sigma_deg=50 * err)
    seen = {n: ([], {}) for n in names}
    for n, nav in navs.items():
        def take(fix, _fix=nav.fix, _n=n):
            seen[_n][0].append(fix)
            seen[_n][1][fix.t_s] = (sim.craft[_n].r_km.copy(), sim.craft[_n].v_kms.copy())
            return _fix(fix)
        nav.fix = take
    t0 = time.perf_counter()
    out = fly_closed_loop(sim, cycles, navigators=navs)
    wall = time.perf_counter() - t0
    rows = []
    for sc in DEFAULT_SPACECRAFT:
        p = sc.propulsion
        inputs = {'fixes': seen[sc.name][0], 'commands': out.commands[sc.name],
                  'truth': seen[sc.name][1], 'engine': (p.thrust_n, p.isp_s, p.wet_mass_kg),
                  'mission': SimpleNamespace(start_time_s=0.0, slot_s=1200.0, n_slots=30),
                  'steering': p.steering, 'theta0_rad': sim.theta0_rad}
        kw = dict(model=model, magnitude_sigma=err, pointing_sigma_deg=50 * err)
        ours, ours_s = run_orbit_nav(inputs, **kw)
        peer, peer_s = run_filterpy(inputs, **kw)
        rows.append({'spacecraft': sc.name, 'fixes': len(inputs['fixes']),
                     'orbit_nav': {**ours._asdict(), 'wall_s_per_fix': ours_s},
                     'filterpy': {**peer._asdict(), 'wall_s_per_fix': peer_s},
                     'mission_wall_s': wall})
    return rows


def main_bench(args) -> int:
    print('== propagation: impulse + 1200 s Kepler step (goal: <= 300 ns/step at batch >= 400)')
    prop = bench_propagation(repeats=args.repeats)
    for row in prop:
        print(f'  {row["backend"]:26s} batch {row["batch"]:5d}: {row["ns_per_step"]:10.1f} ns/step')
    print('== GA: one plan for sat2 polar_circular, 2 x 100 plans, 30 slots, the profile\'s '
          'generations x evolutions (goal: paper <= 0.5 s, fuel <= 1 s median)')
    for row in bench_ga(repeats=args.repeats):
        print(f'  {row["backend"]:6s} {row["profile"]:5s} polish_rounds={row["polish_rounds"]:3d}'
              + (' refine continuous' if row['refine'] == 'continuous' else '')
              + f' ({row["generations"]} x {row["restarts"]}): '
              f'median {row["median_wall_s"]:.3f} s over {row["runs"]} runs, '
              f'{row["steps_per_s"] / 1e6:.2f} M steps/s, median fitness '
              f'{row["median_fitness"]:.4f}, dv/dv_ref '
              + (f'{row["median_dv_ratio"]:.2f}' if row['median_dv_ratio'] is not None else '—'))
    from orbit_autonomy.nav_compare import format_compare
    for model, err in (('two_body', 0.0), ('j2', 0.02)):
        rows = bench_navigation(model, err)
        if not rows:
            print('== navigation: skipped (filterpy, the peers extra, is not installed)')
            break
        print(f'== navigation: the bundled four on GNSS fixes, {model} truth, execution errors '
              f'{err:g} / {50 * err:g} deg; orbit_nav and filterpy on the same fixes and burns '
              f'(goals: RMS <= filterpy, time per fix <= 1/5 of its); the ROS-free mission '
              f'{rows[0]["mission_wall_s"]:.1f} s wall')
        for line in format_compare(rows).splitlines():
            print('  ' + line)
    if not getattr(args, 'skip_campaign', False):
        print('== campaign: ROS-free closed loop (orbit_planner.onboard.cycle + orbit_sim.mission), '
              'Dask LocalCluster, 1 numba thread per worker')
        for line in format_campaign_bench(bench_campaign(runs=getattr(args, 'campaign_runs', 4))):
            print(line)
    if not getattr(args, 'skip_walker', False):
        w = bench_walker()
        print('== Walker 12/3/1: ROS-free twelve-spacecraft mission (config/walker12.yaml, '
              '72 slots, two-body, fuel profile; goal <= 10 s)')
        print(f'  median {w["mission_s"]:.2f} s wall over {len(w["walls_s"])} missions '
              f'({min(w["walls_s"]):.2f}-{max(w["walls_s"]):.2f} s), of which planning '
              f'{w["plan_wall_s"]:.2f} s; worst u error {w["worst_u_error_deg"]:.2f}°, '
              f'dv / summed references {w["dv_ratio"]:.2f}')
    if not args.skip_ros:
        from orbit_autonomy.ros.bench_ros import main_bench_ros
        main_bench_ros(args)
    return 0
