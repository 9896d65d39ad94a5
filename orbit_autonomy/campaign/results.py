"""The results file (JSON Lines): a header with the settings, then whole runs; and resume.

The header holds the campaign's settings (``CampaignConfig.header``), the
planned number of runs, the file format and the build (kernel backend and
package version, ``config.build_info``): a resume must match all of them.
"""
from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Iterable

from orbit_autonomy.campaign.config import (CampaignConfig, build_difference, build_info,
                                            with_unrecorded)

__all__ = ['RESULTS_NAME', 'FORMAT_VERSION', 'read_header', 'read_results', 'ResultsFile',
           'kept_runs']

RESULTS_NAME = 'results.jsonl'
#: 2: per-spacecraft execution-error streams and planner seeds, 'dv_ratio' in the rows,
#: a lost spacecraft is never a success, the build in the header.
FORMAT_VERSION = 2
_ROW_KEYS = ('run', 'mode', 'spacecraft')
log = logging.getLogger(__name__)


def read_results(path: Path) -> tuple[dict | None, list[dict]]:
    """Header and rows of a results file.

    Only the last line may be torn (a writer killed mid-write: no newline at
    its end); it is dropped with a warning. Any other line that is not a JSON
    row is an error naming its line number (ValueError): dropping it would make
    ``--resume`` rewrite the file without every run after it.
    """
    header, rows = None, []
    with open(path, encoding='utf-8') as fh:
        lines = fh.readlines()
    for k, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        if k == len(lines) and not line.endswith('\n'):
            log.warning('%s: dropped its torn last line %d (a write the writer did not finish)',
                        path, k)
            break
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as exc:
            raise ValueError(f'line {k} of {path} is not JSON ({exc.msg} at column {exc.colno}); '
                             'the file is damaged, repair or remove that line') from None
        if header is None:
            if not isinstance(obj, dict) or 'campaign' not in obj:
                raise ValueError(f'{path} is not a campaign results file')
            header = obj
        elif not isinstance(obj, dict) or not all(key in obj for key in _ROW_KEYS):
            raise ValueError(f'line {k} of {path} is not a results row (it lacks '
                             f'{", ".join(_ROW_KEYS)})')
        else:
            rows.append(obj)
    return header, rows


def read_header(path: Path) -> dict | None:
    """The header of a results file alone (its first line), without reading the rows."""
    with open(path, encoding='utf-8') as fh:
        for k, line in enumerate(fh, start=1):
            if line.strip():
                try:
                    obj = json.loads(line)
                except json.JSONDecodeError as exc:
                    raise ValueError(f'line {k} of {path} is not JSON ({exc.msg}); the header '
                                     'is damaged') from None
                if not isinstance(obj, dict) or 'campaign' not in obj:
                    raise ValueError(f'{path} is not a campaign results file')
                return obj
    return None


def complete_runs(cfg: CampaignConfig, rows: Iterable[dict]) -> dict[int, list[dict]]:
    """Rows grouped by run, only for runs with every (mode, spacecraft) row."""
    want = {(m, s.name) for m in cfg.modes for s in cfg.fleet}
    by_run: dict[int, list[dict]] = {}
    for r in rows:
        by_run.setdefault(int(r['run']), []).append(r)
    return {i: rs for i, rs in by_run.items()
            if {(r['mode'], r['spacecraft']) for r in rs} == want}


def kept_runs(cfg: CampaignConfig, path: Path, resume: bool) -> dict[int, list[dict]]:
    """The finished runs ``resume`` keeps from ``path`` (none for a new campaign).

    A file that exists without ``resume``, ``resume`` without a file, a file
    without a header, of another format, build or settings: one sentence each
    (ValueError).
    """
    if not path.exists():
        if resume:
            raise ValueError(f'nothing to resume: {path} does not exist')
        return {}
    if not resume:
        raise ValueError(f'{path} exists; pass --resume to continue it or choose another '
                         '--out')
    header, rows = read_results(path)
    if header is None:
        raise ValueError(f'{path} has no campaign header; it cannot be resumed')
    if header.get('version') != FORMAT_VERSION:
        raise ValueError(f'{path} is results format {header.get("version")}, this is format '
                         f'{FORMAT_VERSION} (other rows for the same seed); start a new '
                         'campaign')
    why = build_difference(header.get('build'), build_info())
    if why:
        raise ValueError(f'{path} cannot be resumed here: {why}, and rows of different '
                         'builds are not bit-identical (ORBIT_AUTONOMY_NO_JIT selects numpy)')
    want = with_unrecorded(json.loads(json.dumps(cfg.header())))
    written = with_unrecorded(header['campaign'])
    if written != want:
        diff = sorted(k for k in want if want[k] != written.get(k))
        raise ValueError(f'{path} was written with other settings ({", ".join(diff)}); '
                         'resume with the same options')
    return complete_runs(cfg, rows)


class ResultsFile:
    """Appends whole runs: one write, flush and fsync per run."""

    def __init__(self, path: Path, cfg: CampaignConfig, kept: dict[int, list[dict]]) -> None:
        tmp = path.with_suffix('.tmp')
        with open(tmp, 'w', encoding='utf-8') as fh:
            fh.write(json.dumps({'campaign': cfg.header(), 'runs': cfg.runs,
                                 'version': FORMAT_VERSION, 'build': build_info()}) + '\n')
            for i in sorted(kept):
                fh.write(''.join(json.dumps(r) + '\n' for r in kept[i]))
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)              # a resume rewrites only the complete runs
        self.fh = open(path, 'a', encoding='utf-8')

    def add(self, rows: list[dict]) -> None:
        self.fh.write(''.join(json.dumps(r) + '\n' for r in rows))
        self.fh.flush()
        os.fsync(self.fh.fileno())

    def close(self) -> None:
        self.fh.close()
