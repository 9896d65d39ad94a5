"""``orbit_autonomy campaign``: Monte Carlo campaigns of dispersed closed-loop missions.

Each run flies the whole fleet through the ROS-free closed loop
(``orbit_planner.onboard.closed_loop.fly_closed_loop`` over ``orbit_sim.mission.MissionSim``,
lockstep: every slot's command exists before the slot is applied). Run i
draws everything random from ``numpy.random.SeedSequence([campaign seed, i])``:
the initial-orbit dispersions, the execution errors and the planners' seeds.
So a row does not depend on the number of workers or on where it ran, and
a resumed campaign gives the same rows as an uninterrupted one.

Runs execute in-process (``workers=0``) or on Dask (``dask.distributed``): a
``LocalCluster`` of K single-threaded worker processes, or an existing
cluster at ``scheduler``. Each worker limits numba's thread pool to
``threads`` (default 1) so that K workers on K cores do not oversubscribe.

The results file (JSON Lines) starts with one header line holding the
campaign's settings, then one line per run and spacecraft (and mode, with the
open-loop comparison). The lines of a run are written together, flushed and
fsynced as soon as the run finishes: an interrupted campaign keeps every
finished run, and ``resume`` continues from the file.

One module per job:

* ``constants``: the names and defaults the others share (the constellation goal, the
  element names, the dispersions);
* ``args``: the verb's options and the scenario/YAML parsing (argparse only at import,
  so building the CLI loads no numba);
* ``config``: the settings (``CampaignConfig``, ``Dispersions``) and the header they make;
* ``runs``: one run of the closed loop, with its dispersions;
* ``results``: the results file and what ``--resume`` reads back;
* ``cluster``: the Dask cluster;
* ``stats``: the summary (success rate, percentiles);
* ``figures``: the distribution figures (matplotlib, imported when drawn);
* ``driver``: the campaign (resume, dispatch, summary) and the CLI verb.

The names below are re-exported lazily (PEP 562), so ``import orbit_autonomy.campaign.args``
stays light.
"""
from __future__ import annotations

import importlib

_EXPORTS = {
    'Dispersions': 'config', 'CampaignConfig': 'config', 'config_from_header': 'config',
    'TIMING_FIELDS': 'config', 'CONSTELLATION': 'constants',
    'load_scenario': 'args', 'config_from_args': 'args', 'constellation_from_args': 'args',
    'planner_section': 'args', 'SIGMA_DEFAULTS': 'constants', 'add_arguments': 'args',
    'add_constellation_arguments': 'args', 'constellation_overrides': 'args',
    'run_one': 'runs', 'RESULTS_NAME': 'results', 'FORMAT_VERSION': 'results',
    'read_results': 'results', 'dask_client': 'cluster', 'summarize': 'stats',
    'format_summary': 'stats', 'dv_ratio': 'stats', 'make_campaign_figures': 'figures',
    'run_campaign': 'driver', 'main_campaign': 'driver',
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    return getattr(importlib.import_module(f'{__name__}.{module}'), name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
