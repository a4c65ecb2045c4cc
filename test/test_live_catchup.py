"""Live graph: a backlog decided in runs gives exactly the decisions of packet-by-packet
processing, and a stream after input silence starts as on a fresh node.

A slip detector in this process (its own rclpy context) is fed serialized packets, as
its ``raw=True`` subscription receives them, through the worker's
``_process_packets``: the same stream packet by packet (the inline path), in the
worker's batches and as one backlog (a 1 s stall); the probabilities and alarm changes
it publishes are tapped on their way to the publishers. Core checks (no ROS): a fused
``update_seq`` of a streamer is bitwise ``update`` per bin.
"""
from __future__ import annotations

import time

import numpy as np
import pytest
import torch

from lsn_ros.bench import soak

S = 1_000_000_000
MS = 1_000_000


@pytest.fixture(scope='module')
def slip_raw(tmp_path_factory):
    """4 s of the synthetic slip stream (empty packets in the slots between events) as
    CDR bytes, and the slip checkpoint."""
    from lsn_ros import serving
    from lsn_ros.data import synth
    bag = synth.make('slip', tmp_path_factory.mktemp('catchup'), seed=2, per_class=1)
    feed = soak.SlipFeed(bag, sensor_s=4.0, slot_ns=2 * MS, tail_ns=13 * MS)
    raws = [soak._restamp(pk.raw, t) for t, _, pk in feed.items()]
    return raws, serving.load_for_sensor(serving.resolve_checkpoint('', 'slip'))


def _reference(ck, raws) -> list[tuple[float, bool]]:
    """(probability, alarm changed to) of each decision of a fresh engine, as the node
    serves the checkpoint, pushed packet by packet (None: the alarm did not change)."""
    from lsn_ros.data.bags import event_decoder
    from lsn_ros.slip_curve import served_engine
    from msg_adapters.cdr import pointcloud2_from_cdr
    engine = served_engine(ck)   # the node's defaults: the checkpoint's operating point
    decode = event_decoder(ck.layout)
    out = []
    for raw in raws:
        m = pointcloud2_from_cdr(raw)
        stamp = m.header.stamp.sec * S + m.header.stamp.nanosec
        out += [(float(d.probability), d.alarm if d.changed else None)
                for d in engine.push(decode(m), stamp)]
    return out


class Tapped:
    """A slip detector whose published probabilities and alarm states are recorded."""

    def __init__(self, context, ns: str, **params):
        from rclpy.parameter import Parameter

        from lsn_ros.nodes.slip_detector import SlipDetectorNode
        self.node = SlipDetectorNode(context=context, namespace=ns, parameter_overrides=[
            Parameter('inline_decisions', value=False),
            *(Parameter(k, value=v) for k, v in params.items())])
        self.probs: list[float] = []
        self.alarms: list[bool] = []
        for pub, out in ((self.node.pub_prob, self.probs), (self.node.pub_alarm, self.alarms)):
            publish = pub.publish
            pub.publish = lambda m, publish=publish, out=out: (out.append(m.data), publish(m))

    def feed(self, raws, sizes) -> None:
        """``raws`` in consecutive calls of the given sizes (cycled)."""
        from lsn_ros.nodes.common import RawPacket
        i, k = 0, 0
        while i < len(raws):
            n = sizes[k % len(sizes)]
            t = time.perf_counter()
            with self.node._engine_lock:   # as the callback's inline path and the worker
                self.node._process_packets([RawPacket(t, r, None) for r in raws[i:i + n]])
            i, k = i + n, k + 1

    def close(self) -> None:
        self.node.shutdown()
        self.node.destroy_node()


def _wait_quiet(tap: Tapped) -> None:
    """Wait until the node's worker has seen input silence longer than quiet_reset_s
    (0.2 s) while awake."""
    from lsn_ros.nodes.common import EventNode
    deadline = time.monotonic() + 20.0
    while tap.node.quiet_s <= 0.2 + EventNode.IDLE_TICK_S and time.monotonic() < deadline:
        time.sleep(EventNode.IDLE_TICK_S)
    assert tap.node.quiet_s > 0.2


@pytest.mark.ros
def test_a_backlog_decided_in_runs_equals_packet_by_packet(rclpy_context, slip_raw):
    """Packet by packet, the worker's batches, random splits and the whole stream as one
    backlog: the same probabilities (bitwise), alarm changes and decision count, equal to
    a fresh engine's, and a backlog is pushed in far fewer engine calls."""
    raws, ck = slip_raw
    ref = _reference(ck, raws)
    assert len(ref) > 300 and True in [a for _, a in ref], 'the stream should raise the alarm'
    rng = np.random.default_rng(0)
    results, pushes = {}, {}
    for name, sizes in (('one_by_one', [1]), ('batches_32', [32]),
                        ('random', list(rng.integers(1, 120, 50))),
                        ('one_backlog', [len(raws)])):
        tap = Tapped(rclpy_context, name)
        calls = []
        push = tap.node.engine.push
        tap.node.engine.push = lambda *a, push=push, **k: (calls.append(1), push(*a, **k))[1]
        try:
            tap.feed(raws, sizes)
            results[name] = (tap.probs, tap.alarms, tap.node.decisions)
            pushes[name] = len(calls)
            assert tap.node.packets == len(raws) and not tap.node.invalid, tap.node.invalid
        finally:
            tap.close()
    want = ([p for p, _ in ref], [a for _, a in ref if a is not None], len(ref))
    for name, got in results.items():
        assert got == want, name
    assert pushes['one_backlog'] * 5 < pushes['one_by_one'], pushes


