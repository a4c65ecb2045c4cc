"""Verify an lsn_ros bag's content digest, or reseal a bag its owner edited on purpose.

``lsn-ros bag verify PATH...`` reads every message of each bag (a bag, or a folder of
bags) and compares it with the content digest the bag stores (``lsn_ros.data.bags``
module docstring, "Content digest") and with ``metadata.yaml``'s message counts: exit 0
when every bag is intact, else one line per problem (exit 2).

``lsn-ros bag reseal PATH...`` accepts a deliberate edit (a bag trimmed or relabelled
with rosbags): it recomputes the digest over what the bag holds now, stores it in
``metadata.yaml`` (atomically) and prints what changed against the old digest — message
counts per topic, each topic's time range and the label counts (as far as the old digest
records them) and the custom_data entries. It refuses a bag whose storage disagrees with
its ``metadata.yaml`` (damage, not an edit: restore it or ``ros2 bag reindex``) and a
bag that cannot be read. Like ``lsn-ros checkpoint reseal``, nothing else is rewritten.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
import os
from pathlib import Path
import sys
import tempfile

from . import bags

__all__ = ['Content', 'read_content', 'verify_bag', 'reseal_bag', 'add_arguments', 'run']


@dataclass(frozen=True)
class Content:
    """What a bag holds now.

    Attributes:
        sums: topic -> ``[messages, digest sum, first t_ns, last t_ns]`` of the messages
            read.
        counted: topic -> message count ``metadata.yaml`` states.
        labels: ``std_msgs/String`` topic -> label -> messages (an end marker is ``''``).
        custom: ``metadata.yaml`` custom_data.
    """

    sums: dict[str, list[int]]
    counted: dict[str, int]
    labels: dict[str, dict[str, int]]
    custom: dict[str, str]


def read_content(path: Path | str) -> Content:
    """Read every message of a bag once (digest sums, time ranges, label counts).

    Raises:
        BagError: the bag cannot be opened or read, or a String message does not
            deserialise.
    """
    path = Path(path)
    r = bags._open_reader(path)
    try:
        conns = list(r.connections)
    finally:
        r.close()
    counted: dict[str, int] = {}
    for c in conns:
        counted[c.topic] = counted.get(c.topic, 0) + int(c.msgcount)
    sums: dict[str, list[int]] = {}
    labels: dict[str, dict[str, int]] = {}
    ts = bags._typestore()
    for topic, msgtype, t, raw in bags.iter_raw_messages(path):
        bags._accumulate(sums, topic, t, raw)
        if msgtype == bags.STRING:
            try:
                text = str(ts.deserialize_cdr(memoryview(raw), bags.STRING).data)
            except Exception as exc:
                raise bags.BagError(str(bags.BagIssue(
                    str(path), f'String message on {topic} does not deserialise ({exc})',
                    t))) from exc
            per = labels.setdefault(topic, {})
            per[text] = per.get(text, 0) + 1
    return Content(sums, counted, labels, bags.read_custom_data(path))


def _count_problems(c: Content) -> list[str]:
    """Topics whose messages read differ from ``metadata.yaml``'s count."""
    return [f'{topic}: {c.sums.get(topic, [0])[0]} messages read, metadata.yaml counts '
            f'{n} (the storage file lost or gained messages, or the metadata is stale: '
            'restore the bag from a good copy or run ros2 bag reindex)'
            for topic, n in sorted(c.counted.items()) if c.sums.get(topic, [0])[0] != n]


def _layout_problem(c: Content) -> list[str]:
    text = c.custom.get(bags.LAYOUT_KEY)
    if not text:
        return []
    try:
        bags.SensorLayout.from_json(text)
    except Exception as exc:  # JSONDecodeError, LayoutError, TypeError
        return [f'custom_data {bags.LAYOUT_KEY!r} is not a sensor layout '
                f'({type(exc).__name__}: {exc})']
    return []


def _custom_changes(old: dict, custom: dict[str, str]) -> list[str]:
    """custom_data entries added, removed or changed since the digest (by key when the
    digest records per-key hashes)."""
    if old['custom_data_sha256'] == bags._custom_hash(custom):
        return []
    keys = old.get('custom_data_keys') or {}
    if not keys:
        return ['custom_data changed']
    import hashlib
    now = {k: hashlib.sha256(v.encode()).hexdigest() for k, v in custom.items()
           if k != bags.DIGEST_KEY}
    out = [f'custom_data {k!r} added' for k in sorted(now.keys() - keys.keys())]
    out += [f'custom_data {k!r} removed' for k in sorted(keys.keys() - now.keys())]
    out += [f'custom_data {k!r} changed' for k in sorted(now.keys() & keys.keys())
            if now[k] != keys[k]]
    return out


def _digest_problems(old: dict, c: Content) -> list[str]:
    """Where the bag's messages and custom_data differ from its stored digest."""
    out = []
    for topic in sorted(old['topics'].keys() | c.sums.keys()):
        want = old['topics'].get(topic, (0, 0))
        got = tuple(c.sums.get(topic, (0, 0))[:2])
        if got[0] != want[0]:
            out.append(f'{topic}: {got[0]} messages, the digest says {want[0]} were written')
        elif got != want:
            out.append(f'{topic}: a message or its time differs from the one written')
    return out + _custom_changes(old, c.custom)


