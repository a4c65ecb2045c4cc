"""``lsn_ros.data.layout``: sensor layouts beyond NeuTouch: built-in names and YAML layout
files, validated with one line naming the file; layouts without coordinates; the layout carried
from the bags into the checkpoint and compared by ``--layout`` / the nodes' ``layout``."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from lsn_ros.data.layout import (check_same_layout, layout_from_yaml_dict,
                                 layout_mismatch, layout_names, layout_to_yaml,
                                 LayoutError, load_layout_file, neutouch, require_coords,
                                 resolve_layout, SensorLayout)
from helpers.nodegraph import spinning  # noqa: I100 - test helper

L108, F108 = 108, 2


def skin_coords(fingers: int = F108, per: int = L108 // F108) -> np.ndarray:
    """A 9 x 6 taxel grid per pad, 2 mm pitch, centred; pad f shifted by 30 mm along x."""
    yy, xx = np.mgrid[0:9, 0:6]
    pad = np.stack([xx.ravel() * 2.0 - 5.0, yy.ravel() * 2.0 - 8.0], axis=1)[:per]
    return np.concatenate([pad + [30.0 * f, 0.0] for f in range(fingers)])


def write_yaml(path: Path, doc: dict) -> Path:
    import yaml
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def skin_doc(**over) -> dict:
    doc = {'name': 'skin-108', 'taxels': L108, 'fingers': F108, 'units': 'mm',
           'coordinates': skin_coords().tolist(), 'frame_ids': ['left_pad', 'right_pad']}
    doc.update(over)
    return {k: v for k, v in doc.items() if v is not None}


# ------------------------------------------------------------------ names and files
@pytest.mark.parametrize('name,L,fingers', [('neutouch', 39, 1), ('neutouch2', 78, 2),
                                            ('neutouch-1f', 39, 1), ('neutouch-2f', 78, 2),
                                            ('grid-4x5', 20, 1)])
def test_builtin_names_resolve_to_the_layouts_checkpoints_store(name, L, fingers):
    lay = resolve_layout(name)
    assert (lay.n_locations, lay.fingers) == (L, fingers)
    if name.startswith('neutouch'):
        assert lay == neutouch(fingers)   # same name and coordinates as the shipped models
    assert 'neutouch' in layout_names() and 'neutouch2' in layout_names()


def test_a_yaml_layout_loads_with_its_coordinates_frames_and_pads(tmp_path):
    lay = load_layout_file(write_yaml(tmp_path / 'skin.yaml', skin_doc()))
    assert lay.n_locations == 108 and lay.fingers == 2 and lay.taxels_per_finger == 54
    np.testing.assert_array_equal(lay.coords, skin_coords())
    assert lay.frame_ids == ('left_pad', 'right_pad') and lay.finger_of_frame('right_pad') == 1
    # the YAML writer and the checkpoint dict both load back equal
    (tmp_path / 'again.yaml').write_text(layout_to_yaml(lay))
    assert load_layout_file(tmp_path / 'again.yaml') == lay
    assert SensorLayout.from_dict(lay.to_dict()) == lay
    assert resolve_layout(str(tmp_path / 'skin.yaml')) == lay


def test_a_layout_without_coordinates_has_a_count_and_round_trips(tmp_path):
    lay = load_layout_file(write_yaml(tmp_path / 'bare.yaml',
                                      {'taxels': 108, 'fingers': 2}))
    assert lay.coords is None and not lay.has_coords and lay.n_locations == 108
    assert lay.name == 'bare' and lay.frame_ids == ('finger0', 'finger1')
    d = lay.to_dict()
    assert 'coords' not in d and d['n_locations'] == 108
    assert SensorLayout.from_dict(d) == lay
    with pytest.raises(LayoutError, match="'hybrid_lif_gnn' builds its spatial graph.*"
                                          "add 'coordinates:'"):
        require_coords(lay, 'hybrid_lif_gnn')
    require_coords(neutouch(2), 'hybrid_lif_gnn')   # coordinates: fine


BAD_DOCS = [
    ({'taxel': 108}, "unknown key 'taxel'"),
    ({'fingers': 2}, 'taxels .* is required'),
    (skin_doc(taxels=107), 'coordinates has 108 rows; the layout has 107 taxels'),
    (skin_doc(taxels=108, fingers=5, frame_ids=None), r'taxels \(108\) is not a multiple '
                                                      r'of fingers \(5\)'),
    (skin_doc(fingers=0), 'fingers must be a whole number >= 1'),
    (skin_doc(taxels='108'), 'taxels must be a whole number'),
    (skin_doc(taxels=True), 'taxels must be a whole number'),
    (skin_doc(coordinates=[[0.0, 0.0]] * 107 + [[1.0]]), r'coordinates\[107\] must be '
                                                         r'\[x, y\]'),
    (skin_doc(coordinates=[[0.0, float('nan')]] + skin_coords()[1:].tolist()),
     r'coordinates\[0\] is not finite'),
    (skin_doc(coordinates=[[0.0, 0.0]] * 108), 'taxels 0 and 1 .finger 0. share the '
                                               'position'),
    (skin_doc(frame_ids=['left']), '1 frame_ids for 2 finger'),
    (skin_doc(frame_ids=['a', 'a']), 'repeat a name'),
    (skin_doc(frame_ids=['tactile', 'b']), "'tactile' is reserved"),
    (skin_doc(taxels_per_finger=50), r'taxels \(108\) is not fingers \(2\) x '
                                     r'taxels_per_finger \(50\)'),
    ([1, 2, 3], 'a layout is a mapping'),
]


@pytest.mark.parametrize('doc,why', BAD_DOCS, ids=[w[:24] for _, w in BAD_DOCS])
def test_every_bad_layout_file_is_refused_with_one_line_naming_it(tmp_path, doc, why):
    path = write_yaml(tmp_path / 'bad.yaml', doc)
    with pytest.raises(LayoutError, match=why) as ei:
        resolve_layout(str(path))
    msg = str(ei.value)
    assert msg.startswith(f'{path}: ') and '\n' not in msg


def test_unreadable_and_unknown_layouts_are_one_line(tmp_path):
    (tmp_path / 'broken.yaml').write_text('taxels: [1, 2\nfingers: 2\n')
    with pytest.raises(LayoutError, match=r'broken.yaml: not valid YAML at line \d'):
        resolve_layout(str(tmp_path / 'broken.yaml'))
    with pytest.raises(LayoutError, match=r'layout file .*missing.yaml not found'):
        resolve_layout(str(tmp_path / 'missing.yaml'))
    with pytest.raises(LayoutError, match="unknown layout 'neutuch': give a built-in "
                                          'name .*neutouch, neutouch2'):
        resolve_layout('neutuch')
    assert resolve_layout('') is None and resolve_layout(None) is None


def test_checkpoint_dicts_that_are_not_layouts_are_layout_errors():
    for bad in ('neutouch', {'name': 'x', 'coords': 'abc'}, {'name': 'x'},
                {'name': 'x', 'n_locations': 10, 'fingers': 3}):
        with pytest.raises(LayoutError):
            SensorLayout.from_dict(bad)


# ------------------------------------------------------------------ comparing
def test_layouts_differ_by_count_fingers_or_coordinates_not_by_name_or_frames(tmp_path):
    skin = layout_from_yaml_dict(skin_doc(), 'skin.yaml')
    assert layout_mismatch(neutouch(2), skin) == '108 taxels instead of 78'
    assert layout_mismatch(neutouch(1), neutouch(2)) == '78 taxels instead of 39'
    renamed = layout_from_yaml_dict(skin_doc(name='other', frame_ids=['a', 'b']), 'o.yaml')
    assert layout_mismatch(skin, renamed) is None
    moved = skin_coords()
    moved[5] += 0.5
    assert 'taxel 5' in layout_mismatch(skin, layout_from_yaml_dict(
        skin_doc(coordinates=moved.tolist()), 'm.yaml'))
    one_pad = layout_from_yaml_dict(skin_doc(fingers=1, frame_ids=None), 'p.yaml')
    assert layout_mismatch(skin, one_pad) == '1 finger(s) instead of 2'
    bare = SensorLayout('bare', None, fingers=2, taxels_per_finger=54)
    assert layout_mismatch(skin, bare) is None   # same sensor, coordinates not given
    with pytest.raises(LayoutError) as ei:
        check_same_layout(neutouch(2).to_dict(), skin, have_what="checkpoint m.pt's layout",
                          want_what='--layout skin.yaml', advice='drop --layout')
    msg = str(ei.value)
    assert msg == ("--layout skin.yaml 'skin-108' (108 taxels, 2 fingers x 54, coordinates) "
                   "differs from checkpoint m.pt's layout 'neutouch-2f' (78 taxels, 2 "
                   'fingers x 39, coordinates): 108 taxels instead of 78; drop --layout')


def test_a_bag_is_read_only_with_its_own_layout_and_frames_and_served_with_the_trained():
    from lsn_ros.data.layout import check_bag_layout, LayoutMismatch, served_layout
    skin = layout_from_yaml_dict(skin_doc(), 'skin.yaml')
    rewired = layout_from_yaml_dict(skin_doc(frame_ids=['a', 'b']), 'rewired.yaml')
    check_bag_layout('bag0', skin, skin, layout_what='--layout')   # the same: fine
    check_bag_layout('bag0', None, skin, layout_what='--layout')   # nothing stored
    with pytest.raises(LayoutMismatch, match=r"bag bag0 names its fingers' packets "
                                             r"\['left_pad', 'right_pad'\], --layout "
                                             r"'skin-108' names them \['a', 'b'\]"):
        check_bag_layout('bag0', skin, rewired, layout_what='--layout')
    with pytest.raises(LayoutMismatch, match='the layout stored in bag bag0.*108 taxels '
                                             'instead of 78.*do this'):
        check_bag_layout('bag0', neutouch(2), skin, layout_what='--layout',
                         advice='do this')
    # serving: the trained coordinates, the given wiring
    bare = SensorLayout('bare', None, fingers=2, taxels_per_finger=54, frame_ids=('a', 'b'))
    served = served_layout(skin, bare)
    assert served.frame_ids == ('a', 'b') and np.array_equal(served.coords, skin.coords)
    assert served_layout(skin, None) is skin and served_layout(None, bare) is bare


# ------------------------------------------------------------------ graphs
def test_graph_models_build_their_mst_per_pad_from_the_layout(tmp_path):
    from lsn_ros.snn.graphs import GraphError, spatial_graph
    skin = layout_from_yaml_dict(skin_doc(), 'skin.yaml')
    ei = spatial_graph(skin.coords, skin.taxels_per_finger)
    assert ei.shape == (2, 2 * (108 - 2))               # one tree per pad, both directions
    assert bool(((ei[0] < 54) == (ei[1] < 54)).all())   # no edge between the pads
    # a 2 mm grid: every tree edge joins grid neighbours (2 mm apart)
    d = np.linalg.norm(skin.coords[ei[0]] - skin.coords[ei[1]], axis=1)
    np.testing.assert_allclose(d, 2.0)
    with pytest.raises(GraphError, match='no taxel coordinates'):
        spatial_graph(None, 54)


# ------------------------------------------------------------------ convert
def test_convert_takes_a_layout_and_checks_the_arrays_against_it(tmp_path, capsys):
    from lsn_ros import cli
    from lsn_ros.data import bags
    src = tmp_path / 'release'
    src.mkdir()
    rng = np.random.default_rng(0)
    for i in range(2):
        np.save(src / f'sample_{i}_label_{i}.npy',
                (rng.random((108, 2, 10)) < 0.2).astype(np.uint8))
    yaml_path = write_yaml(tmp_path / 'skin.yaml', skin_doc())
    # the default layout (NeuTouch, 39 taxels) does not fit 108-taxel arrays: one line
    rc = cli.main(['convert', 'tactilesgnet', str(src), str(tmp_path / 'b0')])
    err = capsys.readouterr().err
    assert rc != 0 and 'expected (39, 2, T)' in err and '--layout' in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / 'b0' / 'all').exists(), 'a failed convert left a partial bag'
    rc = cli.main(['convert', 'tactilesgnet', str(src), str(tmp_path / 'b1'),
                   '--layout', str(yaml_path)])
    assert rc == 0, capsys.readouterr().err
    bag = tmp_path / 'b1' / 'all'
    assert bags.read_layout(bag) == load_layout_file(yaml_path)
    ev = bags.read_events(bag, layout=bags.read_layout(bag))
    assert int(ev['taxel'].max()) >= 54 and int(ev['taxel'].max()) < 108
    # a bad layout file: one line naming it, nothing written
    bad = write_yaml(tmp_path / 'bad.yaml', {'taxels': 108, 'fingers': 5})
    rc = cli.main(['convert', 'tactilesgnet', str(src), str(tmp_path / 'b2'),
                   '--layout', str(bad)])
    err = capsys.readouterr().err
    assert rc != 0 and f'{bad}: taxels (108) is not a multiple of fingers (5)' in err
    assert not (tmp_path / 'b2').exists()


def test_convert_aces_refuses_a_layout_that_is_not_2x39(tmp_path):
    from lsn_ros.data.convert import convert_aces, ConvertError
    (tmp_path / 'tact').mkdir()
    (tmp_path / 'tact' / 'a_01.tact').write_text('1 1 0.5\n')
    with pytest.raises(ConvertError, match="NeuTouch's 2 x 39 taxels; layout 'skin-108'"):
        convert_aces(tmp_path / 'tact', tmp_path, tmp_path / 'out',
                     layout=layout_from_yaml_dict(skin_doc(), 'skin.yaml'))


# ------------------------------------------------------------------ node parameter
@pytest.mark.ros
def test_node_layout_parameter_refuses_a_layout_other_than_the_checkpoints(domain_id,
                                                                           tmp_path):
    """``layout`` (read-only, '' = the checkpoint's): a built-in name or a YAML file; one
    that differs from the checkpoint's, or is invalid, exits 2 with one line (all cases
    start in parallel); the checkpoint's own layout starts and exits cleanly."""
    import subprocess

    from lsn_ros import rosenv
    from lsn_ros.nodes.probe import node_command
    skin = write_yaml(tmp_path / 'skin.yaml', skin_doc())
    bad = write_yaml(tmp_path / 'bad.yaml', skin_doc(frame_ids=['only_one']))
    cases = {   # node, layout, what the one line says (None: starts, exit 0)
        'one_finger': ('classifier', 'neutouch', '39 taxels instead of 78'),
        'skin_108': ('slip_detector', str(skin), '108 taxels instead of 78'),
        'bad_file': ('classifier', str(bad), f'{bad}: 1 frame_ids for 2 finger(s)'),
        'unknown': ('slip_detector', 'neutuch', "unknown layout 'neutuch'"),
        'same': ('classifier', 'neutouch2', None),
    }
    env = rosenv.loopback_env(domain_id)
    procs = {c: subprocess.Popen(node_command(node, '-p', f'layout:={lay}',
                                              '-p', 'exit_after_s:=0.5'),
                                 env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                 text=True) for c, (node, lay, _) in cases.items()}
    for case, p in procs.items():
        node, _, what = cases[case]
        out, err = p.communicate(timeout=120)
        assert 'Traceback' not in out + err, (case, err)
        if what is None:
            assert p.returncode == 0, (case, err[-2000:])
            continue
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert p.returncode == 2 and len(lines) == 1, (case, p.returncode, err)
        assert lines[0].startswith(f'{node}: cannot start: ') and what in lines[0], \
            (case, lines[0])


