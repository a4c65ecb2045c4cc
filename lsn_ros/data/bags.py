"""Event bags: writing and reading rosbag2 bags (sqlite3 and mcap) with rosbags.

The convention (README "Bags") that ``ros2 bag record`` users can follow:

- **Events**: topic ``/tactile/events`` (``EVENT_TOPIC``; any name may be passed),
  ``sensor_msgs/msg/PointCloud2`` event packets as in ``msg_adapters.pointcloud``. Event
  times are the packets' header stamps + per-event offsets. ``header.frame_id`` names the
  finger: a packet whose frame is one of the layout's ``frame_ids`` (``finger0``,
  ``finger1``) carries per-finger taxels 0..38 and is moved to location
  ``finger * 39 + taxel``; a frame of the layout's ``global_frames`` (default
  ``tactile``; ``--global-frames``, e.g. a driver's ``tactile_sensor_link``) carries
  global location indices.
- **Labels**: topic ``/tactile/label`` (``LABEL_TOPIC``), ``std_msgs/msg/String`` whose
  ``data`` is the class name; the label message's *bag timestamp* (the record/receive
  time, in the same clock as the event stamps) marks the start of a grasp window. The
  window's length is T·Δ of the binning config; without T, the window ends at an
  *end marker* (a label message with empty ``data``, e.g. published at release), else at
  the next label, else at the bag's last event. One bag may hold many grasps.
- **Episodes** (slip): a continuous recording is a run of labels without end markers in
  between, e.g. ``stable`` at its start and ``slip`` at the slip onset, then an end
  marker; :func:`read_episodes` returns them with the onset (the first non-``stable``
  label) and per-episode metadata from ``custom_data['lsn_ros.episodes']`` (JSON).
- **Layout** (optional): bags written here store the sensor layout as JSON in the
  metadata's ``custom_data['lsn_ros.layout']`` (readers fall back to NeuTouch).
- **Content digest**: bags written here store, in ``custom_data['lsn_ros.digest']``
  (JSON), per topic the message count and the sum mod 2^256 of sha256(time, CDR bytes)
  over its messages (and its first / last time, and the label counts, to report what an
  edit changed), and a sha256 of the other custom_data; full reads
  (:func:`read_events`, :func:`read_labels`, :func:`read_layout`) verify it, so a flipped
  byte in a message, a time or the layout is refused (``BagError``: "content digest
  mismatch"); ``lsn-ros bag verify|reseal`` (``lsn_ros.data.seal``) check a bag and
  accept a deliberate edit. Bags recorded elsewhere have none; for them only decode
  checks apply (and the mcap chunk CRCs that ``ros2 bag record`` writes, which rosbags
  verifies).
- **Fallback: a manifest** (YAML), for bags recorded without a label topic::

      samples:
        - {bag: session1, start_ns: 1700000000000000000, label: mug}
        - {bag: session1, start_s: 1700000012.5, label: can}

  ``bag`` is relative to the manifest's folder. A manifest entry for a bag overrides
  that bag's label topic.

Reading never loses data silently: unreadable bags (corrupt, truncated), messages that
do not deserialise, unknown message types on the event topic and bad packets raise
:class:`BagError` naming the bag, topic and time — or, with ``on_error='skip'``, are
listed in a report (a list of ``BagIssue``; skipped packets counted per reason, one
entry per bag, topic and reason) the caller prints. Packets are decoded by the live
nodes' rule (:func:`event_decoder`: per-finger frames checked against the taxels per
finger, ``global_frames`` against all locations, other frames ``unknown_frame`` on a
multi-finger sensor), so live == offline.

Bags written here are *live-replayable*: each packet's bag timestamp equals its header
stamp, so :func:`iter_event_packets` / :func:`iter_raw_messages` yield them in time
order with the timing a replay node reproduces.
"""
from __future__ import annotations

from dataclasses import dataclass
import hashlib
import json
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence

import numpy as np

from msg_adapters.cdr import CdrError, pointcloud2_from_cdr, pointcloud2_to_cdr
from msg_adapters.errors import AdapterError
from msg_adapters.events import EVENT_DTYPE, empty_events
from msg_adapters.pointcloud import pointcloud2_to_events
from msg_adapters.types import rosbags_types

from .layout import check_global_frames, DEFAULT_GLOBAL_FRAMES, LayoutError, SensorLayout

__all__ = ['EVENT_TOPIC', 'LABEL_TOPIC', 'POINTCLOUD2', 'STRING', 'BagError', 'BagIssue',
           'Packet', 'EventBagWriter', 'write_event_bag', 'iter_event_packets',
           'iter_raw_messages', 'read_events', 'read_labels', 'read_windows', 'read_layout',
           'read_manifest', 'LAYOUT_KEY', 'GLOBAL_FRAME', 'read_custom_data',
           'write_manifest', 'bag_hash', 'is_bag', 'find_bags', 'STORAGES', 'Window',
           'Episode', 'read_episodes', 'EPISODES_KEY', 'DIGEST_KEY', 'event_decoder',
           'read_digest']

LAYOUT_KEY = 'lsn_ros.layout'
#: custom_data key of optional per-episode metadata (JSON list of dicts with ``start_ns``
#: and e.g. ``kind``, ``speed``, ``grasp``; written by ``lsn_ros.data.synth``)
EPISODES_KEY = 'lsn_ros.episodes'
#: custom_data key of the content digest (module docstring)
DIGEST_KEY = 'lsn_ros.digest'
GLOBAL_FRAME = 'tactile'
#: the command that accepts a deliberately edited bag, named in digest refusals
RESEAL_HINT = 'lsn-ros bag reseal {bag} (it stores the new digest and says what changed)'
EVENT_TOPIC = '/tactile/events'
LABEL_TOPIC = '/tactile/label'
POINTCLOUD2 = 'sensor_msgs/msg/PointCloud2'
STRING = 'std_msgs/msg/String'
DVS_EVENTARRAY = 'dvs_msgs/msg/EventArray'
STORAGES = ('sqlite3', 'mcap')


