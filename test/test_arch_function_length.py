"""Architecture: no function of the package sources (lsn_ros/, msg_adapters/) is longer
than ``MAX_LINES`` lines of body, so each reads as one named step."""
from __future__ import annotations

import ast
from pathlib import Path
from typing import NamedTuple

import pytest

from helpers.lint import ROOT

pytestmark = pytest.mark.linter

MAX_LINES = 60
PACKAGES = ('lsn_ros', 'msg_adapters')


class Span(NamedTuple):
    """One function: its qualified name, where it is defined and its body length."""

    name: str
    where: str
    lines: int


def body_length(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """Lines from the first body statement after the docstring to the function's last
    line, inclusive (nested functions and classes count toward their enclosing
    function); 0 for a function whose body is only a docstring."""
    body = node.body
    if (body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
            and isinstance(body[0].value.value, str)):
        body = body[1:]
    if not body:
        return 0
    return node.end_lineno - body[0].lineno + 1


def function_spans(path: Path) -> list[Span]:
    """Every function and method defined in ``path``, nested ones included, named
    ``Outer.inner`` by their enclosing classes and functions."""
    tree = ast.parse(path.read_text(), filename=str(path))
    rel = path.relative_to(ROOT)
    spans: list[Span] = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                name = f'{prefix}{child.name}'
                spans.append(Span(name, f'{rel}:{child.lineno}', body_length(child)))
                visit(child, f'{name}.')
            elif isinstance(child, ast.ClassDef):
                visit(child, f'{prefix}{child.name}.')
            else:
                visit(child, prefix)

    visit(tree, '')
    return spans


def all_spans() -> list[Span]:
    """The spans of every .py file under ``PACKAGES``, longest first."""
    spans = [span for package in PACKAGES for path in sorted((ROOT / package).rglob('*.py'))
             for span in function_spans(path)]
    return sorted(spans, key=lambda s: (-s.lines, s.where))


def describe(spans: list[Span]) -> str:
    """One ``lines  file:line  name`` row per span."""
    return '\n'.join(f'{s.lines:5d}  {s.where}  {s.name}' for s in spans)


def test_body_length_counts_from_first_statement_after_docstring():
    tree = ast.parse('def f():\n    """Doc.\n\n    More."""\n    a = 1\n\n    return a\n\n\n'
                     'def g():\n    """Only a docstring."""\n\n\n'
                     'def h(): return 1\n')
    assert [body_length(node) for node in tree.body] == [3, 0, 1]


def test_no_function_longer_than_max(capsys):
    spans = all_spans()
    assert spans, f'no functions found under {PACKAGES} in {ROOT}'
    with capsys.disabled():
        print(f'\nlongest functions (body lines, docstring excluded):\n{describe(spans[:10])}')
    over = [s for s in spans if s.lines > MAX_LINES]
    assert not over, (f'{len(over)} functions are over {MAX_LINES} lines; extract named '
                      f'steps:\n{describe(over)}')
