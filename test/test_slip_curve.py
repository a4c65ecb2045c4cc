"""``lsn_ros.slip_curve``, with the CUSUM policy of ``lsn_ros.engine``: evidence accumulation
fed a known probability sequence, operating points simulated on recorded traces equal the live
engine's alarms, the latency <-> false-alarm curve and its pick, the robustness table; the
randomised synthetic sensor is seeded and reproducible."""
from __future__ import annotations

import math

import numpy as np
import pytest

from lsn_ros import slip_curve as sc
from lsn_ros.data import synth
from lsn_ros.engine import CusumPolicy

MS = 1_000_000


def test_cusum_accumulates_log_odds_and_clears_on_off_votes():
    pol = CusumPolicy(drift=0.5, threshold=3.0, off_threshold=0.3, debounce=2)
    lo = lambda p: math.log(p / (1 - p))  # noqa: E731
    # 0.8 adds log(4) - 0.5 = 0.886 nats; 0.4 takes 0.905 away; the sum never goes below 0
    assert not pol.update(0.8) and pol.evidence == pytest.approx(lo(0.8) - 0.5)
    assert not pol.update(0.4) and pol.evidence == 0.0
    assert not pol.update(0.1) and pol.evidence == 0.0
    for _ in range(3):                      # 3 x 0.886 = 2.66 < 3
        assert not pol.update(0.8)
    assert pol.update(0.8) and pol.alarm    # 3.54 >= 3: on, the sum restarts
    assert pol.evidence == 0.0
    assert not pol.update(0.2) and pol.alarm   # one OFF vote of two
    assert not pol.update(0.9) and pol.alarm   # the streak breaks
    assert not pol.update(0.2)
    assert pol.update(0.1) and not pol.alarm   # two in a row: off
    # one certain decision is clipped: p = 1 adds clip - drift = 5.5 >= 3 at once
    assert pol.update(1.0) and pol.alarm
    with pytest.raises(ValueError):
        CusumPolicy(threshold=0.0)
    with pytest.raises(ValueError):
        CusumPolicy(off_threshold=1.5)


def test_operating_point_makes_its_policy():
    assert isinstance(sc.OperatingPoint(policy='cusum').make_policy(), CusumPolicy)
    with pytest.raises(ValueError):
        sc.OperatingPoint(policy='vote').make_policy()
    grid = sc.default_grid((1, 2))
    assert {p.stride for p in grid} == {1, 2} and {p.policy for p in grid} == \
        {'debounce', 'cusum'}


def test_simulated_rises_follow_the_stride_and_reset_per_stream():
    # two streams; decisions at every bin; stride 2 keeps the even bins only
    tr = [sc.Trace(np.arange(75, 85), (np.arange(75, 85) * MS), np.full(10, 0.9)),
          sc.Trace(np.arange(75, 80), (1000 + np.arange(75, 80)) * MS, np.full(5, 0.9))]
    pt = sc.OperatingPoint(stride=2, on_threshold=0.6, off_threshold=0.4, debounce=2)
    # stream 1: even bins 76, 78 -> on at 78; stream 2 (fresh policy): 76, 78 -> on at 78
    assert sc.simulate_rises(tr, pt, window=150) == [78 * MS, 1078 * MS]
    # window decisions fall on W, W + stride, ...: with W = 75, bins 75, 77 -> on at 77
    assert sc.simulate_rises(tr, pt, window=75, decision='window') == [77 * MS, 1077 * MS]


def _rows(*spec):
    return [{'label': f'p{i}', 'point': {}, 'recall': rec, 'detected': det, 'n_slip': 10,
             'false_alarms_per_stable_window': fa,
             'latency_ms': {'p50': p50, 'p99': p99}}
            for i, (rec, det, fa, p50, p99) in enumerate(spec)]