def verify_bag(path: Path | str) -> list[str]:
    """The problems of one bag (empty: intact, or no digest to check and readable).

    Each problem is one line without the bag's path: a read failure, a topic whose
    message count differs from ``metadata.yaml``, a topic or custom_data entry that
    differs from the content digest, an unreadable stored layout or digest.
    """
    path = Path(path)
    try:
        c = read_content(path)
    except bags.BagError as exc:
        return [bags._without_path(str(exc), path)]
    out = _count_problems(c) + _layout_problem(c)
    try:
        old = bags.read_digest(path)
    except bags.BagError as exc:
        return out + [bags._without_path(str(exc), path)]
    if old is not None:
        out += _digest_problems(old, c)
    return out


def _s(t_ns: int) -> str:
    return f'{t_ns / 1e9:.3f}'


def _changes(old: dict | None, c: Content) -> list[str]:
    """What changed since ``old`` (the previous digest; None: the bag had none)."""
    if old is None:
        return [f'had no content digest; sealed {len(c.sums)} topic(s), '
                f'{sum(a[0] for a in c.sums.values())} messages']
    out = []
    ranges = old.get('ranges') or {}
    for topic in sorted(old['topics'].keys() | c.sums.keys()):
        was = old['topics'].get(topic)
        now = c.sums.get(topic)
        if was is None:
            out.append(f'{topic}: added ({now[0]} messages)')
            continue
        if now is None:
            out.append(f'{topic}: removed (had {was[0]} messages)')
            continue
        if now[0] != was[0]:
            out.append(f'{topic}: {was[0]} -> {now[0]} messages')
        elif now[1] != was[1]:
            out.append(f'{topic}: {now[0]} messages, content changed')
        if topic in ranges and tuple(ranges[topic]) != (now[2], now[3]):
            a, b = ranges[topic]
            out.append(f'{topic}: time range [{_s(a)}, {_s(b)}] -> [{_s(now[2])}, '
                       f'{_s(now[3])}] s')
    for topic, counts in sorted((old.get('labels') or {}).items()):
        now = c.labels.get(topic, {})
        for label in sorted(counts.keys() | now.keys()):
            if counts.get(label, 0) != now.get(label, 0):
                name = repr(label) if label else 'end markers'
                out.append(f'{topic}: label {name} {counts.get(label, 0)} -> '
                           f'{now.get(label, 0)} messages')
    return (out + _custom_changes(old, c.custom)) or [
        'nothing changed (the stored digest already matched)']


def _write_digest(path: Path, c: Content) -> None:
    """Store the digest of ``c`` in ``path/metadata.yaml`` (atomic replace)."""
    import yaml
    meta = path / 'metadata.yaml'
    doc = yaml.safe_load(meta.read_text())
    info = doc['rosbag2_bagfile_information']
    custom = dict(info.get('custom_data') or {})
    custom[bags.DIGEST_KEY] = bags._digest_doc(c.sums, custom, c.labels)
    info['custom_data'] = custom
    fd, tmp = tempfile.mkstemp(prefix='.metadata.', suffix='.yaml', dir=path)
    try:
        with os.fdopen(fd, 'w') as f:
            yaml.safe_dump(doc, f, sort_keys=False)
        os.replace(tmp, meta)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def reseal_bag(path: Path | str) -> list[str]:
    """Store a new content digest for what the bag holds now; return what changed.

    Returns:
        One line per change (without the bag's path).

    Raises:
        BagError: the bag cannot be read, its storage disagrees with ``metadata.yaml``,
            or its stored layout is unreadable (damage, which resealing would hide).
    """
    path = Path(path)
    c = read_content(path)
    bad = _count_problems(c) + _layout_problem(c)
    if bad:
        raise bags.BagError(f'{path}: not resealed: {bad[0]}')
    try:
        old = bags.read_digest(path)
        note = []
    except bags.BagError:
        old, note = None, ['the old digest was unreadable; replaced']
    changes = note + _changes(old, c)
    _write_digest(path, c)
    left = verify_bag(path)
    if left:
        raise bags.BagError(f'{path}: resealed, but verify still finds: {left[0]}')
    return changes


def add_arguments(p: argparse.ArgumentParser) -> None:
    """``lsn-ros bag {verify,reseal} PATH...``."""
    p.add_argument('action', choices=('verify', 'reseal'),
                   help='verify: read every message and compare with the content digest '
                        'and metadata.yaml, one line per problem (exit 0: intact); reseal: '
                        'after a deliberate edit (trimmed, relabelled), store the digest '
                        'of what the bag holds now and print what changed')
    p.add_argument('paths', nargs='+', metavar='PATH', help='bags, or folders of bags')


def run(args: argparse.Namespace, prog: str = 'lsn-ros bag') -> int:
    """Exit 0 if every bag passed, 2 otherwise (one ``error:`` line per problem)."""
    rc = 0
    try:
        found = bags.find_bags(args.paths)
    except bags.BagError as exc:
        print(f'{prog} {args.action}: error: {exc}', file=sys.stderr)
        return 2
    for b in found:
        if args.action == 'reseal':
            try:
                for line in reseal_bag(b):
                    print(f'{b}: {line}')
                print(f'{b}: resealed (new content digest stored)')
            except bags.BagError as exc:
                print(f'{prog} reseal: error: {exc}', file=sys.stderr)
                rc = 2
            continue
        problems = verify_bag(b)
        for line in problems:
            print(f'{prog} verify: error: {b}: {line}', file=sys.stderr)
        if problems:
            rc = 2
            print(f'{prog} verify: {b}: restore it from a good copy, or, if you edited it '
                  f'on purpose, run lsn-ros bag reseal {b}', file=sys.stderr)
        else:
            sealed = bags.read_digest(b) is not None
            print(f'{b}: ok' + ('' if sealed else ' (no content digest: readable, not '
                                'sealed; lsn-ros bag reseal adds one)'))
    return rc
