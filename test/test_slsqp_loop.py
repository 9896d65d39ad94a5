"""The lean SLSQP loop (orbit_planner.refine.slsqp_loop) against ``scipy.optimize.minimize``: the
same iterates to the bit, on a textbook problem and on a refinement solve."""
from __future__ import annotations

import numpy as np
import pytest

from orbit_planner.refine import solve as refine_solve

from orbit_planner.refine import slsqp_loop
from orbit_planner.refine.solve import RefineSettings, solve_slots
from orbit_planner.refine.slsqp_loop import slsqp
from test_refine_kernel import _problem

needs_lean = pytest.mark.skipif(not slsqp_loop.LEAN, reason='this scipy has no compiled '
                                'SLSQP routine this loop drives the same way as minimize (its '
                                'self-test at import)')

# scipy's SLSQP example: the least (x0 − 1)² + (x1 − 2.5)² in a triangle, x ≥ 0; the
# optimum is (1.4, 1.7), on the first constraint.
A = np.array([[1.0, -2.0], [-1.0, -2.0], [-1.0, 2.0]])
B = np.array([2.0, 6.0, 2.0])


def _fun(x):
    return float((x[0] - 1.0) ** 2 + (x[1] - 2.5) ** 2)


def _grad(x):
    return np.array([2.0 * (x[0] - 1.0), 2.0 * (x[1] - 2.5)])


def _cons(x):
    return A @ x + B


def _cons_jac(x):
    return A.copy()


def _solve(lean, x0=(2.0, 0.0), maxiter=100, ftol=1e-10, on_iterate=None):
    return slsqp(_fun, _grad, _cons, _cons_jac, np.array(x0), np.zeros(2),
                 np.full(2, np.inf), maxiter=maxiter, ftol=ftol, on_iterate=on_iterate,
                 lean=lean)


@needs_lean
def test_the_textbook_problem_ends_where_minimize_does():
    lean, ref = _solve(True), _solve(False)
    np.testing.assert_allclose(lean.x, [1.4, 1.7], atol=1e-8)
    assert lean.status == ref.status == 0
    assert lean.nit == ref.nit >= 2
    assert np.array_equal(lean.x, ref.x) and lean.fun == ref.fun


@needs_lean
def test_every_iteration_is_reported_and_a_raise_from_it_stops_the_solve():
    seen = []
    out = _solve(True, on_iterate=seen.append)
    assert len(seen) == out.nit and np.array_equal(seen[-1], out.x)
    assert seen[0] is not seen[1]                      # copies, not the routine's x

    class Enough(Exception):
        pass

    def stop_at_two(x):
        seen.append(x)
        if len(seen) == 2:
            raise Enough
    seen.clear()
    with pytest.raises(Enough):
        _solve(True, on_iterate=stop_at_two)
    assert len(seen) == 2


@needs_lean
def test_the_iteration_limit_is_status_9_as_in_scipy():
    lean, ref = _solve(True, maxiter=1), _solve(False, maxiter=1)
    assert lean.status == ref.status == 9 and lean.nit == ref.nit == 1
    assert np.array_equal(lean.x, ref.x)


@needs_lean
def test_a_refinement_solve_takes_the_same_iterates_either_way(monkeypatch):
    """A refinement solve (four burns on the polar goal from a poor start, the compiled or
    numpy rows): the same plan to the bit and the same iteration count (measured: 20-40
    iterations) through the lean loop and through ``minimize``."""
    p = _problem('polar_circular', n_slots=6)
    slots = np.array([0, 1, 3, 4])
    x0 = np.tile([0.0, -0.3, 0.3], (slots.size, 1))
    settings = RefineSettings()
    calls, routine_calls = [], []
    real, routine = slsqp_loop.slsqp, slsqp_loop._routine
    monkeypatch.setattr(refine_solve, 'slsqp', lambda *a, **k: calls.append(k) or real(*a, **k))
    monkeypatch.setattr(slsqp_loop, '_routine',
                        lambda *a: routine_calls.append(1) or routine(*a))
    lean = solve_slots(p, slots, x0, settings)
    lean_routine_calls = len(routine_calls)
    monkeypatch.setattr(slsqp_loop, 'LEAN', False)
    ref = solve_slots(p, slots, x0, settings)
    assert len(calls) == 2
    # The first solve drove the compiled routine itself, the second did not.
    assert lean_routine_calls > lean[1] and len(routine_calls) == lean_routine_calls
    assert lean[0] is not None and np.array_equal(lean[0], ref[0])
    assert lean[1] == ref[1] and lean[1] >= 5 and lean[2] == ref[2]


@pytest.mark.parametrize('lean', [pytest.param(True, marks=needs_lean), False])
def test_bounds_or_a_gradient_of_the_wrong_size_are_one_clear_error(lean):
    """The compiled routine reads its arrays unchecked: the loop checks them first."""
    x0 = np.array([2.0, 0.0])
    with pytest.raises(ValueError, match='bounds must have 2 entries like x0'):
        slsqp(_fun, _grad, _cons, _cons_jac, x0, np.zeros(3), np.full(2, np.inf),
              maxiter=10, ftol=1e-10, lean=lean)
    with pytest.raises(ValueError, match='lower bound above its upper bound at variable 1'):
        slsqp(_fun, _grad, _cons, _cons_jac, x0, np.array([0.0, 2.0]), np.array([1.0, 1.0]),
              maxiter=10, ftol=1e-10, lean=lean)
    if lean:
        with pytest.raises(ValueError, match='gradient must have 2 entries, got shape'):
            slsqp(_fun, lambda x: np.zeros(3), _cons, _cons_jac, x0, np.zeros(2),
                  np.full(2, np.inf), maxiter=10, ftol=1e-10, lean=True)




