"""``lsn_ros.data.seal``: ``lsn-ros bag verify|reseal`` on real bags edited with rosbags: a bag
its owner trimmed or relabelled is refused (the refusal names ``lsn-ros bag reseal``),
``verify`` lists the problems, ``reseal`` stores the new digest and says what changed, and the
bag then verifies and trains."""
from __future__ import annotations

from pathlib import Path

import pytest

from lsn_ros.cli import main
from lsn_ros.data import bags, synth
from lsn_ros.data.binning import BinningConfig
from lsn_ros.data.dataset import BagDataset

SMALL = dict(seed=0, per_class=2, n_classes=2, order_pairs=0)
CFG = BinningConfig(0.2, threshold=1, n_bins=20)


def _edit(src: Path, dst: Path, storage: str, keep=lambda topic, t, raw: True,
          relabel=None) -> Path:
    """Copy bag ``src`` to ``dst`` with rosbags, as a user editing it would: messages
    for which ``keep`` is false left out, label ``relabel = (old, new)`` renamed, the
    custom_data (old digest included) copied as they are."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer
    ts = bags._typestore()
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Reader(src) as r, Writer(dst, version=9, storage_plugin=plugin) as w:
        for k, v in bags.read_custom_data(src).items():
            w.set_custom_data(k, v)
        conns = {c.id: w.add_connection(c.topic, c.msgtype, typestore=ts)
                 for c in r.connections}
        for c, t, raw in r.messages():
            if not keep(c.topic, t, raw):
                continue
            if relabel and c.msgtype == bags.STRING:
                msg = ts.deserialize_cdr(raw, bags.STRING)
                if msg.data == relabel[0]:
                    raw = ts.serialize_cdr(type(msg)(data=relabel[1]), bags.STRING)
            w.write(conns[c.id], t, raw)
    return dst


@pytest.fixture(params=bags.STORAGES)
def bag(request, tmp_path):
    return request.param, synth.make('objects', tmp_path, storage=request.param,
                                     name='orig', **SMALL)


def test_an_intact_bag_verifies(bag, capsys):
    _, p = bag
    assert main(['bag', 'verify', str(p)]) == 0
    assert capsys.readouterr().out.strip() == f'{p}: ok'


def test_a_dropped_label_is_refused_verified_resealed_and_trains(bag, tmp_path, capsys):
    storage, src = bag
    labels = bags.read_labels(src)
    first = labels[0]
    edited = _edit(src, tmp_path / 'edited', storage,
                   keep=lambda topic, t, raw: not (topic == bags.LABEL_TOPIC and
                                                   t == first.start_ns))
    with pytest.raises(bags.BagError, match=r'content digest mismatch on /tactile/label '
                       r'\(7 messages, 8 written\).*lsn-ros bag reseal'):
        bags.read_labels(edited)
    with pytest.raises(bags.BagError, match='no usable windows.*lsn-ros bag reseal'):
        BagDataset([edited], CFG)
    capsys.readouterr()
    assert main(['bag', 'verify', str(edited)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err[0] == (f'lsn-ros bag verify: error: {edited}: /tactile/label: 7 messages, '
                      'the digest says 8 were written')
    assert f'lsn-ros bag reseal {edited}' in err[-1]
    assert main(['bag', 'reseal', str(edited)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert f'{edited}: /tactile/label: 8 -> 7 messages' in out
    assert f'{edited}: /tactile/label: label {first.label!r} 2 -> 1 messages' in out
    assert not any('/tactile/events' in line for line in out), out   # events untouched
    assert out[-1] == f'{edited}: resealed (new content digest stored)'
    assert main(['bag', 'verify', str(edited)]) == 0
    ds = BagDataset([edited], CFG)
    assert len(ds) == len(labels) - 1 == 3
    assert [w.start_ns for w in ds.windows] == [w.start_ns for w in labels[1:]]


def test_relabel_and_trim_are_reported(tmp_path, capsys):
    src = synth.make('objects', tmp_path, storage='sqlite3', name='orig', **SMALL)
    labels = bags.read_labels(src)
    cut = labels[-1].start_ns          # drop the last grasp: its label, events, marker
    a, b = sorted({w.label for w in labels})
    edited = _edit(src, tmp_path / 'edited', 'sqlite3', keep=lambda topic, t, raw: t < cut,
                   relabel=(a, b))
    assert main(['bag', 'reseal', str(edited)]) == 0
    out = [line.split(': ', 1)[1] for line in capsys.readouterr().out.splitlines()]
    assert '/tactile/label: 8 -> 6 messages' in out
    assert f'/tactile/label: label {a!r} 2 -> 0 messages' in out
    assert f'/tactile/label: label {b!r} 2 -> 3 messages' in out
    assert '/tactile/label: label end markers 4 -> 3 messages' in out
    assert any(line.startswith('/tactile/events: time range [') for line in out), out
    ds = BagDataset([edited], CFG)
    assert ds.classes == [b] and len(ds) == 3


def test_reseal_refuses_a_bag_whose_storage_disagrees_with_its_metadata(bag, tmp_path,
                                                                        capsys):
    """Lost messages with a stale metadata.yaml are damage, not an edit: not resealed."""
    import shutil

    import yaml
    storage, src = bag
    p = tmp_path / 'stale'
    shutil.copytree(src, p)
    edited = _edit(src, tmp_path / 'fewer', storage,
                   keep=lambda topic, t, raw: topic != bags.LABEL_TOPIC)
    meta = yaml.safe_load((p / 'metadata.yaml').read_text())
    for f in (p / n for n in meta['rosbag2_bagfile_information']['relative_file_paths']):
        f.unlink()
    for f in edited.iterdir():
        if f.name != 'metadata.yaml':
            shutil.copy(f, p / f.name.replace('fewer', 'stale'))
    meta['rosbag2_bagfile_information']['relative_file_paths'] = sorted(
        f.name for f in p.iterdir() if f.name != 'metadata.yaml')
    (p / 'metadata.yaml').write_text(yaml.safe_dump(meta, sort_keys=False))
    before = (p / 'metadata.yaml').read_text()
    assert main(['bag', 'reseal', str(p)]) == 2
    err = capsys.readouterr().err
    assert 'not resealed' in err and 'metadata.yaml counts 8' in err, err
    assert (p / 'metadata.yaml').read_text() == before


def test_a_bag_recorded_elsewhere_is_sealed_on_request(tmp_path, capsys):
    src = synth.make('objects', tmp_path, storage='mcap', name='orig', **SMALL)
    plain = tmp_path / 'plain'
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer
    with Reader(src) as r, Writer(plain, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {c.id: w.add_connection(c.topic, c.msgtype, typestore=bags._typestore())
                 for c in r.connections}
        for c, t, raw in r.messages():
            w.write(conns[c.id], t, raw)
    assert main(['bag', 'verify', str(plain)]) == 0
    assert 'no content digest' in capsys.readouterr().out
    assert main(['bag', 'reseal', str(plain)]) == 0
    assert 'had no content digest; sealed 2 topic(s)' in capsys.readouterr().out
    assert bags.read_digest(plain) is not None
    assert main(['bag', 'verify', str(plain)]) == 0
    assert capsys.readouterr().out.strip() == f'{plain}: ok'
