"""The Dask cluster a campaign runs on: an existing scheduler, or a LocalCluster on loopback."""
from __future__ import annotations

import contextlib
import os
from typing import Iterator

__all__ = ['dask_client', 'run_on_worker']


def dask_client(workers: int | None, scheduler: str | None, threads: int, *,
                worker_env: dict[str, str] | None = None):
    """A client on ``scheduler``, or on a fresh LocalCluster bound to loopback.

    Returns ``(client, cluster)``; ``cluster`` is None for an existing scheduler.
    A LocalCluster has ``workers`` single-threaded processes (default one per core),
    each with numba's and OpenMP's pools limited to ``threads``; ``worker_env``
    adds environment variables of the workers (tests: ``ORBIT_AUTONOMY_NO_JIT``).
    This process's environment is left as it was.
    """
    import dask
    from dask.distributed import Client, LocalCluster
    if scheduler:
        try:
            # dask's connect timeout (distributed.comm.timeouts.connect, 30 s by default).
            return Client(scheduler, timeout=dask.config.get('distributed.comm.timeouts.connect')
                          ), None
        except (OSError, TimeoutError) as exc:
            raise ValueError(f'cannot reach the Dask scheduler at {scheduler} ({exc})') from None
    k = workers or os.cpu_count() or 1
    # Set before the worker processes start: numba and OpenMP read these at import.
    env = {'NUMBA_NUM_THREADS': str(threads), 'OMP_NUM_THREADS': str(threads),
           **(worker_env or {})}
    with dask.config.set({f'distributed.nanny.pre-spawn-environ.{k_}': v
                          for k_, v in env.items()}), _environ_restored():
        cluster = LocalCluster(n_workers=k, threads_per_worker=1, processes=True,
                               host='127.0.0.1', dashboard_address='127.0.0.1:0',
                               silence_logs=40)   # logging.ERROR: progress stays readable
    return Client(cluster), cluster


@contextlib.contextmanager
def _environ_restored() -> Iterator[None]:
    """Undo what the nannies write into this process's environment before they spawn.

    dask sets ``pre-spawn-environ`` in the nanny's own process (here, for a
    LocalCluster): left there, NUMBA_NUM_THREADS=1 makes numba's next compile in
    this process fail once its pool has started with another size. (A worker the
    nanny restarts later writes them again.)
    """
    before = dict(os.environ)
    try:
        yield
    finally:
        for key in set(os.environ) - set(before):
            del os.environ[key]
        os.environ.update(before)


def run_on_worker(cfg, i: int, threads: int | None, build: dict) -> list[dict]:
    """``run_one`` on a Dask worker, refused (ValueError, one sentence) if the worker's build
    (kernel backend, package version) is not the client's."""
    from orbit_autonomy.campaign.config import build_difference, build_info
    from orbit_autonomy.campaign.runs import run_one
    why = build_difference(build, build_info(), labels=('on the client', 'on the worker'))
    if why:
        from dask.distributed import get_worker
        raise ValueError(f'Dask worker {get_worker().address} refused campaign run {i}: {why}; '
                         'rows of different builds are not bit-identical')
    return run_one(cfg, i, threads=threads)