# ------------------------------------------------------------------ end to end: 108 taxels
T_E2E, BIN_E2E = 50, 0.04       # 2 s windows of 40 ms bins


@pytest.fixture(scope='module')
def skin_bags(tmp_path_factory):
    """A synthetic 108-taxel, 2-pad sensor: its YAML layout, a bag that stores the layout
    (per-pad packets, frames left_pad / right_pad) and a bag that does not (global
    locations on frame 'tactile', as a foreign recorder would write it)."""
    from lsn_ros.data import bags, synth
    root = tmp_path_factory.mktemp('skin108')
    yaml_path = write_yaml(root / 'skin.yaml', skin_doc())
    bare_yaml = write_yaml(root / 'skin_bare.yaml', skin_doc(coordinates=None,
                                                             name='skin-bare'))
    skin = load_layout_file(yaml_path)
    spec = synth.ObjectsSpec(n_classes=3, n_order_pairs=0, per_class=4,
                             bin_duration_s=BIN_E2E, n_bins=T_E2E)
    grasps = synth.generate_objects(spec, seed=1, layout=skin)
    window_ns = T_E2E * spec.bin_ns
    stored = synth.write_bag(root / 'stored', grasps, window_ns=window_ns, layout=skin)
    bare = root / 'bare'
    with bags.EventBagWriter(bare, layout=None) as w:   # no layout in the metadata
        t = synth.T_BASE_NS
        for g in grasps:
            w.write_label(t, g.label)
            w.write_label(t + window_ns, '')
            ev = g.events.copy()
            ev['t'] += t
            w.write_events(ev)
            t += window_ns + synth.S // 2
    assert bags.read_layout(bare) is None and bags.read_layout(stored) == skin
    top = max(int(bags.read_events(stored, layout=skin)['taxel'].max()),
              int(bags.read_events(bare, layout=skin)['taxel'].max()))
    assert 100 <= top < 108, 'the synthetic grasps reach the last taxels'
    return {'root': root, 'yaml': yaml_path, 'bare_yaml': bare_yaml, 'skin': skin,
            'stored': stored, 'bare': bare, 'n': len(grasps)}