class BagError(ValueError):
    """A bag (or a message in it) cannot be used; the message names bag, topic and time."""


@dataclass(frozen=True)
class BagIssue:
    """One skipped item (or ``count`` skipped packets of one ``reason``), for
    skip-with-report. ``value``: for ``taxel_out_of_range``, the largest taxel seen."""

    bag: str
    what: str
    t_ns: int | None = None
    reason: str | None = None
    count: int = 1
    value: int | None = None

    def __str__(self) -> str:
        at = '' if self.t_ns is None else f' at t={self.t_ns} ns ({self.t_ns / 1e9:.6f} s)'
        return f'{self.bag}{at}: {_without_path(self.what, self.bag)}'


def _without_path(text: str, bag: Any) -> str:
    """``text`` with the bag's own path left out (the caller names the bag once)."""
    b = str(bag)
    if not b or b == '*':
        return text
    while text.startswith(b + ': '):
        text = text[len(b) + 2:]
    import re
    return re.sub(re.escape(b) + r'(/|(?![\w-]|\.\w))', lambda m: '' if m.group(1) else 'the bag',
                  text)


@dataclass(frozen=True)
class Packet:
    """One event packet read from a bag.

    Attributes:
        t_ns: bag timestamp (log time) of the message.
        stamp_ns: ``header.stamp``.
        frame_id: ``header.frame_id``.
        events: (E,) ``EVENT_DTYPE``, taxels mapped to global locations.
        topic: the topic it came from.
    """

    t_ns: int
    stamp_ns: int
    frame_id: str
    events: np.ndarray
    topic: str


@dataclass(frozen=True)
class Window:
    """A labelled grasp window ``[start_ns, end_ns)`` of ``bag``.

    ``end_ns`` is where the recording says the grasp ends (end marker, next label or the
    bag's end; ``None`` when unknown); a dataset uses ``start_ns + T·Δ`` when T is set.
    """

    bag: str
    start_ns: int
    label: str
    source: str = 'label_topic'   # or 'manifest'
    end_ns: int | None = None


_TYPESTORE = None


def _typestore():
    global _TYPESTORE
    if _TYPESTORE is None:
        from rosbags.typesys import get_typestore, Stores
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


def _storage_plugin(storage: str):
    from rosbags.rosbag2 import StoragePlugin
    if storage not in STORAGES:
        raise ValueError(f'storage must be one of {STORAGES}, got {storage!r}')
    return StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3


def is_bag(path: Path | str) -> bool:
    """A rosbag2 directory (has ``metadata.yaml``)."""
    return (Path(path) / 'metadata.yaml').is_file()


_STORAGE_SUFFIXES = ('.mcap', '.db3')


def find_bags(paths: Path | str | Iterable[Path | str]) -> list[Path]:
    """Bag directories among ``paths`` (a bag, or a folder searched recursively).

    Raises:
        BagError: a path that is neither a bag nor a folder holding bags, or a folder with
            storage files (``.mcap`` / ``.db3``) but no ``metadata.yaml`` (a bag that lost
            it) — never skipped silently.
    """
    if isinstance(paths, (str, Path)):
        paths = [paths]
    out: list[Path] = []
    for p in map(Path, paths):
        if is_bag(p):
            out.append(p)
            continue
        if not p.is_dir():
            raise BagError(f'{p}: not a rosbag2 bag (no metadata.yaml) nor a folder of bags')
        found = sorted(q.parent for q in p.rglob('metadata.yaml'))
        bag_dirs = set(found)
        for f in sorted(p.rglob('*')):
            if f.suffix in _STORAGE_SUFFIXES and f.is_file() and not any(
                    d == f.parent or d in f.parents for d in bag_dirs):
                raise BagError(f'{f.parent}: holds {f.name} but no metadata.yaml, so it is '
                               'not a readable bag; restore its metadata.yaml (ros2 bag '
                               'reindex) or leave the folder out of --bags')
        if not found:
            raise BagError(f'{p}: no metadata.yaml in it or below, so it is neither a '
                           'rosbag2 bag nor a folder of bags; pass bag folders (each with '
                           'its metadata.yaml)')
        out.extend(found)
    return out


def bag_hash(path: Path | str) -> str:
    """sha256 over a bag's files (names and bytes), for cache keys and provenance. A bag
    given as one file (``.mcap`` / ``.db3``) is hashed as a folder holding that file."""
    h = hashlib.sha256()
    root = Path(path)
    files = [root] if root.is_file() else sorted(p for p in root.rglob('*') if p.is_file())
    if root.is_file():
        root = root.parent
    for f in files:
        h.update(str(f.relative_to(root)).encode())
        with open(f, 'rb') as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b''):
                h.update(chunk)
    return h.hexdigest()


