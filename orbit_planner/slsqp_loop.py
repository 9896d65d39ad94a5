"""SLSQP iterations on scipy's compiled routine, without ``minimize``'s per-call wrappers.

The refinement's solves are small (12-100 variables) and take 100-200 iterations each: a
profile of the reproduce plans put ~0.19 ms of every 0.36 ms iteration in the Python around
the solver (``ScalarFunction``'s caching and copies, the constraint and callback wrappers),
more than the compiled flight or the QP. ``slsqp`` runs the same loop as
``scipy.optimize._slsqp_py._minimize_slsqp`` (scipy 1.17): the same calls of the same
compiled routine with the same arrays, so the iterates are the same to the bit (tested:
``test/test_slsqp_loop.py``), and calls the problem's functions directly.

The compiled routine is private to scipy. Where its layout is not the one this loop was
written against (another scipy release, or the routine missing), ``slsqp`` calls
``scipy.optimize.minimize(method='SLSQP')`` with the same problem instead: the same
iterates, only slower. ROS-free: numpy and scipy.
"""
from __future__ import annotations

import math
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


class SlsqpOutcome:
    """Where a solve ended: ``x``, the cost ``fun`` there, ``nit`` iterations and
    ``status`` (scipy's exit mode: 0 converged, 9 iteration limit, others failed)."""

    __slots__ = ('x', 'fun', 'nit', 'status')

    def __init__(self, x: NDArray, fun: float, nit: int, status: int) -> None:
        self.x, self.fun, self.nit, self.status = x, fun, nit, status


def slsqp(fun: Callable[[NDArray], float], grad: Callable[[NDArray], NDArray],
          cons: Callable[[NDArray], NDArray], cons_jac: Callable[[NDArray], NDArray],
          x0: NDArray, lower: NDArray, upper: NDArray, *, maxiter: int, ftol: float,
          on_iterate: Callable[[NDArray], None] | None = None,
          lean: bool | None = None) -> SlsqpOutcome:
    """Minimise ``fun`` subject to ``cons(x) >= 0`` and ``lower <= x <= upper`` (±inf: no
    bound) by SLSQP from ``x0``, as ``scipy.optimize.minimize`` with ``method='SLSQP'``,
    ``jac=grad``, one inequality constraint ``{'fun': cons, 'jac': cons_jac}``,
    ``maxiter`` and ``ftol``. ``on_iterate(x)`` is called after every iteration (the
    callback; an exception it raises ends the solve and propagates). ``lean``: force the
    lean loop (True) or ``minimize`` (False); None takes the lean loop where it runs.
    """
    lower = np.asarray(lower, dtype=np.float64)
    upper = np.asarray(upper, dtype=np.float64)
    if lean is None:
        lean = LEAN
    if not lean:
        return _with_minimize(fun, grad, cons, cons_jac, x0, lower, upper, maxiter, ftol,
                              on_iterate)
    if _routine is None:
        raise RuntimeError('scipy has no compiled SLSQP routine to drive here')
    x = np.clip(np.asarray(x0, dtype=np.float64).reshape(-1).copy(), lower, upper)
    n = x.size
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
    # As scipy: the cost and its gradient at x clipped to the bounds (the routine can step
    # an ULP outside them), the constraints at x itself.
    fx = float(fun(np.clip(x, lower, upper)))
    g = np.asarray(grad(np.clip(x, lower, upper)), dtype=np.float64)
    C[:m] = cons_jac(x)
    d[:m] = d0
    iter_prev = 0
    while True:
        _routine(state, fx, g, C, d, x, mult, xl, xu, buffer, indices)
        mode = state['mode']
        if mode == 1:                  # the cost and constraints at the new x
            fx = float(fun(np.clip(x, lower, upper)))
            d[:m] = cons(x)
        elif mode == -1:               # their gradients
            g = np.asarray(grad(np.clip(x, lower, upper)), dtype=np.float64)
            C[:m] = cons_jac(x)
        if state['iter'] > iter_prev and on_iterate is not None:
            on_iterate(x.copy())
        if abs(mode) != 1:
            break
        iter_prev = state['iter']
    return SlsqpOutcome(x, fx, int(state['iter']), int(state['mode']))


def _with_minimize(fun, grad, cons, cons_jac, x0, lower, upper, maxiter, ftol, on_iterate):
    """The same solve through ``scipy.optimize.minimize``."""
    from scipy.optimize import minimize
    bounds = [(None if math.isinf(lo) else lo, None if math.isinf(up) else up)
              for lo, up in zip(lower, upper)]
    res = minimize(fun, x0, jac=grad, method='SLSQP', bounds=bounds,
                   constraints=[{'type': 'ineq', 'fun': cons, 'jac': cons_jac}],
                   callback=(lambda xk: on_iterate(np.array(xk))) if on_iterate else None,
                   options={'maxiter': maxiter, 'ftol': ftol})
    return SlsqpOutcome(res.x, float(res.fun), int(res.nit), int(res.status))