@pytest.mark.ros
def test_a_stream_after_silence_starts_as_on_a_fresh_node(rclpy_context, slip_raw):
    """After a clock jump (the stream re-anchored far away) and input silence longer
    than quiet_reset_s, a stream whose stamps lie behind the old one decides exactly as
    on a fresh node: the stamp check and the engine start afresh."""
    raws, ck = slip_raw
    tail = raws[-600:]
    ref = _reference(ck, tail)
    assert len(ref) >= 20
    jumped = [soak._restamp(r, 1_900_000_000 * S + k * MS) for k, r in enumerate(raws[:300])]
    tap = Tapped(rclpy_context, 'after_quiet')
    try:
        tap.feed(raws[:900] + jumped, [16])       # a confirmed jump forward of years
        assert tap.node.clock_jumps == 1
        _wait_quiet(tap)
        n0 = len(tap.probs)
        tap.feed(tail, [16])
        assert tap.probs[n0:] == [p for p, _ in ref]
        assert tap.node.clock_jumps == 1 and tap.node.invalid['bad_stamp'] == 0
    finally:
        tap.close()


@pytest.mark.ros
def test_a_stream_delayed_past_quiet_reset_s_goes_on_where_it_was(rclpy_context, slip_raw):
    """Input silence longer than quiet_reset_s whose next packet continues the stream's
    sensor time (a transport stall: a RELIABLE repair, a starved publisher) is no new
    stream: the decisions are those of the whole stream fed without a pause."""
    raws, ck = slip_raw
    ref = _reference(ck, raws)
    tap = Tapped(rclpy_context, 'delayed')
    try:
        tap.feed(raws[:900], [16])
        _wait_quiet(tap)
        tap.feed(raws[900:], [16])
        assert tap.probs == [p for p, _ in ref]
        assert tap.alarms == [a for _, a in ref if a is not None]
        assert tap.node.clock_jumps == 0 and not tap.node.invalid, tap.node.invalid
    finally:
        tap.close()


@pytest.mark.ros
def test_without_silence_a_stream_behind_is_held_not_a_restart(rclpy_context, slip_raw):
    """The same stream behind the old one with no silence in between is no new stream:
    it is held by the stamp check (a clock jump back once confirmed), so the restart
    above is the silence's doing."""
    raws, _ = slip_raw
    tap = Tapped(rclpy_context, 'no_quiet')
    try:
        tap.feed(raws[:900], [16])
        tap.feed(raws[-600:], [16])
        assert tap.node.clock_jumps == 1
    finally:
        tap.close()


def test_srm_fc_update_seq_is_bitwise_update_per_bin():
    """The fused run update of the SRM FC streamer leaves the state and the outputs of
    one update() per bin, bit for bit (spiking random weights, sparse counts)."""
    from lsn_ros.snn import registry
    torch.manual_seed(0)
    m = registry.build_model('hybrid_srm_fc', n_locations=12, n_channels=2, n_steps=40,
                             n_classes=2, weight_scale=200.0).eval()
    a, b = m.streamer(1), m.streamer(1)
    g = torch.Generator().manual_seed(1)
    seen = []
    for k in (1, 7, 10, 3, 19):
        x = (torch.rand(k, 1, 12, 2, generator=g) < 0.5).float() * \
            torch.randint(1, 4, (k, 1, 12, 2), generator=g)
        a.update_seq(x)
        for frame in x:
            b.update(frame)
        assert torch.equal(a.output().scores, b.output().scores)
        seen.append(tuple(a.output().scores.flatten().tolist()))
    assert a.t == b.t == 40
    assert torch.equal(a._i1, b._i1) and torch.equal(a._c1, b._c1)
    assert len(set(seen)) > 2 and float(a._c1.abs().sum()) > 0, 'the model must spike'
    with pytest.raises(ValueError, match='window full'):
        a.update_seq(x[:1])


@pytest.mark.ros
def test_an_oversized_packet_is_received_refused_and_changes_no_decision(rclpy_context,
                                                                         slip_raw):
    """A valid packet above max_packet_bytes, as the raw subscription hands it over, is
    received and refused unread (invalid.oversized); the stream around it decides as
    without it."""
    from msg_adapters.cdr import pointcloud2_to_cdr
    from msg_adapters.events import make_events
    raws, ck = slip_raw
    part = raws[:800]
    ref = _reference(ck, part)
    t0 = 1_750_000_000 * S
    k = np.arange(20_000)
    big = pointcloud2_to_cdr(make_events(t0 + k * 50, k % 78, k % 2), frame_id='tactile',
                             stamp_ns=t0)
    assert len(big) > 64 * 1024
    tap = Tapped(rclpy_context, 'oversized', max_packet_bytes=64 * 1024)
    try:
        node = tap.node
        tap.feed(part[:400], [32])
        node._on_packet(big, {})
        tap.feed(part[400:], [32])
        assert node.invalid == {'oversized': 1}
        assert node.packets == len(part) + 1
        assert tap.probs == [p for p, _ in ref]
    finally:
        tap.close()
