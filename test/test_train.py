"""``lsn_ros.train``: training loop, checkpoints, resume, crossval schema and 2-process DDP on a
tiny model.

The model is ``test/helpers/train_tiny_model.py`` (a real TactileModel, registered as
``test_tiny``); the data are small TactileSGNet-format folders or in-memory tensors.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import socket
import subprocess
import sys

import numpy as np
import pytest
import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from helpers.train_tiny_model import make_tensor_set, TinyRate, write_tsg  # noqa: E402

from lsn_ros import checkpoint as ckpt_mod  # noqa: E402
from lsn_ros.checkpoint import (CheckpointError, CheckpointMismatch,  # noqa: E402
                                load_checkpoint, read_raw, save_checkpoint)
from lsn_ros.data.binning import BinningConfig  # noqa: E402
from lsn_ros.data.layout import neutouch, SensorLayout  # noqa: E402
from lsn_ros.train import fit  # noqa: E402

L, C, T, K = 6, 2, 10, 3


def _layout(n=L):
    return SensorLayout(name=f'toy-{n}', coords=np.stack([np.arange(n), np.zeros(n)], 1)
                        .astype(float), fingers=1, taxels_per_finger=n)


def _binning(t=T, n=L):
    return BinningConfig(0.02, threshold=0, n_bins=t, n_taxels=n)


def _model(seed=0):
    torch.manual_seed(seed)
    return TinyRate(n_locations=L, n_channels=C, n_steps=T, n_classes=K)


def test_checkpoint_round_trip_self_describing(tmp_path):
    m = _model()
    x = make_tensor_set().x[:5].float()
    path = save_checkpoint(tmp_path / 'm.pt', model=m, classes=['a', 'b', 'c'],
                           binning=_binning(), layout=_layout(), location_order=[2, 0, 1],
                           provenance={'seed': 3, 'sources': [{'path': 'b', 'sha256': 'x'}],
                                       'metrics': {'val_acc': np.float64(0.5)}})
    assert [p.name for p in tmp_path.iterdir()] == ['m.pt']  # no temp file left behind
    raw = read_raw(path)
    assert raw['format_version'] == ckpt_mod.FORMAT_VERSION
    assert raw['model'] == m.config and raw['classes'] == ['a', 'b', 'c']
    assert raw['binning']['n_bins'] == T and raw['layout']['name'] == 'toy-6'
    ck = load_checkpoint(path, layout=_layout(), binning=_binning(), classes=['a', 'b', 'c'])
    assert isinstance(ck.binning, BinningConfig) and isinstance(ck.layout, SensorLayout)
    assert ck.location_order == [2, 0, 1] and ck.provenance['metrics']['val_acc'] == 0.5
    m.eval()
    assert torch.equal(ck.model(x).scores, m(x).scores)


def test_atomic_save_keeps_old_file_when_write_fails(tmp_path, monkeypatch):
    path = save_checkpoint(tmp_path / 'm.pt', model=_model(0), classes=list('abc'),
                           binning=_binning(), layout=_layout())
    before = path.read_bytes()

    def boom(obj, fh, *a, **k):
        fh.write(b'half a checkpoint')
        raise OSError('disk full')
    monkeypatch.setattr(ckpt_mod.torch, 'save', boom)
    with pytest.raises(OSError, match='disk full'):
        save_checkpoint(path, model=_model(1), classes=list('abc'), binning=_binning(),
                        layout=_layout())
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ['m.pt']


@pytest.mark.parametrize('kw, what', [
    ({'layout': neutouch(1)}, 'taxels'),
    ({'binning': BinningConfig(0.02, threshold=0, n_bins=T + 5, n_taxels=L)}, 'T (time'),
    ({'binning': BinningConfig(0.001, threshold=0, n_bins=T, n_taxels=L)}, 'bin duration'),
    ({'classes': ['a', 'b', 'z']}, 'classes'),
    ({'classes': ['b', 'a', 'c']}, 'class order'),
])
def test_mismatch_refused_with_advice(tmp_path, kw, what):
    path = save_checkpoint(tmp_path / 'm.pt', model=_model(), classes=list('abc'),
                           binning=_binning(), layout=_layout())
    with pytest.raises(CheckpointMismatch, match='lsn-ros train') as exc:
        load_checkpoint(path, **kw)
    assert what in str(exc.value)
    assert exc.value.differences


def test_unreadable_and_future_checkpoints_refused(tmp_path):
    bad = tmp_path / 'bad.pt'
    bad.write_bytes(b'not a checkpoint')
    with pytest.raises(CheckpointError, match='not a readable'):
        load_checkpoint(bad)
    fut = tmp_path / 'future.pt'
    torch.save({'format_version': ckpt_mod.FORMAT_VERSION + 1}, fut)
    with pytest.raises(CheckpointError, match='upgrade lsn_ros'):
        load_checkpoint(fut)


def test_fit_learns_and_is_deterministic():
    ds = make_tensor_set()
    tr, te = ds.subset(range(0, 36, 2)), ds.subset(range(1, 36, 2))
    h1 = fit(_model(0), tr, test_ds=te, seed=5)
    h2 = fit(_model(0), tr, test_ds=te, seed=5)
    assert h1.epochs[-1]['loss'] < h1.epochs[0]['loss']
    assert h1.epochs[-1]['test_acc'] > 0.8
    assert [e['loss'] for e in h1.epochs] == [e['loss'] for e in h2.epochs]
    assert h1.epochs[3]['lr'] == pytest.approx(0.025)  # ×0.5 after lr_step=3 epochs


def test_select_val_needs_validation_set_and_keeps_best_epoch():
    ds = make_tensor_set()
    with pytest.raises(ValueError, match='val_ds'):
        fit(_model(), ds, select='val')
    m = _model()
    h = fit(m, ds.subset(range(0, 36, 2)), val_ds=ds.subset(range(1, 36, 2)), select='val',
            seed=1)
    best = max(e['val_acc'] for e in h.epochs)
    assert h.epochs[h.best_val_epoch - 1]['val_acc'] == best


def test_resume_equals_uninterrupted(tmp_path):
    """Interrupt after 2 of 6 epochs, save the state through a real checkpoint file,
    resume in a fresh model: identical weights, history and RNG-dependent dropout."""
    ds = make_tensor_set()
    full = _model(0)
    h_full = fit(full, ds, seed=9)
    part = _model(0)
    h_part = fit(part, ds, seed=9, stop_after=2)
    assert not h_part.completed and len(h_part.epochs) == 2
    save_checkpoint(tmp_path / 'run.pt.state', model=part, classes=list('abc'),
                    binning=_binning(), layout=_layout(), train_state=h_part.train_state())
    torch.manual_seed(1234)  # whatever happened in between must not matter
    state = read_raw(tmp_path / 'run.pt.state')['train_state']
    resumed = _model(0)
    h_res = fit(resumed, ds, seed=9, resume=state)
    assert h_res.completed
    assert [e['loss'] for e in h_res.epochs] == [e['loss'] for e in h_full.epochs]
    for (k, a), b in zip(full.state_dict().items(), resumed.state_dict().values()):
        assert torch.equal(a, b), k
    with pytest.raises(ValueError, match='seed'):
        fit(_model(0), ds, seed=10, resume=state)


def test_train_cli_resume_from_state_file(tmp_path):
    from lsn_ros.cli import main
    folder = write_tsg(tmp_path / 'tsg', make_tensor_set(n_per_class=6))
    a, b = tmp_path / 'a.pt', tmp_path / 'b.pt'
    common = ['--tactilesgnet', str(folder), '--model', 'test_tiny', '--no-progress',
              '--epochs', '4', '--seed', '2']
    assert main(['train', *common, '--out', str(a)]) == 0
    assert main(['train', *common, '--out', str(b), '--stop-after', '1']) == 0
    assert not b.exists() and Path(str(b) + '.state').is_file()
    assert main(['train', *common, '--out', str(b), '--resume']) == 0
    assert b.is_file() and not Path(str(b) + '.state').exists()
    ra, rb = read_raw(a), read_raw(b)
    for k in ra['state_dict']:
        assert torch.equal(ra['state_dict'][k], rb['state_dict'][k]), k
    prov = rb['provenance']
    assert prov['seed'] == 2 and prov['epochs_trained'] == 4
    assert {'torch', 'lsn_ros', 'numpy'} <= set(prov['versions'])
    assert main(['train', *common, '--out', str(b), '--resume']) == 2  # nothing to resume


def test_crossval_json_schema(tmp_path, capsys):
    from lsn_ros.cli import main
    from lsn_ros.crossval import REQUIRED_KEYS
    folder = write_tsg(tmp_path / 'tsg', make_tensor_set(n_per_class=10))
    out = tmp_path / 'cv.json'
    assert main(['crossval', '--tactilesgnet', str(folder), '--model', 'test_tiny',
                 '--splits', '3', '--epochs', '3', '--json', str(out)]) == 0
    rep = json.loads(out.read_text())
    for k in REQUIRED_KEYS:
        assert k in rep, k
    assert rep['model'] == 'test_tiny' and rep['epochs'] == 3
    assert len(rep['accuracy_per_split']) == 3 and rep['completed_splits'] == 3
    assert rep['accuracy_mean'] == pytest.approx(np.mean(rep['accuracy_per_split']))
    assert rep['accuracy_std'] == pytest.approx(np.std(rep['accuracy_per_split'], ddof=1))
    assert all(b >= a - 1e-12 for a, b in zip(rep['final_epoch_test_accuracy_per_split'],
                                              rep['best_epoch_accuracy_per_split']))
    # the final model's accuracy is the last epoch's logged test accuracy
    assert rep['accuracy_per_split'] == rep['final_epoch_test_accuracy_per_split']
    assert all(r['n_test'] == 6 for r in rep['rounds'])  # 20 % of 10 per class × 3
    assert rep['wall_time_s'] > 0 and "optimistic" in rep['protocol']
    assert 'honest' in capsys.readouterr().out


def test_crossval_select_val_carves_from_training_part(tmp_path):
    from lsn_ros.crossval import crossval
    from lsn_ros.datasets import carve_validation
    ds = make_tensor_set(n_per_class=10)
    rep = crossval(ds, 'test_tiny', splits=2, epochs=2, select='val', val_frac=0.25)
    for r in rep['rounds']:
        assert r['n_val'] > 0 and r['n_train'] + r['n_val'] + r['n_test'] == len(ds)
    a, b = carve_validation(ds.labels, 0.25, 0)
    assert not set(a) & set(b)
    assert np.bincount(ds.labels[b]).tolist() == [2, 2, 2]  # round(0.25 * 10) per class


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def test_torchrun_two_cpu_processes_match_one(tmp_path):
    """torchrun --nproc_per_node 2 (gloo, loopback) trains the same model as 1 process."""
    folder = write_tsg(tmp_path / 'tsg', make_tensor_set(n_per_class=8))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(HERE), str(HERE.parent), os.environ.get('PYTHONPATH', '')]),
        GLOO_SOCKET_IFNAME='lo', OMP_NUM_THREADS='1', MASTER_ADDR='127.0.0.1')
    args = ['-m', 'lsn_ros.train', '--tactilesgnet', str(folder), '--model', 'test_tiny',
            '--plugin', 'helpers.train_tiny_model', '--no-progress', '--epochs', '4',
            '--seed', '1', '--model-arg', 'dropout=0.0']
    one, two = tmp_path / 'one.pt', tmp_path / 'two.pt'
    subprocess.run([sys.executable, *args, '--out', str(one)], env=env, check=True,
                   timeout=120)
    r = subprocess.run([sys.executable, '-m', 'torch.distributed.run', '--nnodes', '1',
                        '--nproc_per_node', '2', '--master_addr', '127.0.0.1',
                        '--master_port', str(_free_port()), *args, '--out', str(two)],
                       env=env, timeout=180, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    a, b = read_raw(one), read_raw(two)
    assert b['provenance']['world_size'] == 2 and a['provenance']['world_size'] == 1
    for k in a['state_dict']:
        torch.testing.assert_close(a['state_dict'][k], b['state_dict'][k], rtol=1e-4,
                                   atol=1e-5)
    ha, hb = a['provenance']['history'], b['provenance']['history']
    assert [e['train_acc'] for e in ha] == [e['train_acc'] for e in hb]
    assert [e['loss'] for e in ha] == pytest.approx([e['loss'] for e in hb], rel=1e-4)


def test_crossval_parts_merge_to_the_full_run(tmp_path):
    """Rounds run in separate processes (--rounds) merge into the one-run report."""
    from lsn_ros.crossval import crossval, merge_reports
    ds = make_tensor_set(n_per_class=10)
    full = crossval(ds, 'test_tiny', splits=3, epochs=2)
    a = crossval(ds, 'test_tiny', splits=3, epochs=2, rounds=[2])
    b = crossval(ds, 'test_tiny', splits=3, epochs=2, rounds=[0, 1])
    m = merge_reports([a, b])
    assert m['accuracy_per_split'] == full['accuracy_per_split']
    assert m['accuracy_mean'] == pytest.approx(full['accuracy_mean'])
    assert m['completed_splits'] == 3 and [r['round'] for r in m['rounds']] == [0, 1, 2]
    with pytest.raises(ValueError, match='overlap'):
        merge_reports([a, a])
    with pytest.raises(ValueError, match='differ'):
        merge_reports([a, crossval(ds, 'test_tiny', splits=3, epochs=1, rounds=[0])])


def test_evaluate_confusion_and_strided_timesteps_agree():
    from lsn_ros.evaluate import evaluate
    ds = make_tensor_set()
    m = _model(0)
    fit(m, ds, seed=0)
    full = evaluate(m, ds)
    fast = evaluate(m, ds, timestep_stride=3)
    assert fast['timesteps'] == [3, 6, 9, 10] and full['timesteps'] == list(range(1, T + 1))
    for k in ('rate', 'late', 'hybrid', 'time_weighted'):
        assert [full['timestep_accuracy'][k][t - 1] for t in fast['timesteps']] == \
            fast['timestep_accuracy'][k]
    conf = np.array(full['confusion'])
    assert conf.sum() == len(ds) and np.trace(conf) / len(ds) == full['accuracy']
    assert full['timestep_accuracy']['hybrid'][-1] == full['accuracy']


def test_crossval_checkpoint_eval_heldout(tmp_path):
    """crossval --save-ckpt records the round's test split; eval --heldout uses exactly
    it and reproduces the round's reported accuracy."""
    from lsn_ros.cli import main
    ds = make_tensor_set(n_per_class=10)
    folder = write_tsg(tmp_path / 'tsg', ds)
    cv, ck, ev = tmp_path / 'cv.json', tmp_path / 'r.pt', tmp_path / 'ev.json'
    assert main(['crossval', '--tactilesgnet', str(folder), '--model', 'test_tiny',
                 '--splits', '2', '--epochs', '2', '--json', str(cv),
                 '--save-ckpt', str(ck)]) == 0
    prov = read_raw(ck)['provenance']
    assert len(prov['test_indices']) == 6 and prov['crossval_round'] == 1
    assert main(['eval', '--ckpt', str(ck), '--tactilesgnet', str(folder), '--heldout',
                 '--json', str(ev)]) == 0
    res = json.loads(ev.read_text())
    assert res['n_samples'] == 6
    assert res['accuracy'] == pytest.approx(json.loads(cv.read_text())['accuracy_per_split'][1])


