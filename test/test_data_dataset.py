"""``lsn_ros.data.dataset``: bags and BagDataset: label convention, manifest fallback, caching
and invalidation, problems named by bag and time (corrupt, truncated, unknown type, empty
window), splits."""
from __future__ import annotations

import shutil

import numpy as np
import pytest

from lsn_ros.data import bags
from lsn_ros.data.binning import bin_events, BinningConfig
from lsn_ros.data.dataset import BagDataset, stratified_splits
from lsn_ros.data.layout import neutouch
from msg_adapters.events import make_events

S = 1_000_000_000
T0 = 1_700_000_000 * S
CFG = BinningConfig(0.02, threshold=0, n_bins=25)   # 0.5 s windows


def _session(rng, labels, L=78, gap_s=1.0, per=300):
    """Events + label marks of one recording with one grasp per label."""
    evs, marks = [], []
    for i, lab in enumerate(labels):
        start = T0 + int(i * gap_s * S)
        marks.append((start, lab))
        t = start + np.sort(rng.integers(0, S // 2, per))
        evs.append(make_events(t, rng.integers(0, L, per), rng.integers(0, 2, per)))
    return np.concatenate(evs), marks


@pytest.fixture(scope='module')
def two_bags(tmp_path_factory):
    rng = np.random.default_rng(0)
    d = tmp_path_factory.mktemp('bags')
    out = []
    for k, storage in enumerate(bags.STORAGES):
        ev, marks = _session(rng, ['a', 'b', 'c', 'a', 'b', 'c'])
        out.append((bags.write_event_bag(d / f's{k}', ev, storage=storage, labels=marks,
                                         layout=neutouch(2), packet_ns=20_000_000), ev, marks))
    return out


def test_layout_split_per_finger_and_windows(two_bags):
    path, ev, marks = two_bags[0]
    frames = {p.frame_id for p in bags.iter_event_packets(path)}
    assert frames == {'finger0', 'finger1'}
    assert bags.read_layout(path) == neutouch(2)
    np.testing.assert_array_equal(bags.read_events(path, layout=neutouch(2)), ev)
    ws = bags.read_windows(path)
    assert [(w.start_ns, w.label) for w in ws] == marks
    assert ws[0].end_ns == marks[1][0] and ws[-1].end_ns >= int(ev['t'][-1])


def test_dataset_matches_direct_binning_and_caches(two_bags, tmp_path):
    paths = [p for p, _, _ in two_bags]
    ds = BagDataset(paths, CFG, cache_dir=tmp_path / 'cache')
    assert not ds.cache_hit and len(ds) == 12 and ds.classes == ['a', 'b', 'c']
    assert ds.binning.n_taxels == 78 and ds.layout == neutouch(2)
    assert [s['path'] for s in ds.sources] == [str(p) for p in paths]
    assert all(len(s['sha256']) == 64 for s in ds.sources)
    _, ev, marks = two_bags[1]
    x, y = ds[6 + 4]
    want = bin_events(ev, ds.binning, marks[4][0])
    np.testing.assert_array_equal(x.numpy(), want)
    assert y == 1 and x.shape == (78, 2, 25)
    assert np.bincount(ds.labels).tolist() == [4, 4, 4]
    again = BagDataset(paths, CFG, cache_dir=tmp_path / 'cache')
    assert again.cache_hit
    assert bool((again.x == ds.x).all()) and again.classes == ds.classes
    other = BagDataset(paths, BinningConfig(0.01, threshold=0, n_bins=50),
                       cache_dir=tmp_path / 'cache')
    assert not other.cache_hit and other[0][0].shape == (78, 2, 50)


def test_two_builders_of_one_cache_at_once_both_succeed(two_bags, tmp_path, monkeypatch):
    """crossval --jobs starts workers that may build the same cache at once: writer A is
    held after writing its temp file until writer B has written and replaced the cache;
    both must succeed (a shared temp name would be gone, or mixed, under A) and leave one
    readable cache and no temp file."""
    import threading
    import torch
    paths = [p for p, _, _ in two_bags]
    cache = tmp_path / 'cache'
    real = torch.save
    calls, lock, b_done = [], threading.Lock(), threading.Event()

    def save(obj, f, *a, **k):
        with lock:
            calls.append(1)
            me = len(calls)
        real(obj, f, *a, **k)
        if me == 1:
            assert b_done.wait(60), 'writer B never finished'
    monkeypatch.setattr(torch, 'save', save)
    errs, out = [], {}

    def build(k):
        try:
            out[k] = BagDataset(paths, CFG, cache_dir=cache)
        except Exception as exc:  # noqa: BLE001 - reported below
            errs.append(exc)
        finally:
            if k == 'b':
                b_done.set()
    ta = threading.Thread(target=build, args=('a',))
    ta.start()
    while not calls and ta.is_alive():
        threading.Event().wait(0.01)
    tb = threading.Thread(target=build, args=('b',))
    tb.start()
    tb.join(60)
    ta.join(60)
    assert not errs, errs
    assert len(calls) == 2 and not out['a'].cache_hit and not out['b'].cache_hit
    monkeypatch.setattr(torch, 'save', real)
    again = BagDataset(paths, CFG, cache_dir=cache)
    assert again.cache_hit and bool((again.x == out['a'].x).all())
    assert [f.name for f in cache.iterdir() if f.name.endswith('.tmp')] == []


def test_cache_invalidated_when_bag_content_changes(tmp_path):
    rng = np.random.default_rng(1)
    ev, marks = _session(rng, ['a', 'b'])
    p = bags.write_event_bag(tmp_path / 'bag', ev, labels=marks, layout=neutouch(2))
    ds1 = BagDataset([p], CFG, cache_dir=tmp_path / 'c')
    shutil.rmtree(p)
    ev2, _ = _session(rng, ['a', 'b'])
    bags.write_event_bag(p, ev2, labels=marks, layout=neutouch(2))
    ds2 = BagDataset([p], CFG, cache_dir=tmp_path / 'c')
    assert not ds2.cache_hit
    assert ds1.sources[0]['sha256'] != ds2.sources[0]['sha256']
    np.testing.assert_array_equal(ds2[0][0].numpy(), bin_events(ev2, ds2.binning, marks[0][0]))


def test_manifest_fallback(tmp_path):
    rng = np.random.default_rng(2)
    ev, marks = _session(rng, ['x', 'y', 'x'], L=39)
    p = bags.write_event_bag(tmp_path / 'nolabels', ev, storage='sqlite3')
    assert bags.read_labels(p) == []
    with pytest.raises(bags.BagError, match='no usable windows.*nolabels: no labelled windows'):
        BagDataset([p], CFG)
    man = bags.write_manifest(tmp_path / 'manifest.yaml',
                              [bags.Window(str(p), s, lab) for s, lab in marks])
    ds = BagDataset([man], CFG)
    assert ds.classes == ['x', 'y'] and ds.labels.tolist() == [0, 1, 0]
    assert ds.layout == neutouch(1)
    np.testing.assert_array_equal(ds[1][0].numpy(), bin_events(ev, ds.binning, marks[1][0]))


def test_empty_window_reported_or_refused(tmp_path):
    rng = np.random.default_rng(3)
    ev, marks = _session(rng, ['a', 'b'])
    marks.append((T0 + 10 * S, 'a'))  # a label long after the last event
    p = bags.write_event_bag(tmp_path / 'b', ev, labels=marks)
    with pytest.warns(UserWarning, match=r"b at t=1700000010000000000 ns .* has no events"):
        ds = BagDataset([p], CFG)
    assert len(ds) == 2 and len(ds.report) == 1 and 'has no events' in ds.report[0].what
    with pytest.raises(bags.BagError,
                       match=r"window 'a' \[1700000010\.000, 1700000010\.500\) s has no events on "
                       r"/tactile/events \(the bag's events span \[1700000000\.001, "):
        BagDataset([p], CFG, on_error='raise')


@pytest.mark.parametrize('storage', bags.STORAGES)
def test_corrupt_and_truncated_bags(tmp_path, storage):
    rng = np.random.default_rng(4)
    ev, marks = _session(rng, ['a', 'b'])
    good = bags.write_event_bag(tmp_path / 'good', ev, labels=marks, storage=storage)
    # truncated: cut the storage file in half
    trunc = tmp_path / 'trunc'
    shutil.copytree(good, trunc)
    f = next(q for q in trunc.iterdir() if q.suffix in ('.mcap', '.db3'))
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    with pytest.raises(bags.BagError, match=r'trunc'):
        bags.read_events(trunc)
    # corrupt: garbage bytes in place of the storage file
    bad = tmp_path / 'bad'
    shutil.copytree(good, bad)
    f = next(q for q in bad.iterdir() if q.suffix in ('.mcap', '.db3'))
    f.write_bytes(b'\x00garbage' * 64)
    with pytest.raises(bags.BagError, match=r'bad.*(cannot open bag|read failed|corrupt)'):
        BagDataset([bad], CFG, on_error='raise')
    # skip-with-report keeps the good bag and names the bad one
    with pytest.warns(UserWarning, match='bad'):
        ds = BagDataset([good, bad], CFG)
    assert len(ds) == 2 and any('bad' in r.bag for r in ds.report)


def test_unknown_type_on_event_topic(tmp_path):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import get_typestore, Stores
    ts = get_typestore(Stores.ROS2_JAZZY)
    with Writer(tmp_path / 'w', version=9) as w:
        c = w.add_connection(bags.EVENT_TOPIC, 'std_msgs/msg/String', typestore=ts)
        w.write(c, T0, ts.serialize_cdr(ts.types['std_msgs/msg/String'](data='x'),
                                        'std_msgs/msg/String'))
    with pytest.raises(bags.BagError, match=r"w: topic '/tactile/events' has type "
                                            r"'std_msgs/msg/String'; expected sensor_msgs"):
        list(bags.iter_event_packets(tmp_path / 'w'))
    with pytest.raises(bags.BagError, match="no topic '/other'"):
        list(bags.iter_event_packets(tmp_path / 'w', topic='/other'))


def test_writer_refuses_existing_path(tmp_path):
    (tmp_path / 'x').mkdir()
    with pytest.raises(bags.BagError, match='exists'):
        bags.write_event_bag(tmp_path / 'x', make_events([0], [0], [0]))


def test_stratified_splits_kfold_and_reproducible():
    labels = np.repeat(np.arange(6), 20)
    sp = stratified_splits(labels, n_splits=5, test_frac=0.2, seed=7)
    assert len(sp) == 5
    tests = np.concatenate([te for _, te in sp])
    assert sorted(tests.tolist()) == list(range(120))           # each tested once
    for tr, te in sp:
        assert np.intersect1d(tr, te).size == 0 and tr.size + te.size == 120
        assert np.bincount(labels[te]).tolist() == [4] * 6        # stratified 80/20
    again = stratified_splits(labels, n_splits=5, test_frac=0.2, seed=7)
    assert all((a[1] == b[1]).all() for a, b in zip(sp, again))
    other = stratified_splits(labels, n_splits=5, test_frac=0.2, seed=8)
    assert any((a[1] != b[1]).any() for a, b in zip(sp, other))


def test_stratified_splits_random_rounds():
    labels = np.array([0] * 10 + [1] * 5 + [2] * 2)
    sp = stratified_splits(labels, n_splits=3, test_frac=0.3, seed=0)
    for tr, te in sp:
        assert np.bincount(labels[te], minlength=3).tolist() == [3, 2, 1]
        assert np.intersect1d(tr, te).size == 0
    with pytest.raises(ValueError, match='test_frac'):
        stratified_splits(labels, test_frac=1.0)


def test_dvs_eventarray_bag_through_dataset(tmp_path):
    """An event-camera bag (dvs_msgs/EventArray, registered with the typestore) mapped
    pixel -> 4x4 grid locations; unmapped pixels reported, not silently dropped."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import get_typestore, Stores
    from lsn_ros.data.layout import grid
    from msg_adapters.dvs import grid_location_map, register_dvs_types
    ts = register_dvs_types(get_typestore(Stores.ROS2_JAZZY))
    E, EA = ts.types['dvs_msgs/msg/Event'], ts.types['dvs_msgs/msg/EventArray']
    Tm, H = ts.types['builtin_interfaces/msg/Time'], ts.types['std_msgs/msg/Header']
    rng = np.random.default_rng(0)
    with Writer(tmp_path / 'cam', version=9) as w:
        c = w.add_connection('/dvs/events', 'dvs_msgs/msg/EventArray', typestore=ts)
        lab = w.add_connection(bags.LABEL_TOPIC, bags.STRING, typestore=ts)
        w.write(lab, T0, ts.serialize_cdr(ts.types[bags.STRING](data='edge'), bags.STRING))
        for k in range(5):
            t = T0 + k * 100_000_000
            evs = [E(x=int(rng.integers(0, 8)), y=int(rng.integers(0, 8)),
                     ts=Tm(sec=t // S, nanosec=t % S + i * 1000), polarity=bool(i % 2))
                   for i in range(50)]
            msg = EA(header=H(stamp=Tm(sec=t // S, nanosec=t % S), frame_id='cam'),
                     height=8, width=8, events=evs)
            w.write(c, t, ts.serialize_cdr(msg, 'dvs_msgs/msg/EventArray'))
    lmap = grid_location_map(8, 8, 4, 4)
    lmap[0, 0] = -1
    with pytest.raises(bags.BagError, match='pass location_map'):
        BagDataset([tmp_path / 'cam'], CFG, topic='/dvs/events', layout=grid(4, 4))
    with pytest.warns(UserWarning, match='location map does not use'):
        ds = BagDataset([tmp_path / 'cam'], CFG, topic='/dvs/events', layout=grid(4, 4),
                        location_map=lmap)
    assert len(ds) == 1 and ds[0][0].shape == (16, 2, 25) and ds[0][0].sum() > 0
