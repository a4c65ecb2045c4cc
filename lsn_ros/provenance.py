"""Provenance: content hashes of the data (:func:`file_sha256`, :func:`bag_hash`), the
versions and the machine a run used (:func:`versions`, :func:`machine`), and a
checkpoint's ``provenance`` block (:func:`provenance`)."""
from __future__ import annotations

import hashlib
import os
import platform
import sys
import time
from typing import Any

import numpy as np
import torch

from .data.bags import bag_hash  # noqa: F401 - the one bag hash (cache keys, provenance)
from .distributed import dist_info

__all__ = ['file_sha256', 'bag_hash', 'versions', 'provenance', 'machine']


def file_sha256(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, 'rb') as fh:
        for block in iter(lambda: fh.read(chunk), b''):
            h.update(block)
    return h.hexdigest()


def versions() -> dict[str, str]:
    from . import __version__
    out = {'lsn_ros': str(__version__), 'torch': str(torch.__version__),
           'numpy': str(np.__version__),
           'python': platform.python_version()}
    try:
        import rosbags
        out['rosbags'] = str(getattr(rosbags, '__version__', 'unknown'))
    except ImportError:  # pragma: no cover
        pass
    return out


def provenance(*, sources: Any, seed: int, recipe: dict[str, Any], history: Any,
               extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The ``provenance`` block of a checkpoint (``history``: a
    :class:`lsn_ros.train.History`, or None for a fit without epochs)."""
    out: dict[str, Any] = {
        'sources': sources, 'seed': seed, 'recipe': recipe, 'versions': versions(),
        'created_utc': time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime()),
        'command': ' '.join(sys.argv), 'host': platform.node(),
        'world_size': dist_info().world,
    }
    if history is not None:
        out['metrics'] = {k: history.last(k) for k in ('loss', 'train_acc', 'val_acc')
                          if history.last(k) is not None}
        out['history'] = history.epochs
        out['epochs_trained'] = len(history.epochs)
        out['best_val_epoch'] = history.best_val_epoch
        out['selected'] = history.selected
        out['wall_time_s'] = history.wall_time_s
    out.update(extra or {})
    return out


def machine() -> dict[str, Any]:
    try:
        load = list(os.getloadavg())
    except OSError:  # pragma: no cover
        load = None
    return {'host': platform.node(), 'cpu_count': os.cpu_count(),
            'torch_threads': torch.get_num_threads(), 'processor': platform.processor(),
            'loadavg_at_end': load, 'cuda': torch.cuda.is_available()}