def test_bf16_precision_trains_with_float32_master_weights():
    ds = make_tensor_set()
    tr, te = ds.subset(range(0, 36, 2)), ds.subset(range(1, 36, 2))
    m32, m16 = _model(0), _model(0)
    h32 = fit(m32, tr, test_ds=te, seed=5)
    h16 = fit(m16, tr, test_ds=te, seed=5, recipe={'precision': 'bf16'})
    assert h16.recipe['precision'] == 'bf16'
    # autocast really ran (other rounding), and the model still learns
    assert [e['loss'] for e in h16.epochs] != [e['loss'] for e in h32.epochs]
    assert h16.epochs[-1]['loss'] < h16.epochs[0]['loss']
    assert h16.epochs[-1]['test_acc'] > 0.8
    assert all(p.dtype == torch.float32 for p in m16.parameters())
    with pytest.raises(ValueError, match='precision'):
        fit(_model(0), tr, recipe={'precision': 'fp8'})


@pytest.mark.parametrize('precision', ['fp32', 'bf16'])
def test_per_epoch_test_log_runs_at_the_training_precision_validation_in_fp32(
        precision, monkeypatch):
    """The per-epoch test accuracy is only logged, so it runs at the training precision
    (bf16: the cheap pass); validation picks weights and stays fp32, like the final
    evaluation."""
    import lsn_ros.train as train_mod
    ds = make_tensor_set()
    tr, va, te = ds.subset(range(0, 36, 3)), ds.subset(range(1, 36, 3)), ds.subset(
        range(2, 36, 3))
    seen = []
    real = train_mod.predict_tensor_set

    def spy(model, s, **kw):
        seen.append((len(s), torch.is_autocast_enabled('cpu')))
        return real(model, s, **kw)
    monkeypatch.setattr(train_mod, 'predict_tensor_set', spy)
    h = fit(_model(0), tr, val_ds=va, test_ds=te, seed=1, select='val',
            recipe={'precision': precision, 'epochs': 2})
    assert len(h.epochs) == 2 and all('test_acc' in e and 'val_acc' in e for e in h.epochs)
    # per epoch: validation (fp32), then the test log (autocast under bf16 only)
    assert seen == [(len(va), False), (len(te), precision == 'bf16')] * 2
    assert not torch.is_autocast_enabled('cpu')


