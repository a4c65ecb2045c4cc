"""Lint: pydocstyle (pep257 convention, ignores and their reasons in setup.cfg) is clean on the
sources."""
from __future__ import annotations

import pytest

from helpers.lint import CONFIG, ROOT, TARGETS, report, run_linter

pytestmark = pytest.mark.linter


def test_pep257_clean():
    proc = run_linter('pydocstyle', f'--config={CONFIG}', *TARGETS)
    assert proc.returncode == 0, report(
        proc, f'fix the findings above (run: cd {ROOT} && pydocstyle {" ".join(TARGETS)})')


def test_pep257_config_flags_what_it_selects(tmp_path):
    """The repository configuration really selects: an undocumented module and class, a
    backslash in a non-raw docstring and a blank line after a function docstring are each
    reported, in test_*.py files too."""
    bad = tmp_path / 'test_bad.py'
    bad.write_text('class A:\n    pass\n\n\n'
                   'def f():\n    """Uses \\\\tau."""\n\n    return 1\n')
    proc = run_linter('pydocstyle', f'--config={CONFIG}', str(bad))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    codes = {line.split(':')[0].strip() for line in proc.stdout.splitlines()
             if line.startswith(' ')}
    assert codes == {'D100', 'D101', 'D301', 'D202'}, proc.stdout
