"""End to end: the README is a guide that cannot rot: its runnable blocks run, its flags exist.

Markers in README.md (HTML comments, invisible on GitHub), each right before a fenced block:

* ``<!-- runnable -->`` before a ```` ```bash ```` block: run by
  :func:`test_readme_walkthrough_runs`, in README order, with ``bash -e -o pipefail`` in
  one empty temporary folder (files of earlier blocks stay), loopback DDS discovery and a
  domain id of this test session;
* ``<!-- file: NAME -->`` before any block: its text is written to ``NAME`` in that folder
  before the runnable blocks that follow it (the subscriber snippet the walkthrough runs).

The two commands at the top (the demo and the whole suite) are deliberately not marked.
Every ``lsn-ros`` command line in any bash block of the README and of docs/reference.md is
checked against the real parsers (subcommand, ``--options``, node names, ``-p`` parameters).
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
import importlib
import os
from pathlib import Path
import re
import shlex
import signal
import subprocess
import sys

import pytest

from lsn_ros import rosenv

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / 'README.md'
MAX_LINES = 300
#: history that belongs in docs/status.md, not in the guide or the interfaces
HISTORY = re.compile(r'20[0-9][0-9]-[0-9][0-9]|This stop|\(was |load average|\b[Ii]ssues? [0-9]'
                     r'|\b[0-9]{1,2} (Jan|Feb|Mar|Apr|May|Jun|Jul|Aug|Sep|Oct|Nov|Dec)\b')
MARKER = re.compile(r'^<!--\s*(runnable|file:\s*(\S+))\s*-->\s*$')
FENCE = re.compile(r'^```(\w*)\s*$')
BLOCK_TIMEOUT_S = 240


@dataclass(frozen=True)
class Block:
    """One fenced block: ``kind`` 'runnable' | 'file' | '' (unmarked), ``name`` (file
    blocks), ``lang`` (fence info), ``body`` (text without fences), ``line`` (1-based line
    of the opening fence)."""

    kind: str
    name: str
    lang: str
    body: str
    line: int


def readme_blocks(text: str) -> list[Block]:
    """Every fenced block of ``text`` in order, with its marker.

    Raises:
        ValueError: a marker not directly followed (blank lines aside) by a fence, or an
            unclosed fence.
    """
    lines, blocks, pending, i = text.split('\n'), [], None, 0
    while i < len(lines):
        marker = MARKER.match(lines[i])
        fence = FENCE.match(lines[i])
        if marker:
            pending = (('file', marker.group(2)) if marker.group(2) else ('runnable', ''))
        elif fence:
            end = next((j for j in range(i + 1, len(lines)) if lines[j].strip() == '```'),
                       None)
            if end is None:
                raise ValueError(f'README.md:{i + 1}: fence never closed')
            kind, name = pending or ('', '')
            blocks.append(Block(kind, name, fence.group(1),
                                '\n'.join(lines[i + 1:end]) + '\n', i + 1))
            pending, i = None, end
        elif pending and lines[i].strip():
            raise ValueError(f'README.md:{i + 1}: a marker must be followed by a fence')
        i += 1
    return blocks


def _blocks() -> list[Block]:
    return readme_blocks(README.read_text(encoding='utf-8'))


def test_readme_is_a_short_guide_without_history():
    text = README.read_text(encoding='utf-8')
    n_lines = len(text.splitlines())
    assert n_lines <= MAX_LINES, \
        f'README.md has {n_lines} lines: keep the guide <= {MAX_LINES}'
    for path in (README, ROOT / 'docs' / 'interfaces.md'):
        bad = [f'{path.name}:{n}: {line[:80]}'
               for n, line in enumerate(path.read_text(encoding='utf-8').splitlines(), 1)
               if HISTORY.search(line)]
        assert not bad, 'history belongs in docs/status.md:\n' + '\n'.join(bad)
    for target in re.findall(r'\]\(([^)#]+)\)', text):
        assert (ROOT / target).exists(), f'README links to a missing file: {target}'


def test_readme_top_commands_are_the_scripts_ci_runs():
    first = _blocks()[0]
    commands = [line.split('#')[0].strip() for line in first.body.splitlines()]
    assert [c for c in commands if c] == ['bash scripts/demo.sh', 'bash scripts/test.sh']
    assert first.kind == '', 'the demo and the whole suite are not runnable blocks'
    assert (ROOT / 'scripts' / 'demo.sh').is_file() and (ROOT / 'scripts' / 'test.sh').is_file()
    assert 'bash scripts/test.sh' in (ROOT / '.ci' / 'run').read_text(encoding='utf-8')


def test_readme_walkthrough_records_trains_evaluates_and_serves():
    blocks = _blocks()
    runnable = ''.join(b.body for b in blocks if b.kind == 'runnable')
    files = {b.name for b in blocks if b.kind == 'file'}
    assert 'slip_listener.py' in files
    for step in ('lsn-ros synth', '--frame-id tactile_sensor_link', 'lsn-ros train',
                 'lsn-ros eval', 'lsn-ros run perception', 'lsn-ros run replay',
                 'python slip_listener.py --until-slip'):
        assert step in runnable, f'the README walkthrough no longer runs {step!r}'
    assert all(b.lang == 'bash' for b in blocks if b.kind == 'runnable')


# ------------------------------------------------------------------ flags vs the parsers
def _command_lines(body: str) -> list[list[str]]:
    """The ``lsn-ros`` commands of a bash block as token lists (continuations joined)."""
    joined = re.sub(r'\\\n\s*', ' ', body)
    out = []
    for line in joined.splitlines():
        line = line.split(' #')[0].strip().rstrip('&').strip()
        if line.startswith('lsn-ros '):
            out.append(shlex.split(line))
    return out


def _option_strings(parser) -> set[str]:
    opts = set()
    for action in parser._actions:  # argparse offers no public walk over its actions
        opts.update(action.option_strings)
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                opts |= _option_strings(sub)
    return opts


def _node_params() -> dict[str, set[str]]:
    from lsn_ros.nodes import classifier, common, replay, slip_detector
    shared = {p.name for p in common.COMMON_PARAMS} | {'use_sim_time'}
    return {'classifier': shared | {p.name for p in classifier.PARAMS},
            'slip_detector': shared | {p.name for p in slip_detector.PARAMS},
            'replay': {p.name for p in replay.PARAMS} | {'use_sim_time'}}


def _check_ros_args(where: str, node: str, ros_args: list[str],
                    params: dict[str, set[str]]) -> None:
    nodes = ['classifier', 'slip_detector'] if node.endswith('perception') else \
        [node.removeprefix('managed_')]
    for flag, value in zip(ros_args, ros_args[1:]):
        if flag != '-p':
            continue
        name = value.split(':=')[0]
        target, _, name = name.rpartition(':')
        for n in ([target] if target else nodes):
            assert n in nodes and name in params[n], \
                f'{where}: `-p {value}`: {n} has no parameter {name!r}'


def test_readme_commands_use_real_options():
    from lsn_ros import cli
    from lsn_ros.nodes import run as run_cmd
    params, checked = _node_params(), 0
    reference = ROOT / 'docs' / 'reference.md'
    for block, doc in [(b, 'README.md') for b in _blocks()] + [
            (b, 'docs/reference.md') for b in readme_blocks(reference.read_text('utf-8'))]:
        if block.lang != 'bash':
            continue
        where = f'{doc}:{block.line}'
        for tokens in _command_lines(block.body):
            cmd = tokens[1]
            assert cmd in cli.SUBCOMMANDS, f'{where}: `lsn-ros {cmd}` is no command'
            if cmd == 'run':
                assert tokens[2] in run_cmd.NODES, f'{where}: no node {tokens[2]!r}'
                ros = tokens[tokens.index('--ros-args') + 1:] if '--ros-args' in tokens else []
                _check_ros_args(where, tokens[2], ros, params)
                checked += 1
                continue
            parser = argparse.ArgumentParser()
            importlib.import_module(cli.SUBCOMMANDS[cmd][0]).add_arguments(parser)
            known = _option_strings(parser)
            for tok in tokens[2:]:
                if tok.startswith('--'):
                    opt = tok.split('=')[0]
                    assert opt in known, f'{where}: `lsn-ros {cmd} {opt}`: no such option'
            checked += 1
    assert checked >= 8, 'the README should show the lsn-ros commands a user runs'


def test_readme_launch_arguments_exist():
    checked = 0
    for block in _blocks():
        joined = re.sub(r'\\\n\s*', ' ', block.body) if block.lang == 'bash' else ''
        for line in joined.splitlines():
            tokens = line.split()
            if tokens[:3] != ['ros2', 'launch', 'lsn_ros']:
                continue
            source = (ROOT / 'launch' / tokens[3]).read_text(encoding='utf-8')
            for arg in (t.split(':=')[0] for t in tokens[4:] if ':=' in t):
                side, _, rest = arg.partition('_')
                per_side = side in ('left', 'right') and f"'{rest}'" in source
                assert f"'{arg}'" in source or per_side, \
                    f'README.md:{block.line}: {tokens[3]} declares no argument {arg!r}'
                checked += 1
    assert checked >= 4, 'the README should show the launch files with their arguments'


# ------------------------------------------------------------------ the walkthrough, live
def _run_block(block: Block, cwd: Path, env: dict[str, str]) -> None:
    proc = subprocess.Popen(['bash', '-e', '-o', 'pipefail', '-c', block.body], cwd=cwd,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=BLOCK_TIMEOUT_S)
        rc = proc.returncode
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, rc = proc.communicate()[0], f'timeout after {BLOCK_TIMEOUT_S} s'
    finally:
        try:  # a background process the block left behind (its own session)
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    if rc != 0:
        pytest.fail(f'README.md block at line {block.line} failed ({rc}):\n{block.body}'
                    f'--- output (end) ---\n{out[-4000:]}', pytrace=False)


@pytest.mark.ros
@pytest.mark.slow
def test_readme_walkthrough_runs(tmp_path, domain_id):
    env = rosenv.loopback_env(domain_id)
    env['PATH'] = f'{Path(sys.executable).parent}{os.pathsep}{env.get("PATH", "")}'
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    env.pop('LSN_ROS_FORCE_NEW_DOMAIN', None)
    ran = 0
    for block in _blocks():
        if block.kind == 'file':
            (tmp_path / block.name).write_text(block.body, encoding='utf-8')
        elif block.kind == 'runnable':
            _run_block(block, tmp_path, env)
            ran += 1
    assert ran >= 4