class EventBagWriter:
    """Incremental writer of an event bag (context manager).

    Args:
        path: bag directory to create (must not exist).
        storage: ``'mcap'`` or ``'sqlite3'``.
        topic: event topic; label_topic: label topic.
        packet_ns: events are cut into packets of this duration (aligned to multiples
            of ``packet_ns``); each packet's bag time = its header stamp = its first
            event time (live-replayable).
        time_encoding: PointCloud2 ``t`` encoding.
        layout: with a multi-finger layout and no ``frame_id``, each packet is split per
            finger and written with the finger's frame id and per-finger taxels.
        frame_id: frame of unsplit packets, whose taxels are global locations (a
            driver's TF frame, e.g. ``tactile_sensor_link``; readers must name it in
            ``global_frames``). Default: a 1-finger layout's frame, else per-finger
            packets with a multi-finger layout, else ``GLOBAL_FRAME`` = ``'tactile'``.
        custom_data: extra ``metadata.yaml`` custom_data strings (e.g. generator
            parameters); read back with :func:`read_custom_data`.
    """

    def __init__(self, path: Path | str, *, storage: str = 'mcap',
                 topic: str = EVENT_TOPIC, label_topic: str = LABEL_TOPIC,
                 packet_ns: int = 10_000_000, time_encoding: str = 'uint32_ns',
                 layout: SensorLayout | None = None, frame_id: str | None = None,
                 custom_data: dict[str, str] | None = None):
        from rosbags.rosbag2 import Writer
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f'{self.path}: exists; rosbag2 writers refuse existing paths')
        if packet_ns <= 0 or packet_ns >= (1 << 32) and time_encoding == 'uint32_ns':
            raise ValueError(f'packet_ns must be in (0, 2^32) for uint32_ns, got {packet_ns}')
        self.ts = _typestore()
        self.types = rosbags_types(self.ts)
        self.topic, self.label_topic = topic, label_topic
        self.packet_ns, self.time_encoding = int(packet_ns), time_encoding
        multi = layout is not None and layout.fingers > 1
        if multi and frame_id in layout.frame_ids:
            raise ValueError(f'frame_id {frame_id!r} is a finger\'s frame of layout '
                             f'{layout.name!r}; unsplit packets carry global locations: '
                             'give another frame id, or none to split per finger')
        self._split = multi and frame_id is None
        if frame_id is None:  # per-finger frames carry per-finger taxels, others global
            frame_id = layout.frame_ids[0] if layout is not None and layout.fingers == 1 \
                and layout.frame_ids else GLOBAL_FRAME
        self.layout, self.frame_id = layout, frame_id
        self._writer = Writer(self.path, version=9, storage_plugin=_storage_plugin(storage))
        self._custom: dict[str, str] = {}
        if layout is not None:
            self._custom[LAYOUT_KEY] = layout.to_json()
        for k, v in (custom_data or {}).items():
            self._custom[str(k)] = str(v)
        for k, v in self._custom.items():
            self._writer.set_custom_data(k, v)
        self._sums: dict[str, list[int]] = {}   # topic -> [messages, sum, first, last]
        self._labels: dict[str, dict[str, int]] = {}   # label topic -> label -> messages
        self._writer.open()
        self._ev_conn = self._writer.add_connection(topic, POINTCLOUD2, typestore=self.ts)
        self._lab_conn = None
        self.n_packets = 0
        self.n_events = 0

    def __enter__(self) -> 'EventBagWriter':
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        self.close()
        if exc_type is not None:
            # a write that failed half-way leaves no partial bag that would read as a
            # complete one (the path did not exist before: __init__ refuses that)
            import shutil
            shutil.rmtree(self.path, ignore_errors=True)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.set_custom_data(DIGEST_KEY, _digest_doc(self._sums, self._custom,
                                                                 self._labels))
            self._writer.close()
            self._writer = None

    def _write(self, conn: Any, t_ns: int, raw: bytes) -> None:
        self._writer.write(conn, t_ns, raw)
        _accumulate(self._sums, conn.topic, t_ns, raw)

    def write_label(self, start_ns: int, label: str) -> None:
        """A label message at bag time ``start_ns`` (a grasp window starts there; an
        empty ``label`` is an end marker)."""
        if self._lab_conn is None:
            self._lab_conn = self._writer.add_connection(self.label_topic, STRING,
                                                         typestore=self.ts)
        msg = self.types.String(data=str(label))
        self._write(self._lab_conn, int(start_ns), self.ts.serialize_cdr(msg, STRING))
        counts = self._labels.setdefault(self.label_topic, {})
        counts[str(label)] = counts.get(str(label), 0) + 1

    def write_raw(self, t_ns: int, raw: bytes) -> None:
        """Write CDR bytes on the event topic as they are (e.g. a packet another driver
        serialised); counted in the content digest like every message."""
        self._write(self._ev_conn, int(t_ns), bytes(raw))
        self.n_packets += 1

    def write_packet(self, events: np.ndarray, frame_id: str, stamp_ns: int | None = None,
                     t_ns: int | None = None) -> None:
        """Write one packet as is (events sorted, taxels as they go on the wire)."""
        if stamp_ns is None:
            stamp_ns = int(events['t'][0]) if events.shape[0] else 0
        raw = pointcloud2_to_cdr(events, frame_id=frame_id, stamp_ns=stamp_ns,
                                 time_encoding=self.time_encoding)
        self._write(self._ev_conn, int(stamp_ns) if t_ns is None else int(t_ns), raw)
        self.n_packets += 1
        self.n_events += int(events.shape[0])

    def write_events(self, events: np.ndarray) -> None:
        """Cut sorted events (global locations) into packets and write them."""
        events = np.asarray(events, dtype=EVENT_DTYPE)
        if events.shape[0] == 0:
            return
        t = events['t']
        if np.any(t[1:] < t[:-1]):
            events = events[np.argsort(t, kind='stable')]
            t = events['t']
        if self._split:
            tpf = self.layout.taxels_per_finger
            finger = events['taxel'] // tpf
            parts = []
            for f in range(self.layout.fingers):
                part = events[finger == f]
                if part.shape[0]:
                    part = part.copy()
                    part['taxel'] -= f * tpf
                    parts.append((self.layout.frame_ids[f], part))
        else:
            parts = [(self.frame_id, events)]
        # packets of all frames, written in time order of their first event
        chunks = []
        for fid, part in parts:
            pk = part['t'] // self.packet_ns
            cuts = np.flatnonzero(pk[1:] != pk[:-1]) + 1
            bounds = np.r_[0, cuts, part.shape[0]]
            chunks += [(int(part['t'][a]), fid, part[a:b]) for a, b in zip(bounds[:-1],
                                                                           bounds[1:])]
        chunks.sort(key=lambda c: c[0])
        for _, fid, chunk in chunks:
            self.write_packet(chunk, fid)


