"""The Dask worker plugin of campaigns: BLAS on one thread for each worker process.

A worker that runs several campaign runs in threads refines in all of them at once. The
refinement's per-solve BLAS limit (``orbit_planner.refine.solve.one_blas_thread``) races on
OpenBLAS's process-wide pool there (``one_blas_thread_for_process``), and the runs' plans
then change in their last bits from run to run. The plugin sets one BLAS thread for the
whole worker process when it joins, once.
"""
from __future__ import annotations

from distributed.diagnostics.plugin import WorkerPlugin

__all__ = ['OneBlasThread', 'PLUGIN_NAME']

PLUGIN_NAME = 'orbit-autonomy-one-blas-thread'


class OneBlasThread(WorkerPlugin):
    """Sets BLAS to one thread in every worker process (``setup``: at join)."""

    def setup(self, worker) -> None:
        from orbit_planner.refine.solve import one_blas_thread_for_process
        one_blas_thread_for_process()
