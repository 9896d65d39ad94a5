"""The folder tree is the layer map: modules under a ``ros/`` folder are the ROS adapters,
every other module is ROS-free and imports numpy and the standard library (and its own
numerical or file-format libraries), never rclpy or a message package."""
import ast
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ('orbit_sim', 'orbit_planner', 'orbit_nav', 'orbit_autonomy')
ROS_ROOTS = ("rclpy", "rosidl_runtime_py", "nav_msgs", "geometry_msgs", "diagnostic_msgs",
             "std_msgs", "trajectory_msgs", "rosgraph_msgs", "visualization_msgs",
             "sensor_msgs")


def _modules():
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob('*.py')):
            rel = path.relative_to(ROOT).with_suffix('')
            parts = rel.parts[:-1] if rel.name == '__init__' else rel.parts
            yield '.'.join(parts), 'ros' in parts


ALL = list(_modules())
CORES = [m for m, ros in ALL if not ros]
ADAPTERS = [m for m, ros in ALL if ros and not m.endswith('.ros')]


def _imported(module, roots):
    code = (f'import sys, {module}; '
            f'bad = sorted(m for m in sys.modules if m.split(".")[0] in {roots!r}); '
            'print(",".join(bad))')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, f'{module} does not import: {out.stderr}'
    return out.stdout.strip()


def test_the_tree_has_both_layers():
    """The walk finds the modules (a typo in PACKAGES would make every test below vacuous)."""
    assert {'orbit_sim.dynamics', 'orbit_planner.search.ga', 'orbit_autonomy.cli'} <= set(CORES)
    assert {'orbit_sim.ros.sim_node', 'orbit_planner.ros.planner_node',
            'orbit_autonomy.ros.recorder_node'} <= set(ADAPTERS)
    assert len(CORES) >= 30 and len(ADAPTERS) >= 10, (len(CORES), len(ADAPTERS))


@pytest.mark.parametrize('module', CORES)
def test_core_module_does_not_import_ros(module):
    assert _imported(module, ROS_ROOTS) == '', f'{module} is outside ros/ but pulls in ROS'


@pytest.mark.parametrize('module', ADAPTERS)
def test_adapter_module_is_a_ros_module(module):
    """A module under ros/ that uses no ROS (directly or through an adapter) belongs outside.

    Read from the source: some adapters (the ROS bench, the demo) import rclpy lazily.
    """
    text = (ROOT / (module.replace('.', '/') + '.py')).read_text()
    uses = [root for root in ROS_ROOTS if f'import {root}' in text or f'from {root}' in text]
    uses += [line for line in text.splitlines() if line.lstrip().startswith('from orbit_')
             and '.ros.' in line]          # or builds on another adapter
    assert uses, f'{module} is under ros/ but imports no ROS package nor adapter'


@pytest.mark.parametrize('module', ['orbit_autonomy.recording.mcap_io',
                                    'orbit_autonomy.recording.msgdefs'])
def test_mcap_code_knows_nothing_about_orbits(module):
    assert _imported(module, ('orbit_sim', 'orbit_planner')) == '', module


@pytest.mark.parametrize('module', ['orbit_sim.ros.sim_node', 'orbit_planner.ros.planner_node',
                                    'orbit_autonomy.ros.recorder_node',
                                    'orbit_autonomy.ros.replay_node'])
def test_nodes_do_not_import_matplotlib(module):
    assert _imported(module, ('matplotlib',)) == '', f'{module} imports matplotlib'


def test_no_import_cycle_between_the_propagators():
    """dynamics ← _jit and dynamics ← propagators; neither imports back (constants shared):
    no import statement of dynamics or constants names them, and importing either in a
    fresh interpreter loads neither. (dynamics' deprecated aliases of the names 0.2.0 moved
    to propagators import it when one is read, test_deprecations.py.)"""
    for module, forbidden in [('orbit_sim.dynamics', ('_jit', 'propagators')),
                              ('orbit_sim.constants', ('dynamics', '_jit', 'propagators'))]:
        tree = ast.parse((ROOT / (module.replace('.', '/') + '.py')).read_text())
        imported = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                imported |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                imported |= {node.module or '', *(f'{node.module}.{a.name}' for a in node.names)}
        assert 'orbit_sim.constants' in imported or module == 'orbit_sim.constants', imported
        loaded = set(_imported(module, ('orbit_sim',)).split(','))
        assert module in loaded, loaded
        for name in forbidden:
            assert f'orbit_sim.{name}' not in imported, (module, name)
            assert f'orbit_sim.{name}' not in loaded, (module, name, loaded)


# --------------------------------------------------------------------------- import cycles

def _source_modules() -> dict[str, tuple[pathlib.Path, bool]]:
    """Every module of the three packages: dotted name → (path, is a package's __init__)."""
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob('*.py')):
            rel = path.relative_to(ROOT).with_suffix('')
            parts = rel.parts[:-1] if rel.name == '__init__' else rel.parts
            out['.'.join(parts)] = (path, rel.name == '__init__')
    return out