_MOD = 1 << 256


def _msg_hash(t_ns: int, raw: Any) -> int:
    h = hashlib.sha256(int(t_ns).to_bytes(8, 'little', signed=True))
    h.update(raw)
    return int.from_bytes(h.digest(), 'little')


def _accumulate(sums: dict[str, list[int]], topic: str, t_ns: int, raw: Any) -> None:
    """Add one message to ``sums[topic] = [messages, digest sum, first t, last t]``."""
    acc = sums.setdefault(topic, [0, 0, int(t_ns), int(t_ns)])
    acc[0] += 1
    acc[1] = (acc[1] + _msg_hash(t_ns, raw)) % _MOD
    acc[2], acc[3] = min(acc[2], int(t_ns)), max(acc[3], int(t_ns))


def _custom_hash(custom: dict[str, str]) -> str:
    doc = {k: v for k, v in custom.items() if k != DIGEST_KEY}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def _digest_doc(sums: dict[str, list[int]], custom: dict[str, str],
                labels: dict[str, dict[str, int]] | None = None) -> str:
    """The content digest JSON: per topic the message count, the digest sum and the
    first / last bag time; the label counts per label topic and a sha256 of each other
    custom_data entry (what ``lsn-ros bag reseal`` reports as changed)."""
    return json.dumps({'algorithm': 'sum of sha256(t_ns int64 LE + cdr) mod 2^256',
                       'topics': {t: {'messages': a[0], 'sum': f'{a[1]:064x}',
                                      'first_ns': a[2], 'last_ns': a[3]}
                                  for t, a in sorted(sums.items())},
                       'labels': {t: dict(sorted(c.items()))
                                  for t, c in sorted((labels or {}).items())},
                       'custom_data_sha256': _custom_hash(custom),
                       'custom_data_keys': {k: hashlib.sha256(v.encode()).hexdigest()
                                            for k, v in sorted(custom.items())
                                            if k != DIGEST_KEY}}, sort_keys=True)


def read_digest(path: Path | str) -> dict | None:
    """The content digest a bag written here stores (None for other bags):
    ``{'topics': {topic: (messages, sum)}, 'custom_data_sha256': str, 'ranges': {topic:
    (first_ns, last_ns)}, 'labels': {topic: {label: messages}}, 'custom_data_keys': {key:
    sha256}}`` (the last three empty for digests that do not record them).

    Raises:
        BagError: the digest is not readable (the metadata was damaged).
    """
    path = Path(path)
    custom = read_custom_data(path)
    text = custom.get(DIGEST_KEY)
    if text is None:
        return None
    try:
        doc = json.loads(text)
        topics = {str(t): (int(d['messages']), int(d['sum'], 16))
                  for t, d in doc['topics'].items()}
        ranges = {str(t): (int(d['first_ns']), int(d['last_ns']))
                  for t, d in doc['topics'].items() if 'first_ns' in d}
        return {'topics': topics, 'custom_data_sha256': str(doc['custom_data_sha256']),
                'ranges': ranges,
                'labels': {str(t): {str(k): int(v) for k, v in c.items()}
                           for t, c in (doc.get('labels') or {}).items()},
                'custom_data_keys': {str(k): str(v) for k, v in
                                     (doc.get('custom_data_keys') or {}).items()}}
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise BagError(f'{path}: unreadable custom_data {DIGEST_KEY!r} ({exc}); the '
                       'metadata.yaml is damaged: restore the bag from a good copy') from exc


def _check_custom_digest(path: Path, custom: dict[str, str]) -> None:
    digest = read_digest(path)
    if digest is not None and digest['custom_data_sha256'] != _custom_hash(custom):
        raise BagError(f'{path}: content digest mismatch in metadata.yaml custom_data (the '
                       'layout or other lsn_ros metadata changed after the bag was '
                       'written): restore the bag from a good copy or re-convert it; '
                       f'if you changed it on purpose, run {RESEAL_HINT.format(bag=path)}')


def write_event_bag(path: Path | str, events: np.ndarray, *, storage: str = 'mcap',
                    labels: Sequence[tuple[int, str]] = (), **kw: Any) -> Path:
    """Write events (and optional ``(start_ns, label)`` windows) into a new bag.

    Keyword arguments go to :class:`EventBagWriter`. Returns the bag path.
    """
    with EventBagWriter(path, storage=storage, **kw) as w:
        for start, label in labels:
            w.write_label(start, label)
        w.write_events(events)
    return Path(path)


def _open_reader(path: Path):
    from rosbags.rosbag2 import Reader
    try:
        r = Reader(path)
        r.open()
    except Exception as exc:  # rosbags raises ReaderError and storage-specific errors
        raise BagError(f'{path}: cannot open bag ({type(exc).__name__}: '
                       f'{_without_path(str(exc), path)}); is it corrupt or truncated?'
                       ) from exc
    return r


def _bag_topics(path: Path) -> dict[str, str]:
    """topic -> message type of a bag (opens and closes it; BagError if unreadable)."""
    r = _open_reader(path)
    try:
        return {c.topic: c.msgtype for c in r.connections}
    finally:
        r.close()


