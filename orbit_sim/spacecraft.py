"""The propulsion model: dry mass, propellant, specific impulse and the rocket equation.

Pure numpy, no rclpy. The truth (``orbit_sim.mission``) burns propellant with
it at every executed impulse; the planner can use the same functions to tell
whether a plan fits in the tank. Impulsive burns: the propellant a burn needs
depends only on |Δv| and the mass before it, so a sequence of burns needs
exactly what one burn of the summed |Δv| would (tested).

Tsiolkovsky's rocket equation (Curtis, *Orbital Mechanics for Engineering
Students*, 3rd ed., eq. 6.1; Vallado, 4th ed., §6.2)::

    Δv = Isp · g0 · ln(m0 / m1)      ⇒      Δm = m0 · (1 − exp(−Δv / (Isp · g0)))

with g0 = 9.80665 m/s² (standard gravity, which defines Isp in seconds).
Units: kg, s, km/s (as the astrodynamics core).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ['G0_MPS2', 'Propulsion', 'exhaust_speed_kms', 'propellant_for_dv_kg',
           'dv_capacity_kms', 'burn_duration_s', 'check_thrust', 'STEERINGS',
           'BUNDLED_PROPULSION', 'DEFAULT_PROPULSION', 'BUNDLED_THRUST_N']

#: How a finite burn points: fixed in the inertial frame along the command, or fixed in
#: the local VNB frame (``orbit_sim.frames``), turning with it.
STEERINGS = ('inertial', 'vnb')

#: Standard gravity (m/s²), the constant that turns Isp in seconds into an exhaust speed.
G0_MPS2 = 9.80665

FloatArray = NDArray[np.float64]


def exhaust_speed_kms(isp_s: ArrayLike) -> FloatArray:
    """Effective exhaust speed Isp · g0 in km/s."""
    return np.asarray(isp_s, dtype=np.float64) * (G0_MPS2 / 1000.0)


def propellant_for_dv_kg(m0_kg: ArrayLike, dv_kms: ArrayLike, isp_s: ArrayLike) -> FloatArray:
    """Propellant (kg) an impulsive burn of |Δv| = ``dv_kms`` takes from mass ``m0_kg``.

    Batch-first: ``(N,)`` masses (and Isp) pair with ``(N,)`` or ``(N, k)`` Δv row by
    row; scalars broadcast. Δm = m0 (1 − exp(−Δv / (Isp g0))); ``expm1`` keeps small
    burns exact.
    """
    dv = np.abs(np.asarray(dv_kms, dtype=np.float64))
    m0 = _leading(np.asarray(m0_kg, dtype=np.float64), dv.ndim)
    ve = _leading(exhaust_speed_kms(isp_s), dv.ndim)
    return m0 * -np.expm1(-dv / ve)


def _leading(x: FloatArray, ndim: int) -> FloatArray:
    """Append axes so a per-row array lines up with the leading axis of an ``ndim`` array."""
    return x.reshape(x.shape + (1,) * (ndim - x.ndim)) if 0 < x.ndim < ndim else x


def dv_capacity_kms(m0_kg: ArrayLike, m_dry_kg: ArrayLike, isp_s: ArrayLike) -> FloatArray:
    """Total Δv (km/s) the propellant on board can deliver: Isp g0 ln(m0 / m_dry)."""
    m0 = np.asarray(m0_kg, dtype=np.float64)
    return exhaust_speed_kms(isp_s) * np.log(m0 / np.asarray(m_dry_kg, dtype=np.float64))


def burn_duration_s(m0_kg: ArrayLike, dv_kms: ArrayLike, isp_s: ArrayLike,
                    thrust_n: ArrayLike) -> FloatArray:
    """Seconds a constant thrust F (N) takes to deliver |Δv| from mass m0 (kg).

    t_b = m0 · Isp g0 · (1 − exp(−Δv / (Isp g0))) / F = (propellant burnt) / (mass flow
    F / (Isp g0)); 0 for an impulsive engine (F = inf). Batched as ``propellant_for_dv_kg``.
    """
    dm = propellant_for_dv_kg(m0_kg, dv_kms, isp_s)
    flow = _leading(np.asarray(thrust_n, dtype=np.float64), dm.ndim) / \
        _leading(np.asarray(isp_s, dtype=np.float64) * G0_MPS2, dm.ndim)
    with np.errstate(divide='ignore', invalid='ignore'):
        return np.where(np.isinf(flow), 0.0, dm / flow)


def check_thrust(thrust_n: float, label: str = 'thrust_n') -> str | None:
    """Why ``thrust_n`` is not an engine thrust (one sentence), or None: > 0 N, or inf."""
    if isinstance(thrust_n, bool) or not isinstance(thrust_n, (int, float, np.floating,
                                                               np.integer)):
        return f'{label}={thrust_n!r} must be a number of newtons (or inf for impulses)'
    if math.isnan(thrust_n) or thrust_n <= 0:
        return f'{label}={thrust_n} must be a positive thrust in N (or inf for impulses)'
    return None


def _check_positive(label: str, value: float, *, allow_zero: bool = False) -> None:
    ok = math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        bound = 'a finite number >= 0' if allow_zero else 'a finite positive number'
        raise ValueError(f'{label}={value} must be {bound}')


@dataclass(frozen=True)
class Propulsion:
    """A spacecraft's propulsion at the start of the mission: dry mass, propellant, Isp.

    ``propellant_kg`` may be 0 (an empty tank: every burn is then refused);
    dry mass and Isp must be positive. ``thrust_n`` is the engine's thrust (N);
    ``inf`` (the default here) means impulsive burns. ``steering`` (``STEERINGS``)
    is how a finite burn points (``orbit_sim.burns``).
    """

    dry_mass_kg: float
    propellant_kg: float
    isp_s: float
    thrust_n: float = math.inf
    steering: str = 'inertial'

    def __post_init__(self) -> None:
        for key in ('dry_mass_kg', 'propellant_kg', 'isp_s'):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating,
                                                                 np.integer)):
                raise ValueError(f'{key}={value!r} must be a number')
            object.__setattr__(self, key, float(value))
        _check_positive('dry_mass_kg', self.dry_mass_kg)
        _check_positive('propellant_kg', self.propellant_kg, allow_zero=True)
        _check_positive('isp_s', self.isp_s)
        reason = check_thrust(self.thrust_n)
        if reason:
            raise ValueError(reason)
        object.__setattr__(self, 'thrust_n', float(self.thrust_n))
        if self.steering not in STEERINGS:
            raise ValueError(f"steering={self.steering!r} must be one of "
                             f"{', '.join(STEERINGS)}")

    @property
    def impulsive(self) -> bool:
        """True for an infinite thrust: burns are impulses."""
        return math.isinf(self.thrust_n)

    @property
    def mass_flow_kgps(self) -> float:
        """Propellant flow F / (Isp g0) at full thrust (kg/s; inf when impulsive)."""
        return self.thrust_n / (self.isp_s * G0_MPS2)

    @property
    def wet_mass_kg(self) -> float:
        """Mass at the start, dry plus propellant (kg)."""
        return self.dry_mass_kg + self.propellant_kg

    @property
    def exhaust_speed_kms(self) -> float:
        return float(exhaust_speed_kms(self.isp_s))

    def dv_capacity_kms(self) -> float:
        """Δv (km/s) the full tank delivers, Isp g0 ln(m_wet / m_dry)."""
        return float(dv_capacity_kms(self.wet_mass_kg, self.dry_mass_kg, self.isp_s))

    def propellant_for_dv_kg(self, dv_kms: ArrayLike) -> FloatArray:
        """Propellant (kg) for a total |Δv| flown from the full tank (batched over ``dv_kms``)."""
        return propellant_for_dv_kg(self.wet_mass_kg, dv_kms, self.isp_s)


# The bundled spacecraft: the same small bus (150 kg dry) with a bipropellant (MMH/MON)
# 400 N engine, Isp 310 s (burns are finite: sat1's 200 m/s at 440 kg take 213 s), and a
# tank per spacecraft sized to 1.6x the largest
# textbook Δv of its three preset goals (orbit_sim.goals.dv_reference_kms):
#   sat1 2.04 km/s (polar_circular)  -> 290 kg, capacity 3.27 km/s (1.60x)
#   sat2 1.76 km/s (raan_circular)   -> 230 kg, capacity 2.83 km/s (1.61x)
#   sat3 1.77 km/s (polar_circular)  -> 235 kg, capacity 2.87 km/s (1.62x)
#   sat4 1.39 km/s (polar_circular)  -> 165 kg, capacity 2.26 km/s (1.62x)
# Why not hydrazine (Isp ~225 s): sat1 would need 510 kg on the same bus (mass ratio 4.4,
# 77 % propellant); at 310 s it is 290 kg (mass ratio 2.9, 66 %). Either way these are
# plane changes of 20-24 degrees, which cost about as much as a whole GTO-to-GEO transfer.
_BUS_DRY_KG = 150.0
_BIPROP_ISP_S = 310.0
#: The bundled engine's thrust (N).
BUNDLED_THRUST_N = 400.0
BUNDLED_PROPULSION: dict[str, Propulsion] = {
    'sat1': Propulsion(_BUS_DRY_KG, 290.0, _BIPROP_ISP_S, BUNDLED_THRUST_N),
    'sat2': Propulsion(_BUS_DRY_KG, 230.0, _BIPROP_ISP_S, BUNDLED_THRUST_N),
    'sat3': Propulsion(_BUS_DRY_KG, 235.0, _BIPROP_ISP_S, BUNDLED_THRUST_N),
    'sat4': Propulsion(_BUS_DRY_KG, 165.0, _BIPROP_ISP_S, BUNDLED_THRUST_N),
}
#: For a spacecraft that is not bundled and names no propulsion: sat1's, the largest tank.
DEFAULT_PROPULSION = BUNDLED_PROPULSION['sat1']