@pytest.fixture(scope='module')
def skin_gnn(skin_bags):
    """A tiny Hybrid_LIF_GNN trained (1 epoch) by ``lsn-ros train --layout skin.yaml`` on
    the bag that stores no layout."""
    from lsn_ros import cli
    out = skin_bags['root'] / 'gnn.pt'
    rc = cli.main([str(a) for a in _train_argv(skin_bags, 'hybrid_lif_gnn', 'bare',
                                               skin_bags['yaml'], out, '--model-arg',
                                               'conv_channels=4', '--model-arg',
                                               'hidden=[16,8]')])
    assert rc == 0
    return out


def _train_argv(skin_bags, model, bag, layout, out, *extra):
    argv = ['train', '--bags', skin_bags[bag], '--model', model, '--out', out,
            '--epochs', 1, '--batch-size', 4, '--bin-duration', BIN_E2E, '--n-bins', T_E2E,
            '--threshold', 0, '--no-progress', '--threads', 1, *extra]
    return argv + (['--layout', layout] if layout is not None else [])


def _cli(argv, capsys):
    from lsn_ros import cli
    rc = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def _train(skin_bags, capsys, model, bag, layout, out, *extra):
    return _cli(_train_argv(skin_bags, model, bag, layout, out, *extra), capsys)


