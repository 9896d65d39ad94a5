"""The results file (JSON Lines): a header with the settings, then whole runs; and resume."""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Iterable

from orbit_autonomy.campaign.config import CampaignConfig

__all__ = ['RESULTS_NAME', 'FORMAT_VERSION', 'read_results', 'ResultsFile', 'kept_runs']

RESULTS_NAME = 'results.jsonl'
FORMAT_VERSION = 1


def read_results(path: Path) -> tuple[dict | None, list[dict]]:
    """Header and rows of a results file; a torn last line (a killed writer) is dropped."""
    header, rows = None, []
    with open(path, encoding='utf-8') as fh:
        for line in fh:
            try:
                obj = json.loads(line)
            except json.JSONDecodeError:
                break                      # the line being written when the process died
            if not line.endswith('\n'):
                break
            if header is None:
                if 'campaign' not in obj:
                    raise ValueError(f'{path} is not a campaign results file')
                header = obj
            else:
                rows.append(obj)
    return header, rows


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
    without a header or with other settings: one sentence each (ValueError).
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
    want = json.loads(json.dumps(cfg.header()))
    if header['campaign'] != want:
        diff = sorted(k for k in want if want[k] != header['campaign'].get(k))
        raise ValueError(f'{path} was written with other settings ({", ".join(diff)}); '
                         'resume with the same options')
    return complete_runs(cfg, rows)


class ResultsFile:
    """Appends whole runs: one write, flush and fsync per run."""

    def __init__(self, path: Path, cfg: CampaignConfig, kept: dict[int, list[dict]]) -> None:
        tmp = path.with_suffix('.tmp')
        with open(tmp, 'w', encoding='utf-8') as fh:
            fh.write(json.dumps({'campaign': cfg.header(), 'runs': cfg.runs,
                                 'version': FORMAT_VERSION}) + '\n')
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
