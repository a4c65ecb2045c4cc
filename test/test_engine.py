"""``lsn_ros.engine``: the streaming engine (no ROS): live decisions equal offline ones, the
alarm policy, activity windows."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from lsn_ros import engine as eng
from lsn_ros import serving
from lsn_ros.data.binning import BinningConfig, bin_events
from lsn_ros.snn import registry
from msg_adapters.events import make_events

T0 = 1_000_000_000


def _random_stream(n_bins: int, bin_ns: int, n_taxels: int, rate: float, seed: int):
    rng = np.random.default_rng(seed)
    n = int(rate * n_bins)
    t = T0 + np.sort(rng.integers(0, n_bins * bin_ns, n))
    return make_events(t, rng.integers(0, n_taxels, n), rng.integers(0, 2, n))


def _packets(events, n_packets: int, seed: int):
    """Split a stream at random packet boundaries."""
    cuts = np.sort(np.random.default_rng(seed).choice(len(events), n_packets - 1,
                                                      replace=False))
    return np.split(events, cuts)


@pytest.fixture(scope='module')
def srm_model():
    torch.manual_seed(0)
    # weight_scale: random weights strong enough that the output neurons spike, so the
    # comparisons below compare real decision vectors, not zeros
    return registry.build_model('hybrid_srm_fc', n_locations=12, n_channels=2, n_steps=16,
                                n_classes=3, weight_scale=60.0).eval()


def test_classifier_running_decisions_equal_offline_timestep_scores(srm_model):
    """Live (packets -> StreamBinner -> streamer) == offline (batch bin_events ->
    timestep_scores, time-weighted eq. 20) at every bin, whatever the packet split."""
    cfg = BinningConfig(0.02, threshold=0, n_bins=16, n_taxels=12)
    ev = _random_stream(17, cfg.bin_ns, 12, rate=6.0, seed=1)
    x = torch.from_numpy(bin_events(ev, cfg, T0))[None]
    offline = srm_model.timestep_scores(x)['time_weighted'][:, 0]           # (T, K)
    assert offline[-1].abs().sum() > 0, 'the model must spike for the test to mean much'
    ce = eng.ClassifierEngine(srm_model, ['a', 'b', 'c'], cfg, publish_every=1)
    ce.start(T0)
    got = []
    for pk in _packets(ev, 9, seed=2):
        got += ce.push(pk)
    assert [d.n_bins for d in got] == list(range(1, 17))
    assert got[-1].final and not any(d.final for d in got[:-1])
    assert not ce.active, 'the window closes after T bins'
    live = np.stack([d.scores for d in got])
    np.testing.assert_allclose(live, offline.numpy(), rtol=1e-5, atol=1e-5)
    assert got[-1].label == ['a', 'b', 'c'][int(offline[-1].argmax())]
    assert got[-1].t_ns == T0 + 16 * cfg.bin_ns


def test_the_linear_anchor_runs_live_and_decides_as_offline():
    """The fitted anchor (``fit_anchor``, as ``lsn-ros train --model anchor`` makes it) is
    served by the classifier engine like the SNNs (generic streamer: the model on the
    zero-padded window so far); its live decisions at every bin equal the offline
    timestep scores, and the final one classifies the grasp."""
    from helpers.train_tiny_model import make_tensor_set
    from lsn_ros.anchor import fit_anchor
    ds = make_tensor_set(n_per_class=10, n_classes=3, L=6, T=16)
    model, fit = fit_anchor(ds, grid={'n_chunks': (4,), 'C': (1.0,), 'log': (True,)})
    assert fit.converged
    cfg = BinningConfig(0.02, threshold=0, n_bins=16, n_taxels=6)
    x = ds.x[ds.y == 2][:1].float()                                  # (1, L, C, T)
    taxel, pol, b = torch.nonzero(x[0], as_tuple=True)             # one event per spike
    ev = make_events(T0 + b.numpy().astype(np.int64) * cfg.bin_ns + cfg.bin_ns // 2,
                     taxel.numpy(), pol.numpy())
    assert torch.equal(torch.from_numpy(bin_events(ev, cfg, T0))[None].float(), x)
    # one event after the window: the clock that closes its last bin
    ev = np.concatenate([ev, make_events([T0 + 16 * cfg.bin_ns + 1], [0], [1])])
    offline = model.timestep_scores(x)['hybrid'][:, 0]                      # (T, K)
    ce = eng.ClassifierEngine(model, ds.classes, cfg, publish_every=1)
    ce.start(T0)
    got = []
    for pk in _packets(ev, 5, seed=4):
        got += ce.push(pk)
    assert [d.n_bins for d in got] == list(range(1, 17)) and got[-1].final
    np.testing.assert_allclose(np.stack([d.scores for d in got]), offline.numpy(),
                               rtol=1e-5, atol=1e-5)
    assert got[-1].label == ds.classes[2]


def test_classifier_stop_gives_final_of_partial_window(srm_model):
    cfg = BinningConfig(0.02, threshold=0, n_bins=16, n_taxels=12)
    ev = _random_stream(5, cfg.bin_ns, 12, rate=6.0, seed=3)
    ce = eng.ClassifierEngine(srm_model, ['a', 'b', 'c'], cfg, publish_every=100)
    ce.start(T0)
    assert ce.push(ev) == [], 'publish_every=100: no running decision yet'
    final = ce.stop()
    assert final is not None and final.final and final.n_bins == 5  # 4 full + the partial
    assert ce.stop() is None and ce.push(ev) == [], 'closed window ignores events'


def test_slip_window_decision_equals_full_forward_on_last_window():
    torch.manual_seed(0)
    m = registry.build_model('tactile_snn', n_locations=12, n_channels=2, n_steps=20,
                             n_classes=2, weight_scale=60.0).eval()
    cfg = BinningConfig(0.001, threshold=0, n_bins=20, n_taxels=12)
    ev = _random_stream(61, cfg.bin_ns, 12, rate=5.0, seed=4)
    se = eng.SlipEngine(m, ['stable', 'slip'], cfg, stride=7, decision='window',
                        policy=eng.SlipPolicy(0.5, 0.5, 1))
    decs = []
    for pk in _packets(ev, 13, seed=5):
        decs += se.push(pk, T0 if not decs and se.n_bins == 0 else None)
    # decisions at bins 20, 27, 34, 41, 48, 55 (bin 61 is not complete yet)
    assert [round((d.t_ns - T0) / cfg.bin_ns) for d in decs] == [20, 27, 34, 41, 48, 55]
    for d in decs:
        end = round((d.t_ns - T0) / cfg.bin_ns)
        x = torch.from_numpy(bin_events(ev, cfg, T0 + (end - 20) * cfg.bin_ns))[None]
        with torch.no_grad():
            want = m(x).scores[0].numpy()
        assert d.probability == pytest.approx(eng.slip_probability(want, 1), abs=1e-6)
    assert len({round(d.probability, 6) for d in decs}) > 1, 'decisions must differ'


@pytest.mark.parametrize('name', ['tactile_snn', 'hybrid_srm_fc'])
def test_slip_stream_decisions_equal_full_window_when_a_window_completes(name):
    torch.manual_seed(1)
    m = registry.build_model(name, n_locations=12, n_channels=2, n_steps=20,
                             n_classes=2, weight_scale=60.0).eval()
    cfg = BinningConfig(0.001, threshold=0, n_bins=20, n_taxels=12)
    ev = _random_stream(81, cfg.bin_ns, 12, rate=5.0, seed=6)
    se = eng.SlipEngine(m, ['stable', 'slip'], cfg, stride=10, decision='stream')
    decs = []
    for i, pk in enumerate(_packets(ev, 11, seed=7)):
        decs += se.push(pk, T0 if i == 0 else None)
    ends = [round((d.t_ns - T0) / cfg.bin_ns) for d in decs]
    assert ends == [10, 20, 30, 40, 50, 60, 70, 80], 'every stride once W/2 bins are seen'
    # streamer 0 completes windows [0, 20), [20, 40) ...; streamer 1 [10, 30), [30, 50) ...
    for d, end in zip(decs, ends):
        if end < 20:
            continue
        x = torch.from_numpy(bin_events(ev, cfg, T0 + (end - 20) * cfg.bin_ns))[None]
        with torch.no_grad():
            want = m.running_output(m(x), 20).scores[0].numpy()
        assert d.probability == pytest.approx(eng.slip_probability(want, 1), abs=1e-6)
    assert len({round(d.probability, 6) for d in decs}) >= 2   # decisions that vary


class _EagerStreamer:
    """A streamer that computes its running output at every bin it is fed (``step``),
    whether or not the engine asks for a decision."""

    def __init__(self, st):
        self.st, self.calls = st, 0

    def update(self, frame):
        self.calls += 1
        self._last = self.st.step(frame)

    def output(self):
        return self._last

    def reset(self):
        self.st.reset()


@pytest.fixture
def one_thread():
    """Per-bin streaming as live (one intra-op thread): on a loaded 2-core machine two
    threads make every small op wait for a descheduled worker."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.mark.parametrize('name', ['hybrid_srm_fc', 'hybrid_lif_gnn'])