def test_pick_is_the_fastest_point_within_the_budget():
    rows = _rows((1.0, 10, 0.0, 40, 60),     # p0: no false alarm, slow
                 (1.0, 10, 0.005, 20, 35),   # p1: within 1/100, fastest allowed
                 (1.0, 10, 0.05, 8, 20),     # p2: over budget
                 (0.9, 9, 0.0, 10, 30))      # p3: misses a slip
    assert sc.pick_operating_point(rows)['label'] == 'p1'
    assert sc.pick_operating_point(rows, budget=0.0)['label'] == 'p0'
    assert sc.pick_operating_point(rows, budget=0.0, min_recall=0.9)['label'] == 'p3'
    assert sc.pick_operating_point(rows, min_recall=1.01) is None
    # the front (best recall only): fewer false alarms or a lower p99 than the others
    assert [r['label'] for r in sc.pareto_front(rows)] == ['p0', 'p1', 'p2']
    lines = sc.format_curve(rows, rows[1])
    assert any('p1' in ln and 'picked' in ln for ln in lines)


@pytest.fixture(scope='module')
def one_thread():
    """One torch thread, as the nodes run (two threads on a loaded 2-core machine make
    the batch-1 window passes many times slower)."""
    import torch
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope='module')
def slip_ckpt(tmp_path_factory, one_thread):
    """A small short-window stream model, trained in a few seconds."""
    import dataclasses

    import torch

    from lsn_ros import datasets, train
    from lsn_ros.checkpoint import load_checkpoint
    from lsn_ros.data.layout import neutouch
    from lsn_ros.data.dataset import onset_windows
    tmp = tmp_path_factory.mktemp('slipcurve')
    W = 30
    binning = dataclasses.replace(datasets.binning_for('slip'), n_taxels=78, n_bins=W)
    eps = synth.generate_slip(synth.SlipSpec(per_class=8), 1)
    rng = np.random.default_rng(0)
    xs, ys = [], []
    from lsn_ros.data.binning import bin_events
    for e in eps:
        n = int(np.ceil(e.duration_ns / binning.bin_ns))
        x = bin_events(e.events, binning, 0, n_bins=n).astype(np.uint8)
        xw, after, _ = onset_windows(x, e.event_ns // binning.bin_ns, n_bins=W, rng=rng,
                                     n_before=2, n_after=3, d_min=3, d_early=20)
        xs.append(xw)
        ys.append(np.where(after & (e.label == 'slip'), 0, 1))
    ds = datasets.TensorSet(torch.from_numpy(np.concatenate(xs)),
                            torch.from_numpy(np.concatenate(ys)), classes=['slip', 'stable'],
                            binning=binning)
    ds.layout = neutouch(2)
    out = train.train_from_bags([], model='hybrid_srm_fc', out=tmp / 'slip.pt', task='slip',
                                binning=binning, model_kwargs={'hidden': 8}, epochs=2,
                                dataset=ds)
    test_eps = synth.generate_slip(synth.SlipSpec(per_class=2), 2)
    bag = synth.write_slip_bag(tmp / 'bag', test_eps, packet_ns=2 * MS)
    return load_checkpoint(out), bag, out


@pytest.mark.parametrize('decision', ['stream', 'window'])
def test_simulated_operating_points_equal_the_live_engine(slip_ckpt, decision):
    """The curve's alarms are those of a SlipEngine run at each operating point."""
    from lsn_ros.evaluate import evaluate_slip_stream
    ck, bag, _ = slip_ckpt
    points = [sc.OperatingPoint(3, 'debounce', 0.5, 0.4, 1),
              sc.OperatingPoint(5, 'debounce', 0.55, 0.45, 2),
              sc.OperatingPoint(4, 'cusum', off_threshold=0.4, debounce=2, cusum_drift=0.0,
                                cusum_threshold=1.0)]
    rows = sc.operating_curve(ck, [bag], points, decision=decision)
    for pt, row in zip(points, rows):
        live = evaluate_slip_stream(ck, [bag], stride=pt.stride, decision=decision,
                                    policy=pt.make_policy())
        for k in ('detected', 'false_alarms', 'stable_windows', 'latency_ms'):
            assert row[k] == live[k], (pt, k)
    assert rows[0]['detected'] + rows[0]['false_alarms'] > 0   # the model does alarm


