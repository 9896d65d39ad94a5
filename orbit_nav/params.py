"""The ``orbit_nav`` node's parameters as data (pure, no rclpy), like
``orbit_sim.parameters``: the node declares from this table and the parameter reference
page renders it."""
from __future__ import annotations

from orbit_nav.filter import FilterConfig
from orbit_sim.parameters import ParamSpec

__all__ = ['NAV_PARAMS', 'filter_config']

_RO = dict(read_only=True)
_F = FilterConfig()

NAV_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec('spacecraft', '', "the spacecraft navigated ('' = the namespace's last part)",
              doc_default="'' (namespace)", **_RO),
    ParamSpec('dynamics', 'j2', "the filter's force model (give it the truth's: the "
              'unmodelled rest goes in process_noise_mps2)', choices=('two_body', 'j2'), **_RO),
    ParamSpec('process_noise_mps2', _F.accel_sigma_kms2 * 1000.0, '1σ of the unmodelled '
              'acceleration, a white noise', 'm/s²', (0.0, 1.0), **_RO),
    ParamSpec('thrust_scale_sigma', _F.scale_sigma0, "1σ of the engine's thrust scale at the "
              'start (0 = trust the datasheet, no calibration)', '1', (0.0, 1.0), **_RO),
    ParamSpec('gate_prob', _F.gate_prob, 'χ²(6) gate: a fix whose NIS is beyond this '
              "probability's quantile is rejected", '1', (0.5, 0.9999999), **_RO),
    ParamSpec('exec_error_magnitude', 0.0, 'execution error the burns are flown with: 1σ '
              'relative error of |Δv| (as the planner is told)', '1', (0.0, 1.0), **_RO),
    ParamSpec('exec_error_pointing_deg', 0.0, 'execution error: 1σ pointing error', 'deg',
              (0.0, 90.0), **_RO),
    ParamSpec('diagnostics_period_s', 60.0, 'sim seconds between /diagnostics (and at every '
              'rejected fix or reset)', 's', (0.001, 1e6), **_RO),
    ParamSpec('autostart', True, 'configure and activate at once (false: wait for the '
              'lifecycle transitions)', **_RO),
)


def filter_config(values: dict) -> FilterConfig:
    """The filter's settings from the node's parameter values."""
    return FilterConfig(accel_sigma_kms2=values['process_noise_mps2'] / 1000.0,
                        scale_sigma0=values['thrust_scale_sigma'],
                        gate_prob=values['gate_prob'], truth_model=values['dynamics'])
