"""The campaign: resume what is on disk, fly the other runs (here or on Dask), summarise."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Callable, Iterator, Sequence

from orbit_autonomy.campaign.config import CampaignConfig, config_from_header
from orbit_autonomy.campaign.results import (RESULTS_NAME, ResultsFile, kept_runs, read_header)
from orbit_autonomy.campaign.runs import run_one
from orbit_autonomy.campaign.stats import format_summary, summarize

__all__ = ['run_campaign', 'main_campaign']


def run_campaign(cfg: CampaignConfig, out: str | Path, *, resume: bool = False,
                 workers: int | None = None, scheduler: str | None = None, threads: int = 1,
                 progress: bool = False, on_run: Callable[[int], None] | None = None,
                 client=None) -> dict:
    """Run the campaign into ``out``/results.jsonl; returns {'rows', 'summary', 'path', ...}.

    ``workers=0`` runs in this process; otherwise Dask (``scheduler`` address or a
    LocalCluster of ``workers`` processes, default one per core). ``on_run(i)``
    is called after each finished run is on disk (tests use it to interrupt).
    ``client``: an existing ``dask.distributed.Client`` to use (left open).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / RESULTS_NAME
    kept = kept_runs(cfg, path, resume)
    todo = [i for i in range(cfg.runs) if i not in kept]
    in_process = workers == 0 and scheduler is None and client is None
    own = None
    if todo and not in_process and client is None:
        # Before the results file is touched: an unreachable scheduler changes nothing.
        from orbit_autonomy.campaign.cluster import dask_client
        own = dask_client(workers, scheduler, threads)
        client = own[0]
    if todo and not in_process:
        # Every worker process refines on one BLAS thread (worker_plugin: threads race).
        from orbit_autonomy.campaign.worker_plugin import PLUGIN_NAME, OneBlasThread
        client.register_plugin(OneBlasThread(), name=PLUGIN_NAME)
    results = ResultsFile(path, cfg, kept)
    all_rows = [r for i in sorted(kept) for r in kept[i]]
    bar = _progress_bar(cfg.runs, len(kept)) if progress else None
    t0 = time.perf_counter()
    interrupted = False
    try:
        for rows in _finished_runs(cfg, todo, threads, None if in_process else client):
            results.add(rows)
            all_rows += rows
            if bar:
                bar.update(1)
            if on_run:
                on_run(rows[0]['run'])
    except KeyboardInterrupt:
        interrupted = True
    finally:
        results.close()
        if bar:
            bar.close()
        for closable in own or ():
            if closable is not None:
                closable.close()
    return _outcome(cfg, all_rows, path, len(kept), interrupted, time.perf_counter() - t0)


def _progress_bar(total: int, initial: int):
    """A tqdm bar on stderr, starting at the runs already on disk."""
    from tqdm import tqdm
    return tqdm(total=total, initial=initial, unit='run', file=sys.stderr, dynamic_ncols=True,
                desc='campaign')


def _finished_runs(cfg: CampaignConfig, todo: Sequence[int], threads: int,
                   client) -> Iterator[list[dict]]:
    """The rows of each run in ``todo`` as it finishes: in this process (``client`` None,
    in order) or on the Dask ``client`` (in any order)."""
    if client is None:
        for i in todo:
            yield run_one(cfg, i, threads=threads)
        return
    if not todo:
        return
    from dask.distributed import as_completed

    from orbit_autonomy.campaign.cluster import run_on_worker
    from orbit_autonomy.campaign.config import build_info
    futures = client.map(run_on_worker, [cfg] * len(todo), todo, threads=threads,
                         build=build_info(), pure=False)
    for fut in as_completed(futures):
        yield fut.result()


def _outcome(cfg: CampaignConfig, rows: list[dict], path: Path, kept: int, interrupted: bool,
             wall_s: float) -> dict:
    """What ``run_campaign`` returns: the sorted rows, their summary and the counts."""
    rows.sort(key=lambda r: (r['run'], cfg.modes.index(r['mode']), r['spacecraft']))
    done = len({r['run'] for r in rows})
    return {'rows': rows, 'summary': summarize(rows, cfg), 'path': str(path),
            'runs_done': done, 'runs': cfg.runs, 'interrupted': interrupted,
            'wall_s': wall_s, 'runs_this_session': done - kept}


# --------------------------------------------------------------------------- CLI

def main_campaign(args) -> int:
    """The ``campaign`` verb: 0 done, 130 interrupted (bad input raises ValueError)."""
    from orbit_autonomy.campaign.args import config_from_args
    if args.workers is not None and args.workers < 0:
        raise ValueError('--workers must be >= 0')
    if args.threads < 1:
        raise ValueError('--threads must be >= 1')
    cfg = config_from_args(args, runs=args.runs if args.runs is not None else 100)
    if args.resume:
        path = Path(args.out) / RESULTS_NAME
        if path.exists():
            header = read_header(path)        # the rows are read once, by the resume
            if header is not None:
                # The file's settings win on resume; only --runs may extend it.
                cfg = config_from_header(header['campaign'],
                                         max(int(header.get('runs', 1)), args.runs or 1))
    res = run_campaign(cfg, args.out, resume=args.resume, workers=args.workers,
                       scheduler=args.scheduler, threads=args.threads,
                       progress=not args.no_progress)
    figures = []
    if not args.no_plots and res['rows']:
        from orbit_autonomy.campaign.figures import make_campaign_figures
        figures = [str(p) for p in make_campaign_figures(res['rows'], cfg, Path(args.out))]
    _print_outcome(res, cfg, figures, as_json=args.json)
    if res['interrupted']:
        print(f'interrupted: {res["runs_done"]} of {res["runs"]} runs are in {res["path"]}; '
              '--resume continues', file=sys.stderr)
        return 130
    return 0


def _print_outcome(res: dict, cfg: CampaignConfig, figures: list[str], *, as_json: bool) -> None:
    """The summary table and the counts (or one JSON object) on stdout."""
    if as_json:
        json.dump({k: res[k] for k in ('summary', 'path', 'runs_done', 'runs', 'interrupted',
                                       'wall_s')} | {'figures': figures}, sys.stdout)
        print()
        return
    print(format_summary(res['summary'], cfg))
    rate = res['runs_this_session'] / res['wall_s'] * 60 if res['wall_s'] > 0 else 0.0
    print(f'{res["runs_done"]}/{res["runs"]} runs in {res["path"]}; this session '
          f'{res["runs_this_session"]} runs in {res["wall_s"]:.1f} s ({rate:.1f} runs/min)')
    for f in figures:
        print(f'figure:  {f}')
