"""The Dask cluster a campaign runs on: an existing scheduler, or a LocalCluster on loopback."""
from __future__ import annotations

import os

__all__ = ['dask_client']


def dask_client(workers: int | None, scheduler: str | None, threads: int):
    """A client on ``scheduler``, or on a fresh LocalCluster bound to loopback.

    Returns ``(client, cluster)``; ``cluster`` is None for an existing scheduler.
    A LocalCluster has ``workers`` single-threaded processes (default one per core),
    each with numba's and OpenMP's pools limited to ``threads``.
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
    env = {'NUMBA_NUM_THREADS': str(threads), 'OMP_NUM_THREADS': str(threads)}
    with dask.config.set({f'distributed.nanny.pre-spawn-environ.{k_}': v
                          for k_, v in env.items()}):
        cluster = LocalCluster(n_workers=k, threads_per_worker=1, processes=True,
                               host='127.0.0.1', dashboard_address='127.0.0.1:0',
                               silence_logs=40)   # logging.ERROR: progress stays readable
    return Client(cluster), cluster