def iter_raw_messages(path: Path | str, topics: Sequence[str] | None = None,
                      start_ns: int | None = None, stop_ns: int | None = None, *,
                      verify: bool = False) -> Iterator[tuple[str, str, int, bytes]]:
    """``(topic, msgtype, t_ns, cdr_bytes)`` in bag time order (for replaying raw CDR,
    e.g. ``publisher.publish(cdr_bytes)`` in rclpy).

    Args:
        verify: on a full read (no start/stop), once the last message is read, check each
            read topic's message count against ``metadata.yaml`` and its messages against
            the bag's content digest (if it has one).

    Raises:
        BagError: the bag cannot be opened or read (names bag and last good time), or
            (``verify``) its messages differ from those written / counted.
    """
    path = Path(path)
    full = verify and start_ns is None and stop_ns is None
    digest = read_digest(path) if full else None
    sums: dict[str, list[int]] = {}
    seen: dict[str, int] = {}
    r = _open_reader(path)
    last = None
    try:
        conns = [c for c in r.connections if topics is None or c.topic in topics]
        try:
            for conn, t, raw in r.messages(connections=conns, start=start_ns, stop=stop_ns):
                last = t
                if full:
                    seen[conn.topic] = seen.get(conn.topic, 0) + 1
                if digest is not None:
                    _accumulate(sums, conn.topic, t, raw)
                yield conn.topic, conn.msgtype, t, raw
        except BagError:
            raise
        except Exception as exc:
            at = 'before the first message' if last is None else f'after t={last} ns'
            raise BagError(f'{path}: read failed {at} ({type(exc).__name__}: '
                           f'{_without_path(str(exc), path)}); the bag is corrupt or '
                           'truncated') from exc
        if full:
            counted: dict[str, int] = {}
            for c in conns:
                counted[c.topic] = counted.get(c.topic, 0) + int(c.msgcount)
            for topic, n in sorted(counted.items()):
                if seen.get(topic, 0) != n:
                    raise BagError(f'{path}: {seen.get(topic, 0)} messages read on {topic}, '
                                   f'metadata.yaml counts {n}: the storage file lost or '
                                   'gained messages (damage) or the metadata is stale; '
                                   'restore the bag from a good copy (or ros2 bag reindex)')
        if digest is not None:
            for topic in sorted({c.topic for c in conns} | ({*topics} if topics else set())):
                want = digest['topics'].get(topic, (0, 0))
                got = tuple(sums.get(topic, (0, 0))[:2])
                if got != want:
                    what = (f'{got[0]} messages, {want[0]} written' if got[0] != want[0]
                            else 'a message or its time differs from the one written')
                    raise BagError(f'{path}: content digest mismatch on {topic} ({what}): '
                                   'the bag changed after it was written (bit rot, a bad '
                                   'copy, an edit); restore it from a good copy or '
                                   're-convert it; if you edited it on purpose, run '
                                   f'{RESEAL_HINT.format(bag=path)}')
    finally:
        r.close()


def event_decoder(layout: SensorLayout | None, finger_frames: Sequence[str] | None = None,
                  global_frames: Sequence[str] | None = None):
    """PointCloud2 -> events in the layout's global locations: the live nodes' rule
    (``lsn_ros.nodes.common.make_event_decoder``), so live == offline.

    Args:
        layout: the sensor layout; None: taxels as they are on the wire (only checked to
            fit the uint16 location index).
        finger_frames: a multi-finger sensor's frame id per finger (default the layout's
            ``frame_ids``): such packets carry per-finger taxels (``< taxels_per_finger``),
            moved to ``finger * taxels_per_finger + taxel``.
        global_frames: frame ids whose packets carry global locations (``< n_locations``;
            default the layout's ``global_frames``, ``['tactile']``). Any other frame is
            refused (``unknown_frame``, the message naming ``--global-frames`` / the
            ``global_frames`` parameter). A 1-finger sensor takes any frame id.

    Returns:
        ``decode(msg) -> (E,) EVENT_DTYPE``, raising ``AdapterError`` (with ``reason``).

    Raises:
        ValueError: finger_frames / global_frames that do not fit the layout.
    """
    if layout is None:
        return lambda msg: pointcloud2_to_events(msg)
    n_loc = int(layout.n_locations)
    fingers = int(getattr(layout, 'fingers', 1) or 1)
    per = int(getattr(layout, 'taxels_per_finger', n_loc) or n_loc)
    if fingers == 1:
        return lambda msg: pointcloud2_to_events(msg, n_taxels=n_loc)
    frames = list(finger_frames if finger_frames is not None
                  else getattr(layout, 'frame_ids', ()) or ())
    glob = list(global_frames if global_frames is not None
                else getattr(layout, 'global_frames', None) or DEFAULT_GLOBAL_FRAMES)
    if len(frames) != fingers or len(set(frames)) != fingers:
        raise ValueError(f'finger_frames must name {fingers} distinct frames (one per '
                         f'finger), got {frames}')
    try:
        globs = set(check_global_frames(glob, frames, 'global_frames'))
    except LayoutError as exc:
        raise ValueError(str(exc)) from None
    offsets = {fid: f * per for f, fid in enumerate(frames)}

    def decode(msg: Any) -> np.ndarray:
        fid = msg.header.frame_id
        off = offsets.get(fid)
        if off is None:
            if fid in globs:
                return pointcloud2_to_events(msg, n_taxels=n_loc)
            raise AdapterError(unknown_frame_message(fid, frames, glob), 'unknown_frame')
        ev = pointcloud2_to_events(msg, n_taxels=per)
        if off:
            ev['taxel'] += off
        return ev
    return decode


def unknown_frame_message(frame_id: str, finger_frames: Sequence[str],
                          global_frames: Sequence[str]) -> str:
    """The one-line refusal of a packet whose frame is neither a finger's nor global,
    naming the options that fix it (the same live and offline)."""
    return (f'frame_id {frame_id!r} is none of finger_frames {list(finger_frames)} nor '
            f'global_frames {list(global_frames)}: if its taxels are global indices '
            f'0..L-1, pass --global-frames {frame_id} (node parameter global_frames, '
            'layout YAML key global_frames); if it is one finger\'s frame, name it in the '
            "layout's frame_ids (node parameter finger_frames)")


