"""``lsn-ros bench soak``: both model nodes fed for minutes of sensor time.

``classifier`` and ``slip_detector`` run as their own processes (shipped default models
unless ``--objects-ckpt`` / ``--slip-ckpt``) on a domain id of our own with loopback-only
discovery (:mod:`lsn_ros.rosenv`). This process publishes the packets of synthetic bags
(``lsn_ros.data.synth.make``, written with rosbags and read back) at ``--rate`` x real
time, looped with the stamps moved forward so the sensor time only grows:

* **classifier** (``grasp_mode:=topic``, the mode recommended for manipulation stacks):
  the objects bag's grasp windows one after another; ``grasp_active`` goes True/False in
  the middle of the gap between windows (a gripper closes before contact and releases
  after it), so a window's packets never race its control message.
* **slip_detector**: the slip bag's packets as one continuous stream: every packet slot
  (2 ms) without a bag packet gets an empty packet, as a streaming driver sends, and a
  short empty tail closes the last bins. The node is started with ``quiet_reset_s:=5``
  (see ``--quiet-reset-s``) so a publisher stalled by a busy machine is not taken for a
  sensor that stopped (that would restart the windows and change the decision count).

Reported per node (printed table + ``--json``):

* **RSS** of the node's processes (its process group), sampled every ``--sample-s``:
  start, peak, the median over the first and the last minute of sensor time (quarters
  of the run when it is shorter than 4 min) and the growth between them.
* **decisions made vs expected**. Expected is computed from the fed data: classifier -
  the same :class:`~lsn_ros.engine.ClassifierEngine` run here on every distinct window
  (open at the window's first non-empty packet, close at grasp release), times the
  repetitions; final decisions = windows fed. Slip detector - the engine's decision
  schedule (:func:`expected_slip_decisions`) on the bins the stream closed (the
  :class:`~lsn_ros.data.binning.StreamBinner` rule).
* **losses**: packets sent here vs the node's ``/diagnostics`` counters (received,
  processed, dropped by the queue, invalid by reason, lost before the node when the
  node reports it, late events); ``unexplained`` = sent - processed - dropped - lost.
  Every other numeric diagnostics key is kept under ``counters``; keys the bench does
  not know never break it.

``--short`` (a few seconds of sensor time at 1x) is what ``test/test_bench_soak.py`` runs:
it checks the accounting, not timing. Goals: RSS growth <= 5 % over >= 10 min
of sensor time, no unexplained loss, <= 200 MB per model node.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import json
import math
import os
from pathlib import Path
import struct
import subprocess
import tempfile
import threading
import time
from typing import Any, Callable, Iterator

S = 1_000_000_000
GOALS = {'rss_growth_pct': 5.0, 'rss_mb_per_model_node': 200.0, 'unexplained_loss': 0,
         'sensor_s': 600.0}
NODES = ('classifier', 'slip_detector')
#: header.stamp (int32 sec, uint32 nanosec) right after the 4-byte CDR encapsulation
_STAMP = struct.Struct('<iI')
_CDR_LE = b'\x00\x01'
SHORT_SENSOR_S = 5.0
#: default playback speed (x real time); ``--rate 4`` is the headroom goal
DEFAULT_RATE = 1.0
#: diagnostics keys that count packets lost before the node took them;
#: any other integer key with "lost" in its name (and no ".") counts too
LOST_KEYS = ('packets_lost_before_node', 'packets_lost', 'lost_before_node')


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument('--sensor-s', type=float, default=GOALS['sensor_s'],
                   help='sensor time fed to each node (s; default 600 = 10 min)')
    p.add_argument('--rate', type=float, default=None,
                   help=f'playback speed x real time (default {DEFAULT_RATE:g}; --short: 1). '
                   'Up to 10 on '
                   'a machine where the nodes keep up; a node that falls behind shows a '
                   'growing queue and, past its bounds, counted drops')
    p.add_argument('--short', action='store_true',
                   help=f'{SHORT_SENSOR_S:g} s of sensor time at 1x: the accounting check '
                   'the test suite runs')
    p.add_argument('--seed', type=int, default=0, help='synthetic data seed')
    p.add_argument('--objects-ckpt', default='', help='classifier checkpoint (default: '
                   'the shipped models/objects.pt)')
    p.add_argument('--slip-ckpt', default='', help='slip checkpoint (default models/slip.pt)')
    p.add_argument('--nodes', nargs='+', default=list(NODES), choices=NODES,
                   help='which nodes to feed')
    p.add_argument('--slip-episodes', type=int, default=4,
                   help='slip bag: episodes per class (looped)')
    p.add_argument('--quiet-reset-s', type=float, default=5.0,
                   help='slip_detector quiet_reset_s (wall-clock silence that restarts '
                   'its windows; larger than any publisher stall)')
    p.add_argument('--sample-s', type=float, default=1.0, help='RSS sampling period (s)')
    p.add_argument('--start-timeout-s', type=float, default=180.0,
                   help='give up when a node is not up after this long')
    p.add_argument('--drain-timeout-s', type=float, default=120.0,
                   help='after the feed, wait this long for the nodes to catch up')
    p.add_argument('--node-env', action='append', default=[], metavar='KEY=VALUE',
                   help='extra environment variable for the node processes (repeatable; '
                   'e.g. MALLOC_ARENA_MAX=2 to compare allocator settings)')
    p.add_argument('--node-param', action='append', default=[], metavar='NAME:=VALUE',
                   help='extra ROS parameter for both node processes (repeatable; e.g. '
                   'inline_decisions:=false)')
    p.add_argument('--json', default='', help='write the results here')
    p.add_argument('--log-dir', default='', help='keep the node logs here')


# --------------------------------------------------------------------------- feeds
@dataclass
class Packet:
    """One distinct bag packet: CDR bytes and its event times relative to its stamp."""

    raw: bytes
    stamp_ns: int
    n_events: int
    t_min_ns: int = 0     # first / last event time minus the stamp
    t_max_ns: int = 0


@dataclass
class FeedStats:
    """What a feed thread did (read by the main thread; ints are atomic enough)."""

    sent: int = 0
    controls: int = 0
    windows: int = 0
    sensor_ns: int = 0          # sensor time fed so far
    max_behind_s: float = 0.0   # worst lateness of a publish against the paced schedule
    slipped_s: float = 0.0      # how far the schedule moved on (see _play)
    wall_s: float = 0.0
    done: bool = False
    error: str = ''
    t0_ns: int | None = None    # stream start (first non-empty packet: min(stamp, event))
    t_high_ns: int | None = None  # latest event time or empty-packet stamp sent


def _restamp(raw: bytes, stamp_ns: int) -> bytes:
    buf = bytearray(raw)
    _STAMP.pack_into(buf, 4, *divmod(int(stamp_ns), S))
    return bytes(buf)


def _read_packets(bag: Path) -> list[Packet]:
    """The bag's event packets in time order, with their event time spans."""
    from msg_adapters.cdr import pointcloud2_from_cdr
    from msg_adapters.pointcloud import pointcloud2_to_events, stamp_to_ns

    from lsn_ros.data import bags
    out = []
    for _, _, _, raw in bags.iter_raw_messages(bag, [bags.EVENT_TOPIC]):
        raw = bytes(raw)
        if raw[:2] != _CDR_LE:
            raise RuntimeError(f'{bag}: packets are not little-endian CDR')
        msg = pointcloud2_from_cdr(raw)
        stamp = stamp_to_ns(msg.header.stamp)
        ev = pointcloud2_to_events(msg)
        pk = Packet(raw, stamp, len(ev))
        if len(ev):
            pk.t_min_ns = int(ev['t'].min()) - stamp
            pk.t_max_ns = int(ev['t'].max()) - stamp
        out.append(pk)
    return out