def test_108_taxels_train_and_eval_a_graph_model_with_a_layout_file(skin_bags, skin_gnn,
                                                                    capsys, tmp_path):
    from lsn_ros.checkpoint import load_checkpoint, read_raw
    from lsn_ros.data.dataset import BagDataset
    from lsn_ros.datasets import binning_for
    from lsn_ros.snn.graphs import spatial_graph
    skin = skin_bags['skin']
    # the bare bag read with the layout: every packet decodes, nothing is skipped
    ds = BagDataset([skin_bags['bare']], binning_for('objects', bin_duration_s=BIN_E2E,
                                                     n_bins=T_E2E, threshold=0),
                    layout=skin)
    assert ds.report == [] and len(ds) == skin_bags['n'] and ds.x.shape[1] == 108
    # without --layout the bag without a stored layout is read as NeuTouch (2 x 39 by its
    # largest taxel) and refused in one line that names the way out
    rc, out, err = _train(skin_bags, capsys, 'hybrid_srm_fc', 'bare', None,
                          tmp_path / 'no.pt')
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert str(skin_bags['bare']) in err and '--layout' in err
    assert not (tmp_path / 'no.pt').exists()
    # graph model from the bag without a stored layout: --layout gave the sensor
    gnn = skin_gnn
    raw = read_raw(gnn)
    assert SensorLayout.from_dict(raw['layout']) == skin
    kw = raw['model']['kwargs']
    assert kw['n_locations'] == 108 and kw['taxels_per_finger'] == 54
    np.testing.assert_allclose(kw['coords'], skin.coords)
    ck = load_checkpoint(gnn)   # the model's graph is the MST per pad of these coordinates
    assert ck.model.s_conv.n_nodes == 108
    assert torch.equal(ck.model.s_conv.edge_index, spatial_graph(skin.coords, 54))
    ck.model.check_input(torch.zeros(1, 108, 2, T_E2E))
    # a --layout other than the bag's stored one: refused, the bag named
    rc, out, err = _train(skin_bags, capsys, 'hybrid_srm_fc', 'stored', 'neutouch2',
                          tmp_path / 'no.pt')
    assert rc != 0 and len(err.strip().splitlines()) == 1
    assert f"the layout stored in bag {skin_bags['stored']}" in err and '78 taxels' in err
    # eval: the checkpoint's layout reads the bare bag; a differing --layout is refused
    for bag in ('bare', 'stored'):
        _eval_all(skin_bags, capsys, gnn, bag, tmp_path)
    rc, out, err = _cli(['eval', '--ckpt', gnn, '--bags', skin_bags['bare'],
                         '--layout', skin_bags['yaml'], '--no-timesteps', '--no-stream'],
                        capsys)
    assert rc == 0, err
    rc, out, err = _cli(['eval', '--ckpt', gnn, '--bags', skin_bags['bare'],
                         '--layout', 'neutouch2', '--no-timesteps', '--no-stream'], capsys)
    lines = err.strip().splitlines()
    assert rc == 3 and len(lines) == 1 and 'Traceback' not in err, err
    assert lines[0].startswith('lsn-ros eval: refused: --layout') and \
        f"differs from checkpoint {gnn}'s layout 'skin-108' (108 taxels" in lines[0]


