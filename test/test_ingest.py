"""``lsn_ros.ingest``: stamp checks and loss accounting between the adapters and the engines
(no ROS). The end-to-end cases feed the real default slip engine and compare decision
sequences with a clean run."""
from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from lsn_ros.ingest import Intake, Packet, SequenceTracker, StampGuard
from msg_adapters.events import EVENT_DTYPE
from msg_adapters.pointcloud import events_to_pointcloud2, pointcloud2_to_events
from msg_adapters.types import rosbags_types

MS = 1_000_000
S = 1_000_000_000
T0 = 1_700_000_000 * S
RB = rosbags_types()


def _pkt(t_ns: int, t_rx: float, span_ns: int = MS - 1) -> Packet:
    return Packet(np.zeros(0, EVENT_DTYPE), t_ns, t_rx, t_ns, t_ns + span_ns)


def _guard() -> StampGuard:
    return StampGuard(max_jump_ns=S, behind_ns=11 * MS, confirm_packets=5)


def test_one_far_future_packet_is_rejected_and_never_re_anchors():
    g = _guard()
    for k in range(10):
        p = _pkt(T0 + k * MS, k * 1e-3)
        ready, jumped = g.admit(p)
        assert len(ready) == 1 and ready[0] is p and not jumped
    ready, jumped = g.admit(_pkt(T0 + 3600 * S, 10e-3))
    assert ready == [] and not jumped and g.held == 1
    ready, jumped = g.admit(_pkt(T0 + 10 * MS, 11e-3))
    assert len(ready) == 1 and not jumped
    assert g.rejected == 1 and g.clock_jumps == 0 and g.held == 0
    assert g.high_ns == T0 + 11 * MS - 1, 'the stream time was never moved by the outlier'


def _faster_than_real_time(gaps, skipped_known: bool, n: int = 6000, speed: float = 20.0):
    """1 ms packets at ``speed`` x real time (a replay, a burst), the packets of each
    (start, length) gap lost on the way; returns the guard and how many were passed on."""
    g = _guard()
    lost = {i for a, k in gaps for i in range(a, a + k)}
    passed, skipped = 0, 0
    for i in range(n):
        if i in lost:
            skipped += 1
            continue
        ready, _ = g.admit(_pkt(T0 + i * MS, i * 1e-3 / speed),
                           skipped if skipped_known else 0)
        passed += len(ready)
        skipped = 0
    return g, passed, n - len(lost)


@pytest.mark.parametrize('gaps', [[(2000, 1500)], [(2000, 1500), (3503, 1500)]],
                         ids=['one gap', 'two gaps 3 packets apart'])
def test_packets_lost_on_the_way_of_a_fast_replay_are_no_clock_jump(gaps):
    """A 1.5 s gap of lost packets in a 20x replay: told how many were skipped, the guard
    passes every packet that arrived, with no clock jump (the gap is the lost packets'
    span); not told, it takes the gap for a clock jump, and a second gap within
    confirm_packets costs the packets between as bad stamps (what the nodes did before
    they passed the sequence gaps on)."""
    g, passed, arrived = _faster_than_real_time(gaps, skipped_known=True)
    assert passed == arrived and g.rejected == 0 and g.clock_jumps == 0 and g.held == 0
    assert g.stride_ns() == MS
    g, passed, arrived = _faster_than_real_time(gaps, skipped_known=False)
    assert g.clock_jumps == 1 and g.rejected == (3 if len(gaps) == 2 else 0)


def test_a_far_future_stamp_after_a_gap_is_still_held_and_rejected():
    """Skipped packets widen the check by their usual span only: 100 lost 1 ms packets do
    not make a stamp an hour ahead acceptable, and a pause inflates no stride."""
    g = _guard()
    for k in range(10):
        g.admit(_pkt(T0 + k * MS, k * 1e-3))
    g.admit(_pkt(T0 + 10 * MS + 800 * MS, 0.9))       # a real pause of the sensor
    assert g.stride_ns() == MS, 'the median of the advances ignores one pause'
    ready, _ = g.admit(_pkt(T0 + 3600 * S, 0.901), skipped=100)
    assert ready == [] and g.held == 1
    ready, _ = g.admit(_pkt(T0 + 812 * MS, 0.902))
    assert len(ready) == 1 and g.rejected == 1 and g.clock_jumps == 0


