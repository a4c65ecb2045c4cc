"""``lsn_ros.datasets``: merged time bins (``--merge-bins K``): K = 1 changes nothing, K = 5 is
the hand computation, a merged set equals the events binned at K·Δ, and a checkpoint trained on
merged bins records that binning and is served the same input by the live engine."""
from __future__ import annotations

import json
import numpy as np
import pytest
import torch

import helpers.train_tiny_model  # noqa: F401 - registers test_tiny
from helpers.train_tiny_model import make_tensor_set

from lsn_ros import engine as eng
from lsn_ros.data.binning import BinningConfig, bin_events
from lsn_ros.data.convert import tensor_to_events
from lsn_ros.datasets import TensorSet, merge_time_bins, merged_binning

T0 = 1_000_000_000


def _binned(ts: TensorSet, dt: float = 0.02, threshold: int = 0) -> TensorSet:
    L, C, T = ts.x.shape[1:]
    return TensorSet(ts.x, ts.y, classes=ts.classes, layout=ts.layout,
                     binning=BinningConfig(dt, threshold=threshold, n_bins=T, n_taxels=L,
                                           n_polarities=C), sources=ts.sources)


def _same_report(a: dict, b: dict) -> None:
    timing = {'wall_time_s', 'split_wall_time_s', 'machine', 'histories'}
    assert {k: v for k, v in a.items() if k not in timing} == \
        {k: v for k, v in b.items() if k not in timing}
    strip = [[{k: v for k, v in e.items() if k != 'time_s'} for e in h] for h in a['histories']]
    assert strip == [[{k: v for k, v in e.items() if k != 'time_s'} for e in h]
                     for h in b['histories']]


def test_one_bin_changes_nothing():
    """K = 1: the same set object, the same binning, and a crossval report equal to one
    without the option (every number but the timings)."""
    from lsn_ros.crossval import crossval
    ts = _binned(make_tensor_set(n_per_class=6, T=10))
    assert merge_time_bins(ts, 1) is ts
    assert merged_binning(ts.binning, 1) is ts.binning
    kw = dict(splits=2, epochs=2, seed=3)
    plain = crossval(ts, 'test_tiny', **kw)
    one = crossval(ts, 'test_tiny', merge_bins=1, **kw)
    assert 'merge_bins' not in one and 'binning' not in one
    _same_report(plain, one)


def test_five_bins_by_hand():
    """K = 5 on T = 12: bins 0-4 and 5-9 merge by OR, bins 10-11 are dropped."""
    x = torch.tensor([[[0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 1, 1],
                       [1, 0, 0, 0, 0, 0, 1, 1, 0, 0, 0, 1]],
                      [[0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 1],
                       [0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0]]], dtype=torch.uint8)
    ts = _binned(TensorSet(x[None], torch.tensor([1]), classes=['a', 'b']))
    m = merge_time_bins(ts, 5)
    assert m.x.dtype == torch.uint8
    assert m.x[0].tolist() == [[[1, 0], [1, 1]], [[0, 0], [0, 1]]]
    assert m.y.tolist() == [1] and m.classes == ['a', 'b']
    assert m.binning == BinningConfig(0.1, threshold=0, n_bins=2, n_taxels=2, n_polarities=2)
    assert merged_binning(ts.binning.to_dict(), 5) == m.binning.to_dict()
    assert merged_binning(ts.binning, 3).bin_duration_s == 0.06


@pytest.mark.parametrize('k', [2, 3, 5])
def test_merged_set_is_the_events_binned_at_k_times_the_bin(k):
    """One event per active 20 ms bin (what ``lsn-ros convert tactilesgnet`` writes),
    binned with the merged binning (K·Δ, threshold 0, T // K): the merged tensor."""
    ts = _binned(make_tensor_set(n_per_class=2, L=5, T=23, seed=k))
    m = merge_time_bins(ts, k)
    cfg = merged_binning(ts.binning, k)
    assert cfg.n_bins == 23 // k and cfg.bin_ns == k * 20_000_000
    for i in range(len(ts)):
        ev = tensor_to_events(ts.x[i].numpy(), T0, ts.binning.bin_ns)
        np.testing.assert_array_equal(bin_events(ev, cfg, T0), m.x[i].numpy())


def test_merging_refuses_what_it_cannot_merge():
    ts = _binned(make_tensor_set(n_per_class=2, T=10))
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match='integer >= 1'):
            merge_time_bins(ts, bad)
    with pytest.raises(ValueError, match='only T = 10'):
        merge_time_bins(ts, 11)
    with pytest.raises(ValueError, match='threshold 0'):
        merge_time_bins(_binned(make_tensor_set(n_per_class=2, T=10), threshold=1), 2)
    with pytest.raises(ValueError, match='--bin-duration'):
        merged_binning(BinningConfig(0.02, threshold=1), 5)
    counts = TensorSet(ts.x.float() * 2, ts.y, classes=ts.classes, binning=ts.binning)
    with pytest.raises(ValueError, match='0/1'):
        merge_time_bins(counts, 2)


