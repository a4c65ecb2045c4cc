"""``lsn_ros.data.bags``: offline bag faults: each fault is refused with one line naming the bag
(and the time) and what to do, or skipped and listed in the report; the valid data beside it are
kept. Real bags (rosbags, sqlite3 and mcap), no mocks."""
from __future__ import annotations

import shutil
import warnings

import numpy as np
import pytest

from lsn_ros.data import bags
from lsn_ros.data.binning import bin_events, BinningConfig
from lsn_ros.data.dataset import BagDataset
from lsn_ros.data.layout import neutouch
from msg_adapters.cdr import CdrError, pointcloud2_from_cdr, pointcloud2_to_cdr
from msg_adapters.errors import AdapterError, RangeError, TimeError
from msg_adapters.events import make_events
from msg_adapters.pointcloud import pointcloud2_to_events

S = 1_000_000_000
T0 = 1_700_000_000 * S
CFG = BinningConfig(0.02, threshold=0, n_bins=25)       # 0.5 s windows
OPEN = BinningConfig(0.02, threshold=0)                  # n_bins unset: T from the windows
PC2 = 'sensor_msgs/msg/PointCloud2'


def _session(rng, labels, L=78, gap_s=1.0, per=200, t0=T0):
    evs, marks = [], []
    for i, lab in enumerate(labels):
        start = t0 + int(i * gap_s * S)
        marks.append((start, lab))
        t = start + np.sort(rng.integers(0, S // 2, per))
        evs.append(make_events(t, rng.integers(0, L, per), rng.integers(0, 2, per)))
    return np.concatenate(evs), marks


def _quiet(fn, *a, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        return fn(*a, **kw)


def _good_bag(path, seed=0, storage='mcap', labels=('a', 'b', 'c'), **kw):
    ev, marks = _session(np.random.default_rng(seed), list(labels))
    return bags.write_event_bag(path, ev, storage=storage, labels=marks,
                                layout=neutouch(2), packet_ns=20_000_000, **kw)


def _ts():
    from rosbags.typesys import get_typestore, Stores
    return get_typestore(Stores.ROS2_JAZZY)


def _pc2_raw(taxels, *, frame_id, stamp_ns, taxel_datatype=4, polarity=None):
    """CDR of a PointCloud2 event packet whose taxel field may be UINT32 (datatype 6)."""
    ts = _ts()
    T = ts.types
    n = len(taxels)
    tdt = np.dtype('<u4') if taxel_datatype == 6 else np.dtype('<u2')
    dt = np.dtype({'names': ['t', 'taxel', 'polarity'], 'formats': ['<u4', tdt, 'u1'],
                   'offsets': [0, 4, 4 + tdt.itemsize], 'itemsize': 12})
    buf = np.zeros(n, dt)
    buf['t'] = np.arange(n) * 1000
    buf['taxel'] = taxels
    buf['polarity'] = 1 if polarity is None else polarity
    fields = [T['sensor_msgs/msg/PointField'](name=nm, offset=o, datatype=d, count=1)
              for nm, o, d in (('t', 0, 6), ('taxel', 4, taxel_datatype),
                               ('polarity', 4 + tdt.itemsize, 2))]
    sec, nsec = divmod(stamp_ns, S)
    hdr = T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=sec,
                                                                          nanosec=nsec),
                                   frame_id=frame_id)
    msg = T[PC2](header=hdr, height=1, width=n, fields=fields, is_bigendian=False,
                 point_step=12, row_step=12 * n, data=buf.view(np.uint8).reshape(-1),
                 is_dense=True)
    return ts.serialize_cdr(msg, PC2)


# -------------------------------------------------------------- window length bound
def test_stray_packet_a_day_later_is_bounded_not_a_memory_blow_up(tmp_path):
    rng = np.random.default_rng(1)
    ev, marks = _session(rng, ['a', 'b', 'c'])
    stray = make_events([T0 + 2 * S + 86_400 * S], [5], [1])   # no end marker before it
    p = bags.write_event_bag(tmp_path / 'b', np.concatenate([ev, stray]), labels=marks,
                             layout=neutouch(2))
    with pytest.warns(UserWarning, match='max_window_s'):
        ds = BagDataset([p], OPEN)
    # a and b end at the next label (1 s = 50 bins); c would last a day: skipped, reported
    assert len(ds) == 2 and ds.binning.n_bins == 50 and ds.classes == ['a', 'b']
    (issue,) = ds.report
    assert issue.t_ns == marks[2][0]
    assert "window 'c' lasts 86400 s (it ends at the bag's last event: no end marker " \
           "after it), longer than max_window_s = 60 s" in str(issue)
    assert 'add an end marker' in str(issue) and '--max-window-s' in str(issue)
    # the windows beside it are exactly their events binned
    for k in range(2):
        lo, hi = np.searchsorted(ev['t'], [marks[k][0], marks[k + 1][0]])
        np.testing.assert_array_equal(ds.x[k].numpy(), bin_events(ev[lo:hi], ds.binning,
                                                                  marks[k][0]))
    with pytest.raises(bags.BagError, match=r"b at t=1700000002000000000 ns .*window 'c' "
                                            r"lasts 86400 s"):
        BagDataset([p], OPEN, on_error='raise')
    # the user raises the bound knowingly: c is then kept (here with n_bins set instead)
    assert len(_quiet(BagDataset, [p], CFG)) == 3
    with pytest.raises(ValueError, match='max_window_s'):
        BagDataset([p], OPEN, max_window_s=0)


# -------------------------------------------------------- folders without metadata.yaml
def test_folder_without_metadata_is_refused_naming_it(tmp_path):
    good = _good_bag(tmp_path / 'good')
    lost = tmp_path / 'lost'
    shutil.copytree(good, lost)
    (lost / 'metadata.yaml').unlink()
    with pytest.raises(bags.BagError, match=r'lost: holds good\.mcap but no metadata\.yaml'
                                            r'.*ros2 bag reindex'):
        BagDataset([good, lost], CFG)
    empty = tmp_path / 'empty'
    empty.mkdir()
    with pytest.raises(bags.BagError, match=r'empty: no metadata\.yaml in it or below'):
        BagDataset([good, empty], CFG)
    # a folder of bags holding one that lost its metadata is refused too
    shelf = tmp_path / 'shelf'
    shutil.copytree(good, shelf / 'one')
    shutil.copytree(lost, shelf / 'two')
    with pytest.raises(bags.BagError, match=r'two: holds .* no metadata\.yaml'):
        bags.find_bags([shelf])
    (shelf / 'two' / 'good.mcap').unlink()   # only the good bag left: fine
    assert bags.find_bags([shelf]) == [shelf / 'one']
    assert len(_quiet(BagDataset, [good], CFG)) == 3


# ----------------------------------------------------------------- offline taxel check
def test_offline_taxels_checked_like_live_and_counted(tmp_path):
    """A UINT32 taxel 65539 (was read as 3) and a finger1 taxel 65500 (wrapped onto
    finger0 taxel 3) are out of range: packets skipped and counted per reason, as live."""
    rng = np.random.default_rng(2)
    ev, marks = _session(rng, ['a', 'b'])
    p = tmp_path / 'b'
    bad = [(_pc2_raw([65539], frame_id='tactile', stamp_ns=T0 + S // 4, taxel_datatype=6),
            'tactile'),
           (_pc2_raw([65500], frame_id='finger1', stamp_ns=T0 + S // 4 + 1000), 'finger1'),
           (_pc2_raw([3, 4], frame_id='finger0', stamp_ns=T0 + S + S // 4, polarity=[1, 7]),
            'polarity')]
    with bags.EventBagWriter(p, layout=neutouch(2), packet_ns=20_000_000) as w:
        for t, lab in marks:
            w.write_label(t, lab)
        w.write_events(ev)
        for raw, _ in bad:
            w.write_raw(pointcloud2_from_cdr(raw).header.stamp.sec * S +
                        pointcloud2_from_cdr(raw).header.stamp.nanosec, raw)
    # default: a bag whose packets carry taxels beyond the layout is refused (one line)
    with pytest.raises(bags.BagError) as ei:
        BagDataset([p], CFG)
    msg = str(ei.value)
    assert msg.count(str(p)) == 1 and '\n' not in msg
    assert "2 packet(s) carry taxels beyond layout 'neutouch-2f' (78 locations, 39 per " \
           "finger; largest taxel seen 65539)" in msg and '--layout' in msg
    # opted in: the valid data are kept exactly, the bad packets counted per reason
    with pytest.warns(UserWarning, match='taxel_out_of_range'):
        ds = BagDataset([p], CFG, skip_out_of_range=True)
    assert len(ds) == 2
    for k, (start, _) in enumerate(marks):
        lo, hi = np.searchsorted(ev['t'], [start, start + S // 2])
        np.testing.assert_array_equal(ds.x[k].numpy(), bin_events(ev[lo:hi], ds.binning,
                                                                  start))
    by = {i.reason: i for i in ds.report}
    assert set(by) == {'taxel_out_of_range', 'bad_polarity'}
    assert by['taxel_out_of_range'].count == 2 and by['taxel_out_of_range'].value == 65539
    assert by['bad_polarity'].count == 1
    with pytest.raises(bags.BagError, match=r"b at t=1700000000250000000 ns .*"
                                            r"taxel_out_of_range.*\(--layout\)"):
        BagDataset([p], CFG, on_error='raise')
    assert '2 packet(s) on /tactile/events skipped (taxel_out_of_range; largest taxel ' \
           '65539)' in str(by['taxel_out_of_range'])
    # the adapter itself never narrows a wide taxel silently, even without a layout
    with pytest.raises(RangeError, match='65539 does not fit the uint16'):
        pointcloud2_to_events(pointcloud2_from_cdr(bad[0][0]))


def test_the_one_decoder_rule_live_and_offline():
    """The live nodes decode with the offline reader's function (one rule), and the rule
    maps each packet kind as the README says: per-finger taxels moved by finger, global
    ``tactile`` locations range-checked, wide or out-of-range taxels and unknown frames
    refused with their reason."""
    from lsn_ros.nodes.common import make_event_decoder
    cases = [_pc2_raw([0, 38], frame_id='finger0', stamp_ns=T0),
             _pc2_raw([0, 38], frame_id='finger1', stamp_ns=T0),
             _pc2_raw([39], frame_id='finger0', stamp_ns=T0),
             _pc2_raw([65500], frame_id='finger1', stamp_ns=T0),
             _pc2_raw([77], frame_id='tactile', stamp_ns=T0),
             _pc2_raw([78], frame_id='tactile', stamp_ns=T0),
             _pc2_raw([65539], frame_id='tactile', stamp_ns=T0, taxel_datatype=6),
             _pc2_raw([1], frame_id='palm', stamp_ns=T0),
             _pc2_raw([1], frame_id='finger0', stamp_ns=T0, polarity=[3])]
    out = 'taxel_out_of_range'
    expected = {
        'neutouch-1f': [[0, 38], [0, 38], out, out, out, out, out, [1], 'bad_polarity'],
        'neutouch-2f': [[0, 38], [39, 77], out, out, [77], out, out, 'unknown_frame',
                        'bad_polarity'],
    }
    ts = _ts()
    for layout in (neutouch(1), neutouch(2)):
        for name, dec in (('live', make_event_decoder(layout)),
                          ('offline', bags.event_decoder(layout))):
            got = []
            for raw in cases:
                try:
                    got.append(dec(ts.deserialize_cdr(raw, PC2))['taxel'].tolist())
                except AdapterError as exc:
                    got.append(exc.reason)
            assert got == expected[layout.name], (name, layout.name)


# ------------------------------------------------------------------ bad custom_data
@pytest.mark.parametrize('first', [True, False])
def test_layout_not_json_is_reported_naming_the_bag(tmp_path, first):
    good = _good_bag(tmp_path / 'good')
    broken = _good_bag(tmp_path / 'broken', seed=1,
                       custom_data={bags.LAYOUT_KEY: '{"name": neutouch'})
    order = [broken, good] if first else [good, broken]
    with pytest.warns(UserWarning, match='is not a sensor layout'):
        ds = BagDataset(order, CFG)
    assert len(ds) == 3 and {w.bag for w in ds.windows} == {str(good)}
    (issue,) = ds.report
    assert issue.bag == str(broken) and str(issue).count(str(broken)) == 1
    assert "custom_data 'lsn_ros.layout' is not a sensor layout (JSONDecodeError" in str(issue)
    with pytest.raises(bags.BagError, match=r'broken: custom_data .* is not a sensor layout'):
        BagDataset(order, CFG, on_error='raise')


# ---------------------------------------------------------------- CDR fast path
def _rosbags_refuses(raw) -> bool:
    try:
        _ts().deserialize_cdr(raw, PC2)
        return False
    except Exception:  # noqa: BLE001 - SerdeError and friends
        return True


def test_cdr_fast_path_refuses_what_rosbags_refuses():
    ev = make_events(T0 + np.arange(5) * 1000, np.arange(5), np.ones(5))
    raw = pointcloud2_to_cdr(ev, frame_id='finger0', stamp_ns=T0)
    i_frame = raw.index(b'finger0\x00') + 7        # frame_id's terminator
    i_field = raw.index(b'taxel\x00') + 5          # a field name's terminator
    variants = {
        'as is': raw,
        'pad 1': raw + b'\x00', 'pad 3': raw + b'\x00' * 3,
        'trailing 4': raw + b'\x00' * 4, 'trailing 100': raw + b'\x07' * 100,
        'frame_id unterminated': raw[:i_frame] + b'x' + raw[i_frame + 1:],
        'field name unterminated': raw[:i_field] + b'y' + raw[i_field + 1:],
        'truncated': raw[:-2],
    }
    refused = {}
    for name, b in variants.items():
        try:
            fast = pointcloud2_from_cdr(b)
        except CdrError:
            fast = None
        refused[name] = fast is None
        assert refused[name] == _rosbags_refuses(b), name
        if fast is not None:   # where both accept, both decode the same events
            ref = pointcloud2_to_events(_ts().deserialize_cdr(b, PC2))
            np.testing.assert_array_equal(pointcloud2_to_events(fast), ref)
    assert refused == {'as is': False, 'pad 1': False, 'pad 3': False, 'trailing 4': True,
                       'trailing 100': True, 'frame_id unterminated': True,
                       'field name unterminated': True, 'truncated': True}


def test_stamp_nanosec_out_of_range_refused():
    raw = bytearray(pointcloud2_to_cdr(make_events([T0], [1], [1]), frame_id='f'))
    raw[8:12] = (1_500_000_000).to_bytes(4, 'little')   # header.stamp.nanosec
    with pytest.raises(TimeError, match=r'nanosec 1500000000 is outside \[0, 1e9\)'):
        pointcloud2_to_events(pointcloud2_from_cdr(bytes(raw)))


# -------------------------------------------------------------- DVS negative times
def test_dvs_negative_event_times_refused_and_counted(tmp_path):
    from msg_adapters.dvs import eventarray_to_events, grid_location_map, register_dvs_types
    ts = register_dvs_types(_ts())
    E, EA = ts.types['dvs_msgs/msg/Event'], ts.types['dvs_msgs/msg/EventArray']
    T, H = ts.types['builtin_interfaces/msg/Time'], ts.types['std_msgs/msg/Header']

    def arr(sec, n=4):
        evs = [E(x=i % 4, y=i // 4, ts=T(sec=sec, nanosec=10 * i), polarity=True)
               for i in range(n)]
        return EA(header=H(stamp=T(sec=abs(sec), nanosec=0), frame_id='cam'), height=4,
                  width=4, events=evs)
    lmap = grid_location_map(4, 4, 2, 2)
    with pytest.raises(TimeError, match=r'4 of 4 event times are negative') as ei:
        eventarray_to_events(arr(-3), lmap)
    assert ei.value.reason == 'bad_time'
    from rosbags.rosbag2 import Writer
    p = tmp_path / 'dvs'
    with Writer(p, version=9) as w:
        c = w.add_connection('/events', bags.DVS_EVENTARRAY, typestore=ts)
        for k, sec in enumerate((1, -3, 2)):
            w.write(c, S * (k + 1), ts.serialize_cdr(arr(sec), bags.DVS_EVENTARRAY))
    report: list = []
    ev = bags.read_events(p, topic='/events', location_map=lmap, on_error='skip',
                          report=report)
    assert ev.shape[0] == 8 and (ev['t'] >= 0).all()        # the two good arrays kept
    (issue,) = report
    assert issue.reason == 'bad_time' and issue.t_ns == 2 * S and 'negative' in str(issue)


# ----------------------------------------------------------------- one mention
@pytest.mark.parametrize('storage', bags.STORAGES)
def test_truncated_bag_named_once(tmp_path, storage):
    good = _good_bag(tmp_path / 'good', storage=storage)
    cut = _good_bag(tmp_path / 'cut', seed=1, storage=storage)
    f = next(x for x in cut.iterdir() if x.suffix in ('.mcap', '.db3'))
    f.write_bytes(f.read_bytes()[:f.stat().st_size // 2])
    with pytest.warns(UserWarning):
        ds = BagDataset([good, cut], CFG)
    assert len(ds) == 3
    (issue,) = ds.report
    assert str(issue).count(str(cut)) == 1 and 'corrupt or truncated' in str(issue)
    with pytest.raises(bags.BagError) as ei:
        BagDataset([good, cut], CFG, on_error='raise')
    assert str(ei.value).count(str(cut)) == 1


# ------------------------------------------------------------ namespaced topics
def test_namespaced_topics_train_with_label_topic(tmp_path):
    ev, marks = _session(np.random.default_rng(4), ['a', 'b'])
    p = bags.write_event_bag(tmp_path / 'left', ev, labels=marks, layout=neutouch(2),
                             topic='/left/tactile/events', label_topic='/left/tactile/label')
    with pytest.raises(bags.BagError, match=r'no labelled windows .*--label-topic'):
        BagDataset([p], CFG, topic='/left/tactile/events')
    ds = BagDataset([p], CFG, topic='/left/tactile/events', label_topic='/left/tactile/label')
    assert len(ds) == 2 and not ds.report


# ---------------------------------------------------------------- clock mismatch
def test_since_boot_event_clock_names_both_ranges(tmp_path):
    ev, _ = _session(np.random.default_rng(5), ['a', 'b'], t0=12 * S)   # since boot
    labels = [(1_797_000_000 * S, 'a'), (1_797_000_001 * S, 'b')]      # epoch time
    bad = bags.write_event_bag(tmp_path / 'boot', ev, labels=labels, layout=neutouch(2))
    good = _good_bag(tmp_path / 'good')
    with pytest.raises(bags.BagError) as ei:
        BagDataset([bad], CFG)
    msg = str(ei.value)
    assert 'labels at [1797000000.000, 1797000001.000] s, events on /tactile/events at ' \
           '[12.' in msg and 'different clocks' in msg and 'manifest' in msg
    with pytest.warns(UserWarning, match='different clocks'):
        ds = BagDataset([bad, good], CFG)
    assert len(ds) == 3 and len(ds.report) == 1 and ds.report[0].bag == str(bad)


# ------------------------------------------- checks that need no digest (recorded bags)
def _drop_digest(bag):
    import yaml
    doc = yaml.safe_load((bag / 'metadata.yaml').read_text())
    info = doc['rosbag2_bagfile_information']
    del info['custom_data'][bags.DIGEST_KEY]
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(doc))
    return info


@pytest.mark.parametrize('storage', bags.STORAGES)
def test_message_count_checked_against_metadata(tmp_path, storage):
    import yaml
    p = _good_bag(tmp_path / 'b', storage=storage)
    n = len(list(bags.iter_raw_messages(p, [bags.EVENT_TOPIC])))
    _drop_digest(p)
    doc = yaml.safe_load((p / 'metadata.yaml').read_text())
    for t in doc['rosbag2_bagfile_information']['topics_with_message_count']:
        if t['topic_metadata']['name'] == bags.EVENT_TOPIC:
            t['message_count'] += 1      # one packet the storage no longer holds
    (p / 'metadata.yaml').write_text(yaml.safe_dump(doc))
    with pytest.raises(bags.BagError, match=rf'{n} messages read on /tactile/events, '
                                            rf'metadata.yaml counts {n + 1}'):
        bags.read_events(p)
    good = _good_bag(tmp_path / 'g', seed=2, storage=storage)
    with pytest.warns(UserWarning, match='metadata.yaml counts'):
        ds = BagDataset([p, good], CFG)
    assert len(ds) == 3 and {w.bag for w in ds.windows} == {str(good)}


def test_absurd_packet_stamp_skipped_and_counted(tmp_path):
    ev, marks = _session(np.random.default_rng(8), ['a', 'b'])
    p = tmp_path / 'b'
    odd = make_events([T0 + S // 4 + 5 - 65_536 * S], [7], [1])
    with bags.EventBagWriter(p, layout=neutouch(2), frame_id='tactile') as w:
        for t, lab in marks:
            w.write_label(t, lab)
        w.write_events(ev)
        # a stamp 65536 s early (bit 16 of header.stamp.sec flipped) at its bag time
        w.write_packet(odd, 'tactile', t_ns=T0 + S // 4 + 5)
    with pytest.warns(UserWarning, match=r'1 packet\(s\) on /tactile/events skipped '
                                         r'\(stamp_skew\).*\+65536\.000 s off'):
        ds = BagDataset([p], CFG)
    assert len(ds) == 2 and [i.reason for i in ds.report] == ['stamp_skew']
    lo, hi = np.searchsorted(ev['t'], [marks[0][0], marks[0][0] + S // 2])
    np.testing.assert_array_equal(ds.x[0].numpy(), bin_events(ev[lo:hi], ds.binning,
                                                              marks[0][0]))
    with pytest.raises(bags.BagError, match='stamp_skew'):
        BagDataset([p], CFG, on_error='raise')


# --------------------------------------------------------------- byte flips
def _flip(src, dst, rng):
    shutil.copytree(src, dst)
    files = sorted(f for f in dst.rglob('*') if f.is_file())
    sizes = np.array([f.stat().st_size for f in files])
    k = int(rng.integers(0, sizes.sum()))
    i = int(np.searchsorted(np.cumsum(sizes), k, side='right'))
    off = k - int(sizes[:i].sum())
    b = bytearray(files[i].read_bytes())
    b[off] ^= int(rng.integers(1, 256))
    files[i].write_bytes(bytes(b))
    return files[i].name, off


def _view(ds):
    return (ds.x.numpy().tobytes(), ds.y.tolist(), ds.classes,
            [(w.start_ns, w.label, w.end_ns) for w in ds.windows], ds.layout.to_dict(),
            ds.binning.to_dict())


@pytest.mark.parametrize('storage', bags.STORAGES)
def test_random_byte_flips_detected_or_harmless(tmp_path, storage):
    """Each random byte flip in a small real bag is either refused / reported or leaves
    the decoded data identical (never a silently changed window)."""
    src = _good_bag(tmp_path / 'src', storage=storage, labels=('a', 'b', 'c', 'a'))
    with pytest.warns(UserWarning, match='padded'):   # the last window is shorter
        base = BagDataset([src], OPEN)
    ref, ref_report = _view(base), [i.what for i in base.report]
    rng = np.random.default_rng(13)
    counts = {'refused': 0, 'reported': 0, 'harmless': 0}
    for k in range(40):
        dst = tmp_path / f'f{k}'
        where = _flip(src, dst, rng)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter('ignore')
                ds = BagDataset([dst], OPEN)
        except bags.BagError as exc:
            assert '\n' not in str(exc).split(': ', 1)[0]
            counts['refused'] += 1
            continue
        if [i.what for i in ds.report] != ref_report:
            counts['reported'] += 1
            continue
        assert _view(ds) == ref, f'flip at {where} changed the data with an empty report'
        counts['harmless'] += 1
        shutil.rmtree(dst)
    print(f'{storage}: 40 byte flips -> {counts}')
    assert counts['refused'] + counts['reported'] > 0


# ------------------------------------------------------------------ the CLI
def _train(bag_args, out, *extra):
    from lsn_ros.cli import main
    return main(['train', '--bags', *map(str, bag_args), '--model', 'logreg',
                 '--bin-duration', '0.02', '--threshold', '0', '--n-bins', '25',
                 '--epochs', '1', '--no-progress', '--out', str(out), *extra])


def _one_error_line(err, cmd='train'):
    lines = [ln for ln in err.splitlines() if ln.startswith(f'lsn-ros {cmd}: error: ')]
    assert len(lines) == 1 and 'Traceback' not in err, err
    return lines[0]


def test_cli_refuses_folder_without_metadata_and_foreign_sensor(tmp_path, capsys):
    good = _good_bag(tmp_path / 'good')
    lost = tmp_path / 'lost'
    shutil.copytree(good, lost)
    (lost / 'metadata.yaml').unlink()
    ck = tmp_path / 'm.pt'
    assert _train([good, lost], ck) == 2 and not ck.exists()
    line = _one_error_line(capsys.readouterr().err)
    assert f'{lost}: holds good.mcap but no metadata.yaml' in line
    # a 108-taxel sensor read as NeuTouch: refused naming bag, largest taxel, layout, fix
    rng = np.random.default_rng(6)
    ev, marks = _session(rng, ['a', 'b', 'a', 'b'], L=108)
    big = bags.write_event_bag(tmp_path / 'big', ev, labels=marks, packet_ns=5_000_000)
    assert _train([big], ck) == 2 and not ck.exists()
    line = _one_error_line(capsys.readouterr().err)
    assert str(big) in line and 'largest taxel seen 107' in line and '78 locations' in line \
        and '--layout' in line
    # opted in: trained on the rest, the skipped packets counted in the warning/report
    with pytest.warns(UserWarning, match=r'packet\(s\) on /tactile/events skipped '
                                         r'\(taxel_out_of_range; largest taxel 107\)'):
        assert _train([big], ck, '--skip-out-of-range') == 0
    assert ck.exists()


def test_cli_label_topic_and_max_window(tmp_path, capsys):
    ev, marks = _session(np.random.default_rng(7), ['a', 'b', 'a', 'b'])
    p = bags.write_event_bag(tmp_path / 'ns', ev, labels=marks, layout=neutouch(2),
                             topic='/left/tactile/events', label_topic='/left/tactile/label')
    ck = tmp_path / 'm.pt'
    assert _train([p], ck, '--topic', '/left/tactile/events') == 2
    assert '--label-topic' in _one_error_line(capsys.readouterr().err)
    assert _train([p], ck, '--topic', '/left/tactile/events',
                  '--label-topic', '/left/tactile/label') == 0 and ck.exists()
    from lsn_ros.cli import main
    assert main(['eval', '--ckpt', str(ck), '--bags', str(p), '--topic', '/left/tactile/events',
                 '--label-topic', '/left/tactile/label', '--no-timesteps']) == 0
    assert 'accuracy' in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(['crossval', '--help'])
    assert '--label-topic' in capsys.readouterr().out
    # --max-window-s reaches the dataset (n_bins unset: the windows are 1 s, the last 0.5 s)
    with pytest.warns(UserWarning, match='longer than max_window_s = 0.75 s'):
        rc = main(['train', '--bags', str(p), '--topic', '/left/tactile/events',
                   '--label-topic', '/left/tactile/label', '--model', 'logreg',
                   '--bin-duration', '0.02', '--threshold', '0', '--max-window-s', '0.75',
                   '--epochs', '1', '--no-progress', '--out', str(tmp_path / 'w.pt')])
    assert rc == 0
