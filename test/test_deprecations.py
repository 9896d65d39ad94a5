"""The public names 0.2.0 moved to other modules still work from their 0.1.0 modules until
0.4.0: each alias warns (DeprecationWarning naming the new place, pointing at the caller)
and is the new module's object; other missing names are still AttributeError."""
import importlib
import subprocess
import sys

import pytest

MOVED = [('orbit_sim.dynamics', name, 'orbit_sim.propagators')
         for name in ('propagate', 'propagate_j2', 'integrate_cowell', 'two_body_acceleration',
                      'j2_acceleration')]
MOVED += [('orbit_planner.autonomy', name, 'orbit_planner.closed_loop')
          for name in ('fly_closed_loop', 'ClosedLoopResult', 'cycles_for')]


@pytest.mark.parametrize('old, name, new', MOVED)
def test_a_moved_name_warns_and_is_the_new_object(old, name, new):
    module = importlib.import_module(old)
    with pytest.warns(DeprecationWarning) as record:
        got = getattr(module, name)
    assert got is getattr(importlib.import_module(new), name)
    assert len(record) == 1
    assert str(record[0].message) == (f'{old}.{name} moved to {new}.{name} in 0.2.0; the '
                                      'alias goes in 0.4.0.')
    assert record[0].filename == __file__          # the caller's line, not the alias's


def test_the_users_spelling_of_0_1_0_still_propagates():
    """``from orbit_sim import dynamics; dynamics.propagate(r, v, dt)`` (an AttributeError
    in 0.2.0) and ``from orbit_sim.dynamics import propagate`` give propagators' result."""
    from orbit_sim import dynamics, propagators
    r, v = dynamics.state_from_elements(7000.0, 0.01, 1.0, 0.5, 0.2, 0.1)
    with pytest.warns(DeprecationWarning, match='orbit_sim.propagators.propagate'):
        old = dynamics.propagate(r, v, 600.0)
    with pytest.warns(DeprecationWarning, match='orbit_sim.propagators.propagate'):
        from orbit_sim.dynamics import propagate
    assert propagate is propagators.propagate
    new = propagators.propagate(r, v, 600.0)
    assert old[0].tolist() == new[0].tolist() and old[1].tolist() == new[1].tolist()


@pytest.mark.parametrize('old', ['orbit_sim.dynamics', 'orbit_planner.autonomy'])
def test_an_unknown_name_is_still_an_attribute_error(old, recwarn):
    module = importlib.import_module(old)
    with pytest.raises(AttributeError, match=f"^module '{old}' has no attribute 'propagat'$"):
        module.propagat
    assert not hasattr(module, '__wrapped__')      # what inspect and autodoc probe for
    with pytest.raises(ImportError):
        exec('from orbit_sim.dynamics import no_such_name', {})
    assert [w for w in recwarn if issubclass(w.category, DeprecationWarning)] == []


def test_importing_the_old_modules_imports_the_new_ones_only_when_an_alias_is_read():
    """No import circle: dynamics is imported without propagators (closed_loop imports
    autonomy, so autonomy is imported without closed_loop), each loaded by the first read."""
    code = ('import sys, warnings; warnings.simplefilter("ignore"); '
            'import orbit_sim.dynamics as d; '
            'a = "orbit_sim.propagators" in sys.modules; d.propagate; '
            'b = "orbit_sim.propagators" in sys.modules; '
            'import orbit_planner.autonomy as au; '
            'c = "orbit_planner.closed_loop" in sys.modules; au.fly_closed_loop; '
            'e = "orbit_planner.closed_loop" in sys.modules; print(a, b, c, e)')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ['False', 'True', 'False', 'True']
