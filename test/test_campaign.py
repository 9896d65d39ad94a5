"""Monte Carlo campaigns: determinism across hosts, nothing lost on interruption, the summary."""
import json
import os
import signal
import time

import numpy as np
import pytest

from orbit_autonomy import cli
from orbit_autonomy.campaign import (RESULTS_NAME, TIMING_FIELDS, CampaignConfig, read_results,
                                     run_campaign, run_one, summarize)
from orbit_planner.types import GAConfig
from orbit_sim.scenario import DEFAULT_SPACECRAFT, Spacecraft

from rosutil import start_process

# Small GA budgets: a run of one spacecraft takes a fraction of a second.
TINY_GA = GAConfig(pop_size=12, elite=2, generations=12, polish_rounds=1)
TINY = CampaignConfig(runs=5, seed=7, fleet=DEFAULT_SPACECRAFT[1:2], truth_model='two_body',
                      ga=TINY_GA, replan_generations=3, compare_open_loop=True)
TINY_ARGS = ['campaign', '--runs', '5', '--seed', '7', '--spacecraft', 'sat2', '--no-j2',
             '--generations', '12', '--pop-size', '12', '--polish-rounds', '1',
             '--replan-generations', '3', '--compare-open-loop', '--no-plots', '--no-progress',
             '--profile', 'paper']       # TINY's GA: the paper's settings, a small budget


def outcome(rows):
    """The rows without their wall times (which differ between identical runs)."""
    return [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in rows]


@pytest.fixture(scope='module')
def uninterrupted(tmp_path_factory):
    return run_campaign(TINY, tmp_path_factory.mktemp('full'), workers=0)


def test_rows_carry_the_outcome_and_flags(uninterrupted):
    rows = uninterrupted['rows']
    assert len(rows) == 5 * 2 and [r['run'] for r in rows[:4]] == [0, 0, 1, 1]
    r = rows[0]
    assert r['seed'] == [7, 0] and r['mode'] == 'replan' and r['spacecraft'] == 'sat2'
    assert {'d_a_km', 'd_e', 'd_i_deg', 'final', 'fitness', 'dv_used_kms', 'dv_ref_kms',
            'plan_wall_s', 'infeasible_plans', 'missed_slots', 'success'} <= set(r)
    # Replanning (the paper's objective): one plan per slot from slot 1 (slot 0 flies idle:
    # a 400 N burn centred on t = 0 would ignite before the mission starts). Open loop:
    # the first feasible plan only; sat2's own 230 kg tank is short for the paper's
    # encoding, so the first slots' plans are infeasible and each slot plans afresh until
    # one fits (measured 4).
    assert r['plans'] == 29
    assert rows[1]['plans'] == rows[1]['infeasible_plans'] + 1 and rows[1]['plans'] > 1
    assert all(x['missed_slots'] == 0 and x['rejected_commands'] == 0 for x in rows)
    # Dispersed: each run starts from its own orbit, the same in both modes (paired), and
    # keeps its own tank (sat2's 230 kg, not the default spacecraft's 290 kg).
    assert rows[0]['d_a_km'] == rows[1]['d_a_km'] != rows[2]['d_a_km']
    tank = DEFAULT_SPACECRAFT[1].propulsion.propellant_kg
    assert tank == 230.0
    assert all(x['propellant_used_kg'] + x['propellant_left_kg'] == pytest.approx(tank)
               for x in rows)
    assert rows[0]['initial'] == rows[1]['initial']


def test_run_i_depends_only_on_campaign_seed_and_i(uninterrupted):
    again = run_one(TINY, 3)
    assert outcome(again) == outcome([r for r in uninterrupted['rows'] if r['run'] == 3])
    other = run_one(CampaignConfig(**{**TINY.__dict__, 'seed': 8}), 3)
    assert other[0]['d_a_km'] != again[0]['d_a_km']


