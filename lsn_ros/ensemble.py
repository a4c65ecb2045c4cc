"""``lsn-ros ensemble OUT MEMBER.pt ...``: combine trained checkpoints into one seed
ensemble checkpoint (:class:`lsn_ros.snn.ensemble.Ensemble`: the mean of the members'
scores), served by ``eval``, the engine and the nodes as one model.

The members must be one architecture, trained for the same classes, binning and sensor
layout (typically the same recipe with other ``--seed`` values: ``lsn-ros train
--ensemble K`` trains them and calls :func:`combine_checkpoints`). The ensemble's
provenance is the first member's (its data sources, recipe, task) with ``seed`` the list
of the members' seeds and ``ensemble_members`` one entry per member (file name, sha256,
seed, final metrics).
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import sys
from typing import Any, Sequence

from .checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from .provenance import file_sha256
from .snn.ensemble import ensemble_of


def _same(what: str, values: list[Any], paths: Sequence[Path]) -> None:
    for p, v in zip(paths[1:], values[1:]):
        if v != values[0]:
            raise ValueError(f'{p}: {what} {v!r}, but {paths[0]} has {values[0]!r}; an '
                             'ensemble needs members of one model trained for the same '
                             'classes, binning and layout')


def combine_checkpoints(members: Sequence[str | os.PathLike], out: str | os.PathLike
                        ) -> Path:
    """Write ``out``: the ensemble of the checkpoints ``members`` (atomically).

    Raises:
        CheckpointError: a member is missing or damaged.
        ValueError: fewer than two members, or members of different architectures,
            shapes, classes, binnings or layouts.
    """
    paths = [Path(m) for m in members]
    if len(paths) < 2:
        raise ValueError(f'an ensemble needs at least 2 member checkpoints, got {len(paths)}')
    cks = [load_checkpoint(p) for p in paths]
    _same('model', [ck.model.name for ck in cks], paths)
    _same('classes', [ck.classes for ck in cks], paths)
    _same('binning', [ck.binning.to_dict() for ck in cks], paths)
    _same('layout', [ck.layout.to_dict() if ck.layout else None for ck in cks], paths)
    model = ensemble_of([ck.model for ck in cks])
    prov = dict(cks[0].provenance)
    prov.pop('history', None)
    prov['seed'] = [ck.provenance.get('seed') for ck in cks]
    prov['ensemble_members'] = [
        {'file': p.name, 'sha256': file_sha256(p), 'seed': ck.provenance.get('seed'),
         'metrics': ck.provenance.get('metrics'), 'model': ck.model.name}
        for p, ck in zip(paths, cks)]
    orders = [ck.location_order for ck in cks]
    return save_checkpoint(out, model=model, classes=cks[0].classes, binning=cks[0].binning,
                           layout=cks[0].layout,
                           location_order=orders if any(o is not None for o in orders)
                           else None, provenance=prov)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """``OUT MEMBER MEMBER ...``."""
    p.add_argument('out', help='the ensemble checkpoint to write')
    p.add_argument('members', nargs='+', help='member checkpoints (≥ 2, one architecture)')


def run(args: argparse.Namespace) -> int:
    """Combine; a one-line error and exit 2 on bad members."""
    try:
        out = combine_checkpoints(args.members, args.out)
    except (CheckpointError, ValueError) as exc:
        print(f'lsn-ros ensemble: error: {exc}', file=sys.stderr)
        return 2
    print(f'wrote {out} (ensemble of {len(args.members)})')
    return 0
