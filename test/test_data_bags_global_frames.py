"""``lsn_ros.data.bags``: packets in a driver's own TF frame carrying global taxel indices
(``global_frames``), offline: real rosbag2 bags (sqlite3 and mcap) whose packets are in frame
``tactile_sensor_link``, the ``--global-frames`` option of the bag-reading commands, the layout
YAML key, and the refusal that names the option."""
from __future__ import annotations

import json

import numpy as np
import pytest

from lsn_ros.checkpoint import read_raw
from lsn_ros.cli import main
from lsn_ros.data import bags, synth
from lsn_ros.data.layout import (layout_from_yaml_dict, layout_to_yaml, LayoutError,
                                 load_layout_file, neutouch, with_global_frames)

DRIVER = 'tactile_sensor_link'
SMALL = dict(seed=0, per_class=3, n_classes=2, order_pairs=0)
FAST = ['--task', 'objects', '--model', 'logreg', '--bin-duration', '0.2', '--n-bins', '20',
        '--epochs', '1', '--seed', '0', '--no-progress']


@pytest.fixture(scope='module', params=bags.STORAGES)
def driver_bags(request, tmp_path_factory):
    """``(driver, fingers)``: the same synthetic grasps written as a driver in its TF
    frame publishes them (one stream, global taxels) and per finger (finger0/1)."""
    root = tmp_path_factory.mktemp(f'driver_{request.param}')
    drv = synth.make('objects', root, storage=request.param, name='driver', frame_id=DRIVER,
                     **SMALL)
    per = synth.make('objects', root, storage=request.param, name='fingers', **SMALL)
    return drv, per


def test_the_driver_bag_has_one_stream_of_global_taxels_in_its_frame(driver_bags):
    drv, _ = driver_bags
    packets = list(bags.iter_event_packets(drv))          # no layout: taxels as on the wire
    assert {p.frame_id for p in packets} == {DRIVER}
    top = max(int(p.events['taxel'].max()) for p in packets if len(p.events))
    assert 39 <= top <= 77, 'both fingers in one packet stream'


def test_read_with_global_frames_equals_the_per_finger_bag(driver_bags):
    drv, per = driver_bags
    want = bags.read_events(per, layout=neutouch(2))
    got = bags.read_events(drv, layout=with_global_frames(neutouch(2), [DRIVER]))
    assert len(got) == len(want) > 1000
    order = np.lexsort((got['taxel'], got['t']))
    ref = np.lexsort((want['taxel'], want['t']))
    np.testing.assert_array_equal(got[order], want[ref])


def test_without_global_frames_every_packet_is_refused_naming_the_option(driver_bags):
    drv, _ = driver_bags
    with pytest.raises(bags.BagError, match=r'unknown_frame.*--global-frames '
                       rf'{DRIVER} \(node parameter global_frames'):
        bags.read_events(drv, layout=neutouch(2))
    report: list = []
    ev = bags.read_events(drv, layout=neutouch(2), on_error='skip', report=report)
    n = sum(1 for _ in bags.iter_event_packets(drv))
    assert len(ev) == 0 and [(i.reason, i.count) for i in report] == [('unknown_frame', n)]


def test_train_refuses_without_the_option_and_records_it_with(driver_bags, tmp_path,
                                                              capsys):
    drv, _ = driver_bags
    ck = tmp_path / 'm.pt'
    assert main(['train', '--bags', str(drv), *FAST, '--out', str(ck)]) == 2
    err = capsys.readouterr().err
    assert 'unknown_frame' in err and f'--global-frames {DRIVER}' in err, err
    assert not ck.exists()
    assert main(['train', '--bags', str(drv), *FAST, '--out', str(ck),
                 '--global-frames', DRIVER]) == 0
    raw = read_raw(ck)
    assert raw['layout']['global_frames'] == [DRIVER]
    # serving agrees with training: eval reads the bag with the checkpoint's frames
    out = tmp_path / 'eval.json'
    assert main(['eval', '--ckpt', str(ck), '--bags', str(drv), '--no-timesteps',
                 '--json', str(out)]) == 0
    assert json.loads(out.read_text())['n_samples'] == 6
    # and the option overrides them: naming only 'tactile' refuses the bag again
    assert main(['eval', '--ckpt', str(ck), '--bags', str(drv), '--no-timesteps',
                 '--global-frames', 'tactile']) == 2
    assert f'--global-frames {DRIVER}' in capsys.readouterr().err


