"""``lsn_ros.snn.ensemble`` (with ``lsn_ros.ensemble`` and ``train --ensemble``): a seed
ensemble is one model whose every decision is the mean of its members' decisions,
offline, in the live engine and through a checkpoint."""
from __future__ import annotations

from pathlib import Path
import sys

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from helpers.train_tiny_model import make_tensor_set  # noqa: E402

from lsn_ros import cli, engine as eng  # noqa: E402
from lsn_ros.checkpoint import CheckpointError, load_checkpoint, read_raw  # noqa: E402
from lsn_ros.checkpoint import save_checkpoint  # noqa: E402
from lsn_ros.data.binning import BinningConfig, bin_events  # noqa: E402
from lsn_ros.snn import registry  # noqa: E402
from lsn_ros.snn.ensemble import Ensemble, ensemble_of  # noqa: E402
from msg_adapters.events import make_events  # noqa: E402

T0 = 1_000_000_000
L, T, K = 12, 16, 3


def _srm(seed: int):
    torch.manual_seed(seed)
    return registry.build_model('hybrid_srm_fc', n_locations=L, n_channels=2, n_steps=T,
                                n_classes=K, weight_scale=60.0).eval()


@pytest.fixture(scope='module')
def members():
    return [_srm(s) for s in (0, 1, 2)]


def _x(seed: int = 0, n: int = 3) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(n, L, 2, T, generator=g) < 0.3).float()


def test_every_decision_is_the_mean_of_the_members(members):
    ens = ensemble_of(members)
    x = _x()
    outs = [m(x) for m in members]
    assert outs[0].scores.abs().sum() > 0 and not torch.equal(outs[0].scores, outs[1].scores)
    got = ens(x)
    torch.testing.assert_close(got.scores, torch.stack([o.scores for o in outs]).mean(0))
    for name in outs[0].branches:
        torch.testing.assert_close(got.branches[name],
                                   torch.stack([o.branches[name] for o in outs]).mean(0))
    for t in (1, 7, T):   # eqs. 20/21 per member, then the mean
        want = torch.stack([m.running_output(o, t).scores
                            for m, o in zip(members, outs)]).mean(0)
        torch.testing.assert_close(ens.running_output(got, t).scores, want)
    torch.testing.assert_close(ens.window_scorer()(x), torch.stack(
        [m.window_scorer()(x) for m in members]).mean(0))
    ts = ens.timestep_scores(x[:1])['time_weighted'][:, 0]
    want = torch.stack([m.timestep_scores(x[:1])['time_weighted'][:, 0]
                        for m in members]).mean(0)
    torch.testing.assert_close(ts, want)
    # SynOps: the members' layers, their spike keys in the ensemble's output
    layers = ens.synops_layers()
    assert len(layers) == 3 * len(members[0].synops_layers())
    assert all(la.input == 'input' or la.input in got.spikes for la in layers)


def test_live_classifier_decides_the_members_mean_at_every_bin(members):
    cfg = BinningConfig(0.02, threshold=0, n_bins=T, n_taxels=L)
    rng = np.random.default_rng(1)
    n = 6 * 17
    ev = make_events(T0 + np.sort(rng.integers(0, 17 * cfg.bin_ns, n)),
                     rng.integers(0, L, n), rng.integers(0, 2, n))
    x = torch.from_numpy(bin_events(ev, cfg, T0))[None]
    want = torch.stack([m.timestep_scores(x)['time_weighted'][:, 0]
                        for m in members]).mean(0)
    ce = eng.ClassifierEngine(ensemble_of(members), list('abc'), cfg, publish_every=1)
    ce.start(T0)
    got = ce.push(ev)
    assert [d.n_bins for d in got] == list(range(1, T + 1))
    np.testing.assert_allclose(np.stack([d.scores for d in got]), want.numpy(),
                               rtol=1e-5, atol=1e-5)


def test_checkpoint_round_trip_and_damaged_member_refused(members, tmp_path):
    ens = ensemble_of(members)
    cfg = BinningConfig(0.02, threshold=0, n_bins=T, n_taxels=L)
    path = save_checkpoint(tmp_path / 'e.pt', model=ens, classes=list('abc'), binning=cfg,
                           layout=None)
    ck = load_checkpoint(path)
    assert isinstance(ck.model, Ensemble) and len(ck.model.members) == 3
    torch.testing.assert_close(ck.model(_x(2)).scores, ens(_x(2)).scores, rtol=0, atol=0)
    raw = torch.load(path, weights_only=True)
    raw['model']['kwargs']['members'][1]['name'] = 'no_such_model'
    torch.save(raw, tmp_path / 'bad.pt')
    with pytest.raises(CheckpointError, match=r"model\.kwargs\.members\[1\]\.name"):
        read_raw(tmp_path / 'bad.pt')


def test_members_of_other_shapes_or_kinds_refused(members):
    other = registry.build_model('hybrid_srm_fc', n_locations=L, n_channels=2, n_steps=T,
                                 n_classes=K + 1)
    with pytest.raises(ValueError, match='member 1'):
        ensemble_of([members[0], other])
    with pytest.raises(ValueError, match='one architecture'):
        Ensemble(n_locations=L, n_channels=2, n_steps=T, n_classes=K,
                 members=[members[0].config, {'name': 'ensemble', 'kwargs': {}}])
    with pytest.raises(NotImplementedError, match='--ensemble'):
        ensemble_of(members).loss(None, torch.zeros(1))


def test_train_ensemble_writes_members_and_their_mean(tmp_path, capsys):
    ds = make_tensor_set(n_per_class=8)
    tsg = tmp_path / 'tsg'
    tsg.mkdir()
    for i in range(len(ds)):
        np.save(tsg / f'sample_{i}_label_{int(ds.y[i])}.npy',
                ds.x[i].numpy().astype(np.float32))
    out = tmp_path / 'ens.pt'
    base = ['--tactilesgnet', str(tsg), '--model', 'test_tiny', '--epochs', '2',
            '--no-progress']
    assert cli.main(['train', *base, '--checkpoint', str(out), '--ensemble', '2',
                     '--seed', '5']) == 0
    ck = load_checkpoint(out)
    files = [tmp_path / 'ens.member0.pt', tmp_path / 'ens.member1.pt']
    mem = [load_checkpoint(f) for f in files]
    assert ck.provenance['seed'] == [5, 6]
    assert [m['file'] for m in ck.provenance['ensemble_members']] == [f.name for f in files]
    x = ds.x[:5].float()
    torch.testing.assert_close(ck.model(x).scores,
                               (mem[0].model(x).scores + mem[1].model(x).scores) / 2)
    # a member equals the single run of its seed
    assert cli.main(['train', *base, '--checkpoint', str(tmp_path / 's6.pt'),
                     '--seed', '6']) == 0
    torch.testing.assert_close(load_checkpoint(tmp_path / 's6.pt').model(x).scores,
                               mem[1].model(x).scores, rtol=0, atol=0)
    # combining checkpoints of other classes is refused in one line
    other = tmp_path / 'other.pt'
    save_checkpoint(other, model=mem[0].model, classes=['x', 'y', 'z'],
                    binning=mem[0].binning, layout=mem[0].layout)
    capsys.readouterr()
    assert cli.main(['ensemble', str(tmp_path / 'e2.pt'), str(files[0]), str(other)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "classes ['x', 'y', 'z'], but" in err
    assert cli.main(['ensemble', str(tmp_path / 'e3.pt'), *map(str, files)]) == 0
    torch.testing.assert_close(load_checkpoint(tmp_path / 'e3.pt').model(x).scores,
                               ck.model(x).scores, rtol=0, atol=0)
