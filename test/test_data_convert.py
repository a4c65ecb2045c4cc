"""``lsn_ros.data.convert``: converters: the real Ev-Objects release round trip (convert → bag →
bin == original arrays exactly), raw ACES text (checked against VT-SNN's binarize re-implemented
literally) and tact.pt + split files (small synthetic fixtures)."""
from __future__ import annotations

from pathlib import Path
import re
import shutil

import numpy as np
import pytest
import yaml

from lsn_ros.data import bags, convert
from lsn_ros.data.binning import BinningConfig
from lsn_ros.data.dataset import BagDataset


def _sample_files(folder):
    return sorted(Path(folder).glob('sample_*.npy'),
                  key=lambda f: int(re.search(r'sample_(\d+)_', f.name).group(1)))


def test_ev_objects_round_trip(ev_objects_dir, tmp_path):
    """Real NeuTouch Objects-v0: all 144 test samples and the first 144 of 576 train samples
    (every class of the test split; the full 720 also match, checked by hand)."""
    from lsn_ros.cli import main
    out = tmp_path / 'bags'
    assert main(['convert', 'tactilesgnet', str(ev_objects_dir), str(out), '--limit', '144'
                 ]) == 0
    cfg = BinningConfig(0.02, threshold=0, n_bins=250)
    for split, n in (('test', 144), ('train', 144)):
        ds = BagDataset([out / split], cfg, cache_dir=tmp_path / 'cache')
        files = _sample_files(ev_objects_dir / split)[:n]
        assert len(ds) == len(files) == n
        assert ds.layout.name == 'neutouch-1f' and ds.binning.n_taxels == 39
        for i, f in enumerate(files):
            x, y = ds[i]
            orig = np.load(f)
            assert orig.shape == (39, 2, 250)
            np.testing.assert_array_equal(x.numpy(), orig, err_msg=f.name)
            assert ds.classes[y] == '%02d' % int(re.search(r'label_(\d+)', f.name).group(1))
    man = yaml.safe_load((out / 'test.manifest.yaml').read_text())
    assert [s['source'] for s in man['samples']] == \
        [f.name for f in _sample_files(ev_objects_dir / 'test')]


# ------------------------------------------------------------------------ ACES
def _vtsnn_binarize(rows, start_t, T, bin_duration, threshold=1):
    """VT-SNN ``TactileData.binarize`` (vtsnn/preprocess.py) re-implemented literally
    without pandas: float edges accumulated, channel 0 = polarity 1."""
    bin_number = int(np.floor(T / bin_duration))
    m = np.zeros([80, 2, bin_number], dtype=int)
    end_t = start_t + bin_duration
    count = 0
    init_t = start_t
    while end_t <= T + init_t and count < bin_number:
        for pol, ch in ((1, 0), (0, 1)):
            sel = [c for p, c, t in rows if p == pol and start_t <= t < end_t]
            cells, counts = np.unique(np.array(sel, dtype=int), return_counts=True)
            for c, n in zip(cells, counts):
                if n > threshold:
                    m[c - 1, ch, count] = 1
        start_t = end_t
        end_t += bin_duration
        count += 1
    return np.delete(m, [16, 48], 0)


@pytest.fixture
def aces_dirs(tmp_path):
    rng = np.random.default_rng(0)
    tdir, jdir = tmp_path / 'tact', tmp_path / 'traj'
    tdir.mkdir()
    jdir.mkdir()
    recs = {}
    for name in ('107-a_pepsi_bottle_01', '107-a_pepsi_bottle_02', '108-b_tuna_fish_can_01'):
        t0 = 1_580_000_000.0 + rng.integers(0, 1000)
        traj = [t0, t0 + 0.5, t0 + 2.0, t0 + 2.5, t0 + 6.5, t0 + 7.5]
        n = 6000
        t = np.sort(t0 + rng.uniform(0, 9.5, n))
        cells = rng.integers(1, 81, n)
        cells[:50] = 17                       # cells without a taxel
        pol = rng.integers(0, 2, n)
        rows = list(zip(pol.tolist(), cells.tolist(), t.tolist()))
        (tdir / f'{name}.tact').write_text(
            ''.join(f'{p} {c} {tt:.9f}\n' for p, c, tt in rows))
        (jdir / f'{name}.startend').write_text(' '.join(f'{v:.9f}' for v in traj))
        recs[name] = (rows, traj)
    return tdir, jdir, recs


def test_aces_matches_vtsnn_binarize(aces_dirs, tmp_path):
    tdir, jdir, recs = aces_dirs
    paths = convert.convert_aces(tdir, jdir, tmp_path / 'out', selection='grasp_lift_hold')
    assert [p.name for p in paths] == sorted(recs)
    cfg = BinningConfig.for_window(6.5, 0.02, threshold=1)
    ds = BagDataset(paths, cfg)
    assert ds.classes == ['107-a_pepsi_bottle', '108-b_tuna_fish_can']
    assert ds.binning.n_taxels == 78 and ds.binning.n_bins == 325
    for i, name in enumerate(sorted(recs)):
        rows, traj = recs[name]
        # times parsed from text as VT-SNN does (floats)
        rows = [(p, c, float(f'{t:.9f}')) for p, c, t in rows]
        want = _vtsnn_binarize(rows, traj[3], 6.5, 0.02)
        x, y = ds[i]
        assert want.sum() > 100
        np.testing.assert_array_equal(x.numpy()[:, ::-1], want, err_msg=name)


