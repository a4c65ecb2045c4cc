"""A torch ``Dataset`` over labelled event bags, binned once and cached on disk; splits.

Each labelled window (README "Bags": label topic, or a YAML manifest) becomes one sample
``x (L, C, T)`` by :func:`~lsn_ros.data.binning.bin_events` over
``[start, start + T·Δ)``. The binned tensors are cached in ``cache_dir`` under a key
made of every bag's content hash (sha256 of its files), the binning config, the topics,
the manifest windows and the layout; change any of them and the cache is rebuilt.

Problems never vanish silently: a bag that cannot be read (or whose content digest
differs), a window without events, a window longer than ``max_window_s``, a label
outside ``classes`` are either refused (``on_error='raise'``: ``BagError`` naming bag and
time) or skipped and listed in ``.report`` and a warning (``on_error='skip'``, the
default); bad packets are counted per reason. Packets with taxels beyond the layout are
refused whatever ``on_error`` says (the sensor is not the layout; training on what is
left would be a silently reduced set) unless ``skip_out_of_range=True``.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
from pathlib import Path
import tempfile
from typing import Any, Sequence
import warnings

import numpy as np
import torch

from .bags import (BagError, BagIssue, EVENT_TOPIC, find_bags, bag_hash, LABEL_TOPIC,
                   read_events, read_labels, read_layout, read_manifest, read_windows,
                   Window)
from .binning import bin_events, BinningConfig
from .layout import neutouch, SensorLayout, with_global_frames

__all__ = ['BagDataset', 'stratified_splits', 'onset_windows', 'CACHE_VERSION',
           'MAX_WINDOW_S']

log = logging.getLogger(__name__)
CACHE_VERSION = 2
#: default ``max_window_s``: NeuTouch grasps last ~5 s (Objects-v0 T = 250 x 20 ms), ACES
#: selections up to 8.5 s; 60 s bounds a window without an end to ~60 MB at 1 ms bins
MAX_WINDOW_S = 60.0


def _s(t_ns: Any) -> str:
    """A time in seconds, readable both near 0 (since boot) and near 1.8e9 (epoch)."""
    return f'{int(t_ns) / 1e9:.3f}'


def _bags_and_manifest(bags: Sequence[str | Path] | str | Path,
                       manifest: str | Path | None) -> tuple[list[Path], list[Window]]:
    """The bag directories and the manifest windows ``BagDataset`` reads: YAML files
    among ``bags`` are manifests too; a bag a manifest names is added when not given.

    Raises:
        BagError: no bag found.
    """
    if isinstance(bags, (str, Path)):
        bags = [bags]
    bags = list(bags)
    manifest_windows: list[Window] = []
    if manifest is not None:
        manifest_windows = read_manifest(manifest)
    for b in list(bags):
        if Path(b).is_file() and str(b).endswith(('.yaml', '.yml')):
            bags.remove(b)
            manifest_windows += read_manifest(b)
    bag_paths = find_bags(bags) if bags else []
    for w in manifest_windows:
        if Path(w.bag) not in [p.resolve() for p in bag_paths]:
            bag_paths.append(Path(w.bag))
    if not bag_paths:
        raise BagError(f'no bags found in {bags or manifest}')
    return bag_paths, manifest_windows


class BagDataset(torch.utils.data.Dataset):
    """Labelled grasp windows of a set of bags as spike tensors.

    Args:
        bags: bag directories, folders of bags, or one YAML manifest path (then the bags
            it names, with its windows).
        cfg: binning config. ``n_bins`` None: T = the longest window's ``floor(dur/Δ)``
            (shorter windows zero-padded, reported). ``n_taxels`` is set from the layout.
        topic: event topic; label_topic: label topic.
        manifest: YAML manifest (fallback convention) whose windows override the label
            topic of the bags it names.
        cache_dir: where to cache binned tensors (None: no cache).
        layout: sensor layout (default: the one stored in the first bag, else NeuTouch
            with 1 or 2 fingers by the largest location seen).
        classes: class names in index order (default: sorted labels).
        window_offset_s: shift every window start (VT-SNN selections: phase + offset).
        on_error: ``'skip'`` (report) or ``'raise'``.
        location_map: (H, W) pixel → location for ``dvs_msgs/EventArray`` topics (pass
            ``layout`` too, e.g. ``layout.grid(rows, cols)``).
        max_window_s: with ``n_bins`` None, a window longer than this (e.g. one ending at
            a stray packet a day later, for want of an end marker) is an issue (skipped
            and reported, or ``BagError``); None: unbounded. With ``n_bins`` set, windows
            are ``n_bins`` long.
        skip_out_of_range: train on the rest when packets carry taxels beyond the
            layout (they are counted in the report); default False refuses such a bag.
        global_frames: frame ids whose packets carry global locations (a driver's TF
            frame, ``--global-frames``); they replace the layout's ``global_frames`` and
            are kept in ``.layout`` (so a checkpoint records them). None: the layout's.

    Attributes:
        classes: list[str]; labels: (S,) int64 numpy; layout; binning (the effective
        config, ``n_bins`` and ``n_taxels`` filled in); sources: ``[{'path', 'sha256'}]``;
        windows: list[Window]; report: list[BagIssue]; cache_hit: bool; x: (S, L, C, T)
        uint8 tensor; y: (S,) int64 tensor.
    """

    def __init__(self, bags: Sequence[str | Path] | str | Path, cfg: BinningConfig, *,
                 topic: str = EVENT_TOPIC, label_topic: str = LABEL_TOPIC,
                 manifest: str | Path | None = None, cache_dir: str | Path | None = None,
                 layout: SensorLayout | None = None, classes: Sequence[str] | None = None,
                 window_offset_s: float = 0.0, on_error: str = 'skip',
                 location_map: np.ndarray | None = None,
                 max_window_s: float | None = MAX_WINDOW_S,
                 skip_out_of_range: bool = False,
                 global_frames: Sequence[str] | None = None):
        if on_error not in ('raise', 'skip'):
            raise ValueError(f"on_error must be 'raise' or 'skip', got {on_error!r}")
        self.on_error = on_error
        if max_window_s is not None and not max_window_s > 0:
            raise ValueError(f'max_window_s must be > 0 or None, got {max_window_s}')
        if max_window_s == float('inf'):
            max_window_s = None
        self.max_window_s = max_window_s
        self.skip_out_of_range = bool(skip_out_of_range)
        self.location_map = None if location_map is None else np.asarray(location_map)
        self.topic, self.label_topic = topic, label_topic
        bag_paths, manifest_windows = _bags_and_manifest(bags, manifest)
        self.report: list[BagIssue] = []
        self.sources = [{'path': str(p), 'sha256': bag_hash(p)} for p in bag_paths]
        if layout is None and (bag_paths[0] / 'metadata.yaml').is_file():
            layout = self._stored_layout(bag_paths[0])
        self.global_frames = None if global_frames is None else list(global_frames)
        layout = self._layout_given = with_global_frames(layout, self.global_frames)
        self.cache_key = self._cache_key(cfg, manifest_windows, layout, classes,
                                         window_offset_s, location_map)
        self.cache_hit = False
        cache_file = self._try_cache(cache_dir)
        if not self.cache_hit:
            self._build(bag_paths, manifest_windows, cfg, layout, classes, window_offset_s)
            if cache_file is not None:
                self._save_cache(cache_file)
        if self.report:
            msg = (f'BagDataset: {len(self.report)} problem(s) skipped:\n  ' +
                   '\n  '.join(map(str, self.report[:20])) +
                   ('' if len(self.report) <= 20 else f'\n  ... {len(self.report) - 20} more'))
            warnings.warn(msg, stacklevel=2)

    def _stored_layout(self, bag: Path) -> SensorLayout | None:
        """The layout ``bag`` stores (None: none, or unreadable when skipping: the bag
        itself is then reported, and skipped, by :meth:`_build`)."""
        try:
            return read_layout(bag)
        except BagError:
            if self.on_error == 'raise':
                raise
            return None

    def _cache_key(self, cfg: BinningConfig, manifest_windows: list[Window],
                   layout: SensorLayout | None, classes: Sequence[str] | None,
                   window_offset_s: float, location_map: np.ndarray | None) -> str:
        """sha256 over everything the binned tensors depend on (module docstring)."""
        key_doc = {'version': CACHE_VERSION, 'bags': [s['sha256'] for s in self.sources],
                   'binning': cfg.to_dict(), 'topic': self.topic,
                   'label_topic': self.label_topic,
                   'manifest': [dataclasses.astuple(w)[1:] + (Path(w.bag).name,)
                                for w in manifest_windows],
                   'layout': None if layout is None else layout.to_dict(),
                   'classes': None if classes is None else list(classes),
                   'window_offset_s': window_offset_s, 'max_window_s': self.max_window_s,
                   'skip_out_of_range': self.skip_out_of_range,
                   'global_frames': self.global_frames,
                   'location_map': None if location_map is None else hashlib.sha256(
                       np.ascontiguousarray(location_map, np.int64).tobytes()).hexdigest()}
        return hashlib.sha256(json.dumps(key_doc, sort_keys=True,
                                         default=str).encode()).hexdigest()

    def _try_cache(self, cache_dir: str | Path | None) -> Path | None:
        """The cache file of this key (None: no cache); loaded, setting ``cache_hit``,
        when it is there and readable (a broken cache is rebuilt, and said so)."""
        if cache_dir is None:
            return None
        cache_dir = Path(cache_dir)
        cache_dir.mkdir(parents=True, exist_ok=True)
        cache_file = cache_dir / f'bagdataset-{self.cache_key[:24]}.pt'
        if cache_file.is_file():
            try:
                self._load_cache(cache_file)
                self.cache_hit = True
            except Exception as exc:  # a broken cache is rebuilt, and said so
                log.warning('cache %s unreadable (%s); rebuilding', cache_file, exc)
        return cache_file

    # ----------------------------------------------------------------------------
    def _issue(self, bag: Any, what: str | BagIssue, t_ns: int | None = None) -> None:
        issue = what if isinstance(what, BagIssue) else BagIssue(str(bag), what, t_ns)
        if self.on_error == 'raise':
            raise BagError(str(issue))
        self.report.append(issue)

    def _check_out_of_range(self, bag: Path, issues: list[BagIssue], layout: SensorLayout
                            ) -> None:
        """Refuse a bag whose packets carry taxels beyond the layout (unless opted in)."""
        oor = [i for i in issues if i.reason == 'taxel_out_of_range']
        if not oor or self.skip_out_of_range:
            return
        n = sum(i.count for i in oor)
        top = max((i.value for i in oor if i.value is not None), default=None)
        per = (f', {layout.taxels_per_finger} per finger' if layout.fingers > 1 else '')
        raise BagError(f'{bag}: {n} packet(s) carry taxels beyond layout {layout.name!r} '
                       f'({layout.n_locations} locations{per}; largest taxel seen '
                       f'{top}): pass the sensor\'s layout (--layout NAME|FILE.yaml), or '
                       '--skip-out-of-range to use the rest knowingly')

    def _build(self, bag_paths: list[Path], manifest_windows: list[Window],
               cfg: BinningConfig, layout: SensorLayout | None,
               classes: Sequence[str] | None, offset_s: float) -> None:
        """Read the bags, bin their windows and set ``x``, ``y``, ``windows``,
        ``classes``, ``layout`` and ``binning``.

        Raises:
            BagError: no usable window (or, ``on_error='raise'``, the first issue).
        """
        read_as = layout or with_global_frames(neutouch(2), self.global_frames)
        events_of, windows = self._read_bags(bag_paths, manifest_windows, offset_s, read_as)
        windows = self._bounded(windows, cfg)
        windows = self._clock_check(windows, events_of)
        if not windows:
            raise BagError('no usable windows: ' + ('; '.join(map(str, self.report[:5]))
                                                    if self.report else
                                                    ', '.join(map(str, bag_paths))))
        # layout: given > stored > inferred from the largest location
        if layout is None:
            top = max((int(e['taxel'].max()) for e in events_of.values() if e.shape[0]),
                      default=0)
            layout = with_global_frames(neutouch(1 if top < 39 else 2), self.global_frames)
        eff = dataclasses.replace(cfg, n_bins=int(self._n_bins(windows, cfg)),
                                  n_taxels=layout.n_locations)
        labels_seen = sorted({w.label for w in windows})
        self.classes = list(classes) if classes is not None else labels_seen
        xs, ys, kept = self._bin_windows(windows, events_of, eff,
                                         to_end=cfg.n_bins is None)
        if not xs:
            raise BagError('every window was skipped: ' + '; '.join(map(str, self.report[:5])))
        self.x = torch.from_numpy(np.stack(xs))
        self.y = torch.tensor(ys, dtype=torch.long)
        self.windows = kept
        self.layout = layout
        self.binning = eff

    def _read_bags(self, bag_paths: list[Path], manifest_windows: list[Window],
                   offset_s: float, read_as: SensorLayout
                   ) -> tuple[dict[str, np.ndarray], list[Window]]:
        """The events of each usable bag (by resolved path) and all their windows
        (a manifest's for the bags it names, else the label topic's), shifted by
        ``offset_s``; sets ``_bag_end``."""
        by_bag: dict[str, list[Window]] = {}
        for w in manifest_windows:
            by_bag.setdefault(str(Path(w.bag).resolve()), []).append(w)
        events_of: dict[str, np.ndarray] = {}
        windows: list[Window] = []
        off_ns = int(round(offset_s * 1e9))
        self._bag_end: dict[str, int | None] = {}
        for p in bag_paths:
            key = str(Path(p).resolve())
            got = self._read_bag(p, by_bag.get(key), read_as)
            if got is None:
                continue
            ev, ws = got
            events_of[key] = ev
            self._bag_end[key] = int(ev['t'][-1]) + 1 if ev.shape[0] else None
            windows += [dataclasses.replace(w, start_ns=w.start_ns + off_ns) for w in ws]
        return events_of, windows

    def _read_bag(self, p: Path, ws: list[Window] | None, read_as: SensorLayout
                  ) -> tuple[np.ndarray, list[Window]] | None:
        """``(events, windows)`` of bag ``p`` (``ws``: its manifest windows, None: read
        its label topic); None when the bag is skipped (reported)."""
        try:
            read_layout(p)   # custom_data readable and (digest) unchanged
            if not ws and not read_labels(p, label_topic=self.label_topic):
                self._issue(p, f'no labelled windows (no {self.label_topic} messages '
                            'and no manifest entry); pass --label-topic if the bag was '
                            'recorded under another name, see README "Bags"')
                return None
            bag_report: list[BagIssue] = []
            ev = read_events(p, topic=self.topic, layout=read_as,
                             on_error=self.on_error, report=bag_report,
                             location_map=self.location_map)
            if not ws:   # windows end at most one past the last event/label read
                ws = read_windows(p, label_topic=self.label_topic, bag_end_ns=int(
                    ev['t'][-1]) + 1 if ev.shape[0] else None)
            for issue in bag_report:
                self._issue(issue.bag, issue)
        except BagError as exc:
            if self.on_error == 'raise':
                raise
            self.report.append(BagIssue(str(p), str(exc)))
            return None
        # outside the skip above: a reduced set is refused unless opted in
        self._check_out_of_range(Path(p), bag_report, read_as)
        return ev, ws

    def _n_bins(self, windows: list[Window], cfg: BinningConfig) -> int:
        """T: ``cfg.n_bins``, else the longest window's ``floor(duration / bin)``
        (shorter windows padded, reported)."""
        if cfg.n_bins is not None:
            return cfg.n_bins
        bin_ns = cfg.bin_ns
        durs = [w.end_ns - w.start_ns for w in windows if w.end_ns is not None]
        if not durs:
            raise BagError('binning n_bins is not set and the windows have no end; '
                           'set n_bins (window length) or add end markers')
        T = max(d // bin_ns for d in durs)
        if min(durs) // bin_ns != T:
            self.report.append(BagIssue('*', f'windows differ in length ({min(durs)} '
                                        f'to {max(durs)} ns): shorter ones are padded '
                                        f'with empty bins to T = {T}'))
        return T

    def _bin_windows(self, windows: list[Window], events_of: dict[str, np.ndarray],
                     eff: BinningConfig, *, to_end: bool
                     ) -> tuple[list[np.ndarray], list[int], list[Window]]:
        """``(x (L, C, T) uint8, class index, window)`` lists of the windows binned by
        ``eff`` (``to_end``: a window stops at its ``end_ns`` when that comes first);
        windows without events or of an unknown class are issues."""
        T, bin_ns = eff.n_bins, eff.bin_ns
        cls_index = {c: i for i, c in enumerate(self.classes)}
        xs, ys, kept = [], [], []
        for w in windows:
            key = str(Path(w.bag).resolve())
            ev = events_of[key]
            if w.label not in cls_index:
                self._issue(w.bag, f'label {w.label!r} is not one of the classes', w.start_ns)
                continue
            stop = w.start_ns + T * bin_ns
            if w.end_ns is not None and to_end:
                stop = min(stop, w.end_ns)
            lo, hi = np.searchsorted(ev['t'], [w.start_ns, stop], side='left')
            if hi <= lo:
                span = (f'the bag\'s events span [{_s(ev["t"][0])}, {_s(ev["t"][-1])}] s'
                        if ev.shape[0] else 'the bag has no events')
                self._issue(w.bag, f'window {w.label!r} [{_s(w.start_ns)}, {_s(stop)}) s has '
                            f'no events on {self.topic} ({span})', w.start_ns)
                continue
            try:
                x = bin_events(ev[lo:hi], eff, w.start_ns)
            except ValueError as exc:
                self._issue(w.bag, f'window {w.label!r}: {exc}', w.start_ns)
                continue
            xs.append(x.astype(np.uint8))
            ys.append(cls_index[w.label])
            kept.append(w)
        return xs, ys, kept

    def _bounded(self, windows: list[Window], cfg: BinningConfig) -> list[Window]:
        """Windows longer than ``max_window_s`` (only when their end sets T) are issues."""
        if cfg.n_bins is not None or self.max_window_s is None:
            return windows
        lim = int(round(self.max_window_s * 1e9))
        out = []
        for w in windows:
            if w.end_ns is not None and w.end_ns - w.start_ns > lim:
                key = str(Path(w.bag).resolve())
                why = (' (it ends at the bag\'s last event: no end marker after it)'
                       if w.end_ns == self._bag_end.get(key) else '')
                self._issue(w.bag, f'window {w.label!r} lasts {(w.end_ns - w.start_ns) / 1e9:g}'
                            f' s{why}, longer than max_window_s = {self.max_window_s:g} s: '
                            'add an end marker (empty label at release), set n_bins, or '
                            'raise --max-window-s', w.start_ns)
                continue
            out.append(w)
        return out

    def _clock_check(self, windows: list[Window], events_of: dict) -> list[Window]:
        """A bag whose windows all lie outside its events' time span: one issue naming
        both ranges (labels and events in different clocks), not one per window."""
        out = []
        by_bag: dict[str, list[Window]] = {}
        for w in windows:
            by_bag.setdefault(str(Path(w.bag).resolve()), []).append(w)
        for key, ws in by_bag.items():
            ev = events_of.get(key)
            if ev is not None and ev.shape[0]:
                t0, t1 = int(ev['t'][0]), int(ev['t'][-1])
                ends = [w.end_ns if w.end_ns is not None else w.start_ns for w in ws]
                if all(e < t0 or w.start_ns > t1 for w, e in zip(ws, ends)):
                    lo, hi = min(w.start_ns for w in ws), max(w.start_ns for w in ws)
                    self._issue(ws[0].bag, f'no window overlaps the events: labels at '
                                f'[{_s(lo)}, {_s(hi)}] s, events on {self.topic} at '
                                f'[{_s(t0)}, {_s(t1)}] s; the label (bag) time and the '
                                'events\' header stamps are in different clocks (a driver '
                                'stamping since boot?): stamp the events in the recording '
                                'clock, or give the windows in the events\' clock with a '
                                'manifest (README "Bags")')
                    continue
            out += ws
        return out

    def _save_cache(self, path: Path) -> None:
        """Write the cache atomically through a temp file of this writer's own: processes
        that build the same cache at once (``crossval --jobs``) each replace the file
        with a complete copy; a shared temp name would interleave their bytes."""
        fd, tmp = tempfile.mkstemp(prefix=f'.{path.name}.', suffix='.tmp', dir=path.parent)
        try:
            with os.fdopen(fd, 'wb') as f:
                torch.save({'x': self.x, 'y': self.y, 'classes': self.classes,
                            'windows': [dataclasses.asdict(w) for w in self.windows],
                            'report': [dataclasses.asdict(r) for r in self.report],
                            'layout': self.layout.to_dict(),
                            'binning': self.binning.to_dict(), 'key': self.cache_key}, f)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)

    def _load_cache(self, path: Path) -> None:
        d = torch.load(path, weights_only=True)
        if d.get('key') != self.cache_key:
            raise ValueError('cache key mismatch')
        self.x, self.y, self.classes = d['x'], d['y'], list(d['classes'])
        self.windows = [Window(**w) for w in d['windows']]
        self.report = [BagIssue(**r) for r in d['report']]
        self.layout = SensorLayout.from_dict(d['layout'])
        self.binning = BinningConfig.from_dict(d['binning'])

    # ----------------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self.y.shape[0])

    def __getitem__(self, i: int) -> tuple[torch.Tensor, int]:
        """Sample i: ``(x (L, C, T) float32 0/1, y int)``."""
        return self.x[i].float(), int(self.y[i])

    @property
    def labels(self) -> np.ndarray:
        """(S,) int64 class indices."""
        return self.y.numpy()


def stratified_splits(labels: Sequence[int] | np.ndarray, n_splits: int = 5,
                      test_frac: float = 0.2, seed: int = 0
                      ) -> list[tuple[np.ndarray, np.ndarray]]:
    """k rounds of stratified train/test splits (the paper's 80/20 protocol).

    With ``test_frac == 1 / n_splits`` (5 × 20 %) this is stratified k-fold, as VT-SNN's
    ``StratifiedKFold(n_splits=5, shuffle=True)``: each class's samples are shuffled
    (seeded) and dealt into k folds; round r tests on fold r, so every sample is tested
    exactly once. Otherwise each round draws its own stratified test set of
    ``round(n_c · test_frac)`` samples per class (at least 1 when a class has ≥ 2).

    Args:
        labels: (S,) class index per sample.
        n_splits: k rounds.
        test_frac: test share per class.
        seed: the same seed gives the same splits.

    Returns:
        ``[(train_idx, test_idx)]``, k pairs of sorted int64 index arrays.
    """
    labels = np.asarray(labels)
    if labels.ndim != 1 or labels.shape[0] == 0:
        raise ValueError(f'labels must be a non-empty 1-D array, got shape {labels.shape}')
    if not 0 < test_frac < 1:
        raise ValueError(f'test_frac must be in (0, 1), got {test_frac}')
    if n_splits < 1:
        raise ValueError(f'n_splits must be >= 1, got {n_splits}')
    rng = np.random.default_rng(seed)
    classes = np.unique(labels)
    kfold = abs(test_frac * n_splits - 1.0) < 1e-9 and n_splits > 1
    out = []
    if kfold:
        fold_of = np.empty(labels.shape[0], np.int64)
        start = 0
        for c in classes:
            idx = rng.permutation(np.flatnonzero(labels == c))
            # deal round-robin, starting where the previous class stopped, so fold sizes
            # stay balanced overall as well as per class
            fold_of[idx] = (start + np.arange(idx.shape[0])) % n_splits
            start = (start + idx.shape[0]) % n_splits
        for r in range(n_splits):
            out.append((np.flatnonzero(fold_of != r), np.flatnonzero(fold_of == r)))
        return out
    for _ in range(n_splits):
        test = []
        for c in classes:
            idx = rng.permutation(np.flatnonzero(labels == c))
            k = int(round(idx.shape[0] * test_frac))
            if idx.shape[0] >= 2:
                k = min(max(k, 1), idx.shape[0] - 1)
            else:
                k = 0
            test.append(idx[:k])
        te = np.sort(np.concatenate(test)).astype(np.int64)
        mask = np.ones(labels.shape[0], bool)
        mask[te] = False
        out.append((np.flatnonzero(mask), te))
    return out


def onset_windows(x: np.ndarray, event_bin: int, *, n_bins: int, rng: np.random.Generator,
                  n_before: int = 2, n_after: int = 6, d_min: int = 0,
                  d_early: int = 40, min_age: int | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Training windows of one continuous episode as a streaming detector sees them.

    A live ``SlipEngine`` (``decision='stream'``) decides on a streamer that has seen the
    last ``a`` bins (its age, ``n_bins // 2 <= a <= n_bins``) of its window, the rest of
    the window still empty: its running output equals the model's output on those ``a``
    bins followed by ``n_bins - a`` zero bins (Alg. 1). Each window here is exactly that:
    ``a`` drawn uniformly in ``[min_age, n_bins]``, an end bin ``e`` drawn relative to
    the episode's event bin (slip onset / disturbance start), ``x[..., e - a:e]`` placed at
    the window's start and zero-padded.

    Args:
        x: ``(L, C, T_ep)`` the whole episode binned from its start.
        event_bin: the event's bin index in ``x``.
        n_bins: window length ``W``.
        rng: draws ages and ends.
        n_before: windows ending at or before the event (``e <= event_bin``).
        n_after: windows ending ``d = e - event_bin`` bins after the event, ``d >= d_min``:
            half with ``d < d_early`` (the first moments, where latency is decided), half
            up to the episode's end.
        d_min: the earliest end after the event (bins); the ambiguous first ``d_min``
            bins after an onset get no window.
        min_age: smallest age (default ``n_bins // 2``).

    Returns:
        ``(xw (k, L, C, W) uint8, after (k,) bool, d (k,) int64)``: the windows, whether
        each ends after the event, and its end relative to the event (bins, <= 0 before).

    Raises:
        ValueError: the episode is too short for a window before or after its event.
    """
    L, C, T = x.shape
    lo = n_bins // 2 if min_age is None else int(min_age)
    if not 0 < lo <= n_bins:
        raise ValueError(f'min_age {lo} must be in (0, {n_bins}]')
    if event_bin < n_bins or T - event_bin <= d_min:
        raise ValueError(f'episode of {T} bins, event at {event_bin}: needs >= {n_bins} '
                         f'bins before the event and > {d_min} after it')
    ends, after = [], []
    for _ in range(n_before):
        ends.append(int(rng.integers(n_bins, event_bin + 1)))
        after.append(False)
    top = T - event_bin
    for i in range(n_after):
        if i % 2 == 0 and d_early > d_min:
            d = int(rng.integers(d_min, min(d_early, top) + 1))
        else:
            d = int(rng.integers(min(max(d_early, d_min), top), top + 1))
        ends.append(event_bin + d)
        after.append(True)
    xw = np.zeros((len(ends), L, C, n_bins), np.uint8)
    for k, e in enumerate(ends):
        a = int(rng.integers(lo, n_bins + 1))
        xw[k, ..., :a] = x[..., e - a:e]
    e_arr = np.asarray(ends, np.int64)
    return xw, np.asarray(after, bool), e_arr - int(event_bin)
