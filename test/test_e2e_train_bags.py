"""End to end: product path on real rosbag2 bags (synthetic sensor): train -> checkpoint ->
eval, energy, and refusal of a checkpoint on bags from another sensor (the real Objects-v0)."""
from __future__ import annotations

import json

import pytest

from lsn_ros.checkpoint import read_raw
from lsn_ros.cli import main
from lsn_ros.data import synth

N_BINS = 20  # 4 s synthetic grasps in 0.2 s bins: small and fast, still informative
BIN_S = 0.2


@pytest.fixture(scope='module')
def synth_bags(tmp_path_factory):
    root = tmp_path_factory.mktemp('synth')
    tr = synth.make('objects', root, seed=0, per_class=8, n_classes=3, order_pairs=0,
                    name='train')
    te = synth.make('objects', root, seed=1, per_class=4, n_classes=3, order_pairs=0,
                    name='test')
    return tr, te


def test_train_checkpoint_eval_round_trip(synth_bags, tmp_path, capsys):
    tr, te = synth_bags
    ck = tmp_path / 'hlg.pt'
    assert main(['train', '--bags', str(tr), '--task', 'objects', '--model', 'hybrid_lif_gnn',
                 '--bin-duration', str(BIN_S), '--n-bins', str(N_BINS),
                 '--epochs', '2', '--lr', '3e-3', '--seed', '0', '--no-progress',
                 '--out', str(ck)]) == 0
    raw = read_raw(ck)
    assert raw['model']['name'] == 'hybrid_lif_gnn'
    assert raw['binning']['n_bins'] == N_BINS and raw['binning']['bin_duration_s'] == BIN_S
    assert len(raw['layout']['coords']) == 78 and raw['layout']['fingers'] == 2
    assert raw['location_order'] == 'loop' and len(raw['classes']) == 3
    src = raw['provenance']['sources']
    assert src[0]['path'] == str(tr) and len(src[0]['sha256']) == 64
    assert raw['provenance']['recipe']['optimizer'] == 'adam'
    assert raw['provenance']['recipe']['amsgrad'] is True
    assert 'train_state' not in raw  # final checkpoints carry no optimizer state
    out, plots = tmp_path / 'eval.json', tmp_path / 'plots'
    assert main(['eval', '--ckpt', str(ck), '--bags', str(te), '--json', str(out),
                 '--plots', str(plots)]) == 0
    res = json.loads(out.read_text())
    assert res['n_samples'] == 12 and len(res['confusion']) == 3
    assert sum(map(sum, res['confusion'])) == 12
    ts = res['timestep_accuracy']
    assert {'spatial', 'temporal', 'hybrid', 'time_weighted'} <= set(ts)
    assert all(len(v) == N_BINS for v in ts.values())
    assert ts['hybrid'][-1] == pytest.approx(res['accuracy'])  # t = T is the full window
    assert (plots / 'timesteps.png').stat().st_size > 1000
    assert (plots / 'confusion.png').stat().st_size > 1000
    en = tmp_path / 'energy.json'
    assert main(['energy', '--ckpt', str(ck), '--bags', str(te), '--json', str(en)]) == 0
    rec = json.loads(en.read_text())
    rows = rec['rows']
    assert rows[-1]['layer'] == 'total' and rows[-1]['ratio'] > 1
    assert rec['model_config']['hidden'] and 'coords' not in rec['model_config']
    assert 'SynOps' in capsys.readouterr().out


def test_logreg_from_bags_learns(synth_bags, tmp_path):
    from lsn_ros import datasets, train
    from lsn_ros.checkpoint import load_checkpoint
    tr, te = synth_bags
    cfg = datasets.binning_for('objects', bin_duration_s=BIN_S, n_bins=N_BINS)
    ck = train.train_from_bags([tr], model='logreg', out=tmp_path / 'lr.pt', epochs=15,
                               seed=0, binning=cfg)
    c = load_checkpoint(ck)
    acc = train.accuracy(c.model, datasets.open_bags([te], binning=c.binning))
    assert acc >= 0.75  # 3 classes: chance is 0.33


def test_eval_refuses_checkpoint_from_another_sensor(synth_bags, ev_objects_dir, tmp_path,
                                                     capsys):
    """A 78-taxel synthetic-sensor model on real 39-taxel Objects-v0 bags: refused."""
    from lsn_ros.data.convert import convert_tactilesgnet
    tr, _ = synth_bags
    from lsn_ros import datasets, train
    cfg = datasets.binning_for('objects', bin_duration_s=BIN_S, n_bins=N_BINS)
    ck = train.train_from_bags([tr], model='logreg', out=tmp_path / 'lr.pt', epochs=1,
                               binning=cfg)
    real = convert_tactilesgnet(ev_objects_dir, tmp_path / 'real', limit=4)
    assert main(['eval', '--ckpt', str(ck), '--bags', str(real[0])]) == 3
    err = capsys.readouterr().err
    assert 'taxels' in err and '78' in err and '39' in err and 'lsn-ros train' in err
