"""``lsn-ros checkpoint {verify,reseal} FILE...``: every load check on a file, or its
re-save with the content hash of this format (:func:`reseal`)."""
from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import torch

from .base import _plain, CheckpointError, CheckpointMismatch
from .storage import load_checkpoint, read_raw, save_checkpoint

if TYPE_CHECKING:
    import argparse


def reseal(path: str | os.PathLike, out: str | os.PathLike | None = None) -> Path:
    """Re-save a checkpoint through :func:`save_checkpoint`, so it carries the content hash
    of this format (a legacy file of format 1 gets one). Nothing is retrained: the model,
    classes, binning, layout, location order, provenance and training state are kept; the
    result is checked to hold the same tensors and config.

    Args:
        path: the checkpoint to re-save (it must pass every load check).
        out: destination (default: ``path`` itself, replaced atomically).
    """
    raw = read_raw(path)
    ck = load_checkpoint(path)
    if _plain(ck.model.config) != raw['model']:
        raise CheckpointError(f'{path}: the rebuilt model config differs from the stored '
                              'one; not re-saved')
    dst = Path(out) if out is not None else Path(path)
    save_checkpoint(dst, model=ck.model, classes=raw['classes'], binning=raw['binning'],
                    layout=raw['layout'], location_order=raw.get('location_order'),
                    provenance=raw.get('provenance') or {},
                    train_state=raw.get('train_state'))
    new = read_raw(dst)
    for key in ('model', 'classes', 'binning', 'layout', 'location_order', 'provenance'):
        if new.get(key) != raw.get(key):
            raise CheckpointError(f'{dst}: re-saved {key!r} differs from {path}')
    old_sd, new_sd = raw['state_dict'], new['state_dict']
    if old_sd.keys() != new_sd.keys() or not all(
            old_sd[k].dtype == new_sd[k].dtype and torch.equal(old_sd[k], new_sd[k])
            for k in old_sd):
        raise CheckpointError(f'{dst}: re-saved weights differ from {path}')
    return dst


def add_arguments(p: argparse.ArgumentParser) -> None:
    """``lsn-ros checkpoint {verify,reseal} FILE...``."""
    p.add_argument('action', choices=('verify', 'reseal'),
                   help='verify: every load check (content hash, config block, finite '
                        'weights), one line per file; reseal: re-save (format 1 -> 2) with '
                        'the content hash, same weights and metadata')
    p.add_argument('files', nargs='+', metavar='CKPT')


def run(args: argparse.Namespace, prog: str = 'lsn-ros checkpoint') -> int:
    """Exit 0 if every file passed, 2 otherwise (one ``error:`` line per bad file)."""
    import sys
    rc = 0  # warnings (a format-1 file) reach stderr through logging's last-resort handler
    for f in args.files:
        try:
            if args.action == 'reseal':
                reseal(f)
                print(f'{f}: re-saved with a content hash')
            else:
                raw = read_raw(f)
                load_checkpoint(f)
                n = raw['integrity']['n_tensors'] if raw['integrity_verified'] else 'no'
                print(f'{f}: ok ({n} hashed tensors)')
        except (CheckpointError, CheckpointMismatch) as exc:
            print(f'{prog} {args.action}: error: {exc}', file=sys.stderr)
            rc = 2
    return rc


def main(argv: list[str] | None = None) -> int:
    """``python -m lsn_ros.checkpoint {verify,reseal} FILE...`` (= ``lsn-ros checkpoint``)."""
    import argparse
    p = argparse.ArgumentParser(prog='python -m lsn_ros.checkpoint')
    add_arguments(p)
    return run(p.parse_args(argv), prog='python -m lsn_ros.checkpoint')
