"""Deprecated aliases of public names that moved to another module (PEP 562 ``__getattr__``).

Reading an alias imports the module that holds the name now, warns with a
``DeprecationWarning`` naming it, and returns that module's object. The import
happens when an alias is read, not when the old module is imported, so an old
module can alias a module that imports it. Standard library only.
"""
from __future__ import annotations

import importlib
import warnings
from typing import Any, Callable, Mapping

__all__ = ['moved_names']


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