def test_robustness_table_names_each_corner(slip_ckpt, tmp_path):
    ck, _, _ = slip_ckpt
    corners = {'nominal': synth.NOMINAL,
               'noisy': synth.NOMINAL.corner(noise_hz=60.0)}
    rows = sc.robustness_table(ck, sc.OperatingPoint(2, 'debounce', 0.5, 0.4, 1),
                               corners=corners, per_class=2, work=tmp_path)
    assert [r['corner'] for r in rows] == ['nominal', 'noisy']
    assert all(r['n_slip'] == 2 and r['stable_windows'] == 6 for r in rows)
    assert rows[1]['sensor']['noise_hz'] == (60.0, 60.0)
    lines = sc.format_robustness(rows)
    assert len(lines) == 3 and all(('ok' in ln or 'MISSED' in ln) for ln in lines[1:])
    names = sc.robustness_corners()
    assert 'nominal' in names and 'noise_hz above (60)' in names
    assert 'slow+few+noisy (beyond)' in names


def test_randomised_sensor_is_seeded_and_changes_the_stream():
    spec = synth.SlipSpec(per_class=4, sensor=synth.RANDOMISED)
    a, b = synth.generate_slip(spec, 5), synth.generate_slip(spec, 5)
    assert all(np.array_equal(x.events, y.events) and x.sensor == y.sensor
               for x, y in zip(a, b))
    c = synth.generate_slip(spec, 6)
    assert not np.array_equal(a[0].events, c[0].events)
    lo_hi = synth.RANDOMISED
    for e in a:   # every draw lies in its range
        for k, v in e.sensor.items():
            lo, hi = getattr(lo_hi, k)
            assert lo <= v <= hi
    # the nominal sensor draws nothing more: episodes carry no sensor record
    assert all(e.sensor is None for e in synth.generate_slip(synth.SlipSpec(per_class=2), 5))
    # a dead sensor corner silences every taxel; a noisy one adds events
    dead = synth.generate_slip(synth.SlipSpec(per_class=1, sensor=synth.NOMINAL.corner(
        dead_frac=1.0)), 5)
    assert all(len(e.events) == 0 for e in dead)
    quiet = synth.generate_slip(synth.SlipSpec(per_class=2), 5)
    noisy = synth.generate_slip(synth.SlipSpec(per_class=2, sensor=synth.NOMINAL.corner(
        noise_hz=200.0)), 5)
    assert sum(map(len, (e.events for e in noisy))) > \
        sum(map(len, (e.events for e in quiet))) + 78 * 2 * 100 * 0.45


def test_eval_prints_the_curve_and_writes_its_plot(slip_ckpt, tmp_path, capsys):
    import json

    from lsn_ros.cli import main
    _, bag, path = slip_ckpt
    out = tmp_path / 'eval.json'
    assert main(['eval', '--checkpoint', str(path), '--bags', str(bag), '--no-timesteps',
                 '--policy', 'cusum', '--stride', '2', '--curve', '--fa-budget', '50',
                 '--plots', str(tmp_path), '--json', str(out)]) == 0
    text = capsys.readouterr().out
    assert 'latency <-> false-alarm curve' in text
    res = json.loads(out.read_text())
    assert 'CusumPolicy' in res['slip_stream']['engine']['policy']
    curve = res['slip_curve']
    assert len(curve['points']) == len(sc.default_grid())
    assert curve['fa_budget_per_100_windows'] == 50
    picked = curve['picked']
    assert picked is None or (picked['false_alarms_per_stable_window'] <= 0.5
                              and picked['recall'] >= sc.MIN_RECALL)
    assert (tmp_path / 'slip_curve.png').stat().st_size > 1000


