"""ROS adapter for ``orbit_sim.parameters``: descriptors, declaration and the on-set guard.

``declare`` gives every parameter its ``ParameterDescriptor`` (description with
the unit, ``FloatingPointRange``/``IntegerRange`` where one exists, ``read_only``)
and checks the start-up values with the same ``check`` a run-time set gets:
a bad value stops start-up with one sentence (``ValueError``, exit 2).
``guard`` installs the on-set callback: out-of-range and inconsistent values
are refused with the reason, which ``ros2 param set`` prints.
"""
from __future__ import annotations

import difflib
import math
from typing import Any, Callable, Iterable, Mapping

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.parameter import Parameter

from orbit_sim.parameters import ParamSpec, check

__all__ = ['descriptor', 'declare', 'guard', 'describe_builtin', 'unknown_overrides',
           'warn_unknown_overrides']

#: ROS parameter type numbers (rcl_interfaces/ParameterType) by our type names.
_TYPES = {'bool': 1, 'integer': 2, 'double': 3, 'string': 4, 'bool_array': 6,
          'integer_array': 7, 'double_array': 8, 'string_array': 9}


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The descriptor ``ros2 param describe`` shows for ``spec``."""
    unit = f' [{spec.unit}]' if spec.unit and spec.unit not in ('1', '') else ''
    d = ParameterDescriptor(description=spec.description + unit, read_only=spec.read_only,
                            additional_constraints=spec.constraints,
                            dynamic_typing=spec.number or spec.default is None)
    int_unset = isinstance(spec.unset, int) and not isinstance(spec.unset, bool)
    if spec.range is not None and (spec.unset is None or (spec.integer_range and int_unset)):
        lo, hi = spec.range
        if int_unset:                     # 0 = not set: in the range ROS checks, the rest ours
            lo = min(lo, spec.unset)
        if spec.integer_range:
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
        elif not spec.number:
            # A number parameter takes ints too (dynamic typing): ROS applies a float range
            # only to doubles, so its range is checked by ``check`` (and stated above).
            d.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                         to_value=float(hi), step=0.0)]
    return d


def _plain(value: Any) -> Any:
    """A parameter value as plain Python (arrays as lists)."""
    if hasattr(value, 'tolist'):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    return value


def declare(node, specs: Iterable[ParamSpec]) -> dict[str, Any]:
    """Declare ``specs`` on ``node``; the values, checked (ValueError with one sentence)."""
    values = {}
    for s in specs:
        default = _plain(s.default)
        try:
            value = node.declare_parameter(s.name, default, descriptor(s)).value
        except Exception as exc:          # rclpy's range check: say it our way
            if type(exc).__name__ == 'InvalidParameterValueException':
                given = node._parameter_overrides.get(s.name)
                raise ValueError(check(s, given.value if given is not None else None)
                                 or str(exc)) from None
            raise
        value = _plain(value)
        reason = check(s, value)
        if reason:
            raise ValueError(reason)
        if s.number and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        values[s.name] = value
    return values


def guard(node, specs: Iterable[ParamSpec], *,
          consistent: Callable[[dict[str, Any]], None] | None = None,
          applied: Callable[[dict[str, Any]], None] | None = None) -> None:
    """Refuse bad sets with the reason; call ``applied(changed)`` after a good one.

    ``consistent(values)`` gets every parameter's value as it would be after the
    set and raises ``ValueError`` (one sentence) for a combination that cannot
    work (e.g. elite >= pop_size, a custom goal without a target).
    """
    table = {s.name: s for s in specs}

    def on_set(params: list[Parameter]) -> SetParametersResult:
        new = {}
        for prm in params:
            s = table.get(prm.name)
            if s is None:
                continue
            value = _plain(prm.value)
            reason = check(s, value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            new[prm.name] = float(value) if s.number and isinstance(value, int) else value
        if new and consistent is not None:
            merged = {n: _plain(node.get_parameter(n).value) for n in table
                      if node.has_parameter(n)}
            merged.update(new)
            try:
                consistent(merged)
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)
    if applied is not None:
        def post_set(params: list[Parameter]) -> None:
            changed = {p.name: _plain(p.value) for p in params if p.name in table}
            if changed:
                applied(changed)
        node.add_post_set_parameters_callback(post_set)


def default_sim_time(node) -> None:
    """use_sim_time true for this node, but only as a default, then ``describe_builtin``.

    rclpy declares use_sim_time before the node can, so the given overrides are
    looked at: the command line (-p use_sim_time:=false) and constructor
    overrides still win.
    """
    if 'use_sim_time' not in node._parameter_overrides:
        node.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, True)])
    describe_builtin(node)


def describe_builtin(node) -> None:
    """Descriptions for the parameters rclpy declares itself (use_sim_time, …)."""
    texts = {
        'use_sim_time': 'follow /clock (sim time) instead of the system clock',
        'start_type_description_service': 'serve ~/get_type_description (rclpy)',
    }
    for name, text in texts.items():
        if node.has_parameter(name):
            # describe_parameter returns the stored descriptor; set_descriptor would refuse
            # the read-only start_type_description_service, so the text is set in place.
            node.describe_parameter(name).description = text


def number(value: Any) -> float:
    """A float from a parameter that may hold an int; NaN for anything else."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return math.nan
    return float(value)


def merged_values(node, specs: Iterable[ParamSpec]) -> Mapping[str, Any]:
    """The current values of ``specs`` on ``node``."""
    return {s.name: _plain(node.get_parameter(s.name).value) for s in specs}


def unknown_overrides(given: Iterable[str], known: Iterable[str]) -> list[tuple[str, str]]:
    """The ``given`` parameter names that are not ``known``, each with the closest known one
    (``difflib``; '' when none is close), sorted by name."""
    known = sorted(set(known))
    return [(name, next(iter(difflib.get_close_matches(name, known, n=1)), ''))
            for name in sorted(set(given) - set(known))]


def warn_unknown_overrides(node) -> list[str]:
    """One WARN per parameter given on the command line or in a parameters file that the
    node never declared (ROS ignores it silently); returns the unknown names."""
    known = node.list_parameters([], 0).names
    unknown = unknown_overrides(node._parameter_overrides, known)
    for name, closest in unknown:
        hint = f"; did you mean '{closest}'?" if closest else ''
        node.get_logger().warning(
            f"unknown parameter '{name}' ignored: {node.get_fully_qualified_name()} has no "
            f'such parameter{hint}')
    return [name for name, _ in unknown]