def _wire_taxel_max(msg: Any) -> int | None:
    """The largest taxel of a packet as on the wire (None when it cannot be read)."""
    from msg_adapters.pointcloud import pointcloud2_view
    try:
        view, _ = pointcloud2_view(msg)
        return int(view['taxel'].max()) if view.shape[0] else None
    except Exception:  # noqa: BLE001 - only for the report
        return None


def iter_event_packets(path: Path | str, *, topic: str = EVENT_TOPIC,
                       layout: SensorLayout | None = None, start_ns: int | None = None,
                       stop_ns: int | None = None, on_error: str = 'raise',
                       report: list | None = None,
                       location_map: np.ndarray | None = None,
                       verify: bool = False) -> Iterator[Packet]:
    """Event packets of one topic in bag-time order (the replay node's iterator).

    Offline, a ``dvs_msgs/msg/EventArray`` topic (an event camera used as a tactile
    sensor) is read too, given ``location_map`` ((H, W) pixel → location, −1 = unused;
    see ``msg_adapters.dvs``); events of unused pixels are counted in one report entry.

    Args:
        path: bag directory.
        topic: event topic.
        layout: the sensor; packets are decoded by :func:`event_decoder` (the live rule;
            out-of-range taxels, bad polarities, unknown frames are bad packets). None:
            taxels are taken as they are.
        start_ns, stop_ns: bag-time range (stop exclusive).
        on_error: ``'raise'`` or ``'skip'`` (bad packets counted per reason: one
            :class:`BagIssue` per reason with ``count``, the first time and message,
            and for ``taxel_out_of_range`` the largest taxel seen, appended to ``report``
            once the topic is read).
        report: list receiving the :class:`BagIssue` s when skipping (None: each issue
            is a warning).
        location_map: for EventArray topics.
        verify: check the content digest (see :func:`iter_raw_messages`).

    Raises:
        BagError: topic missing or of another type, bad packet (``on_error='raise'``),
            unreadable bag, digest mismatch.
    """
    if on_error not in ('raise', 'skip'):
        raise ValueError(f"on_error must be 'raise' or 'skip', got {on_error!r}")
    path = Path(path)
    topics = _bag_topics(path)
    if topic not in topics:
        raise BagError(f'{path}: no topic {topic!r} (topics: {sorted(topics)}); pass the '
                       'event topic the bag was recorded under (--topic)')
    if topics[topic] == DVS_EVENTARRAY:
        yield from _iter_dvs_packets(path, topic, location_map, start_ns, stop_ns, on_error,
                                     report, verify)
        return
    if topics[topic] != POINTCLOUD2:
        raise BagError(f'{path}: topic {topic!r} has type {topics[topic]!r}; expected '
                       f'{POINTCLOUD2} event packets (README "Bags")')
    if report is None:
        report = _WarnList()
    decode = event_decoder(layout)
    ts = _typestore()
    bad: dict[str, _SkipTally] = {}   # reason -> its tally
    for _, _, t, raw in iter_raw_messages(path, [topic], start_ns, stop_ns, verify=verify):
        msg = None
        try:
            try:
                msg = pointcloud2_from_cdr(raw)       # fast path (same results)
            except CdrError:
                msg = ts.deserialize_cdr(memoryview(raw), POINTCLOUD2)
            ev = decode(msg)
            stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        except Exception as exc:
            reason = getattr(exc, 'reason', type(exc).__name__)
            if on_error == 'raise':
                hint = ("; is the layout the sensor's? (--layout)"
                        if reason == 'taxel_out_of_range' else '')
                raise BagError(str(BagIssue(str(path), f'bad packet on {topic} ({reason}: '
                                            f'{exc}){hint}', t))) from exc
            tally = bad.get(reason)
            if tally is None:
                tally = bad[reason] = _SkipTally(t, str(exc))
            tally.add(_wire_taxel_max(msg) if reason == 'taxel_out_of_range' else None)
            continue
        yield Packet(t, stamp, msg.header.frame_id, ev, topic)
    for reason, tally in bad.items():
        report.append(tally.issue(str(path), topic, reason))


@dataclass
class _SkipTally:
    """The skipped packets of one reason: how many, the first one's bag time and error
    message, and (``taxel_out_of_range``) the largest taxel seen on the wire."""

    first_t_ns: int
    first: str
    count: int = 0
    max_taxel: int | None = None

    def add(self, taxel: int | None) -> None:
        """Count one packet (``taxel``: its largest taxel, None: not known)."""
        self.count += 1
        if taxel is not None and (self.max_taxel is None or taxel > self.max_taxel):
            self.max_taxel = taxel

    def issue(self, bag: str, topic: str, reason: str) -> BagIssue:
        """The one report entry of this tally."""
        top = '' if self.max_taxel is None else f'; largest taxel {self.max_taxel}'
        return BagIssue(bag, f'{self.count} packet(s) on {topic} skipped ({reason}{top}); '
                        f'first: {self.first}', self.first_t_ns, reason=reason,
                        count=self.count, value=self.max_taxel)


class _WarnList(list):
    """A report that warns for every issue (so skipping is never silent)."""

    def append(self, issue) -> None:
        import warnings
        warnings.warn(str(issue), stacklevel=3)
        super().append(issue)