@pytest.mark.parametrize('jump_ns', [-10 * S, +3600 * S])
def test_a_run_of_consistent_packets_confirms_a_clock_jump_and_loses_none(jump_ns):
    g = _guard()
    for k in range(10):
        g.admit(_pkt(T0 + k * MS, k * 1e-3))
    released = []
    for k in range(10, 20):
        ready, jumped = g.admit(_pkt(T0 + jump_ns + k * MS, k * 1e-3))
        if k < 14:
            assert ready == [] and g.held == k - 9
        elif k == 14:
            assert jumped and [p.t_first for p in ready] == \
                [T0 + jump_ns + j * MS for j in range(10, 15)], 'held packets come back in order'
        else:
            assert not jumped and len(ready) == 1
        released += ready
    assert len(released) == 10 and g.rejected == 0 and g.clock_jumps == 1
    assert g.last_jump_ns == jump_ns + 1, 'signed size of the jump (stream end -> new start)'
    # the old time is now the outlier
    assert g.admit(_pkt(T0 + 20 * MS, 20e-3)) == ([], False)


def test_a_real_pause_moves_the_stream_without_a_jump():
    """A sensor that stops for 5 s and resumes: its stamps moved by as much as the wall
    clock, so the first packet after the pause is accepted at once."""
    g = _guard()
    g.admit(_pkt(T0, 0.0))
    ready, jumped = g.admit(_pkt(T0 + 5 * S, 5.0))
    assert len(ready) == 1 and not jumped and g.rejected == 0


def test_late_and_internally_spanning_packets_are_bad_stamps():
    g = _guard()
    for k in range(20):
        g.admit(_pkt(T0 + k * MS, k * 1e-3))
    # 15 ms behind (> 11 ms): held, then rejected by the stream going on
    assert g.admit(_pkt(T0 + 4 * MS, 20e-3)) == ([], False)
    assert len(g.admit(_pkt(T0 + 20 * MS, 21e-3))[0]) == 1 and g.rejected == 1
    # partly late packets pass (the binner counts their late events)
    assert len(g.admit(_pkt(T0 + 5 * MS, 22e-3, span_ns=17 * MS))[0]) == 1
    # one packet whose events span 2 s
    assert g.admit(_pkt(T0 + 22 * MS, 23e-3, span_ns=2 * S)) == ([], False)
    assert g.rejected == 2 and g.held == 0


def test_held_packets_expire_counted():
    g = _guard()
    g.admit(_pkt(T0, 0.0))
    g.admit(_pkt(T0 - 100 * S, 0.001))
    assert g.expire(0.01, hold_s=0.5) == 0 and g.held == 1
    assert g.expire(1.0, hold_s=0.5) == 1 and g.held == 0 and g.rejected == 1


def test_continues_is_the_stream_time_from_just_behind_to_within_past_it():
    """A packet continues the stream when its stamp lies no further behind the stream's
    latest time than behind_ns and at most within_ns past it; nothing continues before a
    stream, and a message that cannot be parsed does not."""
    invalid: Counter[str] = Counter()
    intake = Intake(lambda m: pointcloud2_to_events(m, n_taxels=39), _guard(), invalid)
    (msg,) = _stream(1, 39, seed=1)
    assert not intake.continues(msg, 200 * MS), 'no stream yet'
    ready, _ = intake.take(msg, t_rx=0.0)
    high = intake.guard.high_ns
    assert ready and high is not None and T0 <= high < T0 + MS
    for dt, want in ((-11 * MS, True), (-11 * MS - 1, False), (0, True),
                     (200 * MS, True), (200 * MS + 1, False), (-50 * S, False)):
        (m,) = _stream(1, 39, seed=2, t0=high + dt)
        assert intake.continues(m, 200 * MS) is want, dt
    intake.parse = lambda raw: (_ for _ in ()).throw(ValueError('damaged'))
    assert not intake.continues(b'\x00\x01', 200 * MS), 'unparsable'
    assert not invalid, 'continues() counts nothing: take() does'