def test_augment_drops_and_shifts_spikes():
    from lsn_ros.recipe import augment
    g = torch.Generator().manual_seed(0)
    x = torch.zeros(4, 3, 2, 20)
    x[..., 5] = 1.0
    assert torch.equal(augment(x), x)                       # off by default
    sh = augment(x, time_shift=3, generator=g)
    for k in range(4):                                      # one bin, moved by <= 3
        t = sh[k].sum((0, 1)).nonzero().flatten().tolist()
        assert len(t) == 1 and abs(t[0] - 5) <= 3 and sh[k].sum() == 6
    dense = torch.ones(8, 39, 2, 100)
    kept = augment(dense, spike_drop=0.2, generator=g).mean().item()
    assert 0.78 < kept < 0.82


def test_time_cutmix_pastes_one_time_block_from_a_partner():
    """Each sample keeps its bins outside one block of round((1 - lam)·T) bins and takes
    its partner's inside it; the same generator seed draws the same mix."""
    from lsn_ros.recipe import time_cutmix
    n, T = 6, 40
    x = torch.arange(n, dtype=torch.float32)[:, None, None, None].expand(n, 3, 2, T) \
        .contiguous() + 1.0     # sample k is all (k + 1): where each bin came from shows
    for seed in range(20):
        out, partner, lam = time_cutmix(x, alpha=1.0,
                                        generator=torch.Generator().manual_seed(seed))
        src = out[:, 0, 0, :] - 1.0                       # (n, T) source sample per bin
        width = round((1 - lam) * T)
        assert lam == 1 - width / T and sorted(partner.tolist()) == list(range(n))
        for k in range(n):
            own = src[k] == k
            taken = (src[k] == partner[k]) & ~own
            assert bool((own | (src[k] == partner[k])).all())
            if partner[k] != k and width:
                idx = taken.nonzero().flatten()
                assert len(idx) == width and idx[-1] - idx[0] == width - 1  # one block
        again = time_cutmix(x, alpha=1.0, generator=torch.Generator().manual_seed(seed))
        assert torch.equal(again[0], out) and again[2] == lam
    spikes = (torch.rand(8, 3, 2, T) < 0.3).float()
    mixed, _, _ = time_cutmix(spikes, alpha=0.4, generator=torch.Generator().manual_seed(1))
    assert set(mixed.unique().tolist()) <= {0.0, 1.0}