def _eval_all(skin_bags, capsys, ckpt, bag, tmp_path):
    """``lsn-ros eval`` of ``ckpt`` on ``bag``: exit 0 and every window evaluated."""
    import json
    rc, out, err = _cli(['eval', '--ckpt', ckpt, '--bags', skin_bags[bag], '--json',
                         tmp_path / 'ev.json', '--no-timesteps', '--no-stream'], capsys)
    assert rc == 0, (ckpt, bag, err)
    res = json.loads((tmp_path / 'ev.json').read_text())
    assert res['n_samples'] == skin_bags['n'], (ckpt, bag, res['n_samples'])


def test_108_taxels_a_layout_without_coordinates_is_refused_by_a_graph_model(skin_bags,
                                                                             capsys,
                                                                             tmp_path):
    rc, out, err = _train(skin_bags, capsys, 'hybrid_lif_gnn', 'stored',
                          skin_bags['bare_yaml'], tmp_path / 'no.pt')
    assert rc == 2 and not (tmp_path / 'no.pt').exists()
    assert len(err.strip().splitlines()) == 1 and 'Traceback' not in err, err
    assert "model 'hybrid_lif_gnn' builds its spatial graph from the taxel coordinates, " \
        "and layout 'skin-bare' (108 taxels, 2 fingers x 54, no coordinates) has none" in err