def test_slip_stream_lazy_streamers_decide_exactly_as_stepping_every_bin(name, one_thread):
    """The engine feeds lazy streamers update() per bin and asks output() only at its
    decisions: the decisions equal those of streamers computing their output every bin,
    and the running output (the location scan) is computed once per decision."""
    torch.manual_seed(2 if name == 'hybrid_srm_fc' else 3)
    kw = dict(weight_scale=60.0) if name == 'hybrid_srm_fc' else dict(
        coords=np.random.default_rng(0).uniform(0, 10, (12, 2)).tolist(),
        taxels_per_finger=12)
    m = registry.build_model(name, n_locations=12, n_channels=2, n_steps=20,
                             n_classes=2, **kw).eval()
    if name == 'hybrid_lif_gnn':
        with torch.no_grad():   # random weights strong enough that both outputs spike
            for prm in m.parameters():
                prm.mul_(4.0)
    cfg = BinningConfig(0.001, threshold=0, n_bins=20, n_taxels=12)
    ev = _random_stream(123, cfg.bin_ns, 12, rate=4.0, seed=8)
    lazy = eng.SlipEngine(m, ['stable', 'slip'], cfg, stride=7,
                          policy=eng.SlipPolicy(0.5, 0.5, 1))
    eager = eng.SlipEngine(m, ['stable', 'slip'], cfg, stride=7,
                           policy=eng.SlipPolicy(0.5, 0.5, 1))
    eager._streamers = [_EagerStreamer(st) for st in eager._streamers]
    outputs = []
    for st in lazy._streamers:   # count the running outputs the lazy engine computes
        def counted(real=st.output):
            outputs.append(1)
            return real()
        st.output = counted
    da, db = [], []
    for i, pk in enumerate(_packets(ev, 17, seed=9)):
        da += lazy.push(pk, T0 if i == 0 else None)
        db += eager.push(pk, T0 if i == 0 else None)
    assert [(d.probability, d.alarm, d.t_ns) for d in da] == \
        [(d.probability, d.alarm, d.t_ns) for d in db]
    assert len(da) == 16 and len({d.probability for d in da}) > 2   # bins 14, 21, .., 119
    assert len(outputs) == len(da)
    assert sum(st.calls for st in eager._streamers) > 10 * len(da)