def test_mixup_trains_on_the_mixed_loss_and_resumes_bitwise():
    """``mixup`` changes the run (and is named in the recipe), a resumed run equals the
    uninterrupted one, and a negative alpha is refused."""
    ds = make_tensor_set()
    rec = {'mixup': 1.0, 'spike_drop': 0.1}
    m_full, m_part, m_res = _model(0), _model(0), _model(0)
    full = fit(m_full, ds, seed=3, recipe=rec)
    assert full.recipe['mixup'] == 1.0
    h_part = fit(m_part, ds, seed=3, recipe=rec, stop_after=2)
    fit(m_res, ds, seed=3, recipe=rec, resume=h_part.train_state())
    for a, b in zip(m_full.state_dict().values(), m_res.state_dict().values()):
        assert torch.equal(a, b)
    drop_only = fit(_model(0), ds, seed=3, recipe={'spike_drop': 0.1})
    assert [e['loss'] for e in drop_only.epochs] != [e['loss'] for e in full.epochs]
    with pytest.raises(ValueError, match='mixup'):
        fit(_model(0), ds, seed=3, recipe={'mixup': -1.0})


def test_resume_equals_uninterrupted_with_augmentation():
    ds = make_tensor_set()
    rec = {'spike_drop': 0.1, 'time_shift': 2}
    m_full = _model(0)
    h_full = fit(m_full, ds, seed=3, recipe=rec)
    m_part = _model(0)
    h_part = fit(m_part, ds, seed=3, recipe=rec, stop_after=2)
    m_res = _model(0)
    fit(m_res, ds, seed=3, recipe=rec, resume=h_part.train_state())
    for a, b in zip(m_full.state_dict().values(), m_res.state_dict().values()):
        assert torch.equal(a, b)
    plain = fit(_model(0), ds, seed=3)
    assert [e['loss'] for e in plain.epochs] != [e['loss'] for e in h_full.epochs]