def test_sequence_gaps_count_losses_per_publisher():
    tr = SequenceTracker()
    for s in [1, 2, 3, 7, 8, 10]:
        tr.observe('finger0', s)
    assert tr.lost == 4 and tr.tracks_opened == 1
    # two publishers on one frame, interleaved, each losing one sample
    tr = SequenceTracker()
    for a, b in zip([1, 2, 4, 5], [1, 2, 3, 5]):
        tr.observe('f', a)
        tr.observe('f', b)
    assert tr.lost == 2 and tr.tracks_opened == 2
    # one publisher sending both fingers: one continuous sequence, no loss
    tr1 = SequenceTracker()
    for s in range(1, 101):
        tr1.observe('events', s)
    assert tr1.lost == 0 and tr1.tracks_opened == 1
    # keys are tracked apart; unnumbered samples are counted, not guessed
    tr.observe('g', 1)
    tr.observe('g', None)
    assert tr.lost == 2 and tr.unnumbered == 1


def test_a_publisher_restarting_opens_a_new_track_not_a_loss():
    tr = SequenceTracker()
    for s in range(1, 501):
        tr.observe('f', s)
    for s in (1, 2, 4):        # a new writer on the same frame (e.g. the driver restarted)
        tr.observe('f', s)
    assert tr.tracks_opened == 2 and tr.lost == 1


# --------------------------------------------------------------------------- engine level
@pytest.fixture(scope='module')
def slip_ck():
    from lsn_ros import serving
    return serving.load_for_sensor(serving.resolve_checkpoint('', 'slip'))


def _engine(ck):
    from lsn_ros import engine as eng
    from lsn_ros import serving
    return eng.SlipEngine(ck.model, list(ck.classes), ck.binning, stride=10,
                          lag_ns=serving.default_lag_ns(ck.layout, -1.0))


def _stream(n_packets: int, n_taxels: int, seed: int, t0: int = T0,
            time_encoding: str = 'uint32_ns') -> list:
    """1 ms PointCloud2 packets (rosbags messages) of a busy random stream."""
    rng = np.random.default_rng(seed)
    msgs = []
    for k in range(n_packets):
        n = int(rng.integers(20, 120))
        ev = np.zeros(n, EVENT_DTYPE)
        ev['t'] = np.sort(t0 + k * MS + rng.integers(0, MS, n))
        ev['taxel'] = rng.integers(0, n_taxels, n)
        ev['polarity'] = rng.integers(0, 2, n)
        msgs.append(events_to_pointcloud2(ev, RB, frame_id='tactile', stamp_ns=t0 + k * MS,
                                          time_encoding=time_encoding))
    return msgs


def _run(ck, msgs, guarded: bool = True):
    """The node's path without DDS: decode -> guard -> engine; a confirmed jump re-anchors
    the engine's stream (as the nodes do). Returns decisions, invalid counts."""
    from lsn_ros import engine as eng
    n = int(ck.layout.n_locations)
    engine = _engine(ck)
    invalid: Counter[str] = Counter()
    intake = Intake(lambda m: pointcloud2_to_events(m, n_taxels=n),
                    StampGuard(S, engine._binner.lag_ns + engine.bin_ns), invalid)
    out = []
    for k, m in enumerate(msgs):
        if guarded:
            ready, jumped = intake.take(m, t_rx=k * 1e-3)
        else:
            ev = pointcloud2_to_events(m, n_taxels=n)
            ready, jumped = [Packet(ev, None, 0.0, 0, 0)], False
        if jumped:
            engine.re_anchor(ready[0].stamp_ns)
        for p in ready:
            try:
                out += [(d.t_ns, round(d.probability, 6), d.alarm)
                        for d in engine.push(p.events, p.stamp_ns)]
            except eng.EngineError as exc:
                invalid[exc.reason] += 1
    return out, invalid


