"""Packaging: the package installs and is laid out the way ROS 2 and pip users expect."""
from __future__ import annotations

import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys

import numpy as np
import pytest

from lsn_ros import cli, resources, rosenv

ROOT = Path(__file__).resolve().parent.parent
NODE_EXES = ('classifier', 'slip_detector', 'perception', 'managed_classifier',
             'managed_slip_detector', 'replay')


def _venv_tool(name: str) -> str | None:
    """A console script of this interpreter's environment (PATH as a fallback)."""
    return shutil.which(name, path=os.path.dirname(sys.executable)) or shutil.which(name)


def test_cli_help_lists_every_subcommand():
    exe = _venv_tool('lsn-ros')
    assert exe, 'lsn-ros is not on PATH: run the README set-up (scripts/setup_env.sh)'
    out = subprocess.run([exe, '--help'], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    for name in cli.SUBCOMMANDS:
        assert name in out.stdout


def test_cli_unknown_command_fails():
    with pytest.raises(SystemExit) as exc:
        cli.main(['no-such-command'])
    assert exc.value.code == 2


def test_models_dir_found_from_source_tree(monkeypatch):
    monkeypatch.delenv('LSN_ROS_MODELS', raising=False)
    found = resources.models_dir()
    assert found.is_dir()
    assert found.name == 'models'


def test_models_dir_override(tmp_path, monkeypatch):
    monkeypatch.setenv('LSN_ROS_MODELS', str(tmp_path))
    assert resources.models_dir() == tmp_path


def test_domain_ids_are_unique_across_processes():
    code = 'from lsn_ros import rosenv; print(rosenv.claim_domain_id())'
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    mine = rosenv.claim_domain_id()
    other = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                           env=env, timeout=60)
    assert other.returncode == 0, other.stderr
    assert int(other.stdout.strip()) != mine
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'