@pytest.mark.ros
def test_node_and_eval_take_the_recorded_operating_point(slip_ckpt, tmp_path, rclpy_context,
                                                         capsys):
    """A checkpoint that records its operating point is served at that point unless
    operating_point:=parameters or a policy parameter is set (at start or at run time)."""
    import shutil

    from rclpy.parameter import Parameter

    from lsn_ros.checkpoint import load_checkpoint
    from lsn_ros.cli import main
    from lsn_ros.engine import CusumPolicy, SlipPolicy
    from lsn_ros.nodes.slip_detector import SlipDetectorNode
    _, bag, path = slip_ckpt
    rec = tmp_path / 'slip_rec.pt'
    shutil.copyfile(path, rec)
    pt = sc.OperatingPoint(3, 'cusum', off_threshold=0.3, debounce=2, cusum_drift=0.5,
                           cusum_threshold=5.0)
    sc.record_point(rec, 'window', pt)
    assert sc.checkpoint_point(load_checkpoint(rec).provenance) == ('window', pt)
    node = SlipDetectorNode(context=rclpy_context, parameter_overrides=[
        Parameter('checkpoint', value=str(rec))])
    try:
        e = node.engine
        assert (e.decision, e.stride, type(e.policy)) == ('window', 3, CusumPolicy)
        assert (e.policy.drift, e.policy.threshold) == (0.5, 5.0)
        pol = e.policy   # another parameter keeps the recorded policy object
        assert node.set_parameters([Parameter('heartbeat_s', value=0.7)])[0].successful
        assert e.policy is pol and dict(node.diagnostic_values())['operating_point'] == \
            'checkpoint'
        # a policy parameter set at run time: the parameters decide from then on
        assert node.set_parameters([Parameter('stride', value=4)])[0].successful
        assert (e.decision, e.stride, type(e.policy)) == ('window', 4, SlipPolicy)
        assert dict(node.diagnostic_values())['operating_point'] == 'parameters'
    finally:
        node.destroy_node()
    # a policy parameter given at start (not its default) wins over the recorded point
    node = SlipDetectorNode(context=rclpy_context, parameter_overrides=[
        Parameter('checkpoint', value=str(rec)), Parameter('on_threshold', value=0.9)])
    try:
        assert (node.engine.decision, node.engine.stride) == ('stream', 10)
        assert node.engine.policy.on_threshold == 0.9
    finally:
        node.destroy_node()
    node = SlipDetectorNode(context=rclpy_context, parameter_overrides=[
        Parameter('checkpoint', value=str(rec)),
        Parameter('operating_point', value='parameters')])
    try:
        e = node.engine
        assert (e.decision, e.stride, type(e.policy)) == ('stream', 10, SlipPolicy)
        assert node.set_parameters([Parameter('stride', value=4)])[0].successful
        assert e.stride == 4
    finally:
        node.destroy_node()
    assert main(['eval', '--checkpoint', str(rec), '--bags', str(bag), '--no-timesteps',
                 '--json', str(tmp_path / 'e.json')]) == 0
    assert 'operating point recorded in the checkpoint' in capsys.readouterr().out
    import json
    eng_rec = json.loads((tmp_path / 'e.json').read_text())['slip_stream']['engine']
    assert (eng_rec['decision'], eng_rec['stride']) == ('window', 3)
    assert 'CusumPolicy' in eng_rec['policy']


@pytest.mark.parametrize('decision', ['window', 'stream'])
def test_stream_decisions_equal_the_offline_scores(slip_ckpt, decision):
    """A live SlipEngine fed 2 ms packets decides, at every bin, what the model says
    offline: on the last W bins (window) or on the streamer's bins zero-padded to W
    (stream, the windows it was trained on: Alg. 1's running output)."""
    import torch

    from lsn_ros import engine as eng
    from lsn_ros.data.binning import bin_events
    from lsn_ros.engine import slip_probability
    ck, _, _ = slip_ckpt
    ep = synth.generate_slip(synth.SlipSpec(per_class=1), 9)[0]
    e = eng.SlipEngine(ck.model, list(ck.classes), ck.binning, stride=1, decision=decision,
                       lag_ns=0)
    got = []
    for t0 in range(0, ep.duration_ns - 2 * MS, 2 * MS):
        part = ep.events[(ep.events['t'] >= t0) & (ep.events['t'] < t0 + 2 * MS)]
        got += [(d.t_ns // MS, d.probability) for d in e.push(part, t0)]
    W = ck.model.n_steps
    x = torch.from_numpy(bin_events(ep.events, ck.binning, 0,
                                    n_bins=got[-1][0]).astype(np.float32))[None]
    assert len(got) > 100
    for k, p in got[::7]:
        if decision == 'window':
            win = x[..., k - W:k]
        else:   # the older streamer's age: they start at bins 0 and W/2, and each
            # decides at age W before it restarts
            age = max((k - s) % W or W for s in (0, W // 2) if k > s)
            win = torch.zeros_like(x[..., :W])
            win[..., :age] = x[..., k - age:k]
        with torch.no_grad():   # the running output (eq. 20) after the bins seen
            res = ck.model.running_output(ck.model(win), W if decision == 'window' else age)
        want = slip_probability(res.scores[0].numpy(), e.slip_index)
        assert p == pytest.approx(want, abs=1e-6), k