def _blas_threads() -> int:
    """The BLAS pool's thread count in this process (threadpoolctl)."""
    from threadpoolctl import threadpool_info
    return max(p['num_threads'] for p in threadpool_info() if p['user_api'] == 'blas')


def test_a_campaign_leaves_every_worker_on_one_blas_thread(tmp_path):
    """Workers the campaign did not start (their BLAS on two threads here, as a scheduler's
    workers with several threads may be) refine on one BLAS thread once a campaign ran on
    them: the worker plugin (runs in threads of one worker race on OpenBLAS's
    process-wide pool otherwise)."""
    from orbit_autonomy.campaign import dask_client
    client, cluster = dask_client(1, None, 1, worker_env={'OPENBLAS_NUM_THREADS': '2'})
    try:
        before = client.run(_blas_threads)
        run_campaign(CampaignConfig(**{**TINY.__dict__, 'runs': 1}), tmp_path, client=client)
        after = client.run(_blas_threads)
    finally:
        client.close()
        cluster.close()
    assert set(before.values()) == {2} and set(after.values()) == {1}, (before, after)


def test_dask_local_cluster_with_two_workers_gives_the_in_process_rows(uninterrupted, tmp_path):
    from orbit_autonomy.campaign import dask_client
    client, cluster = dask_client(2, None, 1)
    try:
        # Each worker's kernel pool was limited before it started (no oversubscription).
        env = client.run(lambda: os.environ.get('NUMBA_NUM_THREADS'))
        assert len(env) == 2 and set(env.values()) == {'1'}
        res = run_campaign(TINY, tmp_path, client=client)
        pids = client.run(os.getpid)
    finally:
        client.close()
        cluster.close()
    assert os.getpid() not in pids.values()          # the runs ran in other processes
    assert outcome(res['rows']) == outcome(uninterrupted['rows'])
    assert res['summary'] == uninterrupted['summary']


def test_interrupted_campaign_keeps_finished_runs_and_resume_equals_uninterrupted(
        uninterrupted, tmp_path):
    def ctrl_c_after_two(i):
        if i == 1:
            raise KeyboardInterrupt
    part = run_campaign(TINY, tmp_path, workers=0, on_run=ctrl_c_after_two)
    assert part['interrupted'] and part['runs_done'] == 2
    _, rows = read_results(tmp_path / RESULTS_NAME)
    assert sorted({r['run'] for r in rows}) == [0, 1]
    seen = []
    res = run_campaign(TINY, tmp_path, workers=0, resume=True, on_run=seen.append)
    assert seen == [2, 3, 4]                           # finished runs are not redone
    assert outcome(res['rows']) == outcome(uninterrupted['rows'])
    assert res['summary'] == uninterrupted['summary']


def test_killed_process_keeps_finished_runs_and_resume_completes(uninterrupted, tmp_path,
                                                                   capsys):
    out = tmp_path / 'c'
    path = out / RESULTS_NAME
    proc = start_process('orbit_autonomy', *TINY_ARGS, '--workers', '0', '--out', str(out),
                         log=tmp_path / 'log')

    def finished_runs():
        if not path.exists():
            return 0
        _, rows = read_results(path)
        return len({r['run'] for r in rows if r['mode'] == 'open_loop'})
    deadline = time.monotonic() + 60
    while finished_runs() < 2 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)                              # polling the file, not synchronising
    still_running = proc.poll() is None
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    kept = finished_runs()
    log = (tmp_path / 'log').read_text()[-2000:]
    assert time.monotonic() < deadline and still_running, log    # killed mid-campaign
    # The kill follows the poll that saw run 2 by milliseconds; a run takes ~0.45 s here
    # (0.4-0.5 s measured, one spacecraft, tiny GA), so at most the run in flight can land
    # in between: 2 measured (5 of 5 tries), 3 allowed.
    assert kept in (2, 3), log
    with open(path, 'a') as fh:                       # a write torn by the kill
        fh.write('{"run": 4, "mode": "replan", "spac')
    assert cli.main([*TINY_ARGS, '--workers', '0', '--out', str(out), '--resume',
                     '--json']) == 0
    summary = json.loads(capsys.readouterr().out)['summary']
    assert summary == json.loads(json.dumps(uninterrupted['summary']))
    _, rows = read_results(path)
    assert outcome(sorted(rows, key=lambda r: (r['run'], r['mode'] != 'replan'))) == \
        outcome(uninterrupted['rows'])


