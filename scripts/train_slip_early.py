#!/usr/bin/env python3
"""Train the shipped early slip detector (``models/slip.pt``) and write its card.

A Hybrid_SRM_FC on short windows (``--window`` bins of 1 ms) trained on the randomised
synthetic sensor (``--ranges``: ``lsn_ros.data.synth.MODERATE`` by default), as the
streaming SlipEngine sees them: windows ending before the event (stable), after a stable
disturbance from its very start (hard negatives) and after a slip onset from the recipe's
``d_min`` bins on (slip). The defaults reproduce the shipped model. The alarm
policy (stride, debounce or CUSUM, thresholds) is picked on validation streams carved from
the training seed (nominal and randomised sensors, :mod:`lsn_ros.slip_curve`) at a budget
of 1 false alarm per 100 stable windows; the held-out seed is judged once at the end, on
the nominal sensor and at every robustness corner.

Usage: ``python scripts/train_slip_early.py [--out models] [--keep DIR]``; the stages
live in :mod:`lsn_ros.slip_early` (card: :func:`lsn_ros.modelcard.slip_early_card`).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import tempfile

import torch

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from lsn_ros.slip_early import RECIPE, run, write_card  # noqa: E402 - after the path

#: the named range sets of lsn_ros.data.synth
RANGES = ('MODERATE', 'MODERATE_WEAK', 'RANDOMISED')


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument('--out', default=str(ROOT / 'models'), help='output folder')
    p.add_argument('--keep', default=None, help='also keep the checkpoint and curve here')
    p.add_argument('--per-class', type=int, default=RECIPE['per_class'],
                   help='training episodes per class (randomised sensor)')
    p.add_argument('--epochs', type=int, default=RECIPE['epochs'], help='training epochs')
    p.add_argument('--window', type=int, default=RECIPE['window'], help='window in bins')
    p.add_argument('--decision', default=RECIPE['decision'], choices=('stream', 'window'),
                   help='the SlipEngine decision the model is trained and judged for')
    p.add_argument('--ranges', default=RECIPE['ranges'], choices=RANGES,
                   help='the sensor ranges of lsn_ros.data.synth to train on')
    p.add_argument('--val-ranges', default=RECIPE.get('val_ranges'), choices=RANGES,
                   help='the ranges of the randomised validation stream (default: the '
                        "recipe's; the training ranges when the recipe names none)")
    p.add_argument('--prefix-every', type=int, default=RECIPE.get('prefix_every'),
                   metavar='K',
                   help="with --decision stream: the loss after every K-th prefix of a "
                        'whole window from half a window on (step_loss prefix; default: '
                        'the loss on the window as a streamer has seen it)')
    p.add_argument('--hidden', type=int, default=RECIPE['model_kwargs']['hidden'],
                   help='hidden neurons of the Hybrid_SRM_FC')
    p.add_argument('--init-seed', type=int, default=None,
                   help='seed of the initialisation and shuffling only (default: the '
                        "recipe's seed; the data and the validation carve keep theirs)")
    p.add_argument('--trained', default=None, metavar='CKPT',
                   help='skip training: judge and ship this checkpoint of the same recipe '
                        '(an earlier run\'s --keep DIR/slip.pt)')
    p.add_argument('--card-only', action='store_true',
                   help='only rewrite OUT/slip.md from OUT/slip.pt and '
                        'docs/results/slip_early.json')
    p.add_argument('--threads', type=int, default=1, help='torch threads')
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.card_only:
        info = json.loads((ROOT / 'docs' / 'results' / 'slip_early.json').read_text())
        write_card(Path(args.out), info)
        return 0
    r = {**RECIPE, 'per_class': args.per_class, 'epochs': args.epochs,
         'window': args.window, 'decision': args.decision, 'ranges': args.ranges,
         'val_ranges': args.val_ranges, 'prefix_every': args.prefix_every,
         'model_kwargs': {**RECIPE['model_kwargs'], 'hidden': args.hidden}}
    if args.init_seed is not None:
        r['init_seed'] = args.init_seed
    with tempfile.TemporaryDirectory(prefix='lsn_slip_early_') as work:
        run(Path(args.out), Path(work), r, Path(args.keep) if args.keep else None,
            Path(args.trained) if args.trained else None, root=ROOT)
    return 0


if __name__ == '__main__':
    sys.exit(main())