# Two planners' refinements overlapping in worker threads of one process, as in the demo,
# in a fresh interpreter (threadpoolctl lets one thread at a time set OpenBLAS's pool, and
# the rest of the session has set it); argv[1] 'process': the demo's process-wide limit.
_OVERLAP = """
import sys, threading, threadpoolctl, scipy.linalg
from orbit_planner.refine.solve import one_blas_thread, one_blas_thread_for_process
def blas():
    return sorted({p['num_threads'] for p in threadpoolctl.threadpool_info()
                   if p['user_api'] == 'blas'})
before = blas()
if sys.argv[1] == 'process':
    one_blas_thread_for_process()
a_in, a_out, seen = threading.Event(), threading.Event(), []
def first():
    with one_blas_thread():
        a_in.set()
        a_out.wait(10)
def second():
    a_in.wait(10)
    with one_blas_thread():
        seen.append(blas())
        a_out.set()
        t1.join(10)
        seen.append(blas())              # the first has left; this one solves on
t1, t2 = threading.Thread(target=first), threading.Thread(target=second)
t1.start(); t2.start(); t2.join(10)
print(before, seen, blas())
"""


def _overlap(mode: str) -> str:
    import os
    import subprocess
    import sys
    env = dict(os.environ, OPENBLAS_NUM_THREADS='2')
    out = subprocess.run([sys.executable, '-c', _OVERLAP, mode], capture_output=True,
                         text=True, env=env, timeout=120, check=True).stdout
    return out.strip().splitlines()[-1]


def test_overlapping_refinements_keep_one_blas_thread_with_the_process_limit():
    """Per solve, the first refinement out gives BLAS its two threads back under one still
    solving (the demo's plans then changed in their last bits run to run); with the
    process-wide limit the demo sets, both solve on one thread throughout."""
    pytest.importorskip('threadpoolctl')
    out = _overlap('process')
    if out.startswith('[]'):
        pytest.skip('no BLAS library loaded that threadpoolctl controls')
    # Without it (measured, threadpoolctl 3.8, OpenBLAS 0.3.30): '[2] [[1], [2]] [1]'.
    assert out == '[2] [[1], [1]] [1]', out


# --------------------------------------------------------------------------- the gate

@needs_lean
def test_the_self_test_refuses_a_routine_whose_iterates_differ(monkeypatch):
    """The lean loop is trusted by a solve, not by scipy's release number: a routine that
    moves x by one part in 1e12 (a changed layout would do worse) fails the self-test, as
    one that raises or is missing does."""
    assert slsqp_loop.self_test()
    routine = slsqp_loop._routine

    def off_by_a_hair(state, fx, g, C, d, x, *rest):
        routine(state, fx, g, C, d, x, *rest)
        x *= 1.0 + 1e-12
    monkeypatch.setattr(slsqp_loop, '_routine', off_by_a_hair)
    assert not slsqp_loop.self_test()

    def broken(*_args):
        raise TypeError('a changed signature')
    monkeypatch.setattr(slsqp_loop, '_routine', broken)
    assert not slsqp_loop.self_test()
    monkeypatch.setattr(slsqp_loop, '_routine', None)
    assert not slsqp_loop.self_test()


@needs_lean
def test_a_routine_that_raises_falls_back_to_minimize_once_and_for_all(monkeypatch):
    """The compiled routine raising mid-solve is not the plan's failure: the solve is done
    by ``minimize`` (the same result as lean=False), one warning says so, and every later
    solve takes ``minimize``; forcing lean=True then is one clear error."""
    expect = _solve(False)
    calls = []

    def fails_on_the_third_call(*args):
        calls.append(1)
        if len(calls) == 3:
            raise ValueError('buffer too small')
        return routine(*args)
    routine = slsqp_loop._routine
    monkeypatch.setattr(slsqp_loop, '_routine', fails_on_the_third_call)
    monkeypatch.setattr(slsqp_loop, 'LEAN', True)
    with pytest.warns(RuntimeWarning, match=r"routine raised ValueError\('buffer too small'\)"):
        got = _solve(None)
    assert np.array_equal(got.x, expect.x) and got.nit == expect.nit
    assert not slsqp_loop.LEAN and len(calls) == 3
    again = _solve(None)                      # minimize: the routine is not called again
    assert len(calls) == 3 and np.array_equal(again.x, expect.x)
    with pytest.raises(RuntimeError, match='did not pass its self-test'):
        _solve(True)


def test_an_exception_of_the_problem_propagates_not_falls_back():
    """Only the routine's own failure falls back: a cost that raises ends the solve."""
    def bad_fun(_x):
        raise ZeroDivisionError('the problem')
    with pytest.raises(ZeroDivisionError, match='the problem'):
        slsqp(bad_fun, _grad, _cons, _cons_jac, np.array([2.0, 0.0]), np.zeros(2),
              np.full(2, np.inf), maxiter=10, ftol=1e-10)
