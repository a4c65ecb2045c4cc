#!/usr/bin/env python
"""Regenerate the shipped default models ``models/objects.pt`` and ``models/slip.pt``.

Both are trained on the synthetic NeuTouch-like sensor (``lsn_ros.data.synth``, two
fingers = 78 taxels) with fixed seeds: training bags from one sample seed, held-out bags
from another (the class definitions are shared through ``class_seed``), so anyone gets the
same files back (CPU, deterministic). Each model gets a model card ``models/<task>.md``.

    python scripts/train_default_models.py                  # both tasks
    python scripts/train_default_models.py --tasks slip     # slip only (the early detector)
    python scripts/train_default_models.py --out /tmp/models --epochs-objects 2 \
        --epochs-slip 1 --slip-per-class 6                  # smoke

The stages live in the package (:mod:`lsn_ros.default_models`; candidates and their pick
:mod:`lsn_ros.candidates`, cards :mod:`lsn_ros.modelcard`); this script parses the
arguments and calls them.

objects = ``hybrid_srm_fc`` (the paper's Hybrid_SRM_FC). slip (default,
``--slip-windows early``): the shipped early detector, exactly as
``scripts/train_slip_early.py`` makes it (:func:`lsn_ros.slip_early.run` with its
``RECIPE``; ``--epochs-slip`` / ``--slip-per-class`` override the recipe's). The two
earlier slip pipelines stay as options. ``--slip-windows stream``
(``train_slip_stream``): ``hybrid_srm_fc`` trained on
windows as the streaming SlipEngine decides on them (``dataset.onset_windows``: the last
a = W/2..W bins, zero-padded, ending before or d ms after the slip onset / the stable
disturbance); the slip_detector parameters and the model (this one or the previously
shipped one) are picked on a validation stream (20 % of the training seed's episodes
replayed through the engine, judged from the true onsets), the held-out seed replayed
once at the end. ``--slip-windows episode`` (``train_slip``): every candidate hybrid
(``hybrid_srm_fc``, ``hybrid_lif_gnn``) and the reference ``tactile_snn`` are trained on
the same training seeds; a stratified validation split carved from them picks each
model's epoch (best validation accuracy) and then the shipped model: the most accurate
candidate on validation among those whose live decision (two staggered streamers, the
running output every ``stride`` bins, ``lsn_ros.bench.models.slip_stream_cost``) costs
under ``--max-decision-ms`` at p50 in process, ties to the cheaper one. A logistic
regression on spike counts in time chunks (chunks and C picked on the same validation
split) is the baseline beside them. The held-out seed is only evaluated, never used to
choose.
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys
import tempfile

import torch

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from lsn_ros import default_models as dm  # noqa: E402 - after the path
from lsn_ros.candidates import CandidateError  # noqa: E402

#: where each card's goal is stated (written into the card's text)
GOAL_REFS = {'objects': 'issue 12', 'slip': 'issue 11'}


def train_objects_select(out_dir: Path, work: Path, **kwargs) -> dict:
    """:func:`lsn_ros.default_models.train_objects_select` with this script's goal
    reference; a pick that cannot be made exits with its reason."""
    try:
        return dm.train_objects_select(out_dir, work, goal_ref=GOAL_REFS['objects'],
                                       **kwargs)
    except CandidateError as exc:
        raise SystemExit(str(exc)) from exc


def train_slip_early(out_dir: Path, work: Path, *, epochs: int | None = None,
                     per_class: int | None = None, keep: Path | None = None) -> dict:
    """The shipped early slip detector (:func:`lsn_ros.slip_early.run`) with its
    ``RECIPE``, ``epochs`` / ``per_class`` overriding the recipe's; its record and plot go
    to this checkout's ``docs/`` as ``scripts/train_slip_early.py`` writes them."""
    from lsn_ros import slip_early
    r = dict(slip_early.RECIPE)
    r.update({k: v for k, v in (('epochs', epochs), ('per_class', per_class))
              if v is not None})
    return slip_early.run(out_dir, work, r, keep, root=ROOT)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--out', default=str(ROOT / 'models'), help='output folder (models/)')
    p.add_argument('--tasks', nargs='+', default=['objects', 'slip'],
                   choices=['objects', 'slip'])
    p.add_argument('--epochs-objects', type=int, default=None)
    p.add_argument('--epochs-slip', type=int, default=None)
    p.add_argument('--objects-per-class', type=int, default=None,
                   help='objects grasps per class in the training bag (held-out: 1/4)')
    p.add_argument('--objects-models', nargs='*', default=None,
                   help='train only these objects candidates')
    p.add_argument('--objects-merge', nargs='+', default=None, metavar='SUMMARY_JSON',
                   help='keep the other candidates\' rows from these kept '
                        'objects_summary.json files (same data and splits) in the pick; '
                        'with an empty --objects-models, only merge and pick')
    p.add_argument('--objects-simple', action='store_true',
                   help='the previous objects path: one hybrid_srm_fc, final weights')
    p.add_argument('--slip-per-class', type=int, default=None,
                   help='slip episodes per class in the training and held-out bags')
    p.add_argument('--slip-windows', default='early', choices=('early', 'stream', 'episode'),
                   help='early: the shipped early detector, as scripts/train_slip_early.py '
                        'makes it (lsn_ros.slip_early); stream: the earlier Hybrid_SRM_FC on '
                        '150-bin onset-relative windows as the streaming SlipEngine sees '
                        'them, parameters and model picked on the validation stream '
                        '(train_slip_stream); episode: the candidates on hold / event '
                        'windows (train_slip)')
    p.add_argument('--slip-models', nargs='*', default=None,
                   help='train only these slip candidates / references')
    p.add_argument('--max-decision-ms', type=float, default=1.0,
                   help='a slip candidate is live when its decision costs less than '
                        'this at p50 (in process)')
    p.add_argument('--card-from', default=None, metavar='SUMMARY_JSON',
                   help='only rewrite OUT/slip.md from a kept slip_summary.json, with the '
                        "shipped model's streaming cost measured again now (on a quieter "
                        'machine than during training)')
    p.add_argument('--keep', default=None,
                   help='also keep every trained slip checkpoint and a JSON summary here')
    p.add_argument('--threads', type=int, default=1,
                   help='torch threads (1: on a shared 2-core machine more threads slow '
                        'the small per-step ops)')
    p.add_argument('--no-progress', action='store_true')
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    if args.card_from:
        dm.card_from_summary(out_dir, Path(args.card_from), goal_ref=GOAL_REFS['slip'])
        return 0
    with tempfile.TemporaryDirectory(prefix='lsn_default_models_') as work:
        for task in args.tasks:
            if task == 'slip' and args.slip_windows == 'early':
                train_slip_early(out_dir, Path(work), epochs=args.epochs_slip,
                                 per_class=args.slip_per_class,
                                 keep=Path(args.keep) if args.keep else None)
                continue
            if task == 'slip' and args.slip_windows == 'stream':
                dm.train_slip_stream(out_dir, Path(work), goal_ref=GOAL_REFS['slip'],
                                     epochs=args.epochs_slip, per_class=args.slip_per_class,
                                     progress=not args.no_progress,
                                     keep_dir=Path(args.keep) if args.keep else None,
                                     previous=out_dir / 'slip.pt')
                continue
            if task == 'slip':
                dm.train_slip(out_dir, Path(work), epochs=args.epochs_slip,
                              per_class=args.slip_per_class, models=args.slip_models,
                              max_decision_ms=args.max_decision_ms,
                              progress=not args.no_progress,
                              keep_dir=Path(args.keep) if args.keep else None)
                continue
            if args.objects_simple:
                dm.train_task(task, out_dir, Path(work), epochs=args.epochs_objects,
                              progress=not args.no_progress)
                continue
            train_objects_select(out_dir, Path(work), epochs=args.epochs_objects,
                                 per_class=args.objects_per_class,
                                 models=args.objects_models, progress=not args.no_progress,
                                 keep_dir=Path(args.keep) if args.keep else None,
                                 merge=[Path(m) for m in args.objects_merge or []])
    total = sum(f.stat().st_size for f in out_dir.iterdir() if f.is_file())
    print(f'{out_dir}: {total / 1e6:.2f} MB in total')
    return 0


if __name__ == '__main__':
    sys.exit(main())
