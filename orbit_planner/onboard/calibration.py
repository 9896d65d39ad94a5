"""The engine as the navigation estimates it: its thrust scale (true thrust over the
datasheet's, ``orbit_nav``'s estimate) turned into the settings the plans fly and the
commands the engine is sent. Numpy only.

Plans fly the calibrated thrust and burns of at most the largest command times the scale
(the simulator caps what is asked, ``max_burn_kms``, not what is delivered); each command
asks for the planned Δv over the scale, so that the engine delivers the planned Δv. The
cycle's ``commanded`` keeps the planned (delivered) Δv.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from orbit_planner.types import Command, GAConfig

__all__ = ['EngineCalibration']


class EngineCalibration:
    """The datasheet settings of a cycle's engine and the thrust scale now."""

    def __init__(self, ga_config: GAConfig) -> None:
        self.scale = 1.0
        self._nominal = (ga_config.engine, ga_config.max_burn_kms)

    def renominal(self, ga_config: GAConfig) -> GAConfig:
        """New datasheet settings (a parameter set); them at the scale now."""
        self._nominal = (ga_config.engine, ga_config.max_burn_kms)
        return self.calibrated(ga_config, self.scale)

    def nominal(self, ga_config: GAConfig) -> GAConfig:
        """``ga_config`` at the datasheet (scale 1), the scale kept as it is."""
        engine, max_burn_kms = self._nominal
        return replace(ga_config, engine=engine, max_burn_kms=max_burn_kms)

    def calibrated(self, ga_config: GAConfig, scale: float) -> GAConfig:
        """``ga_config`` at thrust scale ``scale``, which is kept; ValueError, one sentence,
        outside (0.1, 10)."""
        scale = float(scale)
        if not (math.isfinite(scale) and 0.1 < scale < 10.0):
            raise ValueError(f'a thrust scale must be in (0.1, 10), not {scale}')
        self.scale = scale
        engine, max_burn_kms = self._nominal
        if engine is not None:
            thrust_n, isp_s, m0 = engine
            engine = (thrust_n * scale, isp_s, m0)
        return replace(ga_config, engine=engine, max_burn_kms=max_burn_kms * scale)

    def command(self, cmd: Command) -> Command:
        """``cmd`` as the engine must be asked: the planned Δv over the thrust scale, never
        above the largest command (a refined burn at its cap, over a scale, can land a
        rounding above it, and the simulator refuses that)."""
        if self.scale == 1.0:
            return cmd
        dv = cmd.dv_kms / self.scale
        limit = self._nominal[1]
        size = float(np.linalg.norm(dv))
        if size > limit:
            dv = dv * (limit / size)
        return Command(cmd.slot, cmd.t_s, dv)