def test_aces_cell_mapping_and_bad_input(tmp_path):
    assert convert.cells_to_taxels(np.array([1, 16, 17, 18, 48, 49, 50, 80])).tolist() == \
        [0, 15, -1, 16, 46, -1, 47, 77]
    f = tmp_path / 'x.tact'
    f.write_text('1 81 0.5\n')
    with pytest.raises(convert.ConvertError, match=r'x.tact:1: cell 81.0 outside 1-80'):
        convert.read_aces_events(f)
    f.write_text('2 3 0.5\n')
    with pytest.raises(convert.ConvertError, match='polarity 2.0 is not 0/1'):
        convert.read_aces_events(f)
    f.write_text('1 3 1 2 3\n')
    with pytest.raises(convert.ConvertError, match='5 columns'):
        convert.read_aces_events(f)
    f.write_text('1 3 10 500\n0 49 10 600\n')     # 4-column sec nsec form
    ev, unused = convert.read_aces_events(f)
    assert ev['t'].tolist() == [10_000_000_500] and unused == 1


def test_aces_negative_times_refused_naming_the_line(aces_dirs, tmp_path, capsys):
    f = tmp_path / 'x.tact'
    f.write_text('1 3 0.5\n0 4 -0.25\n')
    with pytest.raises(convert.ConvertError, match=r'x.tact:2: timestamp -0.25 is negative'):
        convert.read_aces_events(f)
    f.write_text('1 3 0 5\n1 4 -1 0\n')
    with pytest.raises(convert.ConvertError, match=r'x.tact:2: timestamp -1.0 0.0 is negative'):
        convert.read_aces_events(f)
    # the CLI: one line, exit 2, nothing half-written for that recording
    tdir, jdir, recs = aces_dirs
    bad_dir = tmp_path / 'tact_bad'
    shutil.copytree(tdir, bad_dir)
    name = sorted(recs)[0]
    lines = (bad_dir / f'{name}.tact').read_text().splitlines()
    lines[7] = '1 3 -0.001'
    (bad_dir / f'{name}.tact').write_text('\n'.join(lines) + '\n')
    from lsn_ros.cli import main
    assert main(['convert', 'aces', str(bad_dir), str(jdir), str(tmp_path / 'o')]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f'lsn-ros convert: error: {bad_dir / name}.tact:8: timestamp -0.001 is '
                   'negative or not finite; event times must be >= 0 s']
    assert not (tmp_path / 'o' / name).exists()


def test_convert_topics_for_namespaced_bags(aces_dirs, tmp_path):
    tdir, jdir, recs = aces_dirs
    from lsn_ros.cli import main
    assert main(['convert', 'aces', str(tdir), str(jdir), str(tmp_path / 'o'), '--topic',
                 '/left/tactile/events', '--label-topic', '/left/tactile/label']) == 0
    bag = tmp_path / 'o' / sorted(recs)[0]
    assert bags._bag_topics(bag) == {'/left/tactile/events': bags.POINTCLOUD2,
                                     '/left/tactile/label': bags.STRING}
    ds = BagDataset([bag], BinningConfig.for_window(6.5, 0.02, threshold=1),
                    topic='/left/tactile/events', label_topic='/left/tactile/label')
    assert len(ds) == 1 and not ds.report


# ---------------------------------------------------------------------- tact.pt
def test_tactpt_round_trip_and_splits(tmp_path):
    import torch
    rng = np.random.default_rng(5)
    N, T = 8, 30
    x = (rng.random((N, 78, 2, T)) < 0.1).astype(np.float32)
    torch.save(torch.from_numpy(x), tmp_path / 'tact.pt')
    labels = np.array([0, 1, 0, 1, 0, 1, 0, 1])
    for k, test_idx in enumerate(([0, 1], [2, 3]), start=1):
        tr = [i for i in range(N) if i not in test_idx]
        np.savetxt(tmp_path / f'train_80_20_{k}.txt', np.c_[tr, labels[tr]], fmt='%d')
        np.savetxt(tmp_path / f'test_80_20_{k}.txt', np.c_[test_idx, labels[test_idx]],
                   fmt='%d')
    from lsn_ros.cli import main
    assert main(['convert', 'tactpt', str(tmp_path / 'tact.pt'), str(tmp_path / 'out'),
                 '--storage', 'sqlite3']) == 0
    ds = BagDataset([tmp_path / 'out' / 'tact'], BinningConfig(0.02, threshold=0, n_bins=T))
    assert len(ds) == N and ds.labels.tolist() == labels.tolist()
    for i in range(N):
        # VT-SNN channel 0 = ON -> lsn_ros channel 1 = ON
        np.testing.assert_array_equal(ds[i][0].numpy(), x[i][:, ::-1])
    sp = yaml.safe_load((tmp_path / 'out' / 'splits.yaml').read_text())
    assert sp['rounds'][0]['test'] == [0, 1] and sp['rounds'][1]['test'] == [2, 3]
    (tmp_path / 'test_80_20_2.txt').write_text('2 1\n')   # clashing label
    with pytest.raises(convert.ConvertError, match='sample 2 has two labels'):
        convert.convert_tactpt(tmp_path / 'tact.pt', tmp_path / 'out2')


def test_aces_slip_selection_starts_at_second_event(aces_dirs, tmp_path):
    tdir, jdir, recs = aces_dirs
    name = sorted(recs)[0]
    path, = convert.convert_aces(tdir, jdir, tmp_path / 'slip', selection='slip',
                                 names=[name], label_of=lambda n: 'rotate')
    from lsn_ros.data import bags
    w, = bags.read_windows(path)
    assert w.start_ns == int(round(float(f'{recs[name][0][1][2]:.9f}') * 1e9))
    assert w.end_ns - w.start_ns == 150_000_000 and w.label == 'rotate'
