"""What a model node serves: the checkpoint (the shipped default when none is named), loaded
and checked for the configured sensor, binning and task; the binner's lag for the sensor's
layout; the model's name for ``/diagnostics``.

The live nodes, ``lsn-ros bench``, ``lsn-ros eval`` and the demo build their engines
(:mod:`lsn_ros.engine`) from what these return.
"""
from __future__ import annotations

import os
from typing import Any

from lsn_ros import checkpoint as ckpt_mod
from lsn_ros.checkpoint import Checkpoint
from lsn_ros import resources
from lsn_ros.data.binning import BinningConfig
from lsn_ros.data.layout import neutouch, SensorLayout
from lsn_ros.engine import SLIP_CLASS_NAMES

__all__ = ['DEFAULT_CHECKPOINTS', 'checkpoint_task', 'default_lag_ns', 'describe',
           'load_for_sensor', 'resolve_checkpoint']


DEFAULT_CHECKPOINTS = {'objects': 'objects.pt', 'slip': 'slip.pt'}


def resolve_checkpoint(path: str, task: str) -> str:
    """``path`` if given, else the shipped default for ``task`` (``models/<task>.pt``,
    found by :func:`lsn_ros.resources.default_model`)."""
    if path:
        return path
    return str(resources.default_model(DEFAULT_CHECKPOINTS[task]))


def default_lag_ns(layout: SensorLayout | None, lag_s: float,
                   binning: BinningConfig | None = None) -> int:
    """``lag_s`` (s) in ns; a negative value means automatic: for a multi-finger layout,
    whose fingers publish separate packets of the same span, one packet of 10 ms or one
    bin, whichever is longer (a finger's packet of one 20 ms bin would otherwise find half
    of that bin already emitted); 0 for one finger."""
    if lag_s >= 0:
        return int(round(lag_s * 1e9))
    if int(getattr(layout, 'fingers', 1) or 1) <= 1:
        return 0
    bin_ns = int(round(binning.bin_duration_s * 1e9)) if binning is not None else 0
    return max(10_000_000, bin_ns)


def checkpoint_task(ck: Checkpoint) -> str:
    """The task a loaded checkpoint was trained for: ``'objects'`` or ``'slip'``.

    ``lsn-ros train`` records it in ``provenance['task']``; checkpoints without it (e.g.
    cross-validation rounds) are judged by their classes: a slip class name
    (:data:`lsn_ros.engine.SLIP_CLASS_NAMES`) means the slip task.
    """
    task = (getattr(ck, 'provenance', None) or {}).get('task')
    if task in DEFAULT_CHECKPOINTS:
        return str(task)
    return 'slip' if any(c in SLIP_CLASS_NAMES for c in ck.classes) else 'objects'


def load_for_sensor(path: str, *, fingers: int = 0, bin_duration_s: float = 0.0,
                    task: str | None = None) -> Checkpoint:
    """Load a checkpoint for the configured sensor.

    Args:
        path: checkpoint file.
        fingers: configured sensor fingers (1: 39 taxels, 2: 78); 0 = take the
            checkpoint's layout.
        bin_duration_s: configured bin duration; 0 = the checkpoint's.
        task: the task the caller serves (``'objects'`` / ``'slip'``); None = any.

    Returns:
        The :class:`lsn_ros.checkpoint.Checkpoint` (model in eval mode).

    Raises:
        lsn_ros.checkpoint.CheckpointMismatch: the checkpoint does not fit the sensor, the
            binning or the task (the message says what differs).
        lsn_ros.checkpoint.CheckpointError: unreadable, damaged (weights that do not
            match their stored hash), NaN/Inf weights, or a malformed config block; one
            line naming the file and the field (the nodes exit 2 with it).
        FileNotFoundError: no such file.
    """
    layout = None
    if fingers:
        layout = neutouch(fingers=int(fingers))
    if not os.path.isfile(path):
        raise FileNotFoundError(f'checkpoint {path} not found')
    ck = ckpt_mod.load_checkpoint(path, layout=layout)
    if bin_duration_s and abs(ck.binning.bin_duration_s - bin_duration_s) > 1e-12:
        raise ckpt_mod.CheckpointMismatch(
            path, [('bin duration [s]', f'{ck.binning.bin_duration_s:g}',
                    f'{bin_duration_s:g} (bin_duration_s)')],
            'Retrain with that binning or set bin_duration_s:=0 to use the checkpoint\'s.')
    if task is not None and checkpoint_task(ck) != task:
        have = checkpoint_task(ck)
        raise ckpt_mod.CheckpointMismatch(
            path, [('task', f'{have} (classes {", ".join(ck.classes)})', task)],
            f'Load a checkpoint trained with --task {task}'
            + (f' or run the {"slip_detector" if have == "slip" else "classifier"} node '
               'with this one.' if have in DEFAULT_CHECKPOINTS else '.'))
    ck.model.eval()
    return ck


def describe(model: Any) -> str:
    """A short model name for diagnostics: the registry name and its parameter count."""
    n = sum(p.numel() for p in model.parameters()) if hasattr(model, 'parameters') else 0
    return f'{getattr(model, "name", type(model).__name__)} ({n} params)'