def test_checkpoint_records_the_merge_and_is_served_the_same_input(tmp_path):
    """crossval with K = 5 sees (and records) T // 5 bins; its checkpoint's binning is
    100 ms / T // 5 / threshold 0, and the live engine fed the 20 ms events decides as
    the model does offline on the merged tensor."""
    from lsn_ros.checkpoint import load_checkpoint
    from lsn_ros.crossval import crossval
    ts = _binned(make_tensor_set(n_per_class=6, L=6, T=20, seed=1))
    ck_path = tmp_path / 'm5.pt'
    rep = crossval(ts, 'test_tiny', splits=2, epochs=2, merge_bins=5, save_ckpt=ck_path)
    assert rep['merge_bins'] == 5 and rep['input_shape'] == [6, 2, 4]
    assert rep['binning']['bin_duration_s'] == 0.1 and rep['binning']['n_bins'] == 4
    ck = load_checkpoint(ck_path)
    assert ck.binning == BinningConfig(0.1, threshold=0, n_bins=4, n_taxels=6, n_polarities=2)
    assert ck.model.n_steps == 4
    model = ck.model.eval()
    m = merge_time_bins(ts, 5)
    for i in (0, 7, 13):
        ev = tensor_to_events(ts.x[i].numpy(), T0, ts.binning.bin_ns)
        # one event after the window: the clock that closes its last bin
        ev = np.concatenate([ev, tensor_to_events(np.ones((1, 1, 1), np.uint8),
                                                  T0 + 20 * ts.binning.bin_ns, 1)])
        ce = eng.ClassifierEngine(model, list(ck.classes), ck.binning, publish_every=1)
        ce.start(T0)
        got = ce.push(ev)
        assert [d.n_bins for d in got] == [1, 2, 3, 4] and got[-1].final
        with torch.no_grad():
            off = model.timestep_scores(m.x[i:i + 1].float())
        want = off.get('time_weighted', off['hybrid'])[:, 0].numpy()
        np.testing.assert_allclose(np.stack([d.scores for d in got]), want,
                                   rtol=1e-5, atol=1e-6)


def test_train_cli_merges_a_release_folder(tmp_path):
    """``lsn-ros train --tactilesgnet DIR --merge-bins 5`` writes a checkpoint with the
    merged binning (and T // 5 model steps)."""
    from lsn_ros.checkpoint import read_raw
    from lsn_ros.cli import main
    ts = make_tensor_set(n_per_class=4, L=39, T=25, seed=2)
    for i in range(len(ts)):
        np.save(tmp_path / f'sample_{i}_label_{int(ts.y[i])}.npy', ts.x[i].numpy())
    ck = tmp_path / 'm5.pt'
    assert main(['train', '--tactilesgnet', str(tmp_path), '--model', 'test_tiny',
                 '--plugin', 'helpers.train_tiny_model', '--merge-bins', '5', '--epochs', '1',
                 '--no-progress', '--threads', '1', '--out', str(ck)]) == 0
    raw = read_raw(ck)
    assert raw['binning']['bin_duration_s'] == 0.1 and raw['binning']['n_bins'] == 5
    assert raw['binning']['threshold'] == 0 and raw['model']['kwargs']['n_steps'] == 5
    # eval on the release merges its bins as training did (it refused the 20 ms set)
    out = tmp_path / 'eval.json'
    assert main(['eval', '--checkpoint', str(ck), '--tactilesgnet', str(tmp_path),
                 '--json', str(out)]) == 0
    res = json.loads(out.read_text())
    assert res['n_samples'] == len(ts) and res['bin_duration_s'] == 0.1
    assert 0.0 <= res['accuracy'] <= 1.0


def test_merge_to_binning_merges_only_to_a_whole_multiple_of_the_bins():
    from lsn_ros.datasets import merge_time_bins, merge_to_binning
    ts = make_tensor_set(n_per_class=2, L=39, T=25, seed=4)
    ts = TensorSet(ts.x, ts.y, classes=ts.classes, layout=ts.layout,
                   binning=BinningConfig(bin_duration_s=0.02, n_bins=25, threshold=0))
    five = merge_time_bins(ts, 5)
    got = merge_to_binning(ts, five.binning)
    assert torch.equal(got.x, five.x) and got.binning == five.binning
    assert merge_to_binning(ts, ts.binning) is ts                 # the same binning
    assert merge_to_binning(ts, None) is ts
    odd = dict(ts.binning.to_dict(), bin_duration_s=0.03)        # 1.5 bins: no merge
    assert merge_to_binning(ts, odd) is ts
    thr = dict(five.binning.to_dict(), threshold=1)              # thresholded: no merge
    assert merge_to_binning(ts, thr) is ts