def test_one_far_future_packet_leaves_the_decisions_of_a_clean_run(slip_ck):
    n = int(slip_ck.layout.n_locations)
    clean = _stream(600, n, seed=1)
    bad = _stream(1, n, seed=2, t0=T0 + 3600 * S)
    faulty = clean[:300] + bad + clean[300:]
    ref, _ = _run(slip_ck, clean)
    got, invalid = _run(slip_ck, faulty)
    assert len(ref) >= 50 and got == ref
    assert invalid == Counter(bad_stamp=1)
    blind, _ = _run(slip_ck, faulty, guarded=False)
    assert len(blind) < len(ref) - 10, 'without the guard one packet blinds the detector'


@pytest.mark.parametrize('jump_ns', [-10 * S, 3600 * S])
def test_a_clock_jump_re_anchors_and_decides_like_a_clean_run(slip_ck, jump_ns):
    """The sensor clock jumps mid-stream (back 10 s, ahead 1 h) while the data go on: the
    detector keeps deciding at its stride, with exactly the decisions of the same data
    without the jump (stream times after it on the new clock)."""
    n = int(slip_ck.layout.n_locations)
    clean = _stream(700, n, seed=1)
    jumped = clean[:300] + _stream(700, n, seed=1, t0=T0 + jump_ns)[300:]
    ref, _ = _run(slip_ck, clean)
    got, invalid = _run(slip_ck, jumped)
    assert sum(invalid.values()) == 0, 'no packet of the new time is lost'
    assert len(ref) >= 50 and [d[1:] for d in got] == [d[1:] for d in ref]
    m = sum(t <= T0 + 300 * MS for t, *_ in ref)  # decided before the jump: old clock
    assert 0 < m < len(ref)
    assert [t for t, *_ in got[:m]] + [t - jump_ns for t, *_ in got[m:]] == \
        [t for t, *_ in ref]
    blind, _ = _run(slip_ck, jumped, guarded=False)
    assert [d[1:] for d in blind] != [d[1:] for d in ref], 'unguarded, the jump shows'


def test_an_overflowing_float_offset_is_bad_time_and_changes_nothing_else(slip_ck):
    n = int(slip_ck.layout.n_locations)
    clean = _stream(400, n, seed=4, time_encoding='float64_s')
    bad = _stream(1, n, seed=5, t0=T0 + 200 * MS, time_encoding='float64_s')[0]
    tv = bad.data.view(np.dtype({'names': ['t'], 'formats': ['<f8'], 'offsets': [0],
                                 'itemsize': 16}))
    tv['t'][-1] = 1e10
    ref, _ = _run(slip_ck, clean)
    got, invalid = _run(slip_ck, clean[:200] + [bad] + clean[200:])
    assert got == ref and invalid == Counter(bad_time=1)


def test_activity_gate_gaps_shorter_than_idle_do_not_split_a_window_nor_do_clock_jumps():
    from lsn_ros.engine import ActivityGate
    from msg_adapters.events import make_events

    def pkt(t):
        return make_events(np.arange(10) + t, np.zeros(10, int), np.zeros(10, int))
    gate = ActivityGate(min_events=5, idle_s=0.3)
    assert gate.observe(pkt(T0)) == (False, True)
    assert gate.observe(pkt(T0 + 290 * MS)) == (False, False), '0.29 s gap: same window'
    gate.re_anchor()                                      # the clock jumped back 10 s
    assert gate.observe(pkt(T0 - 10 * S)) == (False, False), 'a jump neither ends nor opens'
    assert gate.observe(pkt(T0 - 10 * S + 320 * MS)) == (True, True), '0.32 s: a new grasp'