def test_timestep_accuracy_splits_ties():
    from lsn_ros.evaluate import tie_split_hits
    y = torch.tensor([2, 0, 1])
    sc = torch.tensor([[[0., 0., 0.], [0., 0., 0.], [0., 0., 0.]],     # all tied: 1/3 each
                       [[0., 1., 1.], [5., 0., 0.], [0., 2., 2.]]])    # 1/2 + 1 + 1/2
    assert tie_split_hits(sc, y).tolist() == pytest.approx([1.0, 2.0])


@pytest.mark.parametrize('name', ['hybrid_lif_gnn', 'tactile_sgnet', 'hybrid_srm_fc',
                                  'tactile_snn'])
def test_strided_timesteps_equal_running_timesteps_for_real_models(name):
    """Alg. 1/2 at chosen t (zero-padded windows) == the one-pass / streamed curves: in
    particular a time branch's decision after t bins is its rate over its first t steps,
    not over the padded window (whose silent tail still fires from biases)."""
    from lsn_ros.snn.registry import build_model
    from lsn_ros.snn.lif_gnn import LIFGNN
    from lsn_ros.snn.registry import model_class
    lay = neutouch(1)
    kw = dict(n_locations=39, n_channels=2, n_steps=16, n_classes=4)
    if issubclass(model_class(name), LIFGNN):
        kw.update(coords=lay.coords.tolist(), taxels_per_finger=39)
    torch.manual_seed(0)
    m = build_model(name, **kw).double().eval()
    with torch.no_grad():
        for p in m.parameters():
            p.mul_(3.0)
    x = (torch.rand(3, 39, 2, 16, dtype=torch.float64) < 0.3).double()
    x[..., 10:] = 0.0                       # a silent tail, as before and after a grasp
    ts = [4, 9, 13, 16]
    at = m.timestep_scores_at(x, ts)
    every = m.timestep_scores(x)
    assert set(at) == set(every)
    for k, v in every.items():
        torch.testing.assert_close(at[k], v[[t - 1 for t in ts]], msg=k)
    assert any(v.abs().sum() > 0 for v in every.values())


# --------------------------------------------------------------------------- recipe levers
def _hybrid(name, seed=0):
    """A small real hybrid (LIF-GNN or SRM-FC) on the toy layout, one that learns."""
    from lsn_ros.snn.registry import build_model
    torch.manual_seed(seed)
    kw = (dict(coords=_layout().coords.tolist(), taxels_per_finger=L, conv_channels=4,
               hidden=[8, 8], k_hops=2) if name == 'hybrid_lif_gnn'
          else dict(hidden=8, taxels_per_finger=L, theta=2.0))
    return build_model(name, n_locations=L, n_channels=C, n_steps=T, n_classes=K, **kw)


def test_prefix_loss_trains_on_the_labels_after_each_prefix_and_refuses_without_them():
    """``step_loss='prefix'`` reads the TensorSet's ``y_steps``: a run on them differs from
    the whole-window run on the same data; no per-prefix labels, or augmentations that
    move bins off their prefixes, are refused before any epoch runs."""
    from lsn_ros.datasets import TensorSet
    ds = make_tensor_set()
    ys = torch.full((len(ds), T), -1, dtype=torch.long)
    ys[:, [4, 9]] = ds.y[:, None]
    ys[::3, 4] = (ds.y[::3] + 1) % K      # an early prefix that says another class
    with_steps = TensorSet(ds.x, ds.y, classes=ds.classes, y_steps=ys)
    # hybrid_srm_fc's default time shift would move bins off their prefixes: off
    rec = {'epochs': 2, 'lr': 0.01, 'weight_decay': 0.0, 'time_shift': 0}
    prefix_model, window_model = _hybrid('hybrid_srm_fc'), _hybrid('hybrid_srm_fc')
    fit(prefix_model, with_steps, recipe={**rec, 'step_loss': 'prefix'})
    fit(window_model, with_steps, recipe=rec)
    assert prefix_model.step_loss == 'prefix'
    assert not torch.equal(prefix_model.tsrm.fc1.weight, window_model.tsrm.fc1.weight)
    with pytest.raises(ValueError, match="needs the class after each prefix"):
        fit(_hybrid('hybrid_srm_fc'), ds, recipe={**rec, 'step_loss': 'prefix'})
    for extra in ({'time_shift': 2}, {'mixup': 1.0}):
        with pytest.raises(ValueError, match='turn off'):
            fit(_hybrid('hybrid_srm_fc'), with_steps,
                recipe={**rec, 'step_loss': 'prefix', **extra})
    with pytest.raises(ValueError, match=r'y_steps \(S, T\)'):
        TensorSet(ds.x, ds.y, y_steps=ys[:, :5])


