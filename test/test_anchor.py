"""``lsn_ros.anchor``: the strong linear anchor and the derived-dataset options of crossval."""
from __future__ import annotations

import json
from pathlib import Path
import sys

import numpy as np
import pytest
import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from helpers.train_tiny_model import make_tensor_set  # noqa: E402

from lsn_ros.anchor import fit_anchor  # noqa: E402
from lsn_ros.crossval import REQUIRED_KEYS  # noqa: E402
from lsn_ros.datasets import TensorSet, per_class_subset, restrict_classes  # noqa: E402
from lsn_ros.snn.registry import build_model  # noqa: E402


def _timing_set(n_per_class=16, L=4, C=2, T=20, seed=0) -> TensorSet:
    """Two classes with the same spike counts per channel, firing in the first vs the
    second half of the window: only a model that sees time chunks can tell them apart."""
    g = torch.Generator().manual_seed(seed)
    xs, ys = [], []
    for k in range(2):
        for _ in range(n_per_class):
            x = torch.zeros(L, C, T)
            half = slice(0, T // 2) if k == 0 else slice(T // 2, T)
            x[..., half] = (torch.rand(L, C, T // 2, generator=g) < 0.5).float()
            xs.append(x)
            ys.append(k)
    return TensorSet(torch.stack(xs).to(torch.uint8), torch.tensor(ys), classes=['a', 'b'])


def test_anchor_matches_sklearn_and_its_features_are_standardised_chunk_counts():
    from sklearn.linear_model import LogisticRegression
    ds = make_tensor_set(n_per_class=10)
    m, fit = fit_anchor(ds, grid={'n_chunks': [5], 'log': [True], 'C': [1.0]})
    assert fit.chosen == {'n_chunks': 5, 'log': True, 'C': 1.0} and fit.converged
    x = ds.x.float()
    # features by hand: log1p of counts in 5 chunks of 2 bins, standardised on the data
    counts = x.reshape(*x.shape[:3], 5, 2).sum(-1)
    f = torch.log1p(counts).reshape(len(x), -1).double()
    mu, sd = f.mean(0), f.std(0, unbiased=False)
    sd[sd == 0] = 1
    assert torch.allclose(m.features(x).double(), (f - mu) / sd, atol=1e-5)
    ref = LogisticRegression(C=1.0, max_iter=5000, tol=1e-6).fit(((f - mu) / sd).numpy(),
                                                                 ds.y.numpy())
    p = torch.softmax(m(x).scores.detach().double(), -1).numpy()
    assert np.allclose(p, ref.predict_proba(((f - mu) / sd).numpy()), atol=1e-4)


def test_validation_picks_time_chunks_when_only_timing_separates_the_classes():
    ds = _timing_set()
    m, fit = fit_anchor(ds, grid={'n_chunks': [1, 2], 'C': [1.0], 'log': [False]})
    by_k = {r['n_chunks']: r['val_acc'] for r in fit.grid}
    assert by_k[1] <= 0.75 and by_k[2] == 1.0
    assert fit.chosen['n_chunks'] == 2 and m.n_chunks == 2
    assert fit.n_val + fit.n_train == len(ds)


def test_anchor_crossval_json_schema_and_checkpoint(tmp_path, capsys):
    from lsn_ros.checkpoint import load_checkpoint
    from lsn_ros.cli import main
    from helpers.train_tiny_model import write_tsg
    folder = write_tsg(tmp_path / 'tsg', make_tensor_set(n_per_class=10))
    out, ck = tmp_path / 'cv.json', tmp_path / 'a.pt'
    assert main(['crossval', '--tactilesgnet', str(folder), '--model', 'anchor',
                 '--splits', '3', '--json', str(out), '--save-ckpt', str(ck)]) == 0
    rep = json.loads(out.read_text())
    for k in REQUIRED_KEYS:
        assert rep[k] is not None, k
    assert rep['model'] == 'anchor' and rep['epochs'] == 0 and rep['completed_splits'] == 3
    assert len(rep['chosen_per_split']) == 3 and len(rep['fit_time_s_per_split']) == 3
    assert all(set(c) == {'n_chunks', 'log', 'C'} for c in rep['chosen_per_split'])
    assert rep['accuracy_mean'] == pytest.approx(np.mean(rep['accuracy_per_split']))
    assert rep['accuracy_mean'] > 0.9  # separable toy data
    r0 = rep['rounds'][0]
    assert len(r0['anchor']['grid']) == 4 * 4 * 2 and r0['n_val'] > 0
    assert r0['n_train'] == 24 and r0['n_test'] == 6   # validation carved from the 24
    printed = capsys.readouterr()
    assert 'honest' in printed.out
    # progress lines name a round as --rounds and the records do (from 0), then its place
    text = printed.out + printed.err
    assert '[crossval anchor] round 0 (1 of 3): test acc' in text and \
        '[crossval anchor] round 2 (3 of 3): test acc' in text
    # the last round's model is a normal checkpoint: it reloads and scores its test split
    c = load_checkpoint(ck)
    assert c.model.config['name'] == 'anchor'
    assert c.model.config['kwargs']['n_chunks'] == rep['chosen_per_split'][-1]['n_chunks']
    te = c.provenance['test_indices']
    from lsn_ros.datasets import load_tactilesgnet
    full = load_tactilesgnet(folder)
    acc = (c.model.predict(full.x[te].float()) == full.y[te]).float().mean()
    assert acc.item() == pytest.approx(rep['accuracy_per_split'][-1])


def test_anchor_model_round_trips_through_state_dict():
    m = build_model('anchor', n_locations=3, n_channels=2, n_steps=12, n_classes=4,
                    n_chunks=5, log=False)
    m.set_standardisation(torch.rand(30), torch.rand(30) + 0.5)
    m2 = build_model('anchor', **m.config['kwargs'])
    m2.load_state_dict(m.state_dict())
    x = (torch.rand(2, 3, 2, 12) < 0.3).float()
    assert torch.equal(m(x).scores, m2(x).scores)
    assert torch.equal(m2.mu, m.mu) and torch.equal(m2.sigma, m.sigma)


def test_class_subset_and_train_per_class(tmp_path):
    ds = make_tensor_set(n_per_class=6, n_classes=3)
    sub = restrict_classes(ds, [2, 0])
    assert sub.classes == [ds.classes[2], ds.classes[0]]
    assert len(sub) == 12 and sorted(set(sub.y.tolist())) == [0, 1]
    assert torch.equal(sub.x[sub.y == 0], ds.x[ds.y == 2])
    with pytest.raises(ValueError, match='distinct'):
        restrict_classes(ds, [1, 1])
    idx = per_class_subset(ds.labels, 2, seed=0)
    assert np.bincount(ds.labels[idx]).tolist() == [2, 2, 2]
    assert np.array_equal(idx, per_class_subset(ds.labels, 2, seed=0))
    from lsn_ros.cli import main
    from helpers.train_tiny_model import write_tsg
    folder = write_tsg(tmp_path / 'tsg', make_tensor_set(n_per_class=10))
    out = tmp_path / 'cv.json'
    assert main(['crossval', '--tactilesgnet', str(folder), '--model', 'anchor',
                 '--class-subset', '0', '2', '--train-per-class', '5', '--splits', '2',
                 '--json', str(out)]) == 0
    rep = json.loads(out.read_text())
    assert rep['n_classes'] == 2 and rep['n_samples'] == 20
    assert rep['class_subset'] == [0, 2] and rep['train_per_class'] == 5
    assert all(r['n_train'] == 10 and r['n_test'] == 4 for r in rep['rounds'])


def test_train_cli_fits_the_anchor_without_epochs(tmp_path):
    from lsn_ros.checkpoint import load_checkpoint
    from lsn_ros.cli import main
    from helpers.train_tiny_model import write_tsg
    ds = make_tensor_set(n_per_class=10)
    folder = write_tsg(tmp_path / 'tsg', ds)
    out = tmp_path / 'a.pt'
    assert main(['train', '--tactilesgnet', str(folder), '--model', 'anchor', '--out',
                 str(out), '--no-progress']) == 0
    c = load_checkpoint(out)
    assert 'history' not in c.provenance and c.provenance['anchor']['converged']
    assert c.provenance['anchor']['n_val'] == 6     # 20 % of 10 per class
    acc = (c.model.predict(ds.x.float()) == ds.y).float().mean().item()
    assert acc > 0.9
