"""SLSQP iterations on scipy's compiled routine, without ``minimize``'s per-call wrappers.

The refinement's solves are small (12-100 variables) and take 100-200 iterations each: a
profile of the reproduce plans put ~0.19 ms of every 0.36 ms iteration in the Python around
the solver (``ScalarFunction``'s caching and copies, the constraint and callback wrappers),
more than the compiled flight or the QP. ``slsqp`` runs the same loop as
``scipy.optimize._slsqp_py._minimize_slsqp`` (scipy 1.17): the same calls of the same
compiled routine with the same arrays, so the iterates are the same to the bit (tested:
``test/test_slsqp_loop.py``), and calls the problem's functions directly.

The compiled routine is private to scipy, so the loop is gated by scipy's release: on a
release not in ``LEAN_RELEASES`` (or without the routine) ``slsqp`` calls
``scipy.optimize.minimize(method='SLSQP')`` with the same problem instead: the same
iterates, only slower. ROS-free: numpy and scipy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy
from numpy.typing import NDArray

__all__ = ['slsqp', 'LEAN', 'LEAN_RELEASES', 'SlsqpOutcome']

#: The scipy releases whose compiled SLSQP routine this loop drives (the C routine and its
#: state dictionary of 1.17; 1.16 translated it from Fortran, later releases may change it).
LEAN_RELEASES = ('1.17',)

try:
    from scipy.optimize._slsqplib import slsqp as _routine
except ImportError:  # pragma: no cover - depends on the scipy release
    _routine = None

#: True where the lean loop runs (else ``minimize``).
LEAN = _routine is not None and \
    '.'.join(scipy.__version__.split('.')[:2]) in LEAN_RELEASES


Vector = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class SlsqpOutcome:
    """Where a solve ended: ``x``, the cost ``fun`` there, ``nit`` iterations and
    ``status`` (scipy's exit mode: 0 converged, 9 iteration limit, others failed)."""

    x: Vector
    fun: float
    nit: int
    status: int


def slsqp(fun: Callable[[Vector], float], grad: Callable[[Vector], Vector],
          cons: Callable[[Vector], Vector], cons_jac: Callable[[Vector], NDArray[np.float64]],
          x0: Vector, lower: Vector, upper: Vector, *, maxiter: int, ftol: float,
          on_iterate: Callable[[Vector], None] | None = None,
          lean: bool | None = None) -> SlsqpOutcome:
    """Minimise ``fun`` subject to ``cons(x) >= 0`` and ``lower <= x <= upper`` (±inf: no
    bound) by SLSQP from ``x0``, as ``scipy.optimize.minimize`` with ``method='SLSQP'``,
    ``jac=grad``, one inequality constraint ``{'fun': cons, 'jac': cons_jac}``,
    ``maxiter`` and ``ftol``. ``on_iterate(x)`` is called after every iteration (the
    callback; an exception it raises ends the solve and propagates, StopIteration too,
    which ``minimize`` would take as a halt). ``lean``: force the lean loop (True) or
    ``minimize`` (False); None takes the lean loop where it runs. ``lower``, ``upper``
    and ``grad(x)`` have the shape of ``x0`` (checked: the compiled routine reads them
    unchecked).
    """
    x = np.asarray(x0, dtype=np.float64).reshape(-1)
    n = x.size
    lower = np.asarray(lower, dtype=np.float64)
    upper = np.asarray(upper, dtype=np.float64)
    if lower.shape != (n,) or upper.shape != (n,):
        raise ValueError(f'SLSQP bounds must have {n} entries like x0, got '
                         f'{lower.shape} and {upper.shape}')
    if np.any(lower > upper):
        raise ValueError(f'SLSQP lower bound above its upper bound at variable '
                         f'{int(np.argmax(lower > upper))}')
    if lean is None:
        lean = LEAN
    if not lean:
        return _with_minimize(fun, grad, cons, cons_jac, x0, lower, upper, maxiter, ftol,
                              on_iterate)
    if _routine is None:
        raise RuntimeError('scipy has no compiled SLSQP routine to drive here')
    x = np.clip(x, lower, upper)               # a new array, as scipy's first step
    d0 = np.atleast_1d(np.asarray(cons(x), dtype=np.float64))
    m = d0.size
    # The routine marks infinite bounds with NaN.
    xl = np.where(np.isfinite(lower), lower, np.nan)
    xu = np.where(np.isfinite(upper), upper, np.nan)
    state = {'acc': float(ftol), 'alpha': 0.0, 'f0': 0.0, 'gs': 0.0, 'h1': 0.0, 'h2': 0.0,
             'h3': 0.0, 'h4': 0.0, 't': 0.0, 't0': 0.0, 'tol': 10.0 * float(ftol),
             'exact': 0, 'inconsistent': 0, 'reset': 0, 'iter': 0, 'itermax': int(maxiter),
             'line': 0, 'm': m, 'meq': 0, 'mode': 0, 'n': n}
    indices = np.zeros(max(m + 2 * n + 2, 1), dtype=np.int32)
    # scipy's worst-case workspace (SLSQP, LSQ, LSEI, LDP and NNLS) with no equalities.
    size = n * (n + 1) // 2 + 3 * m * n + 9 * m + 8 * n * n + 35 * n + 28
    if m == 0:
        size += 2 * n * (n + 1)
    buffer = np.zeros(max(size, 1), dtype=np.float64)
    mult = np.zeros(max(1, m + 2 * n + 2), dtype=np.float64)
    C = np.zeros((max(1, m), n), dtype=np.float64, order='F')
    d = np.zeros(max(1, m), dtype=np.float64)
    # As scipy's loop: every call at x itself (x0 is clipped to the bounds above).
    fx = float(fun(x))
    g = _gradient(grad, x, n)
    C[:m] = cons_jac(x)
    d[:m] = d0
    iter_prev = 0
    while True:
        _routine(state, fx, g, C, d, x, mult, xl, xu, buffer, indices)
        mode = state['mode']
        if mode == 1:                  # the cost and constraints at the new x
            fx = float(fun(x))
            d[:m] = cons(x)
        elif mode == -1:               # their gradients
            g = _gradient(grad, x, n)
            C[:m] = cons_jac(x)
        if state['iter'] > iter_prev and on_iterate is not None:
            on_iterate(x.copy())
        if abs(mode) != 1:
            break
        iter_prev = state['iter']
    return SlsqpOutcome(x, fx, int(state['iter']), int(state['mode']))


def _gradient(grad: Callable[[Vector], Vector], x: Vector, n: int) -> Vector:
    """``grad(x)`` as the routine reads it: n contiguous float64 values."""
    g = np.ascontiguousarray(grad(x), dtype=np.float64)
    if g.shape != (n,):
        raise ValueError(f'the SLSQP gradient must have {n} entries, got shape {g.shape}')
    return g


def _with_minimize(fun, grad, cons, cons_jac, x0, lower, upper, maxiter, ftol, on_iterate):
    """The same solve through ``scipy.optimize.minimize``."""
    from scipy.optimize import minimize
    bounds = [(None if math.isinf(lo) else lo, None if math.isinf(up) else up)
              for lo, up in zip(lower, upper)]
    res = minimize(fun, x0, jac=grad, method='SLSQP', bounds=bounds,
                   constraints=[{'type': 'ineq', 'fun': cons, 'jac': cons_jac}],
                   callback=on_iterate,
                   options={'maxiter': maxiter, 'ftol': ftol})
    return SlsqpOutcome(res.x, float(res.fun), int(res.nit), int(res.status))
