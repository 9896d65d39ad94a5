"""Deprecated aliases of public names and modules that moved (PEP 562 ``__getattr__``, and an
import finder for whole modules).

Reading an alias imports the module that holds the name now, warns with a
``DeprecationWarning`` naming it, and returns that module's object. The import
happens when an alias is read, not when the old module is imported, so an old
module can alias a module that imports it. Standard library only.
"""
from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import warnings
from typing import Any, Callable, Mapping

__all__ = ['moved_names', 'alias_modules']


def moved_names(module: str, moved: Mapping[str, str], *, moved_in: str,
                removed_in: str) -> Callable[[str], Any]:
    """A module ``__getattr__`` for ``module``: ``moved`` maps each old name to the module
    that holds the same name now; any other name is an AttributeError, as without it."""
    table = dict(moved)

    def __getattr__(name: str) -> Any:
        new = table.get(name)
        if new is None:
            raise AttributeError(f'module {module!r} has no attribute {name!r}')
        warnings.warn(f'{module}.{name} moved to {new}.{name} in {moved_in}; the alias goes '
                      f'in {removed_in}.', DeprecationWarning, stacklevel=2)
        return getattr(importlib.import_module(new), name)
    return __getattr__


class _AliasFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds a moved module's old dotted name and makes it a forwarding module: reading a
    name of it returns the name from the first of its new homes that has it."""

    def __init__(self, table: Mapping[str, tuple[str, ...]], moved_in: str,
                 removed_in: str) -> None:
        self.table, self.moved_in, self.removed_in = dict(table), moved_in, removed_in

    def find_spec(self, fullname: str, path=None, target=None):
        if fullname not in self.table:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec):
        return None                               # a plain module, filled in below

    def exec_module(self, module) -> None:
        old, homes = module.__name__, self.table[module.__name__]
        warnings.warn(f'module {old} moved to {homes[0]} in {self.moved_in}; the alias goes '
                      f'in {self.removed_in}.', DeprecationWarning, stacklevel=2)

        def __getattr__(name: str) -> Any:
            if not name.startswith('__'):
                for home in homes:
                    target = importlib.import_module(home)
                    if hasattr(target, name):
                        return getattr(target, name)
            raise AttributeError(f'module {old!r} has no attribute {name!r} (it moved to '
                                 f'{homes[0]})')
        module.__getattr__ = __getattr__


def alias_modules(table: Mapping[str, tuple[str, ...]], *, moved_in: str,
                  removed_in: str) -> None:
    """Make each old module name of ``table`` importable until ``removed_in``: importing it
    warns (``DeprecationWarning`` naming the first new home), and each name read from it
    comes from the first of its new homes that has it (a module that re-exported names
    lists their homes too). Installed once per table, after the import system's finders:
    a module that exists is never shadowed."""
    if not any(isinstance(f, _AliasFinder) and f.table == dict(table) for f in sys.meta_path):
        sys.meta_path.append(_AliasFinder(table, moved_in, removed_in))
