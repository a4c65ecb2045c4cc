"""Lint: flake8 (pycodestyle + pyflakes, configured in setup.cfg) is clean on the sources."""
from __future__ import annotations

import pytest

from helpers.lint import CONFIG, ROOT, TARGETS, report, run_linter

pytestmark = pytest.mark.linter


def test_flake8_clean():
    proc = run_linter('flake8', f'--config={CONFIG}', *TARGETS)
    assert proc.returncode == 0, report(
        proc, f'fix the findings above (run: cd {ROOT} && flake8 {" ".join(TARGETS)})')


def test_flake8_config_flags_what_it_selects(tmp_path):
    """The repository configuration really selects: an unused import, an unused local
    and a 100-character line are each reported."""
    bad = tmp_path / 'bad.py'
    bad.write_text('import os\n\n\ndef f():\n    unused = 1\n'
                   f"    return '{'x' * 87}'\n")
    proc = run_linter('flake8', f'--config={CONFIG}', str(bad))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    codes = {line.split()[1] for line in proc.stdout.splitlines() if line.strip()}
    assert codes == {'F401', 'F841', 'E501'}, proc.stdout
