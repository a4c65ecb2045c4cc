"""Architecture: the test suite says what each file covers (docs/reference.md "Layout").

* ``test/`` holds ``conftest.py``, ``test_*.py`` files and the ``helpers`` package only
  (``test/helpers/``: no tests in it);
* no test file imports another (shared code is in ``helpers``);
* a module test is ``test_<module path with _>.py``, optionally ``_<aspect>``
  (``lsn_ros.data.layout`` -> ``test_data_layout.py``, ``msg_adapters.frames`` ->
  ``test_msg_adapters_frames.py``, ``scripts/x.py`` -> ``test_scripts_x.py``), and its
  docstring starts with that module in double backticks (``lsn_ros.x.y`` or
  ``lsn_ros.x.y.name``, a module that exists);
* a feature test's name starts with a prefix of :data:`FEATURES` and its docstring with the
  feature's label (``Live graph:``, ``End to end:``, ...); the linters keep the ament names
  ``test_flake8.py`` and ``test_pep257.py`` (label ``Lint:``).
"""
from __future__ import annotations

import ast
from pathlib import Path
import re

import pytest

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
#: file-name prefix -> the label its docstring starts with
FEATURES = {
    'test_live_': 'Live graph:',        # real rclpy graphs: node processes or in-process nodes
    'test_e2e_': 'End to end:',         # product paths: README, bags -> train -> eval, models/
    'test_packaging_': 'Packaging:',    # what colcon / pip install and ship
    'test_arch_': 'Architecture:',      # layout and import rules of the code and the tests
}
#: the ament linter tests, named as ament_python generates them
LINTERS = {'test_flake8': 'Lint:', 'test_pep257': 'Lint:'}
PACKAGES = ('lsn_ros', 'msg_adapters')
_NAMED = re.compile(r'``([A-Za-z_][\w.]*|scripts/\w+\.py)``')


def module_file(dotted: str, root: Path = ROOT) -> Path | None:
    """The source of module ``dotted`` of :data:`PACKAGES`, or None."""
    parts = dotted.split('.')
    if parts[0] not in PACKAGES:
        return None
    base = root.joinpath(*parts)
    for f in (base.with_suffix('.py'), base / '__init__.py'):
        if f.is_file():
            return f
    return None


def top_level_names(path: Path) -> set[str]:
    """Names a module defines or imports at module level."""
    out = set()
    for node in ast.parse(path.read_text(), str(path)).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out.add(node.name)
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            out.update((a.asname or a.name).split('.')[0] for a in node.names)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            out.update(t.id for t in targets if isinstance(t, ast.Name))
    return out


def covered_module(named: str, root: Path = ROOT) -> str | None:
    """The module a docstring's leading ````name```` means: ``scripts/x.py`` if that file
    exists, else the dotted name if it is a module, or the module it is a top-level name
    of (``lsn_ros.x.func``); None when it names no module."""
    if named.startswith('scripts/'):
        return named if (root / named).is_file() else None
    if module_file(named, root):
        return named
    mod, _, attr = named.rpartition('.')
    f = module_file(mod, root) if mod else None
    return mod if f and attr in top_level_names(f) else None


def module_stem(module: str) -> str:
    """``lsn_ros.data.layout`` -> ``test_data_layout``; ``msg_adapters.frames`` ->
    ``test_msg_adapters_frames``; ``scripts/x.py`` -> ``test_scripts_x``."""
    if module.startswith('scripts/'):
        return 'test_scripts_' + module[len('scripts/'):-len('.py')]
    parts = module.split('.')
    return 'test_' + '_'.join(parts[1:] if parts[0] == 'lsn_ros' else parts)


def naming_problem(stem: str, doc: str | None, root: Path = ROOT) -> str | None:
    """Why test file ``stem`` with docstring ``doc`` breaks the convention, or None."""
    if not doc:
        return 'no module docstring'
    label = LINTERS.get(stem) or next(
        (v for k, v in FEATURES.items() if stem.startswith(k)), None)
    if label is not None:
        return None if doc.startswith(label) else f'docstring does not start with {label!r}'
    m = _NAMED.match(doc)
    if not m:
        return ('docstring starts with neither a ``module`` nor a feature label '
                f'({", ".join(sorted(set(FEATURES.values()) | set(LINTERS.values())))})')
    module = covered_module(m.group(1), root)
    if module is None:
        return f'docstring names {m.group(1)}, which is no module of {PACKAGES} or scripts/'
    want = module_stem(module)
    if stem != want and not stem.startswith(want + '_'):
        return f'a test of {module} is named {want}.py (or {want}_<aspect>.py)'
    return None


def _test_files() -> list[Path]:
    return sorted(HERE.glob('test_*.py'))


def test_test_folder_holds_tests_conftest_and_the_helpers_package_only():
    loose = sorted(f.name for f in HERE.glob('*.py')
                   if f.name != 'conftest.py' and not f.name.startswith('test_'))
    assert not loose, f'{loose} in test/: helpers belong in test/helpers/'
    helpers = HERE / 'helpers'
    assert (helpers / '__init__.py').is_file()
    inside = sorted(f.name for f in helpers.rglob('test_*.py'))
    assert not inside, f'tests in test/helpers/: {inside}'


def test_no_test_file_imports_another():
    """Shared code lives in ``test/helpers/``: importing a test module would run its
    module-level set-up and tie two files together."""
    bad = []
    for path in _test_files():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ''] if isinstance(node, ast.ImportFrom) else [])
            bad += [f'{path.name} imports {n}' for n in names if n.startswith('test_')]
    assert not bad, bad


@pytest.mark.parametrize('path', _test_files(), ids=lambda p: p.name)
def test_each_test_file_names_what_it_covers(path):
    doc = ast.get_docstring(ast.parse(path.read_text(), str(path)))
    problem = naming_problem(path.stem, doc)
    assert problem is None, f'{path.name}: {problem}'


@pytest.mark.parametrize('stem, doc, ok', [
    ('test_data_layout', '``lsn_ros.data.layout``: layouts.', True),
    ('test_data_layout_yaml', '``lsn_ros.data.layout``: YAML files.', True),
    ('test_default_models', '``lsn_ros.default_models.make_portable``: paths.', True),
    ('test_msg_adapters_frames', '``msg_adapters.frames``: frames.', True),
    ('test_scripts_validate_recipe', '``scripts/validate_recipe.py``: selection.', True),
    ('test_live_nodes', 'Live graph: the nodes.', True),
    ('test_flake8', 'Lint: flake8.', True),
    ('test_layouts', '``lsn_ros.data.layout``: layouts.', False),       # name says no module
    ('test_data_layoutx', '``lsn_ros.data.layout``: layouts.', False),
    ('test_data_nothing', '``lsn_ros.data.nothing``: gone.', False),    # no such module
    ('test_data_layout', '``lsn_ros.data.layout.a.b``: too deep.', False),
    ('test_scripts_nothing', '``scripts/nothing.py``: gone.', False),
    ('test_data_layout', 'Sensor layouts.', False),                     # names nothing
    ('test_live_nodes', 'The live nodes.', False),                      # label missing
    ('test_data_layout', None, False),
])
def test_the_convention_checker_itself(stem, doc, ok):
    assert (naming_problem(stem, doc) is None) == ok, naming_problem(stem, doc)