LEVERS = {'hybrid_lif_gnn': {'dropout': 0.2, 'label_smoothing': 0.1, 'ema': 0.8,
                             'epochs': 3},
          'hybrid_srm_fc': {'dropout': 0.2, 'loss_scale': 'slayer', 'ema': 0.8, 'epochs': 3,
                            'lr': 0.01, 'weight_decay': 0.0}}


@pytest.mark.parametrize('name', sorted(LEVERS))
def test_levers_resume_through_checkpoint_equals_uninterrupted(tmp_path, name):
    """Dropout + EMA (+ label smoothing / SLAYER loss scale) on: stop after 1 epoch, save
    through a real .state file, resume in a fresh model: identical history and weights;
    the options are in the checkpoint's provenance and the levers change the run."""
    from lsn_ros.provenance import provenance
    ds = make_tensor_set()
    rec = LEVERS[name]
    full = _hybrid(name)
    h_full = fit(full, ds, seed=4, recipe=rec)
    assert h_full.epochs[-1]['loss'] < h_full.epochs[0]['loss']  # it learns
    part = _hybrid(name)
    h_part = fit(part, ds, seed=4, recipe=rec, stop_after=1)
    save_checkpoint(tmp_path / 'r.pt.state', model=part, classes=list('abc'),
                    binning=_binning(), layout=_layout(), train_state=h_part.train_state(),
                    provenance=provenance(sources=[], seed=4, recipe=h_part.recipe,
                                          history=h_part))
    torch.manual_seed(99)
    raw = read_raw(tmp_path / 'r.pt.state')
    for k in ('dropout', 'ema'):
        assert raw['provenance']['recipe'][k] == rec[k]
        assert raw['train_state']['recipe'][k] == rec[k]
    resumed = _hybrid(name)
    h_res = fit(resumed, ds, seed=4, recipe=rec, resume=raw['train_state'])
    assert [e['loss'] for e in h_res.epochs] == [e['loss'] for e in h_full.epochs]
    for (k, a), b in zip(full.state_dict().items(), resumed.state_dict().values()):
        assert torch.equal(a, b), k
    plain = fit(_hybrid(name), ds, seed=4, recipe={k: v for k, v in rec.items()
                                                   if k in ('epochs', 'lr', 'weight_decay')})
    assert [e['loss'] for e in plain.epochs] != [e['loss'] for e in h_full.epochs]
    # a resume with the levers changed is refused
    with pytest.raises(ValueError, match='recipe'):
        fit(_hybrid(name), ds, seed=4, recipe={**rec, 'dropout': 0.3},
            resume=raw['train_state'])


def test_ema_weights_are_the_final_and_evaluated_model():
    ds = make_tensor_set()
    tr, va = ds.subset(range(0, 36, 2)), ds.subset(range(1, 36, 2))
    m = _model(0)
    h = fit(m, tr, val_ds=va, seed=2, recipe={'ema': 0.5})
    st = h.train_state()
    for k, v in m.state_dict().items():
        assert torch.equal(v, st['ema'][k]), k
    assert any(not torch.equal(st['ema'][k], st['model'][k]) for k in st['model'])
    # the logged validation accuracy is that of the averaged weights
    from lsn_ros.train import predict_tensor_set
    c, n = predict_tensor_set(m, va)
    assert h.epochs[-1]['val_acc'] == c / n
    # ema 0 is exactly the plain run
    a, b = _model(0), _model(0)
    fit(a, tr, seed=2, recipe={'ema': 0.0})
    fit(b, tr, seed=2)
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(),
                                                 b.state_dict().values()))


def test_swa_is_the_mean_of_the_last_epochs_and_logs_live_and_snapshots():
    from lsn_ros.train import predict_tensor_set
    ds = make_tensor_set()
    tr, va = ds.subset(range(0, 36, 2)), ds.subset(range(1, 36, 2))
    rec = {'epochs': 6, 'lr_step': 0}
    # plain runs of 4, 5 and 6 epochs: the weights after each of the last 3 epochs
    plain = [_model(0) for _ in range(3)]
    hists = [fit(m, tr, val_ds=va, seed=2, recipe={**rec, 'epochs': e})
             for m, e in zip(plain, (4, 5, 6))]
    m = _model(0)
    h = fit(m, tr, val_ds=va, seed=2, recipe={**rec, 'swa': 3})
    # averaging does not change training: the live weights are the plain run's
    assert [e['loss'] for e in h.epochs] == [e['loss'] for e in hists[-1].epochs]
    live = h.train_state()['model']
    for k, v in plain[-1].state_dict().items():
        assert torch.equal(live[k], v), k
    # the final weights are the uniform mean of the three
    for k, v in m.state_dict().items():
        mean = torch.stack([p.state_dict()[k] for p in plain]).mean(0)
        assert torch.allclose(v, mean, atol=1e-6), k
    assert not all(torch.equal(v, live[k]) for k, v in m.state_dict().items())
    last = h.epochs[-1]
    c, n = predict_tensor_set(m, va)
    assert last['val_acc'] == c / n                      # logged: the mean's accuracy
    assert last['val_acc_live'] == hists[-1].epochs[-1]['val_acc']
    with torch.no_grad():
        scores = sum(p.eval()(va.x.float()).scores for p in plain)
    assert last['val_acc_snapshots'] == float((scores.argmax(-1) == va.y).float().mean())
    assert 'val_acc_live' not in h.epochs[2]             # before the averaged epochs
    # a run interrupted inside the averaged epochs resumes to the same weights
    part = _model(0)
    h_part = fit(part, tr, val_ds=va, seed=2, recipe={**rec, 'swa': 3}, stop_after=4)
    resumed = _model(0)
    fit(resumed, tr, val_ds=va, seed=2, recipe={**rec, 'swa': 3},
        resume=h_part.train_state())
    for (k, a), b in zip(m.state_dict().items(), resumed.state_dict().values()):
        assert torch.equal(a, b), k
    with pytest.raises(ValueError, match='swa'):
        fit(_model(0), tr, recipe={**rec, 'swa': 7})
    with pytest.raises(ValueError, match='swa'):
        fit(_model(0), tr, recipe={**rec, 'swa': 2, 'ema': 0.9})


