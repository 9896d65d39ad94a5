"""A campaign's figures: distributions and CDFs of the true final fitness and of Δv.

matplotlib is imported when a figure is drawn, never at import.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = ['make_campaign_figures']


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
        every = np.array([r[key] for r in rows], dtype=float)
        if every.size == 0:
            plt.close(fig)
            continue
        bins = (np.geomspace(max(every.min(), 1e-5), every.max() * 1.01, 40) if logx
                else np.linspace(every.min(), every.max() + 1e-9, 40))   # shared by the modes
        for mode in cfg.modes:
            vals = np.sort([r[key] for r in rows if r['mode'] == mode])
            if vals.size == 0:
                continue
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