def _imports(name: str, source: str, is_package: bool, known) -> set[str]:
    """The modules of ``known`` that module ``name`` imports anywhere in ``source`` (at the
    top, in a function, under TYPE_CHECKING): ``import a.b`` is an edge to a.b;
    ``from a import b`` to a.b when that is a module, else to a; relative imports are
    resolved against the module's package. Its own packages are left out (importing a
    module runs its packages' __init__ first anyway); a module named in a string
    (importlib.import_module, orbit_sim._moved's aliases) is no import statement."""
    package = name.split('.') if is_package else name.split('.')[:-1]

    def known_prefix(dotted: str) -> str | None:
        while dotted and dotted not in known:
            dotted = dotted.rpartition('.')[0]
        return dotted or None

    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found |= {known_prefix(a.name) for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                up = package[:len(package) - node.level + 1]
                base = '.'.join(up + ([node.module] if node.module else []))
            for a in node.names:
                sub = f'{base}.{a.name}'
                found.add(sub if sub in known else known_prefix(base))
    own = {'.'.join(name.split('.')[:k]) for k in range(1, name.count('.') + 1)}
    return found - own - {None, name}


def _import_graph() -> dict[str, set[str]]:
    known = _source_modules()
    return {name: _imports(name, path.read_text(), is_package, known)
            for name, (path, is_package) in known.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm), or
    of one module that imports itself; each sorted, in the order Tarjan closes them."""
    index, low, on_stack, stack, out = {}, {}, set(), [], []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1 or v in graph.get(v, ()):
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_import_graph_reads_every_kind_of_import_statement():
    """The edges the cycle test relies on, on a made-up package: function-level and
    TYPE_CHECKING imports, ``from pkg import module``, relative imports; not its own
    package, not a module named in a string, not a module outside the packages."""
    known = {'p', 'p.a', 'p.b', 'p.sub', 'p.sub.c', 'p.sub.d', 'q'}
    source = '\n'.join([
        'import os, p.sub.c', 'from p import b, NAME', 'from .. import a',
        'from .d import f', 'from . import NAME', 'from q.missing import g',
        'if TYPE_CHECKING:', '    import q',
        'def later():', '    from p.sub import d', '    importlib.import_module("p.a")'])
    assert _imports('p.sub.e', source, False, known) == {
        'p.sub.c', 'p.b', 'p.sub.d', 'p.a', 'q'}       # 'p', 'p.sub' are its own packages
    assert _imports('p.sub', 'from . import c\nfrom .. import a', True, known) == {
        'p.sub.c', 'p.a'}
    assert _imports('p.a', 'importlib.import_module("p.b")', False, known) == set()


def test_cycles_are_found_and_named():
    graph = {'a': {'b'}, 'b': {'c'}, 'c': {'a', 'd'}, 'd': set(), 'e': {'e'}, 'f': {'d'}}
    assert _cycles(graph) == [['a', 'b', 'c'], ['e']]
    assert _cycles({'a': {'b'}, 'b': set()}) == []


def test_no_import_cycle_in_the_three_packages():
    """Imports run one way (issue #29): no module of orbit_sim, orbit_planner or
    orbit_autonomy imports, however lazily, a module that imports it back."""
    graph = _import_graph()
    assert {'orbit_autonomy.campaign.args', 'orbit_autonomy.arg_types'} <= \
        graph['orbit_autonomy.cli']                   # function-level and top-level edges
    assert 'orbit_sim._jit' in graph['orbit_sim.propagators']      # from orbit_sim import _jit
    cycles = _cycles(graph)
    text = '\n'.join(
        f'{len(c)} modules: ' + '; '.join(
            f'{m} -> {", ".join(sorted(graph[m] & set(c)))}' for m in c) for c in cycles)
    assert not cycles, f'import cycles:\n{text}'


# --------------------------------------------------------------------------- sizes

#: Issue #29's limits for orbit_planner (ros/ included): lines per module, and per function
#: (def line to last line, docstring included; methods and nested functions each count).
MAX_MODULE_LINES, MAX_FUNCTION_LINES = 400, 60


def _oversized(package: str) -> tuple[dict[str, int], dict[str, int]]:
    """(module path → lines, ``path:qualified.name`` → lines) of what exceeds the limits."""
    modules, functions = {}, {}
    for path in sorted((ROOT / package).rglob('*.py')):
        rel, text = str(path.relative_to(ROOT)), path.read_text()
        if len(text.splitlines()) > MAX_MODULE_LINES:
            modules[rel] = len(text.splitlines())
        stack = [(node, '') for node in ast.parse(text).body]
        while stack:
            node, prefix = stack.pop()
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = prefix + node.name
                lines = node.end_lineno - node.lineno + 1
                if not isinstance(node, ast.ClassDef) and lines > MAX_FUNCTION_LINES:
                    functions[f'{rel}:{name}'] = lines
                stack += [(child, name + '.') for child in node.body]
            else:
                stack += [(child, prefix) for child in ast.iter_child_nodes(node)
                          if isinstance(child, ast.stmt)]
    return modules, functions


def test_no_planner_module_over_400_lines_and_no_function_over_60():
    """Issue #29: the planner stays in pieces one can read; split what grows past these."""
    modules, functions = _oversized('orbit_planner')
    assert not modules and not functions, (
        f'over {MAX_MODULE_LINES} lines: {modules}; '
        f'functions over {MAX_FUNCTION_LINES} lines: {functions}')


def test_the_packages_import_one_way():
    """orbit_sim is the bottom; the planner and the navigation build on it and never on each
    other (the planner reads the estimate from a topic or the closed loop's call, duck-typed);
    orbit_autonomy composes them all. Read from every import statement of the source."""
    graph = _import_graph()
    allowed = {'orbit_sim': {'orbit_sim'}, 'orbit_planner': {'orbit_sim', 'orbit_planner'},
               'orbit_nav': {'orbit_sim', 'orbit_nav'},
               'orbit_autonomy': set(PACKAGES)}
    wrong = sorted((a, b) for a, deps in graph.items() for b in deps
                   if b.split('.')[0] not in allowed[a.split('.')[0]])
    assert not wrong, f'imports against the package order: {wrong}'
    assert any(b.startswith('orbit_sim') for a in graph if a.startswith('orbit_nav')
               for b in graph[a])                                      # the walk sees them