def test_hidden_dropout_only_in_training_and_zeroes_spikes():
    for name in LEVERS:
        m = _hybrid(name)
        x = make_tensor_set().x[:4].float()
        m.eval()
        ref = m(x).scores
        m.hidden_dropout = 0.5
        assert torch.equal(m(x).scores, ref)  # eval: the identity
        m.train()
        torch.manual_seed(0)
        a = m(x).scores
        m.hidden_dropout = 0.0
        assert not torch.equal(a, m(x).scores)


def test_train_options_validated_and_refused_where_meaningless():
    ds = make_tensor_set()
    with pytest.raises(ValueError, match='label_smoothing'):
        fit(_hybrid('hybrid_srm_fc'), ds, recipe={'label_smoothing': 0.1, 'epochs': 1})
    with pytest.raises(ValueError, match='dropout'):
        fit(_model(0), ds, recipe={'dropout': 0.2, 'epochs': 1})  # TinyRate has none
    with pytest.raises(ValueError, match='loss_scale'):
        fit(_hybrid('hybrid_srm_fc'), ds, recipe={'loss_scale': 'bogus', 'epochs': 1})
    with pytest.raises(ValueError, match='dropout'):
        fit(_hybrid('hybrid_lif_gnn'), ds, recipe={'dropout': 1.0, 'epochs': 1})
    with pytest.raises(ValueError, match="select='val'"):
        fit(_model(0), ds, recipe={'patience': 2})


def test_patience_stops_when_validation_stops_improving():
    ds = make_tensor_set()
    tr, va = ds.subset(range(0, 36, 2)), ds.subset(range(1, 36, 2))
    h = fit(_model(0), tr, val_ds=va, seed=1, select='val',
            recipe={'patience': 2, 'epochs': 40})
    assert h.completed and len(h.epochs) < 40 and h.epochs[-1].get('early_stop')
    acc = [e['val_acc'] for e in h.epochs]
    first_best = acc.index(max(acc)) + 1   # no strict improvement in the last 2 epochs
    assert len(h.epochs) - first_best == 2
    assert acc[h.best_val_epoch - 1] == max(acc)  # the best-val weights are kept


def test_label_smoothing_targets_and_slayer_loss_scale():
    from lsn_ros.snn import losses
    from lsn_ros.snn.srm import psp_kernel
    y = torch.tensor([0, 2])
    t = losses.smoothed_one_hot(y, 4, 0.2)
    assert torch.allclose(t[0], torch.tensor([0.85, 0.05, 0.05, 0.05]))
    out = torch.full((2, 4), 0.25)
    assert losses.mse_one_hot_loss(out, y, smoothing=0.2) == pytest.approx(
        float(((out - t) ** 2).mean()))
    # SLAYER numSpikes over the hybrid's 325 + 156 = 481 window, batch 8: its gradient is
    # 0.45x the eq.-17 (batch-mean) gradient at the window start, fading to 0 at its end
    S, N, Kc = 481, 8, 5
    o = (torch.rand(S, N, Kc, generator=torch.Generator().manual_seed(0)) < 0.2).float()
    o.requires_grad_(True)
    yy = torch.arange(N) % Kc
    ls = losses.slayer_spike_count_loss(o, yy, 150, 5, psp_kernel(S))
    d = losses.desired_counts(yy, Kc, 150, 5)
    assert ls.item() == pytest.approx(float(((o.sum(0) - d) ** 2).sum() / (2 * S)), rel=1e-5)
    g_slayer = torch.autograd.grad(ls, o)[0]
    g_paper = torch.autograd.grad(losses.spike_count_loss(o.sum(0), yy, 150, 5), o)[0]
    ratio = g_slayer / g_paper
    assert ratio[0].mean().item() == pytest.approx(0.4517, abs=1e-3)
    assert torch.allclose(ratio[0], ratio[0, 0, 0].expand_as(ratio[0]))
    assert ratio[-1].abs().max().item() == 0.0          # eps(0) = 0: the end-of-window fade
    assert (ratio[:-1].diff(dim=0) <= 1e-6).all()        # non-increasing towards the end