def _iter_dvs_packets(path, topic, location_map, start_ns, stop_ns, on_error, report,
                      verify=False):
    from msg_adapters.dvs import eventarray_to_events, register_dvs_types
    if location_map is None:
        raise BagError(f'{path}: topic {topic!r} is {DVS_EVENTARRAY}; pass location_map '
                       '(pixel -> location, e.g. msg_adapters.dvs.grid_location_map)')
    if report is None:
        report = _WarnList()
    global _DVS_TYPESTORE
    if _DVS_TYPESTORE is None:
        from rosbags.typesys import get_typestore, Stores
        _DVS_TYPESTORE = register_dvs_types(get_typestore(Stores.ROS2_JAZZY))
    unmapped = 0
    for _, _, t, raw in iter_raw_messages(path, [topic], start_ns, stop_ns, verify=verify):
        try:
            msg = _DVS_TYPESTORE.deserialize_cdr(memoryview(raw), DVS_EVENTARRAY)
            ev, n_un = eventarray_to_events(msg, location_map)
            stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        except Exception as exc:
            reason = getattr(exc, 'reason', type(exc).__name__)
            issue = BagIssue(str(path), f'bad EventArray on {topic} ({reason}: {exc})', t,
                             reason=reason)
            if on_error == 'raise':
                raise BagError(str(issue)) from exc
            report.append(issue)
            continue
        unmapped += n_un
        yield Packet(t, stamp, msg.header.frame_id, ev, topic)
    if unmapped:
        report.append(BagIssue(str(path), f'{unmapped} events on {topic} fell on pixels the '
                               'location map does not use (-1); not binned'))


_DVS_TYPESTORE = None


def read_events(path: Path | str, *, topic: str = EVENT_TOPIC,
                layout: SensorLayout | None = None, on_error: str = 'raise',
                report: list | None = None,
                location_map: np.ndarray | None = None) -> np.ndarray:
    """All events of a topic, sorted by time (stable: ties keep bag order); the content
    digest is verified (``BagError`` on mismatch: the whole bag is suspect)."""
    if report is None and on_error == 'skip':
        report = _WarnList()
    packets = list(iter_event_packets(path, topic=topic, layout=layout, on_error=on_error,
                                      report=report, location_map=location_map,
                                      verify=True))
    packets = _stamp_outliers(Path(path), topic, packets, on_error, report)
    parts = [p.events for p in packets]
    if not parts:
        return empty_events()
    ev = np.concatenate(parts)
    t = ev['t']
    if ev.shape[0] > 1 and np.any(t[1:] < t[:-1]):
        ev = ev[np.argsort(t, kind='stable')]
    return ev


#: a packet whose header stamp sits further than this from where its bag time puts it
#: (relative to the bag's median bag-time - stamp offset) has an absurd stamp
STAMP_SKEW_NS = 5_000_000_000


def _stamp_outliers(path: Path, topic: str, packets: list[Packet], on_error: str,
                    report: list | None) -> list[Packet]:
    """Drop (count) packets whose ``bag time - header.stamp`` is more than
    :data:`STAMP_SKEW_NS` from the bag's median: a damaged stamp (or a clock jump). A
    constant offset (a driver stamping since boot) is no outlier."""
    if len(packets) < 3:
        return packets
    d = np.array([p.t_ns - p.stamp_ns for p in packets], np.int64)
    med = int(np.median(d))
    bad = np.abs(d - med) > STAMP_SKEW_NS
    if not bad.any():
        return packets
    i = int(np.flatnonzero(bad)[0])
    what = (f'{int(bad.sum())} packet(s) on {topic} skipped (stamp_skew): header.stamp '
            f'{(packets[i].t_ns - d[i]) / 1e9:.6f} s is {(d[i] - med) / 1e9:+.3f} s off '
            f'where its bag time puts it (the median bag time - stamp of the topic\'s '
            f'{len(packets)} packets is {med / 1e9:.6f} s): a damaged stamp or a clock '
            'jump')
    issue = BagIssue(str(path), what, packets[i].t_ns, reason='stamp_skew',
                     count=int(bad.sum()))
    if on_error == 'raise':
        raise BagError(str(issue))
    report.append(issue)
    return [p for p, b in zip(packets, bad) if not b]


def read_custom_data(path: Path | str) -> dict[str, str]:
    """A bag's ``metadata.yaml`` custom_data."""
    import yaml
    path = Path(path)
    try:
        meta = yaml.safe_load((path / 'metadata.yaml').read_text())
        return dict(meta['rosbag2_bagfile_information'].get('custom_data') or {})
    except Exception as exc:
        raise BagError(f'{path}: unreadable metadata.yaml ({exc})') from exc


def read_layout(path: Path | str) -> SensorLayout | None:
    """The layout stored in a bag's ``custom_data`` (None when absent); the custom_data
    digest is verified.

    Raises:
        BagError: the stored layout is not a readable layout JSON, or the digest differs.
    """
    path = Path(path)
    custom = read_custom_data(path)
    _check_custom_digest(path, custom)
    text = custom.get(LAYOUT_KEY)
    if not text:
        return None
    try:
        return SensorLayout.from_json(text)
    except Exception as exc:  # JSONDecodeError, KeyError, TypeError, ValueError
        raise BagError(f'{path}: custom_data {LAYOUT_KEY!r} is not a sensor layout '
                       f'({type(exc).__name__}: {exc}); fix or remove it in metadata.yaml, '
                       'or pass the layout explicitly') from exc


def _bag_end_ns(path: Path) -> int | None:
    """One past the last event time (or last message time) of the bag."""
    r = _open_reader(path)
    try:
        if not r.message_count:
            return None
        last = int(r.end_time)
        start = int(r.start_time)
    finally:
        r.close()
    end = last
    ts = _typestore()
    # packets are stamped with their first event: decode those of the last 4.3 s (the
    # longest span a uint32_ns packet can have) to find the last event
    for _, msgtype, _, raw in iter_raw_messages(path, None, max(start, last - 4_300_000_000),
                                                None):
        if msgtype == POINTCLOUD2:
            try:
                ev = pointcloud2_to_events(ts.deserialize_cdr(memoryview(raw), POINTCLOUD2),
                                           check_monotonic=False)
            except Exception:
                continue
            if ev.shape[0]:
                end = max(end, int(ev['t'].max()))
    return end + 1