class ObjectsFeed:
    """Grasp windows of the objects bag, repeated ``n_windows`` times in all.

    Items: ``(t_ns, 'grasp', bool)`` and ``(t_ns, 'pk', Packet)``.
    """

    def __init__(self, bag: Path, n_windows: int):
        from lsn_ros.data import bags
        packets = _read_packets(bag)
        wins = bags.read_windows(bag)
        if not wins:
            raise RuntimeError(f'{bag}: no grasp windows')
        self.windows = []          # (start, end, label, [packets])
        for w in wins:
            end = int(w.end_ns)
            self.windows.append((int(w.start_ns), end, w.label,
                                 [pk for pk in packets if w.start_ns <= pk.stamp_ns < end]))
        starts = [w[0] for w in self.windows]
        self.gap_ns = (starts[1] - self.windows[0][1]) if len(starts) > 1 else S // 2
        self.period_ns = (self.windows[-1][1] + self.gap_ns) - starts[0]
        self.n_windows = int(n_windows)
        self.t_first = starts[0]

    def sensor_s(self) -> float:
        k, r = divmod(self.n_windows, len(self.windows))
        span = k * self.period_ns + sum(w[1] - w[0] + self.gap_ns for w in self.windows[:r])
        return span / S

    def items(self) -> Iterator[tuple[int, str, Any]]:
        half = self.gap_ns // 2
        for i in range(self.n_windows):
            k, j = divmod(i, len(self.windows))
            start, end, _, pks = self.windows[j]
            off = k * self.period_ns
            yield start + off - half, 'grasp', True
            for pk in pks:
                yield pk.stamp_ns + off, 'pk', pk
            yield end + off + half, 'grasp', False

    def expected(self, ckpt: str) -> dict[str, int]:
        """Decisions the node's engine makes on the fed windows (the same
        :class:`~lsn_ros.engine.ClassifierEngine`, run here once per distinct window)."""
        from msg_adapters.cdr import pointcloud2_from_cdr

        from lsn_ros import engine as eng
        from lsn_ros import serving
        from lsn_ros.nodes.common import make_event_decoder
        ck = serving.load_for_sensor(serving.resolve_checkpoint(ckpt, 'objects'))
        engine = eng.ClassifierEngine(ck.model, list(ck.classes), ck.binning,
                                      publish_every=1,
                                      lag_ns=serving.default_lag_ns(ck.layout, -1.0, ck.binning))
        decode = make_event_decoder(ck.layout)
        per_window = []
        for _, _, _, pks in self.windows:
            n = finals = 0
            opened = False
            for pk in pks:
                ev = decode(pointcloud2_from_cdr(pk.raw))
                if not opened and len(ev):
                    engine.start(min(pk.stamp_ns, int(ev['t'][0])))
                    opened = True
                if engine.active:
                    decs = engine.push(ev)
                    n += len(decs)
                    finals += sum(d.final for d in decs)
            dec = engine.stop()
            if dec is not None:
                n, finals = n + 1, finals + 1
            per_window.append((n, finals))
        k, r = divmod(self.n_windows, len(self.windows))
        tot = [k * a + sum(x[i] for x in per_window[:r])
               for i, a in enumerate((sum(x[0] for x in per_window),
                                      sum(x[1] for x in per_window)))]
        return {'decisions': tot[0], 'finals': tot[1], 'windows': self.n_windows}