def test_crossval_takes_the_option(driver_bags, tmp_path, capsys):
    drv, _ = driver_bags
    args = ['crossval', '--bags', str(drv), '--task', 'objects', '--model', 'logreg',
            '--bin-duration', '0.2', '--n-bins', '20', '--epochs', '1', '--splits', '2',
            '--json', str(tmp_path / 'cv.json')]
    assert main(args) == 2
    assert f'--global-frames {DRIVER}' in capsys.readouterr().err
    assert main(args + ['--global-frames', DRIVER]) == 0


@pytest.mark.parametrize('cmd', ['train', 'crossval', 'eval', 'energy'])
def test_every_bag_reading_command_has_the_option(cmd, capsys):
    with pytest.raises(SystemExit):
        main([cmd, '--help'])
    assert '--global-frames NAME [NAME ...]' in capsys.readouterr().out


def test_layout_yaml_names_global_frames(driver_bags, tmp_path):
    drv, per = driver_bags
    doc = {'name': 'driver-2f', 'taxels': 78, 'fingers': 2,
           'coordinates': neutouch(2).coords.tolist(), 'global_frames': [DRIVER]}
    f = tmp_path / 'driver.yaml'
    f.write_text(layout_to_yaml(layout_from_yaml_dict(doc, str(f))))
    lay = load_layout_file(f)
    assert lay.global_frames == (DRIVER,) and lay.frame_ids == ('finger0', 'finger1')
    assert len(bags.read_events(drv, layout=lay)) == len(bags.read_events(per,
                                                                          layout=lay))
    assert 'global_frames' not in layout_to_yaml(neutouch(2))   # the default is implicit
    with pytest.raises(LayoutError, match="frame id 'finger1' is both a finger"):
        layout_from_yaml_dict({**doc, 'global_frames': ['finger1']}, 'x.yaml')
    with pytest.raises(LayoutError, match='global_frames must be a non-empty list'):
        layout_from_yaml_dict({**doc, 'global_frames': DRIVER}, 'x.yaml')


def test_a_layout_naming_the_driver_frame_lets_tactile_name_a_finger():
    doc = {'taxels': 78, 'fingers': 2, 'frame_ids': ['tactile', 'other'],
           'global_frames': [DRIVER]}
    assert layout_from_yaml_dict(doc, 'x.yaml').frame_ids == ('tactile', 'other')
    with pytest.raises(LayoutError, match="'tactile' is reserved"):
        layout_from_yaml_dict({k: v for k, v in doc.items() if k != 'global_frames'},
                              'x.yaml')


def test_the_layout_json_round_trips_global_frames():
    lay = with_global_frames(neutouch(2), [DRIVER, 'tactile'])
    back = type(lay).from_json(lay.to_json())
    assert back == lay and back.global_frames == (DRIVER, 'tactile')
    assert 'global_frames' not in neutouch(2).to_dict()   # old checkpoints / bags as before
    assert back != neutouch(2)


def test_synth_cli_writes_the_driver_frame(tmp_path, capsys):
    assert main(['synth', '--task', 'objects', '--out', str(tmp_path), '--per-class', '1',
                 '--classes', '2', '--order-pairs', '0', '--frame-id', DRIVER]) == 0
    bag = tmp_path / 'objects'
    assert {p.frame_id for p in bags.iter_event_packets(bag)} == {DRIVER}
    assert main(['synth', '--task', 'objects', '--out', str(tmp_path), '--name', 'bad',
                 '--per-class', '1', '--frame-id', 'finger0']) == 1
    assert "a finger's frame" in capsys.readouterr().err