def read_windows(path: Path | str, *, label_topic: str = LABEL_TOPIC,
                 bag_end_ns: int | None = None) -> list[Window]:
    """Labelled windows of a bag by the label-topic convention, with ``end_ns`` (end
    marker, else the next label, else one past the bag's last message, or
    ``bag_end_ns`` when given, e.g. one past the last event read)."""
    marks = read_labels(path, label_topic=label_topic, with_markers=True)
    if not marks:
        return []
    bag_end = _bag_end_ns(Path(path)) if bag_end_ns is None else max(
        int(bag_end_ns), marks[-1].start_ns + 1)
    out = []
    for i, w in enumerate(marks):
        if not w.label:
            continue
        end = marks[i + 1].start_ns if i + 1 < len(marks) else bag_end
        out.append(Window(w.bag, w.start_ns, w.label, w.source, end))
    return out


@dataclass(frozen=True)
class Episode:
    """A continuous grasp recording ``[start_ns, end_ns)``: consecutive label windows
    (each ending where the next starts) up to an end marker. ``onset_ns`` is the start of
    its first window whose label is not the stable label (a slip onset), None when every
    window is stable; ``label`` is that window's label, else the stable label. ``info``
    holds the bag's per-episode metadata (``EPISODES_KEY``, e.g. ``kind``), if any."""

    bag: str
    start_ns: int
    end_ns: int
    onset_ns: int | None
    label: str
    windows: tuple[Window, ...]
    info: dict

    @property
    def kind(self) -> str:
        return str(self.info.get('kind', ''))


def read_episodes(path: Path | str, *, label_topic: str = LABEL_TOPIC,
                  stable_label: str = 'stable') -> list[Episode]:
    """The episodes of a bag by the label convention (README "Bags"): a label after an
    end marker (or the first label) starts an episode, further labels before the next end
    marker cut it into windows; the first non-stable label marks the (slip) onset."""
    import json
    path = Path(path)
    wins = read_windows(path, label_topic=label_topic)
    info_of: dict[int, dict] = {}
    text = read_custom_data(path).get(EPISODES_KEY)
    if text:
        try:
            info_of = {int(d['start_ns']): dict(d) for d in json.loads(text)}
        except (ValueError, KeyError, TypeError) as exc:
            raise BagError(f'{path}: unreadable custom_data {EPISODES_KEY!r} ({exc})') from exc
    groups: list[list[Window]] = []
    for w in wins:
        if groups and groups[-1][-1].end_ns == w.start_ns:
            groups[-1].append(w)
        else:
            groups.append([w])
    out = []
    for g in groups:
        onset = next((w for w in g if w.label != stable_label), None)
        out.append(Episode(str(path), g[0].start_ns, int(g[-1].end_ns), None if onset is None
                           else onset.start_ns, stable_label if onset is None else
                           onset.label, tuple(g), info_of.get(g[0].start_ns, {})))
    return out


def read_labels(path: Path | str, *, label_topic: str = LABEL_TOPIC,
                with_markers: bool = False) -> list[Window]:
    """Windows marked by the label topic (empty list when the bag has no such topic);
    end markers (empty labels) are left out unless ``with_markers``.

    Raises:
        BagError: the label topic has another type than ``std_msgs/msg/String``, or a
            label message does not deserialise.
    """
    path = Path(path)
    topics = _bag_topics(path)
    if label_topic not in topics:
        return []
    if topics[label_topic] != STRING:
        raise BagError(f'{path}: label topic {label_topic!r} has type '
                       f'{topics[label_topic]!r}; expected {STRING}')
    ts = _typestore()
    out = []
    for _, _, t, raw in iter_raw_messages(path, [label_topic], verify=True):
        try:
            label = ts.deserialize_cdr(memoryview(raw), STRING).data
        except Exception as exc:
            raise BagError(str(BagIssue(str(path), f'label message does not deserialise '
                                        f'({exc})', t))) from exc
        if label or with_markers:
            out.append(Window(str(path), int(t), str(label), 'label_topic'))
    return out


def read_manifest(manifest: Path | str) -> list[Window]:
    """Windows from a YAML manifest (see module docstring); bag paths resolved."""
    import yaml
    manifest = Path(manifest)
    try:
        doc = yaml.safe_load(manifest.read_text())
    except Exception as exc:
        raise BagError(f'{manifest}: unreadable manifest ({exc})') from exc
    if not isinstance(doc, dict) or not isinstance(doc.get('samples'), list):
        raise BagError(f'{manifest}: a manifest is a mapping with a "samples" list')
    out = []
    for i, s in enumerate(doc['samples']):
        try:
            bag = (manifest.parent / s['bag']).resolve()
            start = int(s['start_ns']) if 'start_ns' in s else int(round(float(s['start_s'])
                                                                         * 1e9))
            end = (int(s['end_ns']) if 'end_ns' in s else
                   int(round(float(s['end_s']) * 1e9)) if 'end_s' in s else None)
            out.append(Window(str(bag), start, str(s['label']), 'manifest', end))
        except (KeyError, TypeError, ValueError) as exc:
            raise BagError(f'{manifest}: sample {i} needs bag, start_ns|start_s, label '
                           f'({exc!r})') from exc
    return out


def write_manifest(manifest: Path | str, windows: Sequence[Window]) -> Path:
    """Write windows as a YAML manifest (bag paths relative to its folder)."""
    import os

    import yaml
    manifest = Path(manifest)
    rows = [{'bag': os.path.relpath(w.bag, manifest.parent), 'start_ns': int(w.start_ns),
             'label': w.label, **({} if w.end_ns is None else {'end_ns': int(w.end_ns)})}
            for w in windows]
    manifest.write_text(yaml.safe_dump({'samples': rows}, sort_keys=False))
    return manifest