def test_108_taxels_without_coordinates_train_and_eval_an_fc_model(skin_bags, capsys,
                                                                   tmp_path):
    from lsn_ros.checkpoint import read_raw
    fc = tmp_path / 'fc.pt'
    rc, out, err = _train(skin_bags, capsys, 'hybrid_srm_fc', 'stored',
                          skin_bags['bare_yaml'], fc, '--model-arg', 'hidden=8')
    assert rc == 0, err
    raw = read_raw(fc)
    assert 'coords' not in raw['layout'] and raw['layout']['n_locations'] == 108
    assert raw['model']['kwargs']['n_locations'] == 108
    _eval_all(skin_bags, capsys, fc, 'bare', tmp_path)


@pytest.mark.ros
def test_108_taxels_classifier_node_serves_the_checkpoint_over_dds(skin_bags, skin_gnn,
                                                                   rclpy_context):
    """The classifier node with that checkpoint and ``layout:=skin.yaml`` takes the
    stored bag's per-pad packets (frames left_pad / right_pad, raw CDR over Fast DDS):
    every packet and event is taken, none is invalid, the model sees 108 locations and
    the grasp windows end in decisions of the checkpoint's classes."""
    import time

    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import String

    from lsn_ros.data import bags
    from lsn_ros.nodes.classifier import ClassifierNode
    node = ClassifierNode(context=rclpy_context, parameter_overrides=[
        Parameter('checkpoint', value=str(skin_gnn)),
        Parameter('layout', value=str(skin_bags['yaml'])),
        Parameter('grasp_mode', value='auto'), Parameter('auto_idle_s', value=0.2),
        Parameter('publish_every', value=10), Parameter('input_reliable', value=True),
        Parameter('input_depth', value=5000), Parameter('max_queue_packets', value=20000)])
    driver = __import__('rclpy').create_node('skin_driver', context=rclpy_context)
    with spinning(rclpy_context, node, driver):
        assert node.n_taxels == 108 and node.engine.model.n_locations == 108
        finals = []
        driver.create_subscription(String, '/classifier/final_class',
                                   lambda m: finals.append(m.data), 10)
        pub = driver.create_publisher(PointCloud2, 'tactile/events', QoSProfile(
            depth=5000, reliability=ReliabilityPolicy.RELIABLE))
        deadline = time.monotonic() + 20
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.02)
        # the first three grasps (windows + gaps) of the bag, as recorded
        stop_ns = bags.read_windows(skin_bags['stored'])[3].start_ns
        frames, n_ev, n_pk = set(), 0, 0
        for pk in bags.iter_event_packets(skin_bags['stored'], layout=skin_bags['skin'],
                                          stop_ns=stop_ns):
            frames.add(pk.frame_id)
            n_ev += len(pk.events)
        for _, _, _, raw in bags.iter_raw_messages(skin_bags['stored'], [bags.EVENT_TOPIC],
                                                   stop_ns=stop_ns):
            pub.publish(raw)          # the recorded CDR bytes, as a replay would
            n_pk += 1
            if n_pk % 50 == 0:
                time.sleep(0.005)
        assert frames == {'left_pad', 'right_pad'}
        deadline = time.monotonic() + 60
        while (node.packets < n_pk or len(finals) < 2) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert node.packets == n_pk and node.events_total == n_ev, (node.packets, n_pk)
        assert not node.invalid, dict(node.invalid)
        assert len(finals) >= 2 and set(finals) <= set(node.classes), finals


