"""Input checks between the message adapters and the engines (no rclpy).

A live node takes packets from DDS, decodes them (``msg_adapters``) and hands them to an
engine. Between decoding and the engine, nothing may be trusted blindly and nothing may
vanish without a counter:

* :class:`StampGuard` - a packet whose stream time (header stamp + event offsets) jumps
  ahead of the stream by more than ``max_jump_ns`` (plus the wall time since the last
  accepted packet: a real pause of the sensor moves its clock too) or lies wholly behind
  it beyond ``behind_ns`` (the lag) is *held*, never allowed to re-anchor the stream. If
  the stream goes on where it was, the held packets are rejected (``bad_stamp``). If
  instead ``confirm_packets`` consistent packets arrive at the new time (the sensor's clock
  really jumped, or a replay skipped a gap faster than real time), the stream re-anchors
  there: ``clock_jumps`` counts it and the held packets are released for processing, in
  order, so none is lost.
* :class:`SequenceTracker` - samples lost between the publisher and the node (DDS history
  overwritten, best-effort losses), from gaps in the publication sequence numbers rclpy
  hands to a ``callback(msg, info)``.
* :class:`Intake` - decode + guard for one packet, counting every refused packet under its
  reason (the ``AdapterError`` reason, ``bad_stamp``).

Telling publishers apart: rclpy 7.1.6's message info is a dict with ``source_timestamp``,
``received_timestamp``, ``publication_sequence_number`` and ``reception_sequence_number``
(None on Fast DDS); it carries no publisher GID. Sequence numbers are per publisher (per
DDS writer, starting at 1, over all the frames it sends: one publisher may send both
fingers), so :class:`SequenceTracker` keeps tracks per topic (key) and matches each number
to the track it continues (the nearest smaller last number); a number no track can continue
(not above any track's last) opens a new track (a new publisher). Limitation: a publisher
that joins while its numbers are far above an existing track's (a long-running publisher
matched late) is taken for a loss; two publishers whose numbers run close together can
swap tracks (the total lost stays right while their gaps do not overlap). The
subscription ``matched`` event is no help: under load it reaches the executor after the
first samples (seen: a 114-sample gap taken for a new publisher).
"""
from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass
import time
from typing import Any, Callable

import numpy as np

__all__ = ['Intake', 'Packet', 'Run', 'RunBuilder', 'SequenceTracker', 'StampGuard',
           'pointcloud2_reader', 'serialized_size', 'stamp_ns_of']


@dataclass(eq=False)
class Packet:
    """One decoded packet on its way to the engine.

    Attributes:
        events: (E,) ``EVENT_DTYPE`` events, absolute ``t`` in ns (may be empty).
        stamp_ns: the message's header stamp (None for stamp-less dense frames).
        t_rx: receipt time (``time.perf_counter`` seconds, for latency).
        t_first, t_last: the packet's stream-time span (its stamp when empty).
    """

    events: np.ndarray
    stamp_ns: int | None
    t_rx: float
    t_first: int
    t_last: int


def stamp_ns_of(msg: Any) -> int | None:
    """``header.stamp`` in ns, or None for a message without a header."""
    h = getattr(msg, 'header', None)
    if h is None:
        return None
    return int(h.stamp.sec) * 1_000_000_000 + int(h.stamp.nanosec)