def test_step_loss_is_eq19_at_every_step_of_the_spatial_branch():
    """``step_loss='steps'`` (temporal efficient training): eq. 19 on fuse(o1[t], O2')
    averaged over t, i.e. eq. 19 on O' plus the spatial output's variation over time
    (mean fusion); it changes what training learns; models without it refuse it."""
    from lsn_ros.snn import losses
    ds = make_tensor_set()
    runs = {}
    for mode in ('window', 'steps'):
        net = _hybrid('hybrid_lif_gnn')
        fit(net, ds, seed=1, recipe={'step_loss': mode, 'epochs': 3})
        assert net.step_loss == mode
        runs[mode] = torch.cat([p.detach().flatten() for p in net.parameters()])
    assert not torch.equal(runs['window'], runs['steps'])
    x, y = ds.x.float(), ds.y                 # the trained net spikes: o1 varies over t
    with torch.no_grad():
        out = net.eval()(x)
        steps = net.loss(out, y)
        net.step_loss = 'window'
        window = net.loss(out, y)
    o1, o2 = out.extra['o1'], out.branches['temporal']
    explicit = torch.stack([losses.mse_one_hot_loss((o1[t] + o2) / 2, y)
                            for t in range(o1.shape[0])]).mean()
    variation = ((o1 - out.branches['spatial']) ** 2).mean() / 4
    assert variation > 0
    assert steps.item() == pytest.approx(explicit.item(), rel=1e-5)
    assert steps.item() == pytest.approx((window + variation).item(), rel=1e-5)
    with pytest.raises(ValueError, match='step_loss'):
        fit(_hybrid('hybrid_srm_fc'), ds, recipe={'step_loss': 'steps', 'epochs': 1})
    with pytest.raises(ValueError, match='step_loss'):
        fit(_hybrid('hybrid_lif_gnn'), ds, recipe={'step_loss': 'prefix', 'epochs': 1})


def test_accuracy_passes_use_the_models_eval_batch_size(monkeypatch):
    """Evaluation and the per-epoch logs run in passes of the model's EVAL_BATCH_SIZE
    (8 for the LIF GNNs, whose per-sample tensors fall out of cache beyond it) unless a
    batch size is given."""
    from lsn_ros.snn.lif_gnn import LIFGNN
    from lsn_ros.train import predict_tensor_set
    assert LIFGNN.EVAL_BATCH_SIZE == 8
    ds = make_tensor_set()
    m = _model(0)
    seen = []
    fwd = type(m).forward
    monkeypatch.setattr(type(m), 'forward', lambda self, x: (seen.append(len(x)),
                                                             fwd(self, x))[1])
    monkeypatch.setattr(type(m), 'EVAL_BATCH_SIZE', 5)
    c, n = predict_tensor_set(m, ds)
    assert n == len(ds) and seen == [5] * (len(ds) // 5) + [len(ds) % 5] * (len(ds) % 5 > 0)
    seen.clear()
    assert predict_tensor_set(m, ds, batch_size=64) == (c, n) and seen == [len(ds)]
    seen.clear()
    m.train()
    fit(m, ds.subset(range(8)), test_ds=ds.subset(range(8, 19)), epochs=1, seed=0)
    assert seen[-3:] == [5, 5, 1]    # the test log after the epoch's training batches


def test_crossval_jobs_equals_the_serial_run(tmp_path, capsys):
    """--jobs 2 (worker processes: streams of rounds, then the leftover round with the
    freed cores as threads) writes the serial run's report, plus where each round ran."""
    from lsn_ros.cli import main
    from lsn_ros.checkpoint import read_raw
    from lsn_ros.crossval import job_plan
    folder = write_tsg(tmp_path / 'tsg', make_tensor_set(n_per_class=10))
    base = ['crossval', '--tactilesgnet', str(folder), '--model', 'test_tiny', '--plugin',
            'helpers.train_tiny_model', '--splits', '3', '--epochs', '2']
    one, two, ck = tmp_path / 'one.json', tmp_path / 'two.json', tmp_path / 'last.pt'
    assert main([*base, '--json', str(one)]) == 0
    assert main([*base, '--json', str(two), '--jobs', '2', '--save-ckpt', str(ck)]) == 0
    a, b = json.loads(one.read_text()), json.loads(two.read_text())
    assert b['accuracy_per_split'] == a['accuracy_per_split']
    assert b['best_epoch_accuracy_per_split'] == a['best_epoch_accuracy_per_split']
    keep = ('epoch', 'loss', 'train_acc', 'test_acc')
    assert [[{k: e[k] for k in keep} for e in h] for h in b['histories']] == [
        [{k: e[k] for k in keep} for e in h] for h in a['histories']]
    cpus = len(os.sched_getaffinity(0))
    assert b['parallel_plan'] == [
        {'rounds': [0], 'threads': max(1, cpus // 2), 'phase': 1},
        {'rounds': [1], 'threads': max(1, cpus // 2), 'phase': 1},
        {'rounds': [2], 'threads': cpus, 'phase': 2}]
    assert read_raw(ck)['provenance']['crossval_round'] == 2
    assert not list(tmp_path.glob('two.json.part*'))     # merged, then removed
    assert '2 jobs' in capsys.readouterr().out
    assert job_plan([0, 1, 2, 3, 4], 2, 2)[1] == [{'rounds': [4], 'threads': 2}]
    assert job_plan([3, 4], 3, 2) == [[{'rounds': [3], 'threads': 1},
                                       {'rounds': [4], 'threads': 1}]]
