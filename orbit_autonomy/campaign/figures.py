"""A campaign's figures: distributions and CDFs of the true final fitness and of Δv.

matplotlib is imported when a figure is drawn, never at import.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = ['make_campaign_figures', 'shared_bins']

#: The smallest fitness the log axis shows (a fitness of 0 or 1e-15 is drawn here).
FITNESS_FLOOR = 1e-6


def shared_bins(values, *, log: bool, n: int = 40) -> np.ndarray:
    """``n`` increasing bin edges covering ``values`` (finite ones), shared by the modes.

    Values that are all equal (one run, or every spacecraft already on its goal)
    get a bin around them instead of an empty range; on a log axis, values below
    ``FITNESS_FLOOR`` are drawn at the floor.
    """
    a = np.asarray(values, dtype=float)
    a = a[np.isfinite(a)]
    if log:
        a = np.maximum(a, FITNESS_FLOOR)
        lo, hi = (float(a.min()), float(a.max())) if a.size else (FITNESS_FLOOR, 1.0)
        return np.geomspace(lo, max(hi, lo * 1.01) * 1.01, n)
    lo, hi = (float(a.min()), float(a.max())) if a.size else (0.0, 1.0)
    pad = max(abs(lo), abs(hi), 1e-3) * 1e-2 if hi - lo < 1e-9 * max(1.0, abs(hi)) else 0.0
    return np.linspace(lo - pad, hi + pad + 1e-9 * max(1.0, abs(hi)), n)


def _values(rows: Sequence[dict], key: str, mode: str | None = None) -> np.ndarray:
    """The finite values of ``key`` (of one mode), sorted; an idle spacecraft's None left out."""
    a = np.array([r[key] for r in rows if (mode is None or r['mode'] == mode)
                  and r[key] is not None], dtype=float)
    return np.sort(a[np.isfinite(a)])


def make_campaign_figures(rows: Sequence[dict], cfg, out: Path) -> list[Path]:
    """Distributions and CDFs of the true final fitness and of Δv, one curve per mode."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    paths = []
    for key, label, fname, logx in (
            ('fitness', 'true final fitness', 'campaign_fitness.png', True),
            ('dv_used_kms', 'Δv used [km/s]', 'campaign_dv.png', False)):
        fig, (ax_h, ax_c) = plt.subplots(1, 2, figsize=(11, 4.2))
        every = _values(rows, key)
        if every.size == 0:
            plt.close(fig)
            continue
        bins = shared_bins(every, log=logx)
        for mode in cfg.modes:
            vals = _values(rows, key, mode)
            if vals.size == 0:
                continue
            if logx:
                vals = np.maximum(vals, FITNESS_FLOOR)
            ax_h.hist(vals, bins=bins, alpha=0.55, label=f'{mode} ({vals.size})')
            ax_c.step(vals, np.arange(1, vals.size + 1) / vals.size, where='post', label=mode)
        for ax in (ax_h, ax_c):
            ax.set_xlabel(label)
            if logx:
                ax.set_xscale('log')
            ax.grid(alpha=0.3)
        if key == 'fitness':
            for ax in (ax_h, ax_c):
                ax.axvline(cfg.tolerance, color='k', ls='--', lw=1, label='tolerance')
        ax_h.set_ylabel('spacecraft-runs')
        ax_c.set_ylabel('fraction ≤ x')
        ax_c.legend()
        fig.suptitle(f'{label}: {len({r["run"] for r in rows})} runs, goal {cfg.goal}, truth '
                     f'{cfg.truth_model}')
        fig.tight_layout()
        path = out / fname
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths
