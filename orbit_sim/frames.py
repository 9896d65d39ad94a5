"""Local orbital frames, batched in pure numpy (no rclpy).

VNB ("velocity, normal, binormal"), the frame flight-dynamics tools such as
GMAT and STK use for impulsive burns: V along the inertial velocity, N along
the orbit normal h = r × v, B = V × N (outward radial for a circular orbit).
Right-handed and orthonormal for any state with r × v ≠ 0.

Shapes: ``r_km``, ``v_kms`` and ``dv`` are ``(N, 3)`` or ``(3,)``; the basis is
``(N, 3, 3)`` with rows V, N, B expressed in the inertial frame.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from orbit_sim.dynamics import _cross

__all__ = ['FRAMES', 'vnb_basis', 'vnb_to_eci', 'eci_to_vnb']

#: Frames a plan can be encoded in: the inertial frame (the paper) or local VNB.
FRAMES = ('eci', 'vnb')


def vnb_basis(r_km: ArrayLike, v_kms: ArrayLike) -> NDArray[np.float64]:
    """Rows V, N, B of the local frame at each state, ``(N, 3, 3)`` (or ``(3, 3)``)."""
    r = np.asarray(r_km, dtype=np.float64)
    v = np.asarray(v_kms, dtype=np.float64)
    single = r.ndim == 1
    r, v = np.atleast_2d(r), np.atleast_2d(v)
    with np.errstate(all='ignore'):
        vhat = v / np.linalg.norm(v, axis=1, keepdims=True)
        h = _cross(r, v)
        nhat = h / np.linalg.norm(h, axis=1, keepdims=True)
        bhat = _cross(vhat, nhat)
    basis = np.stack([vhat, nhat, bhat], axis=1)
    return basis[0] if single else basis


def vnb_to_eci(r_km: ArrayLike, v_kms: ArrayLike, dv_vnb: ArrayLike) -> NDArray[np.float64]:
    """Δv given in each state's VNB frame, expressed in the inertial frame (same units)."""
    basis = vnb_basis(r_km, v_kms)
    dv = np.asarray(dv_vnb, dtype=np.float64)
    return np.einsum('...ij,...i->...j', basis, dv)


def eci_to_vnb(r_km: ArrayLike, v_kms: ArrayLike, dv_eci: ArrayLike) -> NDArray[np.float64]:
    """Inertial Δv expressed in each state's VNB frame (the inverse of ``vnb_to_eci``)."""
    basis = vnb_basis(r_km, v_kms)
    dv = np.asarray(dv_eci, dtype=np.float64)
    return np.einsum('...ij,...j->...i', basis, dv)