class SlipFeed:
    """The slip bag as one continuous stream, looped, for ``sensor_s`` seconds: every
    packet slot without a bag packet gets an empty packet; an empty tail of
    ``tail_ns`` closes the last bins."""

    def __init__(self, bag: Path, sensor_s: float, slot_ns: int, tail_ns: int,
                 gap_ns: int = S // 2):
        from msg_adapters.cdr import pointcloud2_to_cdr
        from msg_adapters.events import empty_events
        self.packets = _read_packets(bag)
        if not self.packets:
            raise RuntimeError(f'{bag}: no event packets')
        self.slot_ns = int(slot_ns)
        first = self.packets[0].stamp_ns // self.slot_ns * self.slot_ns
        last = self.packets[-1].stamp_ns // self.slot_ns * self.slot_ns
        self.t_first = first
        # one loop: the bag's slots plus a gap, a whole number of slots
        self.period_ns = (last - first) + (-(-int(gap_ns) // self.slot_ns) + 1) * self.slot_ns
        self.sensor_ns = int(sensor_s * S)
        self.tail_ns = int(tail_ns)
        self._empty = pointcloud2_to_cdr(empty_events(), frame_id='finger0', stamp_ns=first)
        self._empty_pk = Packet(self._empty, 0, 0)
        by_slot: dict[int, list[Packet]] = {}
        for pk in self.packets:
            by_slot.setdefault((pk.stamp_ns - first) // self.slot_ns, []).append(pk)
        self._by_slot = by_slot

    def sensor_s(self) -> float:
        return (self.sensor_ns + self.tail_ns) / S

    def items(self) -> Iterator[tuple[int, str, Any]]:
        n_slots = self.period_ns // self.slot_ns
        total = -(-self.sensor_ns // self.slot_ns)
        tail = -(-self.tail_ns // self.slot_ns)
        for s in range(total + tail):
            k, j = divmod(s, n_slots)
            pks = self._by_slot.get(j) if s < total else None
            if pks:
                for pk in pks:
                    yield pk.stamp_ns + k * self.period_ns, 'pk', pk
            else:
                yield self.t_first + s * self.slot_ns, 'pk', self._empty_pk


def expected_slip_decisions(n_bins: int, window: int, stride: int, decision: str
                            ) -> int | None:
    """Decisions :class:`~lsn_ros.engine.SlipEngine` makes on a stream of ``n_bins``
    closed bins (one stream, no restart).

    ``'stream'``: every ``stride``-th bin once the older streamer has seen at least half
    a window (bins k with k % stride == 0 and k >= window // 2); ``'window'``: bins
    window, window + stride, ...; None for a decision mode this bench does not know.
    """
    if decision == 'stream':
        half = window // 2
        return max(0, n_bins // stride - (half - 1) // stride) if n_bins >= half else 0
    if decision == 'window':
        return (n_bins - window) // stride + 1 if n_bins >= window else 0
    return None


#: a feed more than this late (its own thread was not scheduled) moves its schedule on
#: instead of sending the missed packets in one burst (a real sensor does not burst)
SLIP_AFTER_S = 0.02


def _play(items: Iterator[tuple[int, str, Any]], rate: float, stats: FeedStats,
          publish: Callable[[bytes], None], grasp: Callable[[bool], None] | None) -> None:
    """Publish ``items`` paced at ``rate`` x sensor time. Late by up to
    :data:`SLIP_AFTER_S` it catches up; later, the schedule slips by the excess (counted
    in ``stats.slipped_s``), so a stalled publisher never floods the node."""
    try:
        wall0 = time.perf_counter()
        t_first: int | None = None
        for t, kind, payload in items:
            if t_first is None:
                t_first = t
            due = wall0 + (t - t_first) / S / rate
            now = time.perf_counter()
            if due > now:
                time.sleep(due - now)
            else:
                stats.max_behind_s = max(stats.max_behind_s, now - due)
                if now - due > SLIP_AFTER_S:
                    stats.slipped_s += now - due - SLIP_AFTER_S
                    wall0 += now - due - SLIP_AFTER_S
            if kind == 'pk':
                publish(_restamp(payload.raw, t))
                stats.sent += 1
                if payload.n_events:
                    lo, hi = t + payload.t_min_ns, t + payload.t_max_ns
                    if stats.t0_ns is None:
                        stats.t0_ns = min(t, lo)
                    stats.t_high_ns = hi if stats.t_high_ns is None else max(
                        stats.t_high_ns, hi)
                elif stats.t_high_ns is not None:
                    stats.t_high_ns = max(stats.t_high_ns, t)
            else:
                grasp(bool(payload))
                stats.controls += 1
                stats.windows += int(not payload)
            stats.sensor_ns = t - t_first
        stats.wall_s = time.perf_counter() - wall0
    except Exception as exc:  # noqa: BLE001 - reported by the main thread
        stats.error = repr(exc)
    finally:
        stats.done = True


# --------------------------------------------------------------------------- memory
def group_rss_mb(pgid: int) -> float:
    """Resident memory (MB) of every process in process group ``pgid`` (a node started
    with its own session; the ROS wheels' bootstrap may re-exec or spawn)."""
    total = 0
    for d in os.listdir('/proc'):
        if not d.isdigit():
            continue
        try:
            with open(f'/proc/{d}/stat') as f:
                stat = f.read()
            if int(stat.rsplit(')', 1)[1].split()[2]) != pgid:
                continue
            with open(f'/proc/{d}/status') as f:
                for line in f:
                    if line.startswith('VmRSS:'):
                        total += int(line.split()[1])
                        break
        except (OSError, ValueError, IndexError):
            continue
    return total / 1024.0


def memory_mb(pid: int) -> dict[str, float]:
    """RSS, PSS (shared pages split between the processes that map them) and USS
    (private pages: what stopping the process frees) of one process, from
    ``/proc/<pid>/smaps_rollup``; empty when unreadable."""
    out: dict[str, float] = {}
    try:
        with open(f'/proc/{pid}/smaps_rollup') as f:
            for line in f:
                k, _, rest = line.partition(':')
                if k in ('Rss', 'Pss', 'Private_Clean', 'Private_Dirty', 'Anonymous'):
                    out[k] = int(rest.split()[0]) / 1024.0
    except (OSError, ValueError, IndexError):
        return {}
    return {'rss_mb': out.get('Rss', 0.0), 'pss_mb': out.get('Pss', 0.0),
            'uss_mb': out.get('Private_Clean', 0.0) + out.get('Private_Dirty', 0.0),
            'anon_mb': out.get('Anonymous', 0.0)}


def _median(xs: list[float]) -> float | None:
    if not xs:
        return None
    s = sorted(xs)
    m = len(s) // 2
    return s[m] if len(s) % 2 else 0.5 * (s[m - 1] + s[m])


def rss_summary(samples: list[tuple[float, float, float]]) -> dict[str, Any]:
    """``samples``: ``(wall_s, sensor_s, rss_mb)``. First vs last minute of sensor time
    (vs first and last quarter when the run is shorter than 4 minutes)."""
    if not samples:
        return {'samples': 0}
    fed = max(s[1] for s in samples)
    win = 60.0 if fed >= 240.0 else fed / 4.0
    first = [r for _, t, r in samples if t <= win]
    last = [r for _, t, r in samples if t >= fed - win]
    a, b = _median(first), _median(last)
    growth = None if not a or b is None else 100.0 * (b - a) / a
    return {'samples': len(samples), 'start_mb': samples[0][2],
            'peak_mb': max(s[2] for s in samples), 'end_mb': samples[-1][2],
            'window_s': win, 'first_mb': a, 'last_mb': b, 'growth_pct': growth}


# --------------------------------------------------------------------------- accounting
def _int(d: dict[str, str], key: str) -> int | None:
    try:
        return int(float(d[key]))
    except (KeyError, ValueError, TypeError):
        return None


def losses(d: dict[str, str], sent: int) -> dict[str, Any]:
    """Loss accounting from one ``/diagnostics`` status (unknown keys are kept, never
    required)."""
    counters = {}
    for k, v in d.items():
        if k.startswith('_'):
            continue
        try:
            f = float(v)
        except (TypeError, ValueError):
            continue
        if f == int(f) and not any(s in k for s in ('_ms', '_per_s', 'latency')):
            counters[k] = int(f)
    lost = next((counters[k] for k in LOST_KEYS if k in counters), None)
    if lost is None:
        extra = [v for k, v in counters.items() if 'lost' in k and '.' not in k]
        lost = sum(extra) if extra else None
    processed = counters.get('packets_processed')
    dropped = counters.get('packets_dropped_queue_full', 0)
    out: dict[str, Any] = {
        'sent': sent, 'received': counters.get('packets_received'),
        'processed': processed, 'dropped_queue': dropped,
        'lost_before_node': lost,
        'invalid': counters.get('invalid_packets', 0),
        'invalid_by_reason': {k[len('invalid.'):]: v for k, v in counters.items()
                              if k.startswith('invalid.')},
        'late_events': counters.get('late_events', 0),
        'queue_high_water': counters.get('queue_high_water'),
        'counters': counters}
    # packets that never reached the node's queue (DDS history overwritten, best-effort
    # losses): what the node's lost-before-node counter should have counted
    out['missing_before_node'] = None if processed is None else sent - processed - dropped
    out['unexplained'] = None if processed is None else \
        sent - processed - dropped - (lost or 0)
    return out


# --------------------------------------------------------------------------- run
@dataclass
class _NodeRun:
    name: str
    proc: subprocess.Popen
    log: Any
    topic: str
    feed: Any
    stats: FeedStats = field(default_factory=FeedStats)
    rss: list[tuple[float, float, float]] = field(default_factory=list)
    outputs: dict[str, list] = field(default_factory=dict)
    thread: threading.Thread | None = None
    memory: dict[str, float] = field(default_factory=dict)


def _start(name: str, topic: str, extra: list[str], env: dict[str, str], log_dir: str
           ) -> tuple[subprocess.Popen, Any]:
    from lsn_ros.nodes.probe import start_node
    log: Any = subprocess.DEVNULL
    if log_dir:
        os.makedirs(log_dir, exist_ok=True)
        log = open(os.path.join(log_dir, f'soak_{name}.log'), 'w')
    args = ['-r', f'tactile/events:={topic}', '-p', 'diagnostics_period_s:=0.5', *extra]
    return start_node(name, *args, env=env, log=log), log


def _diag_after(probe: Any, node: str, t: float, timeout: float) -> dict[str, str]:
    """The first ``/diagnostics`` status of ``node`` received after ``t`` (perf_counter)."""
    probe.wait_for(lambda: float(probe.diagnostics.get(node, {}).get('_t', 0.0)) > t,
                   timeout=timeout)
    return probe.diag(node)


def _drain(probe: Any, run: _NodeRun, timeout: float, period: float = 0.5) -> bool:
    """Wait until the node has taken everything it will get: its queue is empty and
    what it processed, dropped or counted as lost covers what was sent, or nothing
    changed for three diagnostics periods."""
    deadline = time.monotonic() + timeout
    last, still = None, 0
    while time.monotonic() < deadline:
        d = _diag_after(probe, run.name, time.perf_counter(), 3 * period + 2.0)
        acc = losses(d, run.stats.sent)
        if acc['processed'] is None:
            return False
        queued = _int(d, 'queue_depth') or 0
        covered = acc['processed'] + acc['dropped_queue'] + (acc['lost_before_node'] or 0)
        if queued == 0 and covered >= run.stats.sent:
            return True
        key = (acc['processed'], queued)
        still = still + 1 if key == last and queued == 0 else 0
        if still >= 3:
            return True
        last = key
    return False


def _report_node(run: _NodeRun, d: dict[str, str], expected: dict[str, Any]
                 ) -> dict[str, Any]:
    acc = losses(d, run.stats.sent)
    made = _int(d, 'decisions')
    res: dict[str, Any] = {
        'node': run.name, 'model': d.get('model', '?'),
        'sensor_s_fed': run.stats.sensor_ns / S, 'feed_wall_s': run.stats.wall_s,
        'publisher_max_behind_s': run.stats.max_behind_s,
        'publisher_slipped_s': run.stats.slipped_s,
        'rss': rss_summary(run.rss), 'rss_samples': run.rss, 'memory_end': run.memory,
        'decisions': {'made': made, **expected,
                      'outputs_received': {k: len(v) for k, v in run.outputs.items()}},
        'losses': acc}
    exp = expected.get('expected')
    # the expectation holds for a node that processed every packet sent
    res['decisions']['every_packet_processed'] = acc['processed'] == run.stats.sent
    res['decisions']['ok'] = exp is not None and made == exp and \
        expected.get('finals_expected') in (None, expected.get('finals_made'))
    res['ok_no_unexplained_loss'] = acc['unexplained'] == 0
    return res


def _rate_and_sensor_s(args: argparse.Namespace) -> tuple[float, float]:
    """The playback speed (x real time) and sensor time per node (s) ``args`` ask for:
    ``--short`` means 1x and :data:`SHORT_SENSOR_S` unless ``--rate`` / ``--sensor-s``
    say otherwise."""
    rate = args.rate if args.rate is not None else (1.0 if args.short else DEFAULT_RATE)
    sensor_s = SHORT_SENSOR_S if args.short and args.sensor_s == GOALS['sensor_s'] \
        else args.sensor_s
    return rate, sensor_s


def _node_env(base: dict[str, str], node_env: list[str]) -> dict[str, str] | None:
    """``base`` with every ``KEY=VALUE`` of ``node_env`` added (in place); None, after
    printing why, for an entry that is not ``KEY=VALUE`` or sets a ``ROS_*`` key (the
    bench owns those: domain and discovery)."""
    for kv in node_env:
        k, sep, v = kv.partition('=')
        if not sep or not k or k.startswith('ROS_'):
            print(f'bench soak: --node-env wants KEY=VALUE (not ROS_*), got {kv!r}')
            return None
        base[k] = v
    return base


def _objects_feed(args: argparse.Namespace, sensor_s: float, tmp: str
                  ) -> tuple[ObjectsFeed, dict[str, Any]]:
    """The classifier's feed (a synthetic objects bag written under ``tmp``, whole grasp
    windows covering ``sensor_s``: a few % short of it rather than one window over) and
    its expected decisions (``expected``, ``finals_expected``, ``windows_fed``)."""
    from lsn_ros.data import synth
    bag = synth.make('objects', tmp, seed=args.seed, per_class=1)
    f = ObjectsFeed(bag, 1)
    per = f.period_ns / len(f.windows) / S
    f.n_windows = max(1, math.ceil(sensor_s / per - 0.15))
    ex = f.expected(args.objects_ckpt)
    return f, {'expected': ex['decisions'], 'finals_expected': ex['finals'],
               'windows_fed': ex['windows']}


def _slip_feed(args: argparse.Namespace, sensor_s: float, tmp: str
               ) -> tuple[SlipFeed, dict[str, Any]]:
    """The slip detector's feed (a synthetic slip bag written under ``tmp`` as one
    stream of ``sensor_s``; the packet slot is the bag's smallest packet spacing of at
    least one bin, in whole bins; the empty tail is the model's lag plus three bins) and
    what its expectation needs later (``bin_ns``, ``lag_ns``)."""
    from lsn_ros import serving
    from lsn_ros.data import synth
    bag = synth.make('slip', tmp, seed=args.seed, per_class=args.slip_episodes)
    ck = serving.load_for_sensor(serving.resolve_checkpoint(args.slip_ckpt, 'slip'))
    bin_ns = int(round(ck.binning.bin_duration_s * S))
    lag_ns = serving.default_lag_ns(ck.layout, -1.0, ck.binning)
    pk = _read_packets(bag)
    slot = min((b.stamp_ns - a.stamp_ns for a, b in zip(pk, pk[1:])
                if b.stamp_ns - a.stamp_ns >= bin_ns), default=2 * bin_ns)
    slot = max(bin_ns, slot // bin_ns * bin_ns)
    return (SlipFeed(bag, sensor_s, slot, lag_ns + 3 * bin_ns),
            {'bin_ns': bin_ns, 'lag_ns': lag_ns})


def _node_args(args: argparse.Namespace, name: str) -> list[str]:
    """The ROS arguments node ``name`` is started with beyond :func:`_start`'s own:
    its checkpoint when given, ``grasp_mode:=topic`` on the soak's grasp topic
    (classifier) or ``quiet_reset_s`` (slip detector), then every ``--node-param``."""
    ckpt = args.objects_ckpt if name == 'classifier' else args.slip_ckpt
    extra = ['-p', f'checkpoint:={ckpt}'] if ckpt else []
    if name == 'classifier':
        extra += ['-p', 'grasp_mode:=topic', '-r', 'grasp_active:=/soak/classifier/grasp']
    else:
        extra += ['-p', f'quiet_reset_s:={args.quiet_reset_s}']
    for prm in args.node_param:
        extra += ['-p', prm]
    return extra


@dataclass
class _Wiring:
    """The probe's publishers: one event publisher per node (``pubs``) and the
    classifier's grasp publisher (None without a classifier)."""

    pubs: dict[str, Any]
    grasp: Any = None


def _wire(probe: Any, runs: dict[str, _NodeRun]) -> _Wiring:
    """Publishers for every node's input on ``probe`` and subscriptions to its outputs
    (stored in ``run.outputs``: ``final_class`` and ``object_class`` for the classifier,
    ``slip_probability`` for the slip detector)."""
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import Bool, Float32, String
    wiring = _Wiring({})
    for name, r in runs.items():
        wiring.pubs[name] = probe.publisher(r.topic, PointCloud2, depth=5000)
        if name == 'classifier':
            wiring.grasp = probe.publisher('/soak/classifier/grasp', Bool, depth=100)
            r.outputs['final_class'] = probe.subscribe('/classifier/final_class', String,
                                                       depth=1000)
            r.outputs['object_class'] = probe.subscribe('/classifier/object_class',
                                                        String, depth=1000)
        else:
            r.outputs['slip_probability'] = probe.subscribe(
                '/slip_detector/slip_probability', Float32, depth=1000)
    return wiring


def _wait_up(probe: Any, runs: dict[str, _NodeRun], wiring: _Wiring, timeout: float
             ) -> None:
    """Wait until every node publishes diagnostics and subscribes to its inputs, then
    one more second for the output subscriptions to match.

    Raises:
        RuntimeError: a node exited or sent no diagnostics within ``timeout`` s.
    """
    def up() -> bool:
        for name, r in runs.items():
            if r.proc.poll() is not None:
                return True
            if name not in probe.diagnostics or \
                    wiring.pubs[name].get_subscription_count() < 1:
                return False
            if name == 'classifier' and wiring.grasp.get_subscription_count() < 1:
                return False
        return True
    t_start = time.perf_counter()
    probe.wait_for(up, timeout=timeout)
    for name, r in runs.items():
        if r.proc.poll() is not None or name not in probe.diagnostics:
            raise RuntimeError(f'{name} did not come up within {timeout:g} '
                               f's (exit code {r.proc.poll()}; --log-dir keeps its log)')
    print(f'  nodes up after {time.perf_counter() - t_start:.1f} s; feeding', flush=True)
    time.sleep(1.0)  # let the outputs' subscriptions match too


def _start_feeds(runs: dict[str, _NodeRun], wiring: _Wiring, rate: float) -> None:
    """Take each node's first RSS sample (at wall and sensor time 0) and start its feed
    thread (:func:`_play` at ``rate`` x real time)."""
    from std_msgs.msg import Bool
    for name, r in runs.items():
        r.rss.append((0.0, 0.0, group_rss_mb(r.proc.pid)))
        grasp = (lambda v: wiring.grasp.publish(Bool(data=v))) if name == 'classifier' \
            else None
        r.thread = threading.Thread(target=_play, name=f'soak_{name}', daemon=True,
                                    args=(r.feed.items(), rate, r.stats,
                                          wiring.pubs[name].publish, grasp))
        r.thread.start()


def _sample_until_fed(probe: Any, runs: dict[str, _NodeRun], t0: float, sample_s: float
                      ) -> None:
    """Sample every node's RSS each ``sample_s`` s (``(wall s since t0, sensor s fed,
    MB)``) until every feed is done, printing progress every 30 s.

    Raises:
        RuntimeError: a node exited, or a feed thread failed.
    """
    next_print = t0 + 30.0
    while any(not r.stats.done for r in runs.values()):
        time.sleep(sample_s)
        now = time.perf_counter()
        for r in runs.values():
            if r.proc.poll() is not None:
                raise RuntimeError(f'{r.name} exited with code {r.proc.returncode} '
                                   'during the soak')
            r.rss.append((now - t0, r.stats.sensor_ns / S, group_rss_mb(r.proc.pid)))
        if now >= next_print:
            next_print = now + 30.0
            print('  ' + '; '.join(
                f'{r.name}: {r.stats.sensor_ns / S:.0f} s fed, RSS {r.rss[-1][2]:.0f} MB, '
                f'queue {probe.diag(r.name).get("queue_depth", "?")}'
                for r in runs.values()), flush=True)
    for r in runs.values():
        if r.stats.error:
            raise RuntimeError(f'feeding {r.name} failed: {r.stats.error}')


def _drain_all(probe: Any, runs: dict[str, _NodeRun], t0: float, timeout: float) -> None:
    """Let every node catch up (:func:`_drain`, saying so when one does not within
    ``timeout`` s), then take its last RSS sample and its end-of-run memory, and wait a
    second for the last decisions' messages."""
    for name, r in runs.items():
        if not _drain(probe, r, timeout):
            print(f'  {name}: did not catch up within {timeout:g} s', flush=True)
        r.rss.append((time.perf_counter() - t0, r.stats.sensor_ns / S,
                      group_rss_mb(r.proc.pid)))
        r.memory = memory_mb(r.proc.pid)
    time.sleep(1.0)  # the last decisions' messages


def _expected_at_end(run: _NodeRun, d: dict[str, str], expected: dict[str, Any]
                     ) -> dict[str, Any]:
    """``expected`` completed with what the node's final diagnostics ``d`` and outputs
    tell: the slip detector's closed bins and expected decisions (None for an unknown
    decision mode or missing ``window_bins`` / ``stride``), the classifier's final
    decisions received."""
    ex = dict(expected)
    if run.name == 'slip_detector':
        st = run.stats
        window, stride = _int(d, 'window_bins'), _int(d, 'stride')
        n_bins = 0 if st.t0_ns is None or st.t_high_ns is None else max(
            0, (st.t_high_ns - ex['lag_ns'] - st.t0_ns) // ex['bin_ns'])
        ex['bins_closed'] = n_bins
        ex['expected'] = None if window is None or stride is None else \
            expected_slip_decisions(n_bins, window, stride, d.get('decision', ''))
    else:
        ex['finals_made'] = len(run.outputs['final_class'])
    return ex


def _soak(args: argparse.Namespace, rate: float, sensor_s: float, env: dict[str, str],
          domain: int, results: dict[str, Any]) -> None:
    """Build the feeds, start and wire the nodes, feed them, drain them and put each
    node's :func:`_report_node` in ``results[name]``. Stops every node it started and
    removes its temporary bags, whatever happens.

    Raises:
        RuntimeError: a node did not come up, exited, or its feed failed.
    """
    from lsn_ros.nodes.probe import Probe, stop_node
    tmp = tempfile.TemporaryDirectory(prefix='lsn_soak_')
    runs: dict[str, _NodeRun] = {}
    probe = None
    try:
        feeds: dict[str, Any] = {}
        expected: dict[str, dict[str, Any]] = {}
        if 'classifier' in args.nodes:
            feeds['classifier'], expected['classifier'] = _objects_feed(args, sensor_s,
                                                                        tmp.name)
        if 'slip_detector' in args.nodes:
            feeds['slip_detector'], expected['slip_detector'] = _slip_feed(args, sensor_s,
                                                                           tmp.name)
        probe = Probe('bench_soak', domain_id=domain)
        for name in args.nodes:
            topic = f'/soak/{name}/events'
            proc, log = _start(name, topic, _node_args(args, name), env, args.log_dir)
            runs[name] = _NodeRun(name, proc, log, topic, feeds[name])
        wiring = _wire(probe, runs)
        _wait_up(probe, runs, wiring, args.start_timeout_s)
        t0 = time.perf_counter()
        _start_feeds(runs, wiring, rate)
        _sample_until_fed(probe, runs, t0, args.sample_s)
        _drain_all(probe, runs, t0, args.drain_timeout_s)
        for name, r in runs.items():
            d = _diag_after(probe, name, time.perf_counter(), 5.0)
            results[name] = _report_node(r, d, _expected_at_end(r, d, expected[name]))
    finally:
        if probe is not None:
            probe.close()
        for r in runs.values():
            stop_node(r.proc)
            if r.log is not subprocess.DEVNULL:
                r.log.close()
        tmp.cleanup()


def run(args: argparse.Namespace) -> int:
    from lsn_ros import rosenv

    rate, sensor_s = _rate_and_sensor_s(args)
    if rate <= 0 or sensor_s <= 0:
        print('bench soak: --rate and --sensor-s must be > 0')
        return 2
    domain = rosenv.isolate_this_process()
    env = _node_env(rosenv.loopback_env(domain), args.node_env)
    if env is None:
        return 2
    load = os.getloadavg()
    print(f'bench soak: domain {domain}, loopback Fast DDS, {os.cpu_count()} CPUs, load '
          f'average {load[0]:.2f}; {sensor_s:g} s of sensor time per node at {rate:g}x, '
          f'nodes {", ".join(args.nodes)}', flush=True)
    results: dict[str, Any] = {'domain_id': domain, 'goals': GOALS, 'rate': rate,
                               'sensor_s': sensor_s, 'short': bool(args.short),
                               'node_env': list(args.node_env),
                               'cpu_count': os.cpu_count(), 'load_avg_start': load}
    try:
        _soak(args, rate, sensor_s, env, domain, results)
    except RuntimeError as exc:
        print(f'bench soak: {exc}', flush=True)
        return 1
    results['load_avg_end'] = os.getloadavg()
    _print_table(results, args.nodes)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


def _fmt(v: Any, spec: str = '.0f') -> str:
    return '-' if v is None else format(v, spec)


def _print_table(results: dict[str, Any], nodes: list[str]) -> None:
    print(f'{"node":14s} {"sensor s":>8s} {"RSS start":>9s} {"first":>6s} {"last":>6s} '
          f'{"peak":>6s} {"growth":>7s} {"decisions":>17s} {"sent":>7s} {"proc":>7s} '
          f'{"drop":>5s} {"missing":>7s} {"lost":>5s} {"inval":>5s} {"unexpl":>6s} '
          f'{"late ev":>7s}')
    for n in nodes:
        r = results.get(n)
        if r is None:
            continue
        m, dc, ls = r['rss'], r['decisions'], r['losses']
        dec = f'{_fmt(dc["made"], "d")}/{_fmt(dc.get("expected"), "d")}'
        print(f'{n:14s} {r["sensor_s_fed"]:8.1f} {_fmt(m.get("start_mb")):>9s} '
              f'{_fmt(m.get("first_mb")):>6s} {_fmt(m.get("last_mb")):>6s} '
              f'{_fmt(m.get("peak_mb")):>6s} {_fmt(m.get("growth_pct"), "+.1f"):>6s}% '
              f'{dec:>17s} {ls["sent"]:7d} {_fmt(ls["processed"], "d"):>7s} '
              f'{ls["dropped_queue"]:5d} {_fmt(ls["missing_before_node"], "d"):>7s} '
              f'{_fmt(ls["lost_before_node"], "d"):>5s} '
              f'{ls["invalid"]:5d} {_fmt(ls["unexplained"], "d"):>6s} {ls["late_events"]:7d}')
        mem = r.get('memory_end') or {}
        if mem:
            print(f'{"":14s} at the end: RSS {mem["rss_mb"]:.0f} MB = PSS {mem["pss_mb"]:.0f} '
                  f'MB shared fairly, USS {mem["uss_mb"]:.0f} MB private '
                  f'({mem["anon_mb"]:.0f} MB anonymous)')
    goals = []
    for n in nodes:
        r = results.get(n)
        if r is None:
            continue
        g = r['rss'].get('growth_pct')
        long_enough = r['sensor_s_fed'] >= GOALS['sensor_s']
        goals.append(f'{n}: RSS growth <= 5 % ' + (
            '(not measured)' if g is None else
            f'({"met" if g <= GOALS["rss_growth_pct"] else "MISSED"}'
            f'{"" if long_enough else ", run shorter than 10 min"})'))
        peak = r['rss'].get('peak_mb')
        goals.append(f'{n}: RSS <= 200 MB ({"met" if peak and peak <= 200 else "MISSED"})')
        ok_dec, ok_loss = r['decisions']['ok'], r['ok_no_unexplained_loss']
        if not r['decisions']['every_packet_processed']:
            goals.append(f'{n}: {r["losses"]["sent"] - (r["losses"]["processed"] or 0)} '
                         'packets not processed (the node fell behind or lost them): '
                         'decisions cannot match the expectation')
        goals.append(f'{n}: every packet processed at {results["rate"]:g}x real time ('
                     f'{"met" if r["decisions"]["every_packet_processed"] else "MISSED"}; '
                     f'publisher schedule slipped {r.get("publisher_slipped_s", 0.0):.2f} s)')
        unexpl = r['losses']['unexplained']
        loss = ('no unexplained loss' if ok_loss else
                'loss not checked (no packets_processed key)' if unexpl is None else
                f'UNEXPLAINED LOSS of {unexpl} packets' if unexpl > 0 else
                f'LOSS OVER-COUNTED: the node reports {-unexpl} more packets lost or '
                'dropped than went missing')
        goals.append(f'{n}: decisions {"as expected" if ok_dec else "NOT as expected"}, '
                     + loss)
    print('goals: ' + '; '.join(goals) +
          f'; load average at the end {results["load_avg_end"][0]:.2f}', flush=True)
