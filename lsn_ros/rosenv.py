"""Keep every ROS process of tests, the demo and benchmarks on loopback and isolated.

``claim_domain_id()`` picks a ``ROS_DOMAIN_ID`` no other lsn_ros process on this machine
holds (an advisory ``flock`` per id, held until the process exits), so parallel runs never
see each other's topics. ``loopback_env()`` returns an environment for child processes.
"""
from __future__ import annotations

import fcntl
import os
from pathlib import Path
import tempfile

# Fast DDS computes UDP ports from the domain id; 0..101 are safe on Linux. 0 is the ROS
# default that an unrelated ROS process would use, so we never hand it out.
_FIRST, _LAST = 1, 101
_held: dict[int, int] = {}


def claim_domain_id() -> int:
    """Claim and return a free domain id (1..101), held until this process exits.

    Raises:
        RuntimeError: if every id is held by another process.
    """
    if _held:
        return next(iter(_held))
    lock_dir = Path(tempfile.gettempdir()) / 'lsn_ros_domains'
    lock_dir.mkdir(exist_ok=True)
    start = os.getpid() % (_LAST - _FIRST + 1)
    for k in range(_LAST - _FIRST + 1):
        dom = _FIRST + (start + k) % (_LAST - _FIRST + 1)
        fd = os.open(lock_dir / f'{dom}.lock', os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        _held[dom] = fd
        return dom
    raise RuntimeError('no free ROS_DOMAIN_ID in 1..101: too many lsn_ros processes running')


def isolate_this_process() -> int:
    """Set loopback discovery and a claimed domain id in ``os.environ``; return the id.

    Must run before ``rclpy.init``. An id already set by a parent (for example the demo
    that starts its nodes in one domain) is kept.
    """
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    if 'ROS_DOMAIN_ID' not in os.environ or os.environ.get('LSN_ROS_FORCE_NEW_DOMAIN'):
        os.environ['ROS_DOMAIN_ID'] = str(claim_domain_id())
    return int(os.environ['ROS_DOMAIN_ID'])


def loopback_env(domain_id: int, base: dict[str, str] | None = None) -> dict[str, str]:
    """Environment for a child ROS process: loopback discovery, the given domain id."""
    env = dict(os.environ if base is None else base)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    env.pop('ROS_LOCALHOST_ONLY', None)
    return env
