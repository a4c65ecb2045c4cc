"""Slip alarms judged from the true onsets: recall, onset -> alarm latency and false
alarms per stable window of one alarm stream over labelled episodes (README "Bags").
Pure numpy: the offline evaluation (:mod:`lsn_ros.evaluate`), the operating-point curve
(:mod:`lsn_ros.slip_curve`) and the demo judge alarms with the same code."""
from __future__ import annotations

from typing import Any, Iterator, Sequence

import numpy as np


def _pcts_ms(values_ns: Sequence[float]) -> dict[str, float | None]:
    """p50 / p99 / mean / max in ms of ``values_ns`` (None when empty)."""
    if len(values_ns) == 0:
        return {'p50': None, 'p99': None, 'mean': None, 'max': None}
    v = np.asarray(values_ns, dtype=np.float64) / 1e6
    return {'p50': float(np.percentile(v, 50)), 'p99': float(np.percentile(v, 99)),
            'mean': float(v.mean()), 'max': float(v.max())}


def slip_stream_metrics(episodes: Sequence[Any], rises_ns: Sequence[int], *,
                        stable_label: str = 'stable',
                        ready_ns: Sequence[int] | None = None) -> dict[str, Any]:
    """Slip quality of one alarm stream, judged from the true onsets.

    Args:
        episodes: :class:`lsn_ros.data.bags.Episode` s of one stream, in time order
            (``start_ns``, ``end_ns``, ``onset_ns`` or None, ``windows``, ``info``).
        rises_ns: sensor times (ns) at which the alarm turned ON (the deciding bin's end).
        stable_label: the label of windows without slip.
        ready_ns: for each rise, the sensor time of the packet that produced it (the
            alarm could not exist before: includes the binner's lag); optional.

    A rise belongs to the last episode that started at or before it. In an episode it
    is a **false alarm** if it falls before the onset (or the episode has none), a
    **detection** if it is the first rise at or after the onset; later rises in the slip
    part count as ``re_alarms``. An alarm already on at the onset (a false alarm that did
    not clear) does not detect the slip. Latency = first rise after the onset - onset.
    Stable time: the pre-onset parts of slip episodes plus whole stable episodes; stable
    windows: the label windows labelled ``stable_label``.

    Returns:
        JSON-able dict: ``n_episodes``, ``n_slip``, ``detected``, ``recall``,
        ``latency_ms`` (p50/p99/mean/max), ``ready_latency_ms`` (with ``ready_ns``),
        ``stable_windows``, ``false_alarms``, ``false_alarm_windows``,
        ``false_alarms_per_stable_window``, ``stable_minutes``,
        ``false_alarms_per_minute``, ``re_alarms``, and the same per ``kind``, ``speed``
        and ``grasp`` (episode ``info``; ``''`` when unknown) under ``per_kind`` etc.
    """
    eps = list(episodes)
    starts = np.array([e.start_ns for e in eps], dtype=np.int64)
    rises = np.asarray(list(rises_ns), dtype=np.int64)
    ready = None if ready_ns is None else np.asarray(list(ready_ns), dtype=np.int64)
    order = np.argsort(rises, kind='stable')        # time order (first rise = detection)
    rises = rises[order]
    ready = None if ready is None else ready[order]
    owner = np.searchsorted(starts, rises, side='right') - 1
    rows = [_episode_row(e, rises, ready, np.flatnonzero(owner == i),
                         int(starts[i + 1]) if i + 1 < len(eps) else None, stable_label)
            for i, e in enumerate(eps)]
    res = _summarise(rows, with_ready=ready is not None)
    for key in ('kind', 'speed', 'grasp'):
        groups: dict[str, list[dict[str, Any]]] = {}
        for x in rows:
            groups.setdefault(str(x['info'].get(key, '')), []).append(x)
        if set(groups) != {''}:
            res[f'per_{key}'] = {k: _summarise(v, with_ready=ready is not None)
                                 for k, v in sorted(groups.items())}
    return res


