"""Atomic writes (temp file beside the destination, fsync, rename) and the removal of the
temp files an interrupted save left behind."""
from __future__ import annotations

import logging
import os
from pathlib import Path
import re
import tempfile
import time
from typing import Any

import torch

log = logging.getLogger(__package__)

_TEMP_CHARS = '[a-z0-9_]{8}'  # tempfile.mkstemp's random part


def _process_start_time() -> float:
    """Wall-clock start of this process (``/proc``), else the import of this module."""
    try:
        with open('/proc/self/stat') as fh:
            ticks = int(fh.read().rsplit(')', 1)[1].split()[19])  # field 22: starttime
        with open('/proc/uptime') as fh:
            uptime = float(fh.read().split()[0])
        # both on the boot clock (``btime`` + ticks drifts from the wall clock by seconds)
        age = uptime - ticks / os.sysconf('SC_CLK_TCK')
        return min(_IMPORTED_AT, time.time() - max(age, 0.0))
    except (OSError, ValueError, IndexError):
        return _IMPORTED_AT


_IMPORTED_AT = time.time()


def temp_pattern(path: str | os.PathLike) -> re.Pattern[str]:
    """The names :func:`atomic_torch_save` gives the temp files of ``path``."""
    return re.compile(rf'\.{re.escape(Path(path).name)}\.{_TEMP_CHARS}\.tmp')


def clean_stale_temps(path: str | os.PathLike) -> list[Path]:
    """Remove temp files an interrupted save of ``path`` left behind (kill -9, power loss).

    Only files named like our own temp files of this very checkpoint
    (``.<name>.XXXXXXXX.tmp`` beside it) and last modified before this process started
    are removed: a save still running in another process keeps its temp file.

    Returns:
        The files removed (each logged on one line).
    """
    path = Path(path)
    if not path.parent.is_dir():
        return []
    pat, since, removed = temp_pattern(path), _process_start_time(), []
    for f in path.parent.iterdir():
        if not pat.fullmatch(f.name):
            continue
        try:
            if f.is_file() and not f.is_symlink() and f.stat().st_mtime < since:
                f.unlink()
                removed.append(f)
        except FileNotFoundError:  # removed by someone else meanwhile
            continue
    if removed:
        log.warning('%s: removed %d temp file(s) left by an interrupted save: %s', path,
                    len(removed), ', '.join(f.name for f in removed))
    return removed


def atomic_torch_save(obj: Any, path: str | os.PathLike) -> Path:
    """``torch.save`` to a temp file beside ``path``, fsync, then rename over ``path``
    (stale temp files of ``path`` from an interrupted earlier save are removed first)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_temps(path)
    fd, tmp = tempfile.mkstemp(prefix=f'.{path.name}.', suffix='.tmp', dir=path.parent)
    try:
        with os.fdopen(fd, 'wb') as fh:
            torch.save(obj, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    try:  # make the rename itself durable
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:  # pragma: no cover - e.g. filesystems without directory fsync
        pass
    return path
