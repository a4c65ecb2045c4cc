"""Architecture: the rooms of the code base (README "Layout"), checked on the source with
``ast``.

Every ``import`` counts, also those inside functions or ``try`` blocks: a function-level
import still ties two modules together, it only hides the circle until the call.

* no import circle among the ``lsn_ros`` and ``msg_adapters`` modules
  (``train``, ``crossval`` and ``evaluate`` import no module that imports them back);
* ``msg_adapters`` imports neither rclpy nor ``lsn_ros``;
* ``lsn_ros.snn`` imports nothing of ``lsn_ros`` outside ``lsn_ros.snn`` (no data, nodes,
  training) and no rclpy;
* ``lsn_ros.data`` imports nothing of ``lsn_ros`` outside ``lsn_ros.data``;
* only ``lsn_ros.nodes`` imports rclpy;
* the training helpers (``datasets``, ``recipe``, ``provenance``) import none of the
  stages that use them (``train``, ``crossval``, ``evaluate``) nor the nodes;
* the live path: ``lsn_ros.plumbing`` and ``lsn_ros.ingest`` import nothing of ``lsn_ros``
  but each other (``msg_adapters`` is allowed), no torch and no rclpy, and only the
  engine and the nodes import them (``ingest``: the nodes only); the modules a node
  without a model starts from (``nodes.common``, ``replay``, ``probe``, ``run``) reach
  no torch and none of ``engine``, ``serving``, ``snn``, ``checkpoint`` at any depth;
* each node module imports, at module level, only the ``lsn_ros`` modules of
  :data:`NODE_IMPORTS` (the model nodes: ``engine`` and ``serving``; ``common``:
  ``plumbing`` and ``ingest``), ``lsn_ros.data`` only inside functions, torch only inside
  functions; outside ``lsn_ros.nodes`` only the graph tools (:data:`NODE_USERS`) import a
  node module, and only inside functions.

"Module level" is every statement Python runs on ``import`` (also inside ``if``, ``try``
and class bodies); "inside functions" is a ``def`` body, run only when called.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ('lsn_ros', 'msg_adapters')
STAGES = ('lsn_ros.train', 'lsn_ros.crossval', 'lsn_ros.evaluate')
HELPERS = ('lsn_ros.datasets', 'lsn_ros.recipe', 'lsn_ros.provenance')


def module_files(root: Path, packages: tuple[str, ...] = PACKAGES) -> dict[str, Path]:
    """``{'lsn_ros.data.bags': path, 'lsn_ros.data': .../__init__.py, ...}``."""
    out = {}
    for pkg in packages:
        for f in sorted((root / pkg).rglob('*.py')):
            parts = list(f.relative_to(root).with_suffix('').parts)
            if parts[-1] == '__init__':
                parts = parts[:-1]
            out['.'.join(parts)] = f
    return out


def import_statements(tree: ast.Module, module_level: bool = False) -> list[ast.stmt]:
    """Every ``import`` / ``from ... import`` of ``tree`` Python may run (not the body of an
    ``if TYPE_CHECKING:``, which only type checkers read); with ``module_level`` only
    those it runs on import (not inside a ``def`` or ``lambda`` body)."""
    def typing_only(n: ast.AST) -> bool:
        t = n.test if isinstance(n, ast.If) else None
        return (isinstance(t, ast.Name) and t.id == 'TYPE_CHECKING') or (
            isinstance(t, ast.Attribute) and t.attr == 'TYPE_CHECKING')
    out, todo = [], list(tree.body)
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            out.append(node)
        elif typing_only(node):
            todo.extend(node.orelse)
        elif not (module_level and isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                     ast.Lambda))):
            todo.extend(ast.iter_child_nodes(node))
    return out


def imports_of(name: str, path: Path, known: set[str], module_level: bool = False
               ) -> tuple[set[str], set[str]]:
    """(``known`` modules, top-level names of other packages) that module ``name`` imports
    anywhere in its source (``module_level``: only at module level, see
    :func:`import_statements`). ``from pkg import sub`` counts as an import of ``pkg.sub``
    when that is a module (not of ``pkg``'s ``__init__``, which Python runs first anyway)."""
    is_pkg = path.name == '__init__.py'
    inner: set[str] = set()
    outer: set[str] = set()

    def add(mod: str) -> None:
        if mod.split('.')[0] in PACKAGES or mod in known:
            inner.add(mod)
        else:
            outer.add(mod.split('.')[0])

    for node in import_statements(ast.parse(path.read_text(), str(path)), module_level):
        if isinstance(node, ast.Import):
            for a in node.names:
                add(a.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split('.') if is_pkg else name.split('.')[:-1]
                base = base[:len(base) - (node.level - 1)]
                mod = '.'.join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ''
            subs = [f'{mod}.{a.name}' for a in node.names if f'{mod}.{a.name}' in known]
            for s in subs:
                add(s)
            if len(subs) < len(node.names):
                add(mod)
    return {m for m in inner if m in known}, outer


def import_graph(root: Path = ROOT, packages: tuple[str, ...] = PACKAGES,
                 module_level: bool = False
                 ) -> tuple[dict[str, set[str]], dict[str, set[str]]]:
    """(module -> modules of ours it imports, module -> other top-level packages); with
    ``module_level`` only the imports Python runs on import."""
    files = module_files(root, packages)
    known = set(files)
    graph, outer = {}, {}
    for name, f in files.items():
        graph[name], outer[name] = imports_of(name, f, known, module_level)
        graph[name].discard(name)
    return graph, outer


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import circles: strongly connected components of more than one module (Tarjan),
    each as a sorted list."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def reaches(graph: dict[str, set[str]], src: str) -> set[str]:
    seen, todo = set(), [src]
    while todo:
        for w in graph.get(todo.pop(), ()):
            if w not in seen:
                seen.add(w)
                todo.append(w)
    return seen


def path_between(graph: dict[str, set[str]], src: str, dst: str) -> list[str]:
    """One import chain src -> ... -> dst (breadth first), for the failure message."""
    prev, frontier = {src: None}, [src]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(graph.get(v, ())):
                if w not in prev:
                    prev[w] = v
                    nxt.append(w)
        frontier = nxt
    if dst not in prev:
        return []
    chain = [dst]
    while prev[chain[-1]] is not None:
        chain.append(prev[chain[-1]])
    return chain[::-1]


GRAPH, OUTER = import_graph()
TOP_GRAPH, TOP_OUTER = import_graph(module_level=True)

#: The live path's plumbing: what it may import of ours, and who may import it.
LIVE_PLUMBING = {'lsn_ros.plumbing': ('lsn_ros.engine', 'lsn_ros.nodes'),
                 'lsn_ros.ingest': ('lsn_ros.nodes',)}
#: What the live plumbing must never reach (model code, the nodes), also through a chain.
MODEL_CODE = ('lsn_ros.engine', 'lsn_ros.serving', 'lsn_ros.snn', 'lsn_ros.checkpoint')
#: Node modules a node without a model (replay, probe, ``lsn-ros run``) starts from.
STARTUP_NODES = ('lsn_ros.nodes', 'lsn_ros.nodes.common', 'lsn_ros.nodes.replay',
                 'lsn_ros.nodes.probe', 'lsn_ros.nodes.run')
#: Node module -> the ``lsn_ros`` modules it imports at module level (anything else of
#: ours only inside functions, and then only ``lsn_ros.data``).
NODE_IMPORTS = {
    'lsn_ros.nodes': (),
    'lsn_ros.nodes.common': ('lsn_ros.plumbing', 'lsn_ros.ingest', 'lsn_ros.nodes.pump'),
    'lsn_ros.nodes.pump': (),
    'lsn_ros.nodes.classifier': ('lsn_ros.engine', 'lsn_ros.serving', 'lsn_ros.nodes.common'),
    'lsn_ros.nodes.slip_detector': ('lsn_ros.engine', 'lsn_ros.serving', 'lsn_ros.slip_curve',
                                    'lsn_ros.nodes.common'),
    'lsn_ros.nodes.managed': ('lsn_ros.nodes.classifier', 'lsn_ros.nodes.slip_detector',
                              'lsn_ros.nodes.common'),
    'lsn_ros.nodes.perception': ('lsn_ros.nodes.classifier', 'lsn_ros.nodes.slip_detector',
                                 'lsn_ros.nodes.common'),
    'lsn_ros.nodes.probe': ('lsn_ros.nodes.common',),
    'lsn_ros.nodes.replay': ('lsn_ros.nodes.common',),
    'lsn_ros.nodes.run': (),
}
#: Modules outside ``lsn_ros.nodes`` that start or probe a graph: they import node modules,
#: inside functions only (so ``lsn-ros`` training commands never load rclpy).
NODE_USERS = ('lsn_ros.bench.live', 'lsn_ros.bench.soak', 'lsn_ros.demo')


def _in(mod: str, room: str) -> bool:
    return mod == room or mod.startswith(room + '.')


def test_the_graph_sees_the_modules_and_their_imports():
    # the rules below pass vacuously if the parse finds nothing: pin a few known edges
    assert {'lsn_ros.train', 'lsn_ros.crossval', 'lsn_ros.evaluate', 'lsn_ros.snn.srm',
            'lsn_ros.nodes.common', 'msg_adapters.pointcloud'} <= set(GRAPH)
    assert 'lsn_ros.snn.native' in GRAPH['lsn_ros.snn.srm']  # from . import native
    assert 'rclpy' in OUTER['lsn_ros.nodes.common']
    assert 'lsn_ros.checkpoint' in GRAPH['lsn_ros.train']  # imported inside a function


def test_no_import_circle():
    found = cycles(GRAPH)
    assert not found, 'import circles (each a set of modules that import each other, ' \
        'directly or through a chain): ' + '; '.join(' <-> '.join(c) for c in found)


@pytest.mark.parametrize('stage', STAGES)
def test_training_stages_import_nothing_that_imports_them_back(stage):
    back = sorted(m for m in reaches(GRAPH, stage) - {stage} if stage in reaches(GRAPH, m))
    assert not back, f'{stage} imports {back}, which import {stage} back: ' + '; '.join(
        ' -> '.join(path_between(GRAPH, stage, m) + path_between(GRAPH, m, stage)[1:])
        for m in back)


@pytest.mark.parametrize('helper', HELPERS)
def test_training_helpers_import_no_stage_and_no_node(helper):
    if helper not in GRAPH:
        pytest.fail(f'{helper} is missing: the dataset helpers, the recipe and the '
                    'provenance each have one module')
    bad = sorted(m for m in reaches(GRAPH, helper)
                 if m in STAGES or _in(m, 'lsn_ros.nodes'))
    assert not bad, f'{helper} imports {bad} (directly or through a chain)'
    assert 'rclpy' not in OUTER[helper]


def _room_violations(room: str, allowed: tuple[str, ...], banned_outer: tuple[str, ...]
                     ) -> list[str]:
    out = []
    for mod in sorted(m for m in GRAPH if _in(m, room)):
        for dep in sorted(GRAPH[mod]):
            if not any(_in(dep, a) for a in allowed):
                out.append(f'{mod} imports {dep}')
        for dep in sorted(OUTER[mod] & set(banned_outer)):
            out.append(f'{mod} imports {dep}')
    return out


def test_msg_adapters_import_no_rclpy_and_no_lsn_ros():
    bad = _room_violations('msg_adapters', ('msg_adapters',), ('rclpy', 'lsn_ros'))
    assert not bad, bad


def test_snn_imports_only_snn_and_no_rclpy():
    bad = _room_violations('lsn_ros.snn', ('lsn_ros.snn',), ('rclpy',))
    assert not bad, bad


def test_data_imports_only_data_and_msg_adapters():
    bad = _room_violations('lsn_ros.data', ('lsn_ros.data', 'msg_adapters'), ('rclpy',))
    assert not bad, bad


def test_only_nodes_import_rclpy():
    bad = sorted(m for m, ext in OUTER.items() if 'rclpy' in ext and not _in(m, 'lsn_ros.nodes'))
    assert not bad, f'rclpy imported outside lsn_ros.nodes: {bad}'


def _ours(mods: set[str]) -> set[str]:
    return {m for m in mods if _in(m, 'lsn_ros')}


@pytest.mark.parametrize('plumbing', sorted(LIVE_PLUMBING))
def test_live_plumbing_imports_no_torch_no_model_code_and_no_node(plumbing):
    assert plumbing in GRAPH, f'{plumbing} is missing'
    reached = reaches(GRAPH, plumbing) | {plumbing}
    bad = sorted(m for m in _ours(reached) if m not in LIVE_PLUMBING)
    assert not bad, f'{plumbing} imports {bad} (directly or through a chain): only ' \
        f'{sorted(LIVE_PLUMBING)} and msg_adapters belong to the live plumbing'
    for mod in sorted(reached):
        assert not OUTER[mod] & {'torch', 'rclpy'}, \
            f'{plumbing} reaches {mod}, which imports {sorted(OUTER[mod] & {"torch", "rclpy"})}'


@pytest.mark.parametrize('plumbing', sorted(LIVE_PLUMBING))
def test_only_the_live_path_imports_the_plumbing(plumbing):
    users = sorted(m for m, deps in GRAPH.items() if plumbing in deps and m not in LIVE_PLUMBING)
    bad = [m for m in users if not any(_in(m, room) for room in LIVE_PLUMBING[plumbing])]
    assert not bad, f'{plumbing} imported by {bad}; only {LIVE_PLUMBING[plumbing]} may'
    assert users, f'nothing imports {plumbing}: the rule checks nothing'


@pytest.mark.parametrize('node', STARTUP_NODES)
def test_nodes_without_a_model_reach_no_torch_and_no_model_code(node):
    reached = reaches(GRAPH, node) | {node}
    bad = sorted(m for m in reached if any(_in(m, c) for c in MODEL_CODE))
    assert not bad, f'{node} reaches {bad}: ' + '; '.join(
        ' -> '.join(path_between(GRAPH, node, m)) for m in bad)
    torch = sorted(m for m in reached if 'torch' in OUTER[m])
    assert not torch, f'{node} reaches torch through {torch}'


def test_every_node_module_has_its_module_level_imports_stated():
    nodes = sorted(m for m in GRAPH if _in(m, 'lsn_ros.nodes'))
    assert nodes == sorted(NODE_IMPORTS), 'NODE_IMPORTS names other modules than lsn_ros/nodes/'


@pytest.mark.parametrize('node', sorted(NODE_IMPORTS))
def test_node_modules_import_as_designed(node):
    top = _ours(TOP_GRAPH[node])
    extra = sorted(top - set(NODE_IMPORTS[node]))
    assert not extra, f'{node} imports {extra} at module level; only {NODE_IMPORTS[node]}'
    late = sorted(_ours(GRAPH[node]) - top)
    bad = [m for m in late if not _in(m, 'lsn_ros.data') and m not in NODE_IMPORTS[node]]
    assert not bad, f'{node} imports {bad} inside functions; only lsn_ros.data there'
    assert 'torch' not in TOP_OUTER[node], f'{node} imports torch at module level'


def test_the_model_nodes_import_the_engine_and_serving_at_module_level():
    # pin the design the rule above allows, so that it cannot pass vacuously
    for node in ('lsn_ros.nodes.classifier', 'lsn_ros.nodes.slip_detector'):
        assert {'lsn_ros.engine', 'lsn_ros.serving'} <= TOP_GRAPH[node]
        assert 'torch' in OUTER[node] and 'torch' not in TOP_OUTER[node]
    assert {'lsn_ros.plumbing', 'lsn_ros.ingest'} <= TOP_GRAPH['lsn_ros.nodes.common']
    assert 'lsn_ros.data.layout' in GRAPH['lsn_ros.nodes.common'] - TOP_GRAPH[
        'lsn_ros.nodes.common']


def test_only_graph_tools_import_node_modules_and_only_inside_functions():
    users = sorted(m for m, deps in GRAPH.items()
                   if not _in(m, 'lsn_ros.nodes') and any(_in(d, 'lsn_ros.nodes') for d in deps))
    bad = [m for m in users if m not in NODE_USERS]
    assert not bad, f'{bad} import lsn_ros.nodes; only {NODE_USERS} may'
    top = [m for m in users if any(_in(d, 'lsn_ros.nodes') for d in TOP_GRAPH[m])]
    assert not top, f'{top} import lsn_ros.nodes at module level (inside functions only)'


def test_module_level_imports_skip_function_bodies_only():
    """The checker itself: imports in ``if``/``try``/class bodies run on import, those in a
    ``def`` body do not."""
    tree = ast.parse('import a\nif x:\n    import b\ntry:\n    from c import d\n'
                     'except ImportError:\n    pass\nclass K:\n    import e\n'
                     'def f():\n    import g\n    class L:\n        import h\n')

    def names(nodes):
        return sorted(a.name if isinstance(n, ast.Import) else n.module
                      for n in nodes for a in n.names)
    assert names(import_statements(tree, module_level=True)) == ['a', 'b', 'c', 'e']
    assert names(import_statements(tree)) == ['a', 'b', 'c', 'e', 'g', 'h']


def test_circle_finder_sees_a_function_level_circle(tmp_path):
    """The checker itself: a circle closed only by an import inside a function is found."""
    pkg = tmp_path / 'lsn_ros'
    (pkg / 'sub').mkdir(parents=True)
    (pkg / '__init__.py').write_text('')
    (pkg / 'sub' / '__init__.py').write_text('')
    (pkg / 'a.py').write_text('from .sub import b\n')
    (pkg / 'sub' / 'b.py').write_text('def f():\n    from .. import c\n')
    (pkg / 'c.py').write_text('import lsn_ros.a\n')
    (pkg / 'd.py').write_text('from lsn_ros.sub import b\n')
    graph, _ = import_graph(tmp_path, ('lsn_ros',))
    assert cycles(graph) == [['lsn_ros.a', 'lsn_ros.c', 'lsn_ros.sub.b']]
    assert path_between(graph, 'lsn_ros.a', 'lsn_ros.c') == [
        'lsn_ros.a', 'lsn_ros.sub.b', 'lsn_ros.c']
    assert 'lsn_ros.d' not in reaches(graph, 'lsn_ros.a')
