"""Test-session isolation: loopback-only DDS discovery and a domain id of our own."""
from __future__ import annotations

import os
from pathlib import Path
import sys

import pytest

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from lsn_ros import rosenv  # noqa: E402

# Before any test can call rclpy.init: loopback discovery + a domain id no other lsn_ros
# process on this machine holds (parallel CI jobs never see each other).
os.environ['LSN_ROS_FORCE_NEW_DOMAIN'] = '1'
DOMAIN_ID = rosenv.isolate_this_process()
os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)


def ev_objects_zip() -> Path:
    """The verified Ev-Objects.zip (lsn_ros.data.fetch.find: $LSN_ROS_DATA, ../shared/data,
    the fetch cache). Missing: the test is skipped with the fetch command, or fails under
    CI=true (CI must run the data tests). A wrong file always fails."""
    from lsn_ros.data import fetch
    try:
        found = fetch.find('ev-objects')
    except fetch.FetchError as exc:
        pytest.fail(str(exc))
    if found is None:
        where = ', '.join(str(c.parent) for c in fetch.candidates('ev-objects'))
        msg = (f'Ev-Objects.zip (NeuTouch Objects-v0) not in {where}: run `'
               f"{fetch.fetch_command('ev-objects')}` (or set LSN_ROS_DATA to its folder)")
        if os.environ.get('CI', '').strip().lower() in ('true', '1', 'yes'):
            pytest.fail(f'{msg} [CI=true: the data tests must run]')
        pytest.skip(msg)
    return found


@pytest.fixture(scope='session')
def domain_id() -> int:
    return DOMAIN_ID


@pytest.fixture(scope='session')
def ev_objects_dir(tmp_path_factory) -> Path:
    """The real NeuTouch Objects-v0 release, unzipped once per session (never copied
    into the repository)."""
    src = ev_objects_zip()
    import zipfile
    out = tmp_path_factory.mktemp('ev_objects')
    with zipfile.ZipFile(src) as zf:
        zf.extractall(out)
    root = out / 'Ev-Objects'
    return root if root.is_dir() else out


@pytest.fixture
def rclpy_context():
    """A fresh rclpy context on this session's isolated domain; shut down afterwards."""
    import rclpy
    from rclpy.context import Context
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_ID)
    try:
        yield ctx
    finally:
        ctx.try_shutdown()