def _episode_row(e: Any, rises: np.ndarray, ready: np.ndarray | None, mine: np.ndarray,
                 next_start: int | None, stable_label: str) -> dict[str, Any]:
    """One episode's tally (see :func:`slip_stream_metrics`): ``mine`` indexes the
    time-sorted ``rises`` (and ``ready``) that belong to ``e``; ``next_start`` is the next
    episode's start (None: ``e`` is the last), where its last stable window ends."""
    r = rises[mine]
    onset = e.onset_ns
    stable_end = onset if onset is not None else e.end_ns
    fa = r[r < stable_end] if onset is not None else r
    row = {'slip': onset is not None, 'false_alarms': int(fa.size),
           'stable_ns': int(stable_end - e.start_ns), 'latency_ns': None,
           'ready_ns': None, 're_alarms': 0, 'info': dict(e.info)}
    after = mine[r >= onset] if onset is not None else mine[:0]
    if after.size:
        row['latency_ns'] = int(rises[after[0]] - onset)
        if ready is not None:
            row['ready_ns'] = int(ready[after[0]] - onset)
        row['re_alarms'] = int(after.size - 1)
    wins = [w for w in e.windows if w.label == stable_label]
    row['stable_windows'] = len(wins)
    fa_w = 0
    for w in wins:   # the last window of an episode runs to the next
        hi = w.end_ns if w.end_ns is not None and (w is not e.windows[-1]) else \
            (next_start if next_start is not None else np.iinfo(np.int64).max)
        fa_w += bool(((r >= w.start_ns) & (r < hi)).any())
    row['false_alarm_windows'] = fa_w
    return row


def _summarise(rs: list[dict[str, Any]], *, with_ready: bool) -> dict[str, Any]:
    """The metrics of :func:`slip_stream_metrics` over episode rows ``rs``."""
    slips = [x for x in rs if x['slip']]
    lat = [x['latency_ns'] for x in slips if x['latency_ns'] is not None]
    n_fa = sum(x['false_alarms'] for x in rs)
    n_sw = sum(x['stable_windows'] for x in rs)
    minutes = sum(x['stable_ns'] for x in rs) / 60e9
    out = {'n_episodes': len(rs), 'n_slip': len(slips), 'detected': len(lat),
           'recall': (len(lat) / len(slips)) if slips else None,
           'latency_ms': _pcts_ms(lat), 'stable_windows': n_sw,
           'false_alarms': n_fa,
           'false_alarm_windows': sum(x['false_alarm_windows'] for x in rs),
           'false_alarms_per_stable_window': (n_fa / n_sw) if n_sw else None,
           'stable_minutes': minutes,
           'false_alarms_per_minute': (n_fa / minutes) if minutes else None,
           're_alarms': sum(x['re_alarms'] for x in rs)}
    if with_ready:
        out['ready_latency_ms'] = _pcts_ms([x['ready_ns'] for x in slips
                                            if x['ready_ns'] is not None])
    return out


def _shifted_episode(e: Any, shift: int) -> Any:
    import dataclasses
    ws = tuple(dataclasses.replace(w, start_ns=w.start_ns + shift,
                                   end_ns=None if w.end_ns is None else w.end_ns + shift)
               for w in e.windows)
    return dataclasses.replace(e, start_ns=e.start_ns + shift, end_ns=e.end_ns + shift,
                               onset_ns=None if e.onset_ns is None else e.onset_ns + shift,
                               windows=ws)


def bag_episodes(paths: Sequence[Any], *, label_topic: str | None = None
                 ) -> Iterator[tuple[Any, list[Any], int]]:
    """Each bag's episodes (README "Bags" label convention) with the shift (ns) that
    places them after the previous bag's, so that several bags are judged as one stream:
    ``(path, episodes, shift)`` in order; a bag without episodes yields ``[]`` and moves
    nothing (apply the shift with :func:`_shifted_episode`)."""
    from .data import bags as bagmod
    offset = 0
    for p in paths:
        eps = bagmod.read_episodes(p, **({'label_topic': label_topic} if label_topic
                                         else {}))
        shift = offset - eps[0].start_ns if eps else 0
        yield p, eps, shift
        if eps:
            offset = max(x.end_ns for x in eps) + shift + 10**12