def test_classifier_window_goes_on_across_a_clock_jump():
    """A clock jump inside a grasp window: the window continues on the new clock and its
    decisions equal those of the same data without the jump."""
    from lsn_ros import engine as eng
    from lsn_ros import serving
    ck = serving.load_for_sensor(serving.resolve_checkpoint('', 'objects'))
    n = int(ck.layout.n_locations)
    bin_ns = int(round(ck.binning.bin_duration_s * 1e9))
    rng = np.random.default_rng(7)

    def packets(t0):
        out = []
        for k in range(60):  # 60 packets of one bin each
            m = int(rng.integers(20, 80))
            ev = np.zeros(m, EVENT_DTYPE)
            ev['t'] = np.sort(t0 + k * bin_ns + rng.integers(0, bin_ns, m))
            ev['taxel'] = rng.integers(0, n, m)
            ev['polarity'] = rng.integers(0, 2, m)
            out.append(ev)
        return out
    clean = packets(T0)
    shifted = [p.copy() for p in clean]
    for p in shifted[30:]:
        p['t'] -= 10 * S

    def run(pkts, jump_at=None):
        e = eng.ClassifierEngine(ck.model, list(ck.classes), ck.binning, publish_every=5)
        e.start(T0)
        out = []
        for k, p in enumerate(pkts):
            if k == jump_at:
                e.re_anchor(T0 - 10 * S + k * bin_ns)  # the packet's stamp
            out += [(d.n_bins, d.label, np.round(d.scores, 5).tolist()) for d in e.push(p)]
        fin = e.stop()
        return out + [(fin.n_bins, fin.label, np.round(fin.scores, 5).tolist())]
    ref = run(clean)
    assert len(ref) >= 10 and run(shifted, jump_at=30) == ref
    assert run(shifted) != ref, 'without re-anchoring the jump shows'


# --------------------------------------------------------------------------- runs
def _ev_pkt(t_ns: int, n: int, span_ns: int = MS - 1) -> Packet:
    from msg_adapters.events import make_events
    ts = t_ns + np.linspace(0, span_ns, n).astype(np.int64)
    return Packet(make_events(ts, np.arange(n) % 7, np.zeros(n, int)), t_ns, t_ns * 1e-9,
                  int(ts[0]), int(ts[-1]))


def _runs(builder, packets):
    out = []
    for p in packets:
        out += builder.add(p)
    return out + builder.finish()


def test_runs_merge_events_and_keep_empty_stamps_where_they_matter():
    """Events of consecutive packets become one run (oldest receipt and first stamp);
    empty packets after a run's first event only move its stream time (advance_ns); an
    empty packet before any event, a gap, or events behind an empty stamp start anew."""
    from lsn_ros.ingest import RunBuilder
    e0, e1 = _pkt(T0, 0.0, 0), _pkt(T0 + 1 * MS, 1e-3, 0)      # empty packets
    a, b, c = _ev_pkt(T0 + 2 * MS, 3), _ev_pkt(T0 + 3 * MS, 2), _ev_pkt(T0 + 5 * MS, 4)
    e4 = _pkt(T0 + 4 * MS, 4e-3, 0)
    runs = _runs(RunBuilder(50 * MS, merge_empty=True), [e0, e1, a, b, e4, c, e4])
    assert [r.packets for r in runs] == [1, 1, 5]
    assert [len(r.events) for r in runs] == [0, 0, 9]
    last = runs[-1]
    assert last.stamp_ns == a.stamp_ns and last.t_rx == a.t_rx
    assert last.advance_ns == e4.stamp_ns, 'the trailing empty stamp moves time on'
    assert np.array_equal(last.events, np.concatenate([a.events, b.events, c.events]))
    # without merging, every empty packet is pushed alone, in order
    runs = _runs(RunBuilder(50 * MS, merge_empty=False), [a, e4, c])
    assert [(r.packets, len(r.events), r.advance_ns) for r in runs] == \
        [(1, 3, None), (1, 0, None), (1, 4, None)]
    # a gap wider than gap_ns, and events that start before a merged empty stamp
    far = _ev_pkt(T0 + 80 * MS, 2)
    early = _ev_pkt(T0 + 3 * MS + MS // 2, 1, 0)
    runs = _runs(RunBuilder(50 * MS, merge_empty=True), [a, far, e4, early])
    assert [r.packets for r in runs] == [1, 2, 1]
    assert runs[1].advance_ns == e4.stamp_ns and len(runs[2].events) == 1
