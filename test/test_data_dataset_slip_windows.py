"""``lsn_ros.data.dataset``: onset-relative slip training windows (``dataset.onset_windows``)
are what the streaming SlipEngine decides on: a streamer of age ``a`` == the model on the last
``a`` bins, zero-padded to the window length."""
import numpy as np
import pytest
import torch

from lsn_ros import engine as eng
from msg_adapters.events import EVENT_DTYPE
from lsn_ros.data.binning import bin_events, BinningConfig
from lsn_ros.data.dataset import onset_windows
from lsn_ros.snn import registry

T0 = 1_000_000_000


def _random_stream(n_bins, bin_ns, n_taxels, rate, seed):
    rng = np.random.default_rng(seed)
    n = rng.poisson(rate * n_bins * n_taxels)
    ev = np.zeros(n, EVENT_DTYPE)
    ev['t'] = np.sort(T0 + rng.integers(0, n_bins * bin_ns, n))
    ev['taxel'] = rng.integers(0, n_taxels, n)
    ev['polarity'] = rng.integers(0, 2, n)
    return ev


def test_onset_windows_are_zero_padded_slices_around_the_event():
    T, W, ev_bin = 250, 20, 120
    x = np.zeros((1, 1, T), np.uint8)
    x[0, 0] = np.arange(1, T + 1) % 256          # bin t holds t + 1: slices are visible
    rng = np.random.default_rng(0)
    xw, after, d = onset_windows(x, ev_bin, n_bins=W, rng=rng, n_before=40, n_after=60,
                                 d_min=4, d_early=15)
    assert xw.shape == (100, 1, 1, W) and xw.dtype == np.uint8
    assert after.sum() == 60 and not after[:40].any()
    ages = set()
    for k in range(len(xw)):
        row = xw[k, 0, 0].astype(int)
        a = int((row > 0).sum())
        ages.add(a)
        assert W // 2 <= a <= W
        assert (row[a:] == 0).all(), 'the rest of the window is empty'
        end = ev_bin + int(d[k])                 # x[..., end - a:end] at the start
        np.testing.assert_array_equal(row[:a], np.arange(end - a, end) + 1)
    assert len(ages) > 5, 'ages vary over [W/2, W]'
    assert (d[~after] <= 0).all() and (ev_bin + d[~after] >= W).all()
    da = d[after]
    assert (da >= 4).all() and (ev_bin + da <= T).all()
    assert (da < 15).sum() >= 25, 'half the windows after the event are early ones'
    assert da.max() > 60, 'the other half reaches far into the episode'


def test_onset_windows_refuse_an_episode_too_short():
    x = np.zeros((1, 1, 30), np.uint8)
    with pytest.raises(ValueError):
        onset_windows(x, 10, n_bins=20, rng=np.random.default_rng(0))
    with pytest.raises(ValueError):
        onset_windows(x, 28, n_bins=20, rng=np.random.default_rng(0), d_min=4)


@pytest.mark.parametrize('name', ['hybrid_srm_fc', 'tactile_snn'])
def test_stream_decisions_equal_the_model_on_zero_padded_windows(name):
    """Every streaming decision (ages W/2..W, not only completed windows) equals the
    running output of the model on the window ``onset_windows`` builds for that age."""
    torch.manual_seed(1)
    W = 20
    m = registry.build_model(name, n_locations=12, n_channels=2, n_steps=W, n_classes=2,
                             weight_scale=60.0).eval()
    cfg = BinningConfig(0.001, threshold=0, n_bins=W, n_taxels=12)
    ev = _random_stream(81, cfg.bin_ns, 12, rate=0.3, seed=6)
    se = eng.SlipEngine(m, ['stable', 'slip'], cfg, stride=5, decision='stream')
    decs = se.push(ev, T0) + se.advance_to(T0 + 81 * cfg.bin_ns)
    x = bin_events(ev, cfg, T0, n_bins=81)
    ends = [round((d.t_ns - T0) / cfg.bin_ns) for d in decs]
    assert ends == list(range(10, 81, 5))
    ages_seen = set()
    for dec, end in zip(decs, ends):
        # streamer 0 restarts every W bins from bin 0, streamer 1 from bin W/2
        ages = [(end - off - 1) % W + 1 for off in (0, W // 2) if end > off]
        a = max(ages)
        ages_seen.add(a)
        xin = np.zeros((1, 12, 2, W), np.float32)
        xin[0, ..., :a] = x[..., end - a:end]
        with torch.no_grad():
            want = m.running_output(m(torch.from_numpy(xin)), a).scores[0].numpy()
        assert dec.probability == pytest.approx(eng.slip_probability(want, 1), abs=1e-5)
    assert ages_seen >= {10, 15, 20}, 'decisions on partial windows, not only full ones'
    assert len({round(d.probability, 4) for d in decs}) >= 3, 'decisions that vary'