class StampGuard:
    """Checks each packet's stream time against the stream before the engine sees it.

    Args:
        max_jump_ns: how far ahead of the stream's latest time a packet may reach (beyond
            the wall time elapsed since the last accepted packet, and beyond the stream
            time of the packets known to be skipped just before it: see :meth:`admit`).
        behind_ns: how far behind the stream's latest time a packet may lie entirely
            (the binner's lag plus one bin; partly late packets pass, their late events
            are the binner's ``late_events``).
        confirm_packets: consistent packets at a new time that confirm a clock jump.

    The first packet anchors the stream. :meth:`admit` returns the packets to process now
    (usually just the one given; none while it is held; the whole held run, oldest first,
    when a jump is confirmed) and whether they start a re-anchored stream.

    Counters: ``rejected`` (packets refused as ``bad_stamp``), ``clock_jumps``,
    ``last_jump_ns`` (size of the last confirmed jump, signed), :attr:`held`.

    Skipped packets: input faster than real time (a replay or a burst after a stall) that
    loses packets on the way (DDS history overwritten, the node's queue full) moves the
    stream time on by the lost packets' span while little wall time passes. Without more,
    the next packet looks like a jump ahead: it would be taken for a clock jump (a false
    WARN) or, when a second gap follows within ``confirm_packets`` packets, rejected as a
    bad stamp although it is good. The node knows from publication sequence numbers how
    many packets of the publisher were skipped before each one (``skipped``); such a
    packet may also reach ``2 · skipped`` times the stream's usual advance per packet (the
    median of the last :attr:`STRIDES` advances) further. A far-future stamp stays held
    unless the gap explains it.
    """

    #: accepted packets whose stream-time advance gives the usual stride (median)
    STRIDES = 16

    def __init__(self, max_jump_ns: int, behind_ns: int, confirm_packets: int = 5):
        if max_jump_ns <= 0 or behind_ns < 0 or confirm_packets < 1:
            raise ValueError(f'need max_jump_ns > 0, behind_ns >= 0, confirm_packets >= 1; '
                             f'got {max_jump_ns}, {behind_ns}, {confirm_packets}')
        self.max_jump_ns = int(max_jump_ns)
        self.behind_ns = int(behind_ns)
        self.confirm_packets = int(confirm_packets)
        self.rejected = 0
        self.clock_jumps = 0
        self.last_jump_ns = 0
        self.reset()

    def reset(self) -> None:
        """Forget the stream (the next packet anchors a new one); held packets are
        rejected and counted."""
        self.rejected += len(getattr(self, '_run', ()))
        self.high_ns: int | None = None
        self._last_rx = 0.0
        self._run: list[Packet] = []
        self._run_high = 0
        self._run_rx = 0.0
        self._strides: deque[int] = deque(maxlen=self.STRIDES)

    @property
    def held(self) -> int:
        """Packets held while a possible clock jump is being confirmed."""
        return len(self._run)

    def _fits(self, p: Packet, high: int, last_rx: float, slack_ns: int = 0) -> bool:
        pause_ns = max(0, int((p.t_rx - last_rx) * 1e9))
        return (p.t_last <= high + self.max_jump_ns + pause_ns + slack_ns
                and p.t_last >= high - self.behind_ns)

    def stride_ns(self) -> int:
        """The stream's usual advance per accepted packet (median of the last
        :attr:`STRIDES`; 0 before any)."""
        if not self._strides:
            return 0
        return sorted(self._strides)[len(self._strides) // 2]

    def admit(self, p: Packet, skipped: int = 0) -> tuple[list[Packet], bool]:
        """Check one packet; return ``(packets_to_process, re_anchored)``.

        ``skipped``: packets of its publisher known to be lost right before it (sequence
        numbers); their span, at the usual stride, is not a jump."""
        if p.t_last - p.t_first > self.max_jump_ns:  # one packet spanning a "jump"
            self.rejected += 1
            return [], False
        if self.high_ns is None:
            self.high_ns, self._last_rx = p.t_last, p.t_rx
            return [p], False
        slack = 2 * int(skipped) * self.stride_ns() if skipped > 0 else 0
        if self._fits(p, self.high_ns, self._last_rx, slack):
            if self._run:  # the stream went on where it was: the outliers were bad
                self.rejected += len(self._run)
                self._run = []
            if not skipped and p.t_last > self.high_ns:
                self._strides.append(p.t_last - self.high_ns)
            self.high_ns = max(self.high_ns, p.t_last)
            self._last_rx = p.t_rx
            return [p], False
        if self._run and self._fits(p, self._run_high, self._run_rx):
            self._run.append(p)
            self._run_high = max(self._run_high, p.t_last)
        else:  # a new candidate time; an older, different candidate run was bad
            self.rejected += len(self._run)
            self._run = [p]
            self._run_high = p.t_last
        self._run_rx = p.t_rx
        if len(self._run) < self.confirm_packets:
            return [], False
        run, self._run = self._run, []
        self.last_jump_ns = run[0].t_first - self.high_ns
        self.clock_jumps += 1
        self.high_ns, self._last_rx = self._run_high, self._run_rx
        return run, True

    def expire(self, now_rx: float, hold_s: float) -> int:
        """Reject a held run whose last packet came more than ``hold_s`` ago (the stream
        stopped before confirming a jump); return how many were rejected."""
        if self._run and now_rx - self._run_rx > hold_s:
            n = len(self._run)
            self.rejected += n
            self._run = []
            return n
        return 0


class SequenceTracker:
    """Samples lost before the node took them, from publication sequence numbers.

    Args:
        max_tracks: publisher tracks kept per key (the oldest is forgotten beyond it).

    ``lost`` is the total of all gaps; ``tracks_opened`` counts publishers seen.
    """

    def __init__(self, max_tracks: int = 16):
        self.max_tracks = int(max_tracks)
        self._tracks: dict[Any, list[int]] = {}
        self.lost = 0
        self.tracks_opened = 0
        self.unnumbered = 0

    def observe(self, key: Any, seq: int | None) -> int:
        """One sample with publication sequence number ``seq`` from the publisher(s) of
        ``key`` (e.g. the frame id); return the samples it shows lost (0 if none)."""
        if seq is None or int(seq) <= 0:
            self.unnumbered += 1
            return 0
        seq = int(seq)
        lasts = self._tracks.setdefault(key, [])
        best = -1
        for j, last in enumerate(lasts):
            if last < seq and (best < 0 or last > lasts[best]):
                best = j
        if best >= 0 and lasts[best] == seq - 1:
            lasts[best] = seq
            return 0
        if best < 0:
            lasts.append(seq)
            self.tracks_opened += 1
            if len(lasts) > self.max_tracks:
                lasts.remove(min(lasts))
            return 0
        gap = seq - lasts[best] - 1
        lasts[best] = seq
        self.lost += gap
        return gap


def pointcloud2_reader(fallback: Callable[[bytes], Any]) -> Callable[[bytes], Any]:
    """Serialized ``sensor_msgs/PointCloud2`` -> a message the event decoders read.

    Little-endian CDR is parsed by :func:`msg_adapters.cdr.pointcloud2_from_cdr` (a view
    of the bytes, no per-field objects); anything it does not understand goes to
    ``fallback`` (the middleware's full deserialiser), so results never depend on the
    path taken."""
    from msg_adapters.cdr import CdrError, pointcloud2_from_cdr

    def read(raw: bytes) -> Any:
        try:
            return pointcloud2_from_cdr(raw)
        except CdrError:
            return fallback(bytes(raw))
    return read


def serialized_size(msg: Any) -> int:
    """Bytes of a packet as it came: the serialized length of ``bytes`` (a raw
    subscription), else the length of a message's ``data`` (0 without one)."""
    if isinstance(msg, (bytes, bytearray, memoryview)):
        return len(msg)
    data = getattr(msg, 'data', None)
    try:
        return 0 if data is None else len(data)
    except TypeError:
        return 0


class Intake:
    """Decode + stamp check of one packet, every refusal counted by reason.

    Args:
        decode: message -> events (raises an error with a ``reason`` for bad packets).
        guard: the stream's :class:`StampGuard`.
        invalid: the node's counter of refused packets by reason (``bad_stamp`` for the
            guard's rejections).
    """

    def __init__(self, decode: Callable[[Any], np.ndarray], guard: StampGuard,
                 invalid: Counter[str], parse: Callable[[bytes], Any] | None = None):
        self.decode = decode
        self.guard = guard
        self.invalid = invalid
        #: serialized message (``bytes``, from a ``raw=True`` subscription) -> message;
        #: messages that are not bytes are taken as they are
        self.parse = parse
        self.decode_s = 0.0   # time of the last take's decode and stamp check (stages)
        self.guard_s = 0.0

    def _count_guard(self, before: int) -> None:
        if self.guard.rejected != before:
            self.invalid['bad_stamp'] += self.guard.rejected - before

    def _message(self, msg: Any) -> Any:
        """``msg`` parsed by :attr:`parse` when it is serialized bytes, else as it is."""
        if self.parse is not None and isinstance(msg, (bytes, bytearray, memoryview)):
            return self.parse(msg)
        return msg

    def take(self, msg: Any, t_rx: float, skipped: int = 0) -> tuple[list[Packet], bool]:
        """Decode and check one message; return ``(packets_to_process, re_anchored)``.
        ``skipped``: packets of its publisher lost right before it (see
        :meth:`StampGuard.admit`)."""
        t0 = time.perf_counter()
        self.guard_s = 0.0
        try:
            msg = self._message(msg)
            events = self.decode(msg)
        except Exception as exc:  # noqa: BLE001 - the node never dies from input
            self.invalid[getattr(exc, 'reason', type(exc).__name__)] += 1
            self.decode_s = time.perf_counter() - t0
            return [], False
        t1 = time.perf_counter()
        self.decode_s = t1 - t0
        stamp = stamp_ns_of(msg)
        if len(events):
            t_first, t_last = int(events['t'][0]), int(events['t'][-1])
        elif stamp is not None:
            t_first = t_last = stamp
        else:  # an empty stamp-less frame: nothing to place in time
            return [], False
        before = self.guard.rejected
        out = self.guard.admit(Packet(events, stamp, t_rx, t_first, t_last), skipped)
        self._count_guard(before)
        self.guard_s = time.perf_counter() - t1
        return out

    def continues(self, msg: Any, within_ns: int) -> bool:
        """Whether ``msg``'s header stamp continues the guard's stream: not behind its
        latest time by more than ``guard.behind_ns`` and at most ``within_ns`` past it
        (a packet delayed on its way, not a new stream). False before any stream, for a
        message without a stamp and for one that cannot be parsed (:meth:`take` then
        counts it)."""
        high = self.guard.high_ns
        if high is None:
            return False
        try:
            stamp = stamp_ns_of(self._message(msg))
        except Exception:  # noqa: BLE001 - take() refuses and counts it
            return False
        return stamp is not None and high - self.guard.behind_ns <= stamp <= high + within_ns

    def expire(self, now_rx: float, hold_s: float) -> None:
        before = self.guard.rejected
        self.guard.expire(now_rx, hold_s)
        self._count_guard(before)

    def reset(self) -> None:
        before = self.guard.rejected
        self.guard.reset()
        self._count_guard(before)


@dataclass(frozen=True)
class Run:
    """Consecutive accepted packets handed to the engine as one push.

    Attributes:
        events: (E,) ``EVENT_DTYPE``, the packets' events concatenated in order (empty
            for a run of one empty packet).
        stamp_ns: the first packet's header stamp (None: stamp-less frames).
        t_rx: the first (oldest) packet's receipt time (``time.perf_counter`` s).
        advance_ns: stamp of empty packets after the last event (None: none): stream
            time the engine is moved to after ``events``.
        packets: packets merged into it.
    """

    events: np.ndarray
    stamp_ns: int | None
    t_rx: float
    advance_ns: int | None
    packets: int


class RunBuilder:
    """Merges a backlog of accepted packets into runs, so the engine is pushed once per
    run instead of once per packet, with the bins, decisions and alarm of packet-by-packet
    pushes.

    Args:
        gap_ns: a packet whose first event lies more than this after the run's latest
            time (event or empty packet stamp) starts a new run (keep it below the
            engine's stream restart gap minus its lag, so the engine sees every gap that
            restarts its stream).
        merge_empty: empty packets after a run's first event only move its stream time
            (``advance_ns``) instead of being pushed alone. Exact for an engine whose
            bins close on stream time (the slip engine); a run never starts with one (an
            empty first packet would anchor a stream that is not yet started) and a packet
            whose events start before such a stamp starts a new run (its events would be
            late packet by packet).

    :meth:`add` returns the runs completed by a packet, :meth:`finish` the last one.
    """

    def __init__(self, gap_ns: int, merge_empty: bool):
        self.gap_ns = int(gap_ns)
        self.merge_empty = bool(merge_empty)
        self._parts: list[np.ndarray] = []
        self._stamp: int | None = None
        self._t_rx = 0.0
        self._last_t: int | None = None
        self._advance: int | None = None
        self._n = 0

    def _close(self) -> list[Run]:
        if not self._n:
            return []
        from msg_adapters.events import concat_events
        ev = self._parts[0] if len(self._parts) == 1 else concat_events(self._parts)
        run = Run(ev, self._stamp, self._t_rx, self._advance, self._n)
        self._parts, self._advance, self._last_t, self._n = [], None, None, 0
        return [run]

    def finish(self) -> list[Run]:
        """The run being built (``[]`` when none); the next packet starts a new one."""
        return self._close()

    def add(self, p: Packet) -> list[Run]:
        """One accepted packet; return the runs it completed (oldest first)."""
        if not len(p.events):
            if self.merge_empty and self._last_t is not None and p.stamp_ns is not None:
                self._advance = p.stamp_ns if self._advance is None else max(
                    self._advance, p.stamp_ns)
                self._last_t = max(self._last_t, p.stamp_ns)
                self._n += 1
                return []
            out = self._close()
            return out + [Run(p.events, p.stamp_ns, p.t_rx, None, 1)]
        out: list[Run] = []
        if self._last_t is not None and (p.t_first - self._last_t > self.gap_ns or (
                self._advance is not None and p.t_first < self._advance)):
            out = self._close()
        if not self._n:
            self._stamp, self._t_rx = p.stamp_ns, p.t_rx
        self._parts.append(p.events)
        self._advance = None   # the events come at or after it: they move time further
        self._last_t = p.t_last if self._last_t is None else max(self._last_t, p.t_last)
        self._n += 1
        return out
