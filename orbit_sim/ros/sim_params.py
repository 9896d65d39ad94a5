"""The simulator node's per-spacecraft parameters: elements, propulsion, the engine's true
thrust and the GNSS receiver (``orbit_sim.parameters``), declared on the node and turned
into the core's objects. Every message names the parameter and the value that is wrong."""
from __future__ import annotations

import math
from dataclasses import replace

from orbit_sim.gnss import GnssConfig, check_outages
from orbit_sim.parameters import ParamSpec, craft_specs, sensor_specs
from orbit_sim.ros.node_params import declare, descriptor
from orbit_sim.scenario import DEFAULT_SPACECRAFT, Spacecraft, validate_name
from orbit_sim.spacecraft import DEFAULT_PROPULSION, Propulsion

__all__ = ['spacecraft_from_parameters', 'sensors_from_parameters']

_ELEMENT_KEYS = ('a_km', 'e', 'i_deg', 'raan_deg', 'argp_deg', 'nu_deg')
_PROPULSION_KEYS = ('dry_mass_kg', 'propellant_kg', 'isp_s', 'thrust_n')
BUNDLED = {s.name: s for s in DEFAULT_SPACECRAFT}


def _float_param(node, name: str, default: float, spec: ParamSpec) -> float:
    """A float parameter that also takes an integer (``-p sat1.propellant_kg:=200``)."""
    value = node.declare_parameter(name, float(default), descriptor(spec)).value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f'{name}={value!r} must be a number')
    return float(value)


def spacecraft_from_parameters(node, name: str) -> Spacecraft:
    """``<name>.<element>`` and ``<name>.<propulsion>``, defaulting to the bundled values."""
    validate_name(name)
    base = BUNDLED.get(name)
    cspecs = {s.name.split('.', 1)[1]: s for s in craft_specs(name, {})}
    vals: dict[str, float] = {}
    missing = []
    for key in _ELEMENT_KEYS:
        if base is None:
            # No default: the value stays None (not set) unless the user gives it.
            raw = node.declare_parameter(f'{name}.{key}', None, descriptor(cspecs[key])).value
            if raw is None:
                missing.append(f'{name}.{key}')
                continue
            if isinstance(raw, bool) or not isinstance(raw, (int, float)):
                raise ValueError(f'{name}.{key}={raw!r} must be a number')
            vals[key] = float(raw)
        else:
            vals[key] = _float_param(node, f'{name}.{key}', getattr(base, key), cspecs[key])
    if missing:
        raise ValueError(f'spacecraft {name!r} is not bundled, so its elements must be '
                         f'given; {", ".join(missing)} are not set')
    for key, value in vals.items():
        if not math.isfinite(value):
            raise ValueError(f'{name}.{key}={value} is not a finite number')
    prop0 = base.propulsion if base is not None else DEFAULT_PROPULSION
    prop_vals = {key: _float_param(node, f'{name}.{key}', getattr(prop0, key), cspecs[key])
                 for key in _PROPULSION_KEYS}
    steering = cspecs['steering']
    prop_vals['steering'] = declare(node, [replace(steering, name=f'{name}.steering',
                                                   default=prop0.steering)])[f'{name}.steering']
    try:
        propulsion = Propulsion(**prop_vals)
    except ValueError as exc:
        raise ValueError(f'{name}.{exc}') from None
    return Spacecraft(name, **vals, propulsion=propulsion)


def sensors_from_parameters(node, name: str) -> tuple[float, GnssConfig]:
    """``<name>.thrust_scale`` and the ``<name>.gnss_*`` receiver settings."""
    v = declare(node, sensor_specs(name))
    key = f'{name}.'
    outages = v[key + 'gnss_outages_s'] or []
    try:
        windows = check_outages(outages)
    except ValueError as exc:
        raise ValueError(f'{name}.{exc}') from None
    config = GnssConfig(v[key + 'gnss_position_sigma_m'], v[key + 'gnss_velocity_sigma_mps'],
                        v[key + 'gnss_period_s'], windows, v[key + 'gnss_outlier_prob'],
                        v[key + 'gnss_outlier_m'])
    return v[key + 'thrust_scale'], config