def test_slip_gap_restarts_stream():
    torch.manual_seed(0)
    m = registry.build_model('tactile_snn', n_locations=12, n_channels=2, n_steps=20,
                             n_classes=2, weight_scale=60.0).eval()
    cfg = BinningConfig(0.001, threshold=0, n_bins=20, n_taxels=12)
    se = eng.SlipEngine(m, ['stable', 'slip'], cfg, stride=5, gap_reset_s=0.1)
    ev = _random_stream(30, cfg.bin_ns, 12, rate=5.0, seed=8)
    se.push(ev, T0)
    assert se.n_bins > 20
    se.policy.alarm = True    # as if slip had been detected
    later = ev.copy()
    later['t'] += 10 * 10**9  # 10 s later: no 10 000 empty bins, a fresh stream
    decs = se.push(later)
    assert se.n_bins < 30
    assert decs[0].changed and not decs[0].alarm, 'silence turns the alarm off'
    se.quiet()
    assert not se.quiet().changed and not se.policy.alarm, 'already off'


@pytest.mark.parametrize('decision', ['stream', 'window'])
def test_slip_engine_refuses_models_without_slip_class(decision):
    m = registry.build_model('tactile_snn', n_locations=4, n_channels=2, n_steps=4,
                             n_classes=2)
    cfg = BinningConfig(0.001, n_bins=4, n_taxels=4)
    with pytest.raises(ValueError, match='no .slip or rotate'):
        eng.SlipEngine(m, ['a', 'b'], cfg, decision=decision)
    assert eng.SlipEngine(m, ['stable', 'rotate'], cfg, decision=decision).slip_index == 1
    with pytest.raises(ValueError, match='decision must be'):
        eng.SlipEngine(m, ['a', 'slip'], cfg, decision='sometimes')


def test_slip_policy_hysteresis_and_debounce():
    pol = eng.SlipPolicy(on_threshold=0.6, off_threshold=0.4, debounce=2)
    seq = [0.7, 0.3, 0.7, 0.7, 0.5, 0.5, 0.35, 0.5, 0.35, 0.35, 0.9]
    states, changes = [], []
    for p in seq:
        changes.append(pol.update(p))
        states.append(pol.alarm)
    # one high vote is not enough (debounce); in-between values keep the state;
    # one low vote after an in-between value is not enough either
    assert states == [False, False, False, True, True, True, True, True, True, False,
                      False]
    assert changes == [False, False, False, True, False, False, False, False, False, True,
                       False]


@pytest.mark.parametrize('on,off,deb', [(0.4, 0.6, 1), (1.2, 0.5, 1), (0.6, 0.4, 0)])
def test_slip_policy_rejects_bad_settings(on, off, deb):
    with pytest.raises(ValueError):
        eng.SlipPolicy(on, off, deb)