def test_summary_percentiles_and_success_rate_on_known_rows():
    cfg = CampaignConfig(runs=4, fleet=DEFAULT_SPACECRAFT[:1])
    rows = [{'run': i, 'mode': 'replan', 'spacecraft': 'sat1', 'fitness': f, 'success': f <= 0.01,
             'dv_used_kms': dv, 'dv_ref_kms': 2.0, 'infeasible_plans': 0, 'missed_slots': 0,
             'rejected_commands': 0}
            for i, (f, dv) in enumerate([(0.004, 4.0), (0.008, 5.0), (0.012, 6.0),
                                         (0.002, 3.0)])]
    s = summarize(rows, cfg)['replan']
    assert s['success_rate'] == 0.75 and s['spacecraft_runs'] == 4
    # numpy's linear percentiles of [0.002, 0.004, 0.008, 0.012]: p50 0.006, p95 0.0114.
    assert s['fitness']['p50'] == pytest.approx(0.006) and s['fitness']['worst'] == 0.012
    assert s['fitness']['p95'] == pytest.approx(0.0114)
    assert s['dv_ratio']['p50'] == pytest.approx(2.25) and s['dv_used_kms']['worst'] == 6.0
    assert summarize(list(reversed(rows)), cfg) == summarize(rows, cfg)


def test_summary_counts_runs_and_losses_and_leaves_unassigned_spacecraft_out():
    # Two runs of two spacecraft (constellation rows): in run 1, sat2 got no plane (flies
    # idle, fitness None) and is not scored; sat1 was lost in run 0. By hand: 3 scored
    # spacecraft-runs over 2 runs, 2 of 3 successes, 1 lost, 1 unassigned.
    cfg = CampaignConfig(runs=2, fleet=DEFAULT_SPACECRAFT[:2])

    def row(i, name, f, plane, lost=False):
        return {'run': i, 'mode': 'replan', 'spacecraft': name, 'fitness': f,
                'success': f is not None and f <= 0.01, 'dv_used_kms': 1.0, 'dv_ref_kms': 1.0,
                'infeasible_plans': 0, 'missed_slots': 0, 'rejected_commands': 0,
                'assigned_plane': plane, 'lost': lost}
    rows = [row(0, 'sat1', 0.5, 0, lost=True), row(0, 'sat2', 0.004, 1),
            row(1, 'sat1', 0.006, 0), row(1, 'sat2', None, -1)]
    s = summarize(rows, cfg)['replan']
    assert (s['spacecraft_runs'], s['runs'], s['unassigned'], s['lost']) == (3, 2, 1, 1)
    assert s['success_rate'] == pytest.approx(2 / 3)
    assert s['fitness']['worst'] == 0.5


def test_dispersions_are_independent_valid_and_above_the_minimum_perigee():
    from orbit_autonomy.campaign.runs import Dispersions, _dispersed
    from orbit_sim.dynamics import R_EARTH_KM
    # A circular orbit with its perigee 30 km above the 200 km minimum: with σ_a = 100 km
    # and σ_e = 0.01, 58 % of raw draws go below (numpy, 1e5 draws) and must be redrawn; e is
    # folded at 0.
    sc = Spacecraft('c', a_km=R_EARTH_KM + 230.0, e=0.0, i_deg=51.6, raan_deg=0.0,
                    argp_deg=0.0, nu_deg=0.0)
    rng = np.random.default_rng(0)
    out = [_dispersed(sc, Dispersions(), rng, 200.0) for _ in range(400)]
    assert all(new.a_km * (1 - new.e) > R_EARTH_KM + 200.0 for new, _ in out)
    assert all(new.e == abs(d['d_e']) >= 0.0 for new, d in out)
    # Each element has its own draw: the argp and nu offsets are uncorrelated with
    # σ = 5° each (for 400 draws, |r| > 0.2 has probability ~5e-5).
    d_argp = np.array([d['d_argp_deg'] for _, d in out])
    d_nu = np.array([d['d_nu_deg'] for _, d in out])
    assert abs(np.corrcoef(d_argp, d_nu)[0, 1]) < 0.2
    assert 4.0 < np.std(d_nu) < 6.0


