"""Whether the bags a checkpoint's provenance records changed since it was made
(:func:`verify_sources`)."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence

from .base import BagChanged


def _recorded_sources(provenance: dict[str, Any] | None) -> list[dict[str, str]]:
    """The ``[{path, sha256}]`` bags a checkpoint's provenance records (other forms, e.g.
    a TactileSGNet folder, record no bags: ``[]``)."""
    src = (provenance or {}).get('sources')
    if isinstance(src, dict) and isinstance(src.get('parent'), list):  # a class subset
        src = src['parent']
    if not isinstance(src, list):
        return []
    return [s for s in src if isinstance(s, dict) and isinstance(s.get('path'), str)
            and isinstance(s.get('sha256'), str)]


def _same_path(a: str, b: str) -> bool:
    if a == b:
        return True
    try:
        return os.path.realpath(a) == os.path.realpath(b)
    except (OSError, ValueError):  # pragma: no cover
        return False


def _short(h: str) -> str:
    return h[:12]


def verify_sources(provenance: dict[str, Any] | None, current: Sequence[dict[str, Any]] | None,
                   path: str | os.PathLike, *, same_set: bool = False,
                   advice: str = 'restore the bag or retrain', escape: str = '') -> None:
    """Check that the bags a checkpoint was trained on did not change since.

    ``current`` are the ``[{path, sha256}]`` of the bags opened now (``BagDataset.sources``).

    * ``same_set=False`` (evaluation): a bag opened now is compared with the recorded bag
      of the same path, or - when that recorded path no longer exists here (bags moved) -
      of the same name; another hash means it changed since training. Bags the checkpoint
      never saw are not checked.
    * ``same_set=True`` (``--resume``, ``--heldout``): the bags must be the recorded ones,
      same count, same order, same hashes.

    Args:
        advice: what to do, said after the bag that changed.
        escape: appended in parentheses (e.g. the CLI flag that skips this check).

    Raises:
        BagChanged: one line naming the bag that changed and the checkpoint.
    """
    rec = _recorded_sources(provenance)
    cur = [s for s in (current or []) if isinstance(s, dict) and 'sha256' in s]
    if not rec or not cur:
        return
    tail = f' ({escape})' if escape else ''
    if same_set:
        if [r['sha256'] for r in rec] == [c['sha256'] for c in cur]:
            return
        if sorted(r['sha256'] for r in rec) == sorted(c['sha256'] for c in cur):
            names = ' '.join(Path(r['path']).name for r in rec)
            raise BagChanged(f'{path}: the same bags in another order: pass them in the '
                             f'recorded order ({names}){tail}')
        if len(rec) != len(cur):
            raise BagChanged(f'{path}: recorded {len(rec)} bag(s), {len(cur)} given: pass '
                             f'the bags it was made from '
                             f"({' '.join(r['path'] for r in rec)}){tail}")
    for i, c in enumerate(cur):
        match = next((r for r in rec if _same_path(r['path'], str(c['path']))), None)
        if match is None:
            match = next((r for r in rec if Path(r['path']).name == Path(c['path']).name
                          and not os.path.exists(r['path'])), None)
        if match is None and same_set:
            match = rec[i]
        if match is not None and match['sha256'] != c['sha256']:
            raise BagChanged(
                f"{c['path']}: bag changed since {path} was made from it (sha256 "
                f"{_short(match['sha256'])}... then, {_short(c['sha256'])}... now): "
                f'{advice}{tail}')
