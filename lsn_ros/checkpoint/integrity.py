"""The content hash over a checkpoint's tensors, and the finite-weights check."""
from __future__ import annotations

import hashlib
import logging
import os
from typing import Any, Iterator

import torch

from .base import CheckpointError, HASHED_SINCE

log = logging.getLogger(__package__)

#: the parts of a checkpoint whose tensors the content hash covers, in this order
HASHED_PARTS = ('state_dict', 'train_state')


def _walk_tensors(obj: Any, key: str) -> Iterator[tuple[str, torch.Tensor]]:
    """Every tensor inside ``obj`` (nested dicts / lists / tuples) with its key path, in a
    fixed order: dict keys sorted as strings, sequences by index."""
    if isinstance(obj, torch.Tensor):
        yield key, obj
    elif isinstance(obj, dict):
        for k in sorted(obj, key=str):
            yield from _walk_tensors(obj[k], f'{key}/{k}')
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            yield from _walk_tensors(v, f'{key}/{i}')


def tensor_digest(obj: dict[str, Any]) -> tuple[str, int]:
    """sha256 over every tensor of ``obj['state_dict']`` and ``obj['train_state']``.

    Each tensor contributes its key path, dtype, shape and its bytes in row-major order
    (independent of strides and of storage shared between tensors).

    Returns:
        ``(hexdigest, number of tensors)``.
    """
    h = hashlib.sha256()
    n = 0
    for part in HASHED_PARTS:
        if obj.get(part) is None:
            continue
        for key, t in _walk_tensors(obj[part], part):
            h.update(f'{key}\0{t.dtype}\0{tuple(t.shape)}\0'.encode())
            flat = t.detach().cpu().contiguous().reshape(-1)
            h.update(memoryview(flat.view(torch.uint8).numpy()))
            n += 1
    return h.hexdigest(), n


def integrity_block(obj: dict[str, Any]) -> dict[str, Any]:
    """The ``integrity`` entry stored with ``obj`` (see :func:`tensor_digest`)."""
    digest, n = tensor_digest(obj)
    return {'algorithm': 'sha256', 'tensors_sha256': digest, 'n_tensors': n,
            'covers': list(HASHED_PARTS)}


_WARNED_LEGACY: set[str] = set()


def verify_integrity(raw: dict[str, Any], path: str | os.PathLike) -> bool:
    """Check the stored content hash against the loaded tensors.

    Returns:
        True if verified; False for a legacy file (format 1, no hash), after one warning.

    Raises:
        CheckpointError: the hash differs (a damaged or edited tensor) or a file of format
            >= 2 has no usable ``integrity`` entry.
    """
    block = raw.get('integrity')
    if block is None and raw['format_version'] < HASHED_SINCE:
        key = os.path.realpath(path)
        if key in _WARNED_LEGACY:  # one warning per file and process
            return False
        _WARNED_LEGACY.add(key)
        log.warning('%s: saved without a content hash (format_version %s): damage to its '
                    'weights cannot be detected; re-save it with `lsn-ros checkpoint '
                    'reseal %s`', path, raw['format_version'], path)
        return False
    if not isinstance(block, dict) or not isinstance(block.get('tensors_sha256'), str):
        raise CheckpointError(f'{path}: the content hash of its weights is missing or '
                              'malformed (damaged or edited): retrain or restore it')
    digest, _ = tensor_digest(raw)
    if digest != block['tensors_sha256']:
        raise CheckpointError(f'{path}: weights do not match their stored hash (damaged or '
                              'edited): retrain or restore it')
    return True


def _non_finite(state_dict: dict[str, Any]) -> str:
    """``'1 in 'fc.weight', ...'`` for the NaN/Inf values of ``state_dict`` ('' if none)."""
    bad = []
    for key, t in _walk_tensors(state_dict, 'state_dict'):
        if t.is_floating_point() or t.is_complex():
            n = int((~torch.isfinite(t)).sum())
            if n:
                bad.append((key.split('/', 1)[1], n))
    return ', '.join(f'{n} in {k!r}' for k, n in bad[:3]) + \
        (f' and {len(bad) - 3} more tensors' if len(bad) > 3 else '')


def check_finite(raw: dict[str, Any], path: str | os.PathLike) -> None:
    """Raise :class:`CheckpointError` if a weight of ``state_dict`` is NaN or infinite."""
    what = _non_finite(raw['state_dict'])
    if what:
        raise CheckpointError(f'{path}: weights hold NaN/Inf values ({what}): the training '
                              'diverged or the file was edited; retrain or restore it')