def test_open_loop_alone_is_one_mode():
    # Without replanning there is nothing to compare open loop with: one mode, not two.
    assert CampaignConfig(replan=False, compare_open_loop=True).modes == ('open_loop',)
    assert CampaignConfig(compare_open_loop=True).modes == ('replan', 'open_loop')


def test_success_is_the_configured_tolerance(uninterrupted):
    # The tiny GA leaves run 0 far from the goal (measured fitness 0.185 replan, 0.326 open
    # loop), so a 1.0 tolerance makes every row a success and 1e-9 none.
    again = run_one(CampaignConfig(**{**TINY.__dict__, 'tolerance': 1.0}), 0)
    assert any(r['fitness'] > 0.01 for r in again)
    assert all(r['success'] for r in again)
    none = run_one(CampaignConfig(**{**TINY.__dict__, 'tolerance': 1e-9}), 0)
    assert not any(r['success'] for r in none)


@pytest.mark.parametrize('extra, message', [
    (['--runs', '0'], '--runs must be at least 1'),
    (['--spacecraft', 'sat9'], 'unknown spacecraft sat9'),
    (['--goal', 'geo'], "unknown goal 'geo'"),
    (['--workers', '-1'], '--workers must be >= 0'),
    (['--sigma-a-km', 'nan'], 'dispersion sigma of a_km must be finite'),
    (['--scenario', 'nosuch.yaml'], "neither 'paper', 'constellation' nor a parameters file"),
    (['--resume'], 'nothing to resume'),
])
def test_bad_campaign_input_is_one_sentence_and_exit_2(extra, message, tmp_path, capsys):
    code = cli.main([*TINY_ARGS, '--workers', '0', '--out', str(tmp_path / 'x'), *extra])
    err = capsys.readouterr().err
    assert code == 2 and message in err and 'Traceback' not in err, err


def test_an_existing_results_file_is_never_overwritten(uninterrupted, tmp_path, capsys):
    out = os.path.dirname(uninterrupted['path'])
    before = open(uninterrupted['path']).read()
    assert cli.main([*TINY_ARGS, '--workers', '0', '--out', out]) == 2
    assert 'exists; pass --resume' in capsys.readouterr().err
    assert open(uninterrupted['path']).read() == before
    # Resuming with other settings through the API is refused, naming the setting.
    with pytest.raises(ValueError, match=r'other settings \(seed\)'):
        run_campaign(CampaignConfig(**{**TINY.__dict__, 'seed': 8}), out, resume=True, workers=0)
    assert open(uninterrupted['path']).read() == before


def test_resume_without_options_takes_the_files_settings_and_loses_nothing(uninterrupted,
                                                                          tmp_path, capsys):
    import shutil
    out = tmp_path / 'copy'
    out.mkdir()
    shutil.copy(uninterrupted['path'], out / RESULTS_NAME)
    # No --runs, no GA options: the defaults (100 runs, full GA) must not override the file.
    assert cli.main(['campaign', '--out', str(out), '--resume', '--workers', '0', '--no-plots',
                     '--no-progress', '--json']) == 0
    res = json.loads(capsys.readouterr().out)
    assert res['runs_done'] == 5 and res['runs'] == 5
    _, rows = read_results(out / RESULTS_NAME)
    assert outcome(rows) == outcome(uninterrupted['rows'])


