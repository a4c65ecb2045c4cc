"""Architecture: annotations of layouts, checkpoints, configs and binnings name their type.

The package sources (lsn_ros/, msg_adapters/) are parsed with ``ast``; a function
parameter, a function's return or an annotated attribute / variable whose name is a layout,
checkpoint, config or binning name (:func:`is_typed_name`) must not be annotated ``Any``
(bare, ``typing.Any``, ``'Any'`` or a union with ``Any`` in it, e.g. ``Any | None``): the
loaded checkpoint is ``lsn_ros.checkpoint.Checkpoint``, a layout
``lsn_ros.data.layout.SensorLayout`` (``LayoutLike`` where its dict is accepted), a binning
``lsn_ros.data.binning.BinningConfig``, a JSON-like config block ``dict[str, Any]``.
Containers of ``Any`` (``dict[str, Any]``) are fine.
"""
from __future__ import annotations

import ast
from typing import NamedTuple

import pytest

from helpers.lint import ROOT

pytestmark = pytest.mark.linter

PACKAGES = ('lsn_ros', 'msg_adapters')

#: ``_``-separated words that make a name a layout / checkpoint / config / binning name:
#: ``layout``, ``ck_layout``, ``sensor_layout``, ``ck``, ``ckpt``, ``checkpoint``,
#: ``binning``, ``merged_binning``, ``config``, ``cfg``, ``config_from``, ...
TYPED_WORDS = frozenset({'layout', 'ck', 'ckpt', 'checkpoint', 'binning', 'config', 'cfg'})

#: ``(file, kind, name)`` findings left ``Any`` on purpose (none).
KNOWN_ANY: frozenset[tuple[str, str, str]] = frozenset()


class Finding(NamedTuple):
    """One ``Any`` annotation of a typed name: where, what kind, which name."""

    where: str
    kind: str
    name: str


def is_typed_name(name: str) -> bool:
    """Whether ``name`` (leading underscores ignored) has a word of :data:`TYPED_WORDS`."""
    return bool(set(name.lstrip('_').lower().split('_')) & TYPED_WORDS)


def is_any(node: ast.expr | None) -> bool:
    """Whether annotation ``node`` is ``Any`` or a ``|`` / ``Optional`` / ``Union`` with
    ``Any`` as one of its members (a string annotation is parsed first)."""
    if node is None:
        return False
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        try:
            return is_any(ast.parse(node.value, mode='eval').body)
        except SyntaxError:
            return False
    if isinstance(node, ast.Name):
        return node.id == 'Any'
    if isinstance(node, ast.Attribute):
        return node.attr == 'Any'
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.BitOr):
        return is_any(node.left) or is_any(node.right)
    if isinstance(node, ast.Subscript):
        head = node.value.id if isinstance(node.value, ast.Name) else getattr(
            node.value, 'attr', '')
        if head in ('Optional', 'Union'):
            members = node.slice.elts if isinstance(node.slice, ast.Tuple) else [node.slice]
            return any(is_any(m) for m in members)
    return False


def _target_name(target: ast.expr) -> str | None:
    if isinstance(target, ast.Name):
        return target.id
    if isinstance(target, ast.Attribute):
        return target.attr
    return None


def findings_in(source: str, where: str) -> list[Finding]:
    """Every parameter, return and annotated assignment of ``source`` whose name is a
    typed name (:func:`is_typed_name`) annotated ``Any`` (:func:`is_any`)."""
    out: list[Finding] = []
    for node in ast.walk(ast.parse(source, filename=where)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            a = node.args
            params = a.posonlyargs + a.args + a.kwonlyargs + [
                p for p in (a.vararg, a.kwarg) if p is not None]
            out += [Finding(f'{where}:{p.lineno}', 'parameter', f'{node.name}({p.arg})')
                    for p in params if is_typed_name(p.arg) and is_any(p.annotation)]
            if is_typed_name(node.name) and is_any(node.returns):
                out.append(Finding(f'{where}:{node.lineno}', 'return', f'{node.name}()'))
        elif isinstance(node, ast.AnnAssign):
            name = _target_name(node.target)
            if name and is_typed_name(name) and is_any(node.annotation):
                out.append(Finding(f'{where}:{node.lineno}', 'attribute', name))
    return out


def all_findings() -> list[Finding]:
    """The findings of every .py file under :data:`PACKAGES`."""
    return [f for package in PACKAGES for path in sorted((ROOT / package).rglob('*.py'))
            for f in findings_in(path.read_text(), str(path.relative_to(ROOT)))]


def test_the_checker_sees_any_on_typed_names_only():
    src = ('from typing import Any, Optional\nimport typing\n'
           'def f(layout: Any, ck_layout: "Any", *, binning: Any | None = None,\n'
           '      cfg: Optional[Any] = None, config: dict[str, Any] = {},\n'
           '      model: Any = None, ckpt: typing.Any = None, **checkpoint: Any) -> Any:\n'
           '    pass\n'
           'def sensor_layout() -> Any:\n    pass\n'
           'def layouts() -> Any:\n    pass\n'
           'class K:\n    binning: Any\n    name: Any\n'
           '    def __init__(self):\n        self._layout: Any = None\n'
           '        self.config: dict[str, Any] = {}\n')
    found = {(f.kind, f.name) for f in findings_in(src, 'x.py')}
    assert found == {('attribute', '_layout'), ('attribute', 'binning'),
                     ('parameter', 'f(binning)'), ('parameter', 'f(cfg)'),
                     ('parameter', 'f(ck_layout)'), ('parameter', 'f(checkpoint)'),
                     ('parameter', 'f(ckpt)'), ('parameter', 'f(layout)'),
                     ('return', 'sensor_layout()')}


def test_the_checker_reads_the_package_sources():
    paths = [p for package in PACKAGES for p in (ROOT / package).rglob('*.py')]
    assert any(p.name == 'layout.py' for p in paths), f'no package sources under {ROOT}'


def _key(f: Finding) -> tuple[str, str, str]:
    return f.where.rsplit(':', 1)[0], f.kind, f.name


def test_no_layout_checkpoint_config_or_binning_is_annotated_any():
    found = [f for f in all_findings() if _key(f) not in KNOWN_ANY]
    assert not found, (f'{len(found)} layout / checkpoint / config / binning annotations '
                       'say Any; name the type (Checkpoint, SensorLayout, LayoutLike, '
                       'BinningConfig, dict[str, Any] for a JSON-like block):\n'
                       + '\n'.join(f'  {f.where}  {f.kind}  {f.name}' for f in found))


def test_every_known_any_is_still_there():
    stale = sorted(KNOWN_ANY - {_key(f) for f in all_findings()})
    assert not stale, f'typed now, drop them from KNOWN_ANY: {stale}'
