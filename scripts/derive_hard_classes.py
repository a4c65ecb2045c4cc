r"""Derive the second dataset of issue 12: Objects-v0 restricted to its harder half of
classes, defined without any test split.

"Harder" = lowest per-class validation accuracy (ties: lower mean probability of the true
class) of the linear anchor on a 20 % validation split carved from round 0's *training*
part (5-round stratified 80/20 protocol, seed 0), with the anchor configuration chosen by
that round's own validation grid. The test part of round 0 is never touched.

    python scripts/derive_hard_classes.py EV_OBJECTS_DIR \
        [--out docs/results/objects_v0_hard_classes.json]

Then: ``lsn-ros crossval --tactilesgnet DIR --class-subset $(ids) ...``.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from lsn_ros.anchor import _features, _fit, _standardise, fit_anchor
from lsn_ros.datasets import carve_validation, load_tactilesgnet, stratified_splits


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('folder')
    ap.add_argument('--out', default='docs/results/objects_v0_hard_classes.json')
    ap.add_argument('--n', type=int, default=None, help='classes to keep (default: half)')
    a = ap.parse_args()
    torch.set_num_threads(1)
    ds = load_tactilesgnet(a.folder)
    tr_idx, _ = stratified_splits(ds.labels, n_splits=5, test_frac=0.2, seed=0)[0]
    tr = ds.subset(tr_idx)
    _, fit = fit_anchor(tr, val_frac=0.2, seed=0)          # round 0's own choice
    c = fit.chosen
    a_idx, v_idx = carve_validation(tr.labels, 0.2, 0)      # the same carve fit_anchor used
    f = _features(tr.x, c['n_chunks'], c['log'])
    mu, sd = _standardise(f[a_idx])
    clf, _, _ = _fit((f[a_idx] - mu) / sd, tr.labels[a_idx], c['C'], 0)
    proba = clf.predict_proba((f[v_idx] - mu) / sd)
    yv = tr.labels[v_idx]
    pred = clf.classes_[proba.argmax(1)]
    K = len(ds.classes)
    rows = []
    for k in range(K):
        m = yv == k
        col = int(np.flatnonzero(clf.classes_ == k)[0])
        rows.append({'class': k, 'val_acc': float((pred[m] == k).mean()),
                     'val_p_true': float(proba[m, col].mean()), 'n_val': int(m.sum())})
    n = a.n or K // 2
    hard = sorted(rows, key=lambda r: (r['val_acc'], r['val_p_true']))[:n]
    ids = sorted(r['class'] for r in hard)
    out = {'definition': __doc__.split('\n\n')[1].replace('\n', ' '),
           'anchor_chosen': c, 'per_class': rows, 'hard_classes': ids,
           'n_classes': n}
    Path(a.out).write_text(json.dumps(out, indent=1))
    print(' '.join(map(str, ids)))


if __name__ == '__main__':
    main()