@pytest.mark.slow
def test_colcon_build_puts_executables_where_ros2_run_looks(tmp_path):
    """colcon build in a scratch workspace; ament_index finds the package prefix and
    lib/lsn_ros/<exe> exists and is executable (what ``ros2 run lsn_ros <exe>`` execs)."""
    colcon = _venv_tool('colcon')
    assert colcon, 'colcon missing: it is a test dependency in requirements-test.txt'
    ws = tmp_path / 'ws'
    (ws / 'src').mkdir(parents=True)
    # A clean copy of the package (no venv, no build outputs), as a user would clone it.
    shutil.copytree(ROOT, ws / 'src' / 'lsn_ros', ignore=shutil.ignore_patterns(
        '.venv', '.git', 'build', 'install', 'log', '__pycache__', '*.egg-info',
        '.pytest_cache', '.hypothesis', 'out'))
    env = dict(os.environ)
    proc = subprocess.run([colcon, 'build', '--packages-select', 'lsn_ros'], cwd=ws,
                          env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    prefix = ws / 'install' / 'lsn_ros'
    probe = ('from ament_index_python.packages import get_package_prefix, '
             'get_package_share_directory as s; '
             'print(get_package_prefix("lsn_ros")); print(s("lsn_ros"))')
    env['AMENT_PREFIX_PATH'] = f'{prefix}:{sys.prefix}'
    # what `source install/setup.bash` adds: the installed package (and its entry-point
    # metadata) comes before this checkout's editable pip install, which has no node
    # executables (pip mode puts only lsn-ros on PATH)
    site = sorted(prefix.glob('lib/python*/site-packages'))
    assert site, 'colcon installed no site-packages'
    env['PYTHONPATH'] = os.pathsep.join([str(site[0]), *filter(None, [env.get('PYTHONPATH')])])
    found = subprocess.run([sys.executable, '-c', probe], env=env, capture_output=True,
                           text=True, timeout=60)
    assert found.returncode == 0, found.stderr
    pkg_prefix, share = found.stdout.split()
    assert Path(pkg_prefix) == prefix
    assert (Path(share) / 'package.xml').is_file()
    assert (Path(share) / 'LICENSE').is_file()
    assert (Path(share) / 'models').is_dir()
    # params files and the launch file, where ros2 launch / --params-file users look
    for f in ('config/classifier.yaml', 'config/slip_detector.yaml',
              'launch/lsn_ros.launch.py', 'launch/two_grippers.launch.py'):
        assert (Path(share) / f).is_file(), f'share/lsn_ros/{f} not installed'
    # the native neuron loops' C source and every header it includes are installed beside
    # the module that compiles them
    sources = sorted(f.name for f in (ROOT / 'lsn_ros' / 'snn').glob('*.[ch]'))
    assert {'_kernels.c', '_kernels_body.h'} <= set(sources)
    for name in sources:
        assert list(Path(pkg_prefix).glob(f'lib/python*/site-packages/lsn_ros/snn/{name}')), \
            f'lsn_ros/snn/{name} not installed (setup.py package_data)'
    for exe in NODE_EXES + ('lsn-ros',):
        path = Path(pkg_prefix) / 'lib' / 'lsn_ros' / exe
        assert path.is_file(), f'{path} missing: ros2 run lsn_ros {exe} would fail'
        assert os.access(path, os.X_OK)
    help_ = subprocess.run([str(Path(pkg_prefix) / 'lib' / 'lsn_ros' / 'lsn-ros'), '--help'],
                           env=env, capture_output=True, text=True, timeout=120)
    assert help_.returncode == 0, help_.stderr
    _installed_nodes_start(Path(pkg_prefix), Path(share), env, tmp_path)


def _installed_nodes_start(prefix: Path, share: Path, env: dict, tmp_path: Path) -> None:
    """What ``ros2 run lsn_ros <node>`` execs starts: classifier (with the installed
    params file share/lsn_ros/config/classifier.yaml) and slip_detector (through the
    installed ``lsn-ros run``) load the default models installed in share/lsn_ros/models
    and exit cleanly after a timed run; replay plays a small bag and exits 0 (all on this
    session's loopback domain)."""
    from lsn_ros.data import bags
    from msg_adapters.events import make_events
    bag = tmp_path / 'tiny_bag'
    t0 = 1_700_000_000 * 10**9
    bags.write_event_bag(bag, make_events(t0 + np.arange(50) * 1_000_000, np.arange(50) % 39,
                                          np.arange(50) % 2), labels=[(t0, 'mug')])
    env = rosenv.loopback_env(int(os.environ['ROS_DOMAIN_ID']), env)
    env.pop('LSN_ROS_MODELS', None)
    lib = prefix / 'lib' / 'lsn_ros'
    runs = {
        'classifier': [str(lib / 'classifier'), '--ros-args', '--params-file',
                       str(share / 'config' / 'classifier.yaml'), '-p', 'exit_after_s:=1.0'],
        'slip_detector': [str(lib / 'lsn-ros'), 'run', 'slip_detector', '--ros-args',
                          '-p', 'exit_after_s:=1.0'],
        # nobody subscribes here: publish without waiting for a subscriber
        'replay': [str(lib / 'replay'), '--ros-args', '-p', f'bag:={bag}', '-p', 'rate:=0.0',
                   '-p', 'wait_subscribers:=0', '-p', 'start_delay_s:=0.0',
                   '-p', 'linger_s:=0.1'],
    }
    # a node that hangs is killed with SIGABRT: faulthandler then prints every thread's
    # stack, so the failure says where it hung
    env['PYTHONFAULTHANDLER'] = '1'
    procs = {exe: subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE,
                                   stderr=subprocess.STDOUT, text=True)
             for exe, cmd in runs.items()}
    for exe, p in procs.items():
        try:
            out, _ = p.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            p.send_signal(signal.SIGABRT)
            out, _ = p.communicate(timeout=30)
            pytest.fail(f'{exe} did not stop within 120 s of exit_after_s:=1.0; its threads:\n'
                        f'{out[-6000:]}')
        assert p.returncode == 0, f'{exe} did not start and stop cleanly:\n{out[-3000:]}'
        assert 'Traceback' not in out, out[-3000:]
        if exe != 'replay':
            assert str(share / 'models') in out, f'{exe} did not load the installed model'