@pytest.mark.parametrize('cmd', [['train'], ['eval'], ['crossval'],
                                 ['convert', 'tactilesgnet']])
def test_every_offline_command_takes_layout_and_lists_the_builtin_names(cmd, capsys):
    from lsn_ros import cli
    with pytest.raises(SystemExit) as ei:
        cli.main([*cmd, '--help'])
    assert ei.value.code == 0
    out = ' '.join(capsys.readouterr().out.split())
    assert '--layout NAME|YAML' in out
    assert 'neutouch = 39 taxels, neutouch2 = 2 x 39, grid-<R>x<C>' in out


def test_crossval_reads_a_bare_bag_with_layout_and_a_folder_that_does_not_fit_is_refused(
        skin_bags, capsys, tmp_path):
    import json
    rc, out, err = _cli(['crossval', '--bags', skin_bags['bare'], '--layout',
                         skin_bags['yaml'], '--model', 'logreg', '--splits', 2,
                         '--test-frac', 0.25, '--epochs', 1, '--bin-duration', BIN_E2E,
                         '--n-bins', T_E2E, '--threshold', 0, '--threads', 1,
                         '--json', tmp_path / 'cv.json'], capsys)
    assert rc == 0, err
    rep = json.loads((tmp_path / 'cv.json').read_text())
    assert rep['completed_splits'] == 2
    # a TactileSGNet folder of 108-taxel arrays read as NeuTouch: one line, the folder
    src = tmp_path / 'release'
    src.mkdir()
    for i in range(2):
        np.save(src / f'sample_{i}_label_{i}.npy', np.zeros((108, 2, 5), np.uint8))
    rc, out, err = _cli(['crossval', '--tactilesgnet', src, '--layout', 'neutouch',
                         '--model', 'logreg', '--json', tmp_path / 'x.json'], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert f'{src}: the arrays have 108 taxels, layout' in err and '--layout' in err
    # the folder read with the sensor's layout trains; eval takes --layout without
    # coordinates for the same sensor (served with the trained coordinates), not another
    rc, out, err = _cli(['train', '--tactilesgnet', src, '--layout', skin_bags['yaml'],
                         '--model', 'logreg', '--epochs', 1, '--no-progress',
                         '--out', tmp_path / 'lr.pt'], capsys)
    assert rc == 0, err
    for lay, want in ((skin_bags['bare_yaml'], 0), ('neutouch2', 3)):
        rc, out, err = _cli(['eval', '--ckpt', tmp_path / 'lr.pt', '--tactilesgnet', src,
                             '--layout', lay, '--no-timesteps'], capsys)
        assert rc == want, (lay, err)
    assert "lsn-ros eval: refused: --layout 'neutouch-2f' (78 taxels" in err
