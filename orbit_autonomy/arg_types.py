"""Argument types the verbs share: ``--thrust-n`` and ``--n-slots``.

A leaf under ``orbit_autonomy.cli`` and ``orbit_autonomy.campaign.args``, which both wire
them: the standard library at import (so building the CLI loads no numba); each type
imports the orbit_sim check it applies when it is called. A bad value is one sentence
(``argparse.ArgumentTypeError``), as argparse prints it.
"""
from __future__ import annotations

import argparse

__all__ = ['thrust_arg', 'n_slots_arg', 'thrust_scale_arg']


def thrust_arg(text: str) -> float:
    """``--thrust-n``: a positive number of newtons or inf (one sentence otherwise)."""
    from orbit_sim.spacecraft import check_thrust
    try:
        value = float(text)
    except ValueError:
        value = text
    reason = check_thrust(value, '--thrust-n')
    if reason:
        raise argparse.ArgumentTypeError(reason)
    return value


def n_slots_arg(text: str) -> int:
    """``--n-slots``: a whole number of slots in the simulator's range (one sentence otherwise)."""
    from orbit_sim.parameters import SIM_PARAMS, check
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'--n-slots must be a whole number of slots, not '
                                         f'{text!r}') from None
    reason = check(next(s for s in SIM_PARAMS if s.name == 'n_slots'), value)
    if reason:
        raise argparse.ArgumentTypeError(reason.replace('n_slots', '--n-slots', 1))
    return value


def thrust_scale_arg(text: str) -> float:
    """``--thrust-scale``: every engine's true thrust over its datasheet's, in the
    simulator's range of ``<sc>.thrust_scale`` (one sentence otherwise)."""
    from orbit_sim.parameters import SIM_SENSOR_PARAMS, check
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'--thrust-scale must be a number, not {text!r}') \
            from None
    reason = check(next(s for s in SIM_SENSOR_PARAMS if s.name.endswith('thrust_scale')), value)
    if reason:
        raise argparse.ArgumentTypeError(reason.replace('<sc>.thrust_scale', '--thrust-scale'))
    return value