def test_resume_with_more_runs_extends_the_campaign(uninterrupted, tmp_path, capsys):
    import shutil
    out = tmp_path / 'more'
    out.mkdir()
    shutil.copy(uninterrupted['path'], out / RESULTS_NAME)
    # The file's settings win on resume, but --runs may extend it: 5 runs become 6.
    assert cli.main(['campaign', '--out', str(out), '--resume', '--runs', '6', '--workers', '0',
                     '--no-plots', '--no-progress', '--json']) == 0
    res = json.loads(capsys.readouterr().out)
    assert res['runs_done'] == 6 and res['runs'] == 6
    _, rows = read_results(out / RESULTS_NAME)
    assert outcome(rows[:10]) == outcome(uninterrupted['rows'])
    assert outcome(rows[10:]) == outcome(run_one(TINY, 5))      # run 5 depends on (7, 5) only


def test_a_run_missing_a_mode_row_is_flown_again_on_resume(uninterrupted, tmp_path):
    # Runs 0 and 1 complete, then run 2's replan row without its open-loop row: run 2 is
    # not complete, so the resume flies it again and the file ends as the uninterrupted one.
    rows = uninterrupted['rows']
    keep = [r for r in rows if r['run'] < 2 or (r['run'] == 2 and r['mode'] == 'replan')]
    header = open(uninterrupted['path']).readline()
    (tmp_path / RESULTS_NAME).write_text(header + ''.join(json.dumps(r) + '\n' for r in keep))
    seen = []
    res = run_campaign(TINY, tmp_path, workers=0, resume=True, on_run=seen.append)
    assert seen == [2, 3, 4]
    assert outcome(res['rows']) == outcome(rows)


def test_resume_fills_a_hole_left_by_runs_that_finished_out_of_order(uninterrupted, tmp_path):
    # Dask finishes runs in any order: a file holding runs 0 and 2 lacks run 1. The resume
    # flies 1, 3 and 4 (not "from run 2 on") and ends as the uninterrupted campaign.
    rows = uninterrupted['rows']
    header = open(uninterrupted['path']).readline()
    keep = [r for r in rows if r['run'] in (0, 2)]
    (tmp_path / RESULTS_NAME).write_text(header + ''.join(json.dumps(r) + '\n' for r in keep))
    seen = []
    res = run_campaign(TINY, tmp_path, workers=0, resume=True, on_run=seen.append)
    assert seen == [1, 3, 4]
    assert outcome(res['rows']) == outcome(rows)


def test_a_file_that_is_not_a_campaign_is_refused(tmp_path):
    path = tmp_path / RESULTS_NAME
    path.write_text('{"run": 0, "mode": "replan"}\n')
    with pytest.raises(ValueError, match='is not a campaign results file'):
        read_results(path)


def test_an_unreachable_scheduler_is_one_sentence_and_writes_nothing(tmp_path, capsys):
    import dask
    # Port 9 (discard) on loopback: nothing listens there; dask retries until its timeout.
    with dask.config.set({'distributed.comm.timeouts.connect': '2s'}):
        code = cli.main([*TINY_ARGS, '--scheduler', 'tcp://127.0.0.1:9', '--out',
                         str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and 'cannot reach the Dask scheduler at tcp://127.0.0.1:9' in err, err
    assert not (tmp_path / RESULTS_NAME).exists()


def test_the_results_header_rebuilds_the_same_campaign():
    from orbit_autonomy.campaign import config_from_header
    cfg = CampaignConfig(runs=3, seed=4, compare_open_loop=True, tolerance=0.02)
    header = json.loads(json.dumps(cfg.header()))       # as read back from the file
    assert config_from_header(header, 3) == cfg
    with pytest.raises(ValueError, match='written by another version'):
        config_from_header({**header, 'ga': {**header['ga'], 'no_such_field': 1}}, 3)
