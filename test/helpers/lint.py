"""Shared by the linter tests: what is linted and how a linter is run on it."""
from __future__ import annotations

import importlib.util
from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / 'setup.cfg'
# Every Python source of the package, its tests, scripts and launch files.
TARGETS = ('lsn_ros', 'msg_adapters', 'test', 'scripts', 'launch', 'setup.py')


def run_linter(module: str, *args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    """``python -m <module> <args>`` with this interpreter; stdout and stderr as text.

    A linter this interpreter lacks fails the test, saying how to install it.
    """
    if importlib.util.find_spec(module) is None:
        pytest.fail(f'{module} is not installed for {sys.executable}: it is pinned in '
                    'requirements-test.txt; run `source scripts/setup_env.sh`')
    return subprocess.run([sys.executable, '-m', module, *args], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


def report(proc: subprocess.CompletedProcess, fix: str) -> str:
    """An assertion message: the linter's findings and how to fix or run them."""
    out = (proc.stdout + proc.stderr).strip()
    lines = out.splitlines()
    head = '\n'.join(lines[:60]) + (f'\n... ({len(lines) - 60} more lines)' if len(lines) > 60
                                    else '')
    return f'{head}\n{fix}'