def test_slip_probability_rates_counts_and_logits():
    assert eng.slip_probability(np.array([1.0, 3.0]), 1) == pytest.approx(0.75)
    assert eng.slip_probability(np.array([0.0, 0.0]), 1) == pytest.approx(0.5)
    p = eng.slip_probability(np.array([-1.0, 1.0]), 1)
    assert p == pytest.approx(1 / (1 + np.exp(-2.0)))


def test_activity_gate_opens_once_per_burst():
    gate = eng.ActivityGate(min_events=3, idle_s=0.1)
    burst = make_events(T0 + np.arange(5) * 1000, np.zeros(5), np.zeros(5))
    assert gate.observe(burst) == (False, True)
    later = burst.copy()
    later['t'] += 50_000_000          # 50 ms later: same grasp, no new window
    assert gate.observe(later) == (False, False)
    far = burst.copy()
    far['t'] += 500_000_000           # after 0.45 s of silence: end + new window
    assert gate.observe(far) == (True, True)
    assert gate.observe(make_events([T0 + 600_000_000], [0], [0])) == (False, False), \
        'one event is below min_events'


def test_two_finger_packets_need_the_lag_to_match_offline(srm_model):
    """Fingers publish separate packets of the same span (as bags and the synthetic sensor
    do): with ``lag_ns`` = one packet span, live decisions equal offline ones; without it
    the second finger's events arrive after their bins were decided and are lost."""
    cfg = BinningConfig(0.001, threshold=0, n_bins=16, n_taxels=12)
    ev = _random_stream(17, cfg.bin_ns, 12, rate=6.0, seed=9)
    x = torch.from_numpy(bin_events(ev, cfg, T0))[None]
    want = srm_model.timestep_scores(x)['time_weighted'][:, 0].numpy()
    assert np.abs(want[-1]).sum() > 0
    span_ns = 4 * cfg.bin_ns
    packets = []
    for k in range(5):  # finger 0 (taxels 0..5), then finger 1 (6..11), per span
        span = ev[(ev['t'] >= T0 + k * span_ns) & (ev['t'] < T0 + (k + 1) * span_ns)]
        packets += [span[span['taxel'] < 6], span[span['taxel'] >= 6]]
    for lag, equal in ((span_ns, True), (0, False)):
        ce = eng.ClassifierEngine(srm_model, ['a', 'b', 'c'], cfg, lag_ns=lag)
        ce.start(T0)
        got = [d for pk in packets for d in ce.push(pk)]
        got += ce.advance_to(T0 + 16 * cfg.bin_ns + lag)  # time passes: the rest is due
        scores = np.stack([d.scores for d in got])
        assert scores.shape == want.shape
        assert np.allclose(scores, want, atol=1e-5) == equal
        assert (ce.late_events > 0) != equal


def test_automatic_lag_covers_a_finger_packet_of_one_bin():
    """The automatic two-finger lag is 10 ms or one bin, whichever is longer: the
    synthetic object bags publish one 20 ms bin per finger packet, and a 10 ms lag let
    half of each second-finger packet arrive after its bin (counted late, not binned)."""
    from lsn_ros.data.layout import neutouch
    two, one = neutouch(fingers=2), neutouch(fingers=1)
    objects, slip = BinningConfig(0.02, n_taxels=78), BinningConfig(0.001, n_taxels=78)
    assert serving.default_lag_ns(two, -1.0, objects) == 20_000_000
    assert serving.default_lag_ns(two, -1.0, slip) == 10_000_000
    assert serving.default_lag_ns(two, -1.0) == 10_000_000
    assert serving.default_lag_ns(one, -1.0, objects) == 0
    assert serving.default_lag_ns(two, 0.004, objects) == 4_000_000
    from lsn_ros.data.binning import StreamBinner
    ev = make_events(T0 + np.arange(0, 20_000_000, 100_000), np.arange(200) % 78,
                     np.zeros(200, dtype=np.uint8))
    # the window's bin grid need not start on a packet: here a bin ends 5 ms into each
    # 20 ms packet span, so finger 1's first 5 ms fall into a bin that a 10 ms lag has
    # already emitted when finger 0's packet of the same span arrives
    early = int(((ev['t'] < T0 + 5_000_000) & (ev['taxel'] >= 39)).sum())
    assert early > 0
    for lag, late in ((serving.default_lag_ns(two, -1.0, objects), 0), (10_000_000, early)):
        b = StreamBinner(objects, lag_ns=lag)
        b.reset(T0 - 15_000_000)
        for k in range(3):  # per 20 ms span: finger 0's packet, then finger 1's
            span = ev.copy()
            span['t'] += k * 20_000_000
            b.push(span[span['taxel'] < 39])
            b.push(span[span['taxel'] >= 39])
        assert b.stats['late'] == 3 * late, (lag, b.stats)
