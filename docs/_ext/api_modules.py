"""``.. api-modules:: PACKAGE``: an ``automodule`` section for every ROS-free module of PACKAGE.

The module list is walked from the source tree at build time, so a module added to a
package appears in the API reference without an edit. Skipped: every ``ros/`` folder (the
ROS adapters; their interface is the nodes' parameters and topics, documented in the
reference pages) and private modules (``_jit``, ``_kernel``: compiled kernels behind the
public functions).

Docstrings are read as reStructuredText with one exception: a ``|`` outside an inline
literal is text. The project writes |Δv|, |i − 90°| for magnitudes and absolute values, as
the paper and the textbooks do, and uses no substitutions, so reStructuredText's reading of
``|x|`` as a substitution reference would only ever be wrong (``escape_bars`` below).
"""
from __future__ import annotations

import pathlib
import re

from docutils import nodes
from docutils.statemachine import StringList
from sphinx.util.docutils import SphinxDirective
from sphinx.util.nodes import nested_parse_with_titles

ROOT = pathlib.Path(__file__).resolve().parents[2]


def core_modules(package: str) -> list[str]:
    """Dotted names of PACKAGE's ROS-free public modules, packages first, in path order."""
    out = []
    for path in sorted((ROOT / package).rglob('*.py')):
        rel = path.relative_to(ROOT).with_suffix('')
        parts = rel.parts[:-1] if rel.name == '__init__' else rel.parts
        if 'ros' in parts or any(p.startswith('_') for p in parts):
            continue
        out.append('.'.join(parts))
    return out


def escape_bars(line: str) -> str:
    """``line`` with every ``|`` outside a ``literal`` escaped (a bar, not a substitution)."""
    parts = line.split('``')
    for k in range(0, len(parts), 2):              # even parts are outside ``literal``
        parts[k] = re.sub(r'(?<!\\)\|', r'\\|', parts[k])
    return '``'.join(parts)


def _on_docstring(app, what, name, obj, options, lines: list[str]) -> None:
    if name.split('.')[0] in PACKAGES:
        lines[:] = [escape_bars(line) for line in lines]


PACKAGES = ('orbit_sim', 'orbit_planner', 'orbit_autonomy')


class ApiModules(SphinxDirective):
    """One titled section per module, each ``.. automodule::`` with the default options."""

    required_arguments = 1

    def run(self) -> list[nodes.Node]:
        package = self.arguments[0]
        lines = []
        for mod in core_modules(package):
            lines += [mod, '-' * len(mod), '', f'.. automodule:: {mod}', '']
        for path in (ROOT / package).rglob('*.py'):
            self.env.note_dependency(str(path))
        node = nodes.section()
        node.document = self.state.document
        nested_parse_with_titles(self.state, StringList(lines, source=f'<api-modules {package}>'),
                                 node)
        return node.children


def setup(app):
    app.add_directive('api-modules', ApiModules)
    app.connect('autodoc-process-docstring', _on_docstring)
    return {'version': '1', 'parallel_read_safe': True, 'parallel_write_safe': True}
