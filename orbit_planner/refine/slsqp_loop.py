"""SLSQP iterations on scipy's compiled routine, without ``minimize``'s per-call wrappers.

The refinement's solves are small (12-100 variables) and take 100-200 iterations each: a
profile of the reproduce plans put ~0.19 ms of every 0.36 ms iteration in the Python around
the solver (``ScalarFunction``'s caching and copies, the constraint and callback wrappers),
more than the compiled flight or the QP. ``slsqp`` runs the same loop as
``scipy.optimize._slsqp_py._minimize_slsqp`` (scipy 1.17): the same calls of the same
compiled routine with the same arrays, so the iterates are the same to the bit (tested:
``test/test_slsqp_loop.py``), and calls the problem's functions directly.

The compiled routine is private to scipy, so the loop is not trusted by scipy's release
number: at import it solves a textbook problem (scipy's own SLSQP tutorial case, with
inequalities and bounds) both ways, and the lean loop runs only where the two give the
same iterates to the bit (``LEAN``). Elsewhere, and from the first call in which the
routine raises (a warning says so once), ``slsqp`` calls
``scipy.optimize.minimize(method='SLSQP')`` with the same problem instead: the same
iterates, only slower. ``EXIT_MODES`` names scipy's exit modes. ROS-free: numpy and scipy.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy
from numpy.typing import NDArray

__all__ = ['slsqp', 'LEAN', 'EXIT_MODES', 'SlsqpOutcome', 'self_test']

#: SLSQP's exit modes (scipy's ``_slsqp_py`` messages): 0 converged, 9 the iteration limit,
#: the others failures of the search or of its QP.
EXIT_MODES = {
    0: 'converged',
    2: 'more equality constraints than independent variables',
    3: 'more than 3*n iterations in the LSQ subproblem',
    4: 'inequality constraints incompatible',
    5: 'singular matrix E in the LSQ subproblem',
    6: 'singular matrix C in the LSQ subproblem',
    7: 'rank-deficient equality constraint subproblem (HFTI)',
    8: 'positive directional derivative in the line search',
    9: 'iteration limit reached',
}

try:
    from scipy.optimize._slsqplib import slsqp as _routine
except ImportError:  # pragma: no cover - depends on the scipy release
    _routine = None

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
    which ``minimize`` would take as a halt). ``lean``: the lean loop (True; a
    RuntimeError where it did not pass its self-test) or ``minimize`` (False); None takes
    the lean loop where it runs. A routine that raises is taken as broken: this solve and
    every later one go through ``minimize``. ``lower``, ``upper``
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
    elif lean and not LEAN:
        raise RuntimeError(f'the lean SLSQP loop did not pass its self-test on scipy '
                           f'{scipy.__version__}, or was disabled after its routine raised; '
                           'leave lean unset to take minimize')
    if not lean:
        return _with_minimize(fun, grad, cons, cons_jac, x0, lower, upper, maxiter, ftol,
                              on_iterate)
    try:
        return _lean(fun, grad, cons, cons_jac, x, lower, upper, maxiter, ftol, on_iterate)
    except _RoutineFailed as exc:
        _disable(exc.__cause__)
        return _with_minimize(fun, grad, cons, cons_jac, x0, lower, upper, maxiter, ftol,
                              on_iterate)


class _RoutineFailed(Exception):
    """The compiled routine raised (its cause): the solve is done again by ``minimize``."""


def _disable(cause: BaseException | None) -> None:
    """From now on every solve takes ``minimize``; one warning says why."""
    global LEAN
    if LEAN:
        LEAN = False
        warnings.warn(f'scipy {scipy.__version__}: the compiled SLSQP routine raised '
                      f'{cause!r}; the refinement solves with scipy.optimize.minimize from '
                      'now on (the same iterates, slower)', RuntimeWarning, stacklevel=3)


def _lean(fun, grad, cons, cons_jac, x, lower, upper, maxiter, ftol, on_iterate
          ) -> SlsqpOutcome:
    """The loop itself on the compiled routine (``slsqp``'s checks done)."""
    n = x.size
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
        try:
            _routine(state, fx, g, C, d, x, mult, xl, xu, buffer, indices)
        except Exception as exc:          # its layout changed, or a bug: not the problem's
            raise _RoutineFailed() from exc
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


def _hs_problem():
    """scipy's SLSQP tutorial problem: min (x0 − 1)² + (x1 − 2.5)² subject to three
    linear inequalities and x ≥ 0 (solution (1.4, 1.7)), with its exact gradients."""
    a = np.array([[1.0, -2.0], [-1.0, -2.0], [-1.0, 2.0]])
    b = np.array([2.0, 6.0, 2.0])
    return (lambda x: float((x[0] - 1.0) ** 2 + (x[1] - 2.5) ** 2),
            lambda x: np.array([2.0 * (x[0] - 1.0), 2.0 * (x[1] - 2.5)]),
            lambda x: a @ x + b, lambda x: a.copy())


def self_test() -> bool:
    """Whether the lean loop and ``minimize`` solve the textbook problem from (2, 0) to the
    same iterates, the same result to the bit and the same iteration count."""
    if _routine is None:
        return False
    fun, grad, cons, cons_jac = _hs_problem()
    x0, lower, upper = np.array([2.0, 0.0]), np.zeros(2), np.full(2, np.inf)
    seen = ([], [])
    try:
        out = [_lean(fun, grad, cons, cons_jac, x0.copy(), lower, upper, 100, 1e-10,
                     lambda x: seen[0].append(x)),
               _with_minimize(fun, grad, cons, cons_jac, x0.copy(), lower, upper, 100, 1e-10,
                              lambda x: seen[1].append(np.array(x)))]
    except Exception:               # the routine's layout is not the one driven here
        return False
    return (out[0].status == out[1].status == 0 and out[0].nit == out[1].nit
            and np.array_equal(out[0].x, out[1].x) and len(seen[0]) == len(seen[1])
            and all(np.array_equal(a, b) for a, b in zip(*seen))
            and bool(np.allclose(out[0].x, [1.4, 1.7], atol=1e-8)))


#: True where the lean loop runs (else ``minimize``): it passed ``self_test`` at import.
LEAN = self_test()
