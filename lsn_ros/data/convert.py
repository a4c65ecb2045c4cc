"""``lsn-ros convert``: published tactile datasets → labelled event bags (README "Bags").

Sources:

- ``tactilesgnet``: the TactileSGNet release (``sample_<i>_label_<k>.npy``, arrays
  ``(39, 2, T)`` of 0/1 per 20 ms bin, folders ``train/`` ``test/``; e.g. NeuTouch
  Objects-v0 = Ev-Objects, 720 samples, 36 classes, T = 250). One event per active
  (taxel, polarity, bin), at the bin centre; binning the bag with Δ = 20 ms, θ = 0,
  T = 250 gives back the arrays exactly (tested on the real data). Channel c becomes
  polarity c (the release does not document its channel order; ``--channel-order
  on-first`` maps channel 0 to ON as VT-SNN's preprocessing does).
- ``aces``: raw VT-SNN NeuTouch recordings (ACES): text lines ``polarity cell_index
  timestamp`` (seconds; the 4-column ``polarity cell sec nsec`` form is read too), cells
  1–80 with 17 and 49 carrying no taxel → 78 taxels = 2 fingers × 39 (finger-major), and
  ``<name>.startend`` trajectory timings (start reaching reached grasping lifting
  holding). Windows by the published selections (``SELECTIONS``, VT-SNN
  ``vtsnn/preprocess.py``): the label is written at ``phase + offset`` and an end marker
  ``length`` later; the full recording is kept.
- ``tactpt``: VT-SNN preprocessed ``tact.pt`` ``(N, 78, 2, T)`` with
  ``train_80_20_k.txt`` / ``test_80_20_k.txt`` (rows ``index label``). VT-SNN stores ON in
  channel 0 (``preprocess.py``: ``polarity == 1`` → channel 0), so channel c becomes
  polarity ``1 - c``; binning the bag returns the tensor with its channel axis flipped
  into lsn_ros order (0 = OFF, 1 = ON). The splits are written to ``splits.yaml``.

Every converter takes ``topics`` (``{'topic': ..., 'label_topic': ...}``, CLI ``--topic`` /
``--label-topic``: e.g. a namespace ``/left/tactile/events``) and writes windows with
gaps between samples, each closed by its end (end marker or manifest ``end_ns``, so
the windows are bounded without ``max_window_s``), labels as class names
(``'00'`` … zero-padded indices unless names are given), the layout in the bag metadata,
and a manifest (``<bag>.manifest.yaml``) naming each window's source file.
"""
from __future__ import annotations

import argparse
from pathlib import Path
import re
import sys
from typing import Sequence

import numpy as np

from msg_adapters.errors import AdapterError
from msg_adapters.events import EVENT_DTYPE, make_events

from . import bags
from .layout import LAYOUT_HELP, LayoutError, neutouch, resolve_layout, SensorLayout

__all__ = ['SELECTIONS', 'ACES_UNUSED_CELLS', 'cells_to_taxels', 'tensor_to_events',
           'convert_tactilesgnet', 'read_aces_events', 'read_startend', 'convert_aces',
           'convert_tactpt', 'read_split_files', 'T_BASE_NS', 'add_arguments', 'run']

S = 1_000_000_000
T_BASE_NS = 1_600_000_000 * S   # first window of converted datasets (2020-09-13 UTC)
GAP_NS = S // 2                 # empty time between converted samples
# VT-SNN vtsnn/preprocess.py ``selections``: trajectory phase index, offset s, length s
SELECTIONS = {
    'full': (1, 0.0, 8.5), 'reaching': (1, 0.0, 2.0), 'grasp': (3, 0.0, 4.0),
    'lift': (4, 0.0, 0.75), 'hold': (4, 2.0, 1.25), 'lift_hold': (4, 0.0, 2.0),
    'grasp_lift': (3, 0.0, 4.75), 'grasp_lift_hold': (3, 0.0, 6.5),
    # slip_detection/preprocess_slip_data.py: the window starts at the recording's second
    # event (``df.timestamp[1]``), 0.15 s long, 1 ms bins (phase None = that rule)
    'slip': (None, 0.0, 0.15),
}
TRAJECTORY = ('start', 'reaching', 'reached', 'grasping', 'lifting', 'holding')
ACES_UNUSED_CELLS = (17, 49)   # 1-based cells without a taxel
_SAMPLE_RE = re.compile(r'sample_(\d+)_label_(\d+)\.npy$')


class ConvertError(ValueError):
    """Input files that do not match the format; names the file (and line)."""


def tensor_to_events(x: np.ndarray, t0_ns: int, bin_ns: int,
                     polarity_of_channel: Sequence[int] = (0, 1)) -> np.ndarray:
    """One event per active cell of a 0/1 tensor, at the bin centre.

    Args:
        x: (L, C, T) 0/1.
        t0_ns: window start; bin_ns: Δ in ns.
        polarity_of_channel: polarity written for channel c.

    Returns:
        (E,) events sorted by time (ties: taxel, then channel order).
    """
    x = np.asarray(x)
    if x.ndim != 3:
        raise ConvertError(f'expected a (L, C, T) array, got shape {x.shape}')
    vals = np.unique(x)
    if not np.all(np.isin(vals, (0, 1))):
        raise ConvertError(f'expected 0/1 values, got {vals[:5]}')
    taxel, ch, k = np.nonzero(x)
    order = np.lexsort((ch, taxel, k))
    pol = np.asarray(polarity_of_channel, dtype=np.uint8)[ch[order]]
    return make_events(t0_ns + k[order].astype(np.int64) * bin_ns + bin_ns // 2,
                       taxel[order], pol, sort=False)


def _label_name(k: int, names: Sequence[str] | None) -> str:
    return names[k] if names else f'{k:02d}'


# ------------------------------------------------------------------ TactileSGNet
def _sgnet_files(folder: Path) -> list[tuple[int, int, Path]]:
    out = []
    for f in folder.glob('*.npy'):
        m = _SAMPLE_RE.search(f.name)
        if m:
            out.append((int(m.group(1)), int(m.group(2)), f))
    return sorted(out)


def convert_tactilesgnet(src: Path | str, out: Path | str, *, storage: str = 'mcap',
                         bin_duration_s: float = 0.02, limit: int | None = None,
                         channel_order: str = 'index', packet_ns: int = 100_000_000,
                         class_names: Sequence[str] | None = None,
                         layout: SensorLayout | None = None,
                         topics: dict[str, str] | None = None) -> list[Path]:
    """TactileSGNet ``.npy`` folders → one bag per split folder (``train``, ``test``; or
    ``all`` when ``src`` holds the files directly).

    Args:
        src: release folder (with ``train/`` and ``test/``, or the files).
        out: output folder (created); bags ``out/<split>``.
        limit: convert at most this many samples per split (first by sample index).
        channel_order: ``'index'`` (channel c → polarity c) or ``'on-first'``.
        layout: the sensor the arrays come from (default NeuTouch, 1 finger): arrays
            must have its L taxels; stored in the bags' metadata.

    Returns:
        The bag paths.
    """
    src, out = Path(src), Path(out)
    splits = [d for d in ('train', 'test') if (src / d).is_dir()]
    folders = [(d, src / d) for d in splits] or [('all', src)]
    pol = (0, 1) if channel_order == 'index' else (1, 0)
    if channel_order not in ('index', 'on-first'):
        raise ValueError(f"channel_order must be 'index' or 'on-first', got {channel_order!r}")
    bin_ns = int(round(bin_duration_s * 1e9))
    out.mkdir(parents=True, exist_ok=True)
    layout = layout or neutouch(1)
    written = []
    for split, folder in folders:
        files = _sgnet_files(folder)
        if not files:
            raise ConvertError(f'{folder}: no sample_<i>_label_<k>.npy files')
        if limit is not None:
            files = files[:limit]
        path = out / split
        windows = []
        t = T_BASE_NS
        with bags.EventBagWriter(path, storage=storage, layout=layout,
                                 packet_ns=packet_ns, **(topics or {})) as w:
            for i, k, f in files:
                x = np.load(f)
                if x.ndim != 3 or x.shape[:2] != (layout.n_locations, 2):
                    raise ConvertError(f'{f}: expected ({layout.n_locations}, 2, T) for '
                                       f'layout {layout.name!r}, got {x.shape}; pass '
                                       '--layout for the sensor the arrays come from')
                label = _label_name(k, class_names)
                w.write_label(t, label)
                w.write_events(tensor_to_events(x, t, bin_ns, pol))
                windows.append((bags.Window(str(path), t, label, 'manifest',
                                            t + x.shape[2] * bin_ns), f.name))
                t += x.shape[2] * bin_ns + GAP_NS
        _write_source_manifest(path, windows)
        written.append(path)
    return written


def _write_source_manifest(bag: Path, windows) -> Path:
    import yaml
    man = bag.parent / f'{bag.name}.manifest.yaml'
    rows = [{'bag': bag.name, 'start_ns': w.start_ns, 'end_ns': w.end_ns, 'label': w.label,
             'source': src} for w, src in windows]
    man.write_text(yaml.safe_dump({'samples': rows}, sort_keys=False))
    return man


# ------------------------------------------------------------------------ ACES
def cells_to_taxels(cells: np.ndarray) -> np.ndarray:
    """ACES cell index (1–80) → location (0–77); cells 17 and 49 → −1 (no taxel).

    Same as VT-SNN: ``data_matrix[cell - 1]`` then ``np.delete(..., [16, 48], 0)``.
    """
    c0 = np.asarray(cells, dtype=np.int64) - 1
    out = c0 - (c0 > 16) - (c0 > 48)
    out[(c0 == 16) | (c0 == 48)] = -1
    return out


def read_aces_events(path: Path | str, *, with_raw_times: bool = False):
    """Read an ACES ``.tact`` text file.

    Returns:
        ``(events, n_unused)``: events sorted by time (locations 0–77) and the number of
        events on cells 17/49 (no taxel; counted, not kept); with ``with_raw_times`` also
        the (E,) ns times of all lines in file order.

    Raises:
        ConvertError: malformed lines, cells outside 1–80, polarity not 0/1, negative
            or non-finite times (file and line named).
    """
    path = Path(path)
    try:
        arr = np.loadtxt(path, ndmin=2, dtype=np.float64)
    except ValueError as exc:
        raise ConvertError(f'{path}: not "polarity cell_index timestamp" lines ({exc})') \
            from exc
    if arr.shape[0] == 0:
        empty = (np.zeros(0, EVENT_DTYPE), 0)
        return (*empty, np.zeros(0, np.int64)) if with_raw_times else empty
    if arr.shape[1] == 3:
        t_ns = np.rint(arr[:, 2] * 1e9).astype(np.int64)
    elif arr.shape[1] == 4:   # polarity cell sec nsec (VT-SNN's newer files)
        t_ns = arr[:, 2].astype(np.int64) * S + arr[:, 3].astype(np.int64)
    else:
        raise ConvertError(f'{path}: {arr.shape[1]} columns; expected 3 (polarity cell '
                           't_s) or 4 (polarity cell sec nsec)')
    if np.any(t_ns < 0) or not np.all(np.isfinite(arr[:, 2:])):
        i = int(np.flatnonzero((t_ns < 0) | ~np.isfinite(arr[:, 2:]).all(axis=1))[0])
        raise ConvertError(f'{path}:{i + 1}: timestamp {" ".join(map(str, arr[i, 2:]))} is '
                           'negative or not finite; event times must be >= 0 s')
    pol, cell = arr[:, 0], arr[:, 1]
    if not np.all(np.isin(pol, (0, 1))):
        i = int(np.flatnonzero(~np.isin(pol, (0, 1)))[0])
        raise ConvertError(f'{path}:{i + 1}: polarity {pol[i]} is not 0/1')
    if np.any((cell < 1) | (cell > 80) | (cell != np.round(cell))):
        i = int(np.flatnonzero((cell < 1) | (cell > 80) | (cell != np.round(cell)))[0])
        raise ConvertError(f'{path}:{i + 1}: cell {cell[i]} outside 1-80')
    loc = cells_to_taxels(cell.astype(np.int64))
    keep = loc >= 0
    ev = make_events(t_ns[keep], loc[keep], pol[keep].astype(np.uint8))
    if with_raw_times:
        return ev, int((~keep).sum()), t_ns
    return ev, int((~keep).sum())


def read_startend(path: Path | str) -> tuple[float, ...]:
    """The six trajectory timings (s) of a ``.startend`` file."""
    path = Path(path)
    vals = path.read_text().split()
    if len(vals) != 6:
        raise ConvertError(f'{path}: expected 6 timings ({" ".join(TRAJECTORY)}), '
                           f'got {len(vals)}')
    return tuple(float(v) for v in vals)


def convert_aces(tactile_dir: Path | str, trajectory_dir: Path | str, out: Path | str, *,
                 selection: str = 'grasp_lift_hold', storage: str = 'mcap',
                 names: Sequence[str] | None = None, packet_ns: int = 10_000_000,
                 label_of=None, layout: SensorLayout | None = None,
                 topics: dict[str, str] | None = None) -> list[Path]:
    """ACES recordings → one bag per recording (``out/<name>``).

    Args:
        tactile_dir: folder of ``<name>.tact`` files.
        trajectory_dir: folder of ``<name>.startend`` files.
        selection: key of :data:`SELECTIONS`.
        names: recordings to convert (default: every ``.tact``).
        label_of: ``name -> label`` (default: the name without its ``_NN`` suffix, e.g.
            ``107-a_pepsi_bottle_03`` → ``107-a_pepsi_bottle``; ``stable_01`` → ``stable``).
    """
    if selection not in SELECTIONS:
        raise ValueError(f'unknown selection {selection!r}; one of {sorted(SELECTIONS)}')
    phase, offset, length = SELECTIONS[selection]
    tactile_dir, trajectory_dir, out = Path(tactile_dir), Path(trajectory_dir), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    names = sorted(names or [p.stem for p in tactile_dir.glob('*.tact')])
    if not names:
        raise ConvertError(f'{tactile_dir}: no .tact files')
    label_of = label_of or (lambda n: re.sub(r'_\d+$', '', n))
    layout = _neutouch2_like(layout, 'ACES cells 1-80')
    written = []
    for name in names:
        ev, n_unused, raw_t = read_aces_events(tactile_dir / f'{name}.tact',
                                               with_raw_times=True)
        if phase is None:   # slip: from the recording's second event
            if raw_t.shape[0] < 2:
                raise ConvertError(f'{name}.tact: fewer than 2 events; no slip window')
            start = int(raw_t[1]) + int(round(offset * 1e9))
        else:
            traj = read_startend(trajectory_dir / f'{name}.startend')
            start = int(round((traj[phase] + offset) * 1e9))
        end = start + int(round(length * 1e9))
        path = out / name
        with bags.EventBagWriter(path, storage=storage, layout=layout,
                                 packet_ns=packet_ns, **(topics or {})) as w:
            w.write_label(start, label_of(name))
            w.write_label(end, '')
            w.write_events(ev)
        if n_unused:
            print(f'{name}: {n_unused} events on cells {ACES_UNUSED_CELLS} (no taxel) '
                  'not written', file=sys.stderr)
        _write_source_manifest(path, [(bags.Window(str(path), start, label_of(name),
                                                   'manifest', end), f'{name}.tact')])
        written.append(path)
    return written


def _neutouch2_like(layout: SensorLayout | None, what: str) -> SensorLayout:
    """``layout`` (default NeuTouch, 2 fingers) for sources whose taxels are NeuTouch's 2 x
    39 (other coordinates or frame ids are fine); anything else is refused."""
    if layout is None:
        return neutouch(2)
    if layout.n_locations != 78 or layout.fingers != 2:
        raise ConvertError(f'{what} map onto NeuTouch\'s 2 x 39 taxels; layout '
                           f'{layout.summary()} does not fit (use --layout neutouch2 or a '
                           'layout of 78 taxels on 2 fingers)')
    return layout


# ---------------------------------------------------------------------- tact.pt
def read_split_files(folder: Path | str, prefix: str = '80_20') -> list[dict[str, np.ndarray]]:
    """VT-SNN ``train_<prefix>_<k>.txt`` / ``test_<prefix>_<k>.txt`` (rows ``index label``).

    Returns:
        ``[{'train': (n, 2) int, 'test': (m, 2) int}]`` for k = 1, 2, ...
    """
    folder = Path(folder)
    out = []
    k = 1
    while (folder / f'train_{prefix}_{k}.txt').is_file():
        d = {}
        for part in ('train', 'test'):
            f = folder / f'{part}_{prefix}_{k}.txt'
            try:
                d[part] = np.loadtxt(f, dtype=np.int64, ndmin=2)
            except (OSError, ValueError) as exc:
                raise ConvertError(f'{f}: expected rows "index label" ({exc})') from exc
            if d[part].shape[1] != 2:
                raise ConvertError(f'{f}: expected 2 columns, got {d[part].shape[1]}')
        out.append(d)
        k += 1
    return out


def convert_tactpt(tact: Path | str, out: Path | str, *, splits_dir: Path | str | None = None,
                   bin_duration_s: float = 0.02, storage: str = 'mcap',
                   class_names: Sequence[str] | None = None,
                   packet_ns: int = 100_000_000, layout: SensorLayout | None = None,
                   topics: dict[str, str] | None = None) -> Path:
    """``tact.pt`` (N, 78, 2, T) + split files → one bag ``out/tact`` (+ ``splits.yaml``).

    Sample i's window is the i-th window of the bag (index order); its label comes from
    the split files (every index must have one consistent label).
    """
    import torch
    import yaml
    tact, out = Path(tact), Path(out)
    splits_dir = Path(splits_dir) if splits_dir is not None else tact.parent
    x = torch.load(tact, map_location='cpu', weights_only=True)
    x = np.asarray(x.numpy() if hasattr(x, 'numpy') else x)
    if x.ndim == 5 and x.shape[2:4] == (1, 1):   # the (N, 156, 1, 1, T) view
        x = x.reshape(x.shape[0], 78, 2, x.shape[-1])
    if x.ndim != 4 or x.shape[1:3] != (78, 2):
        raise ConvertError(f'{tact}: expected (N, 78, 2, T), got {x.shape}')
    layout = _neutouch2_like(layout, 'tact.pt (N, 78, 2, T)')
    rounds = read_split_files(splits_dir)
    if not rounds:
        raise ConvertError(f'{splits_dir}: no train_80_20_<k>.txt / test_80_20_<k>.txt')
    label = np.full(x.shape[0], -1, np.int64)
    for r in rounds:
        for rows in r.values():
            idx, lab = rows[:, 0], rows[:, 1]
            if idx.min() < 0 or idx.max() >= x.shape[0]:
                raise ConvertError(f'split index outside 0..{x.shape[0] - 1}')
            clash = (label[idx] >= 0) & (label[idx] != lab)
            if clash.any():
                raise ConvertError(f'sample {int(idx[clash][0])} has two labels in the '
                                   'split files')
            label[idx] = lab
    missing = np.flatnonzero(label < 0)
    if missing.size:
        print(f'{tact}: {missing.size} samples appear in no split file; written without a '
              'label (skipped by datasets)', file=sys.stderr)
    out.mkdir(parents=True, exist_ok=True)
    bin_ns = int(round(bin_duration_s * 1e9))
    path = out / 'tact'
    t = T_BASE_NS
    windows = []
    starts = np.zeros(x.shape[0], np.int64)
    with bags.EventBagWriter(path, storage=storage, layout=layout,
                             packet_ns=packet_ns, **(topics or {})) as w:
        for i in range(x.shape[0]):
            starts[i] = t
            if label[i] >= 0:
                name = _label_name(int(label[i]), class_names)
                w.write_label(t, name)
                windows.append((bags.Window(str(path), t, name, 'manifest',
                                            t + x.shape[3] * bin_ns), f'{tact.name}[{i}]'))
            w.write_events(tensor_to_events(x[i], t, bin_ns, (1, 0)))
            t += x.shape[3] * bin_ns + GAP_NS
    _write_source_manifest(path, windows)
    # splits as window indices of the bag's labelled windows (index order)
    win_of = {int(i): j for j, i in enumerate(np.flatnonzero(label >= 0))}
    doc = {'bag': 'tact', 'rounds': [{'train': [win_of[int(i)] for i in r['train'][:, 0]],
                                      'test': [win_of[int(i)] for i in r['test'][:, 0]]}
                                     for r in rounds]}
    (out / 'splits.yaml').write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


# --------------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest='source', required=True, metavar='SOURCE')
    p = sub.add_parser('tactilesgnet', help='TactileSGNet .npy folders (e.g. Ev-Objects)')
    p.add_argument('src', help='release folder (train/ test/) or a .zip of it')
    p.add_argument('out', help='output folder (bags out/train, out/test)')
    p.add_argument('--limit', type=int, default=None, help='samples per split (first N)')
    p.add_argument('--channel-order', choices=('index', 'on-first'), default='index',
                   help='index: channel c is polarity c; on-first: channel 0 is ON (as '
                        "VT-SNN's preprocessing)")
    p.add_argument('--bin-duration', type=float, default=0.02,
                   help="seconds per bin of the release's arrays")
    p = sub.add_parser('aces', help='raw VT-SNN ACES recordings + .startend timings')
    p.add_argument('tactile_dir', help='folder of the ACES tactile recordings')
    p.add_argument('trajectory_dir', help='folder of the .startend phase timings')
    p.add_argument('out', help='output folder of the bags')
    p.add_argument('--selection', choices=sorted(SELECTIONS), default='grasp_lift_hold',
                   help='which phases of each recording make the window')
    p = sub.add_parser('tactpt', help='VT-SNN tact.pt + train/test_80_20_k.txt')
    p.add_argument('tact', help='tact.pt')
    p.add_argument('out', help='output folder of the bags')
    p.add_argument('--splits-dir', default=None, help='folder of split files (default: '
                   "tact.pt's folder)")
    p.add_argument('--bin-duration', type=float, default=0.02,
                   help="seconds per bin of tact.pt's arrays")
    for p in sub.choices.values():
        p.add_argument('--storage', choices=bags.STORAGES, default='mcap',
                       help='rosbag2 storage plugin of the bags')
        p.add_argument('--topic', default=bags.EVENT_TOPIC,
                       help=f'event topic written (default {bags.EVENT_TOPIC})')
        p.add_argument('--label-topic', default=bags.LABEL_TOPIC,
                       help=f'label topic written (default {bags.LABEL_TOPIC})')
        p.add_argument('--layout', default=None, metavar='NAME|YAML',
                       help=LAYOUT_HELP + '; stored in the bags (default: neutouch for '
                       'tactilesgnet, neutouch2 for aces / tactpt)')


def run(args: argparse.Namespace) -> int:
    import shutil
    tmp = None
    try:
        layout = resolve_layout(getattr(args, 'layout', None))
        topics = {'topic': getattr(args, 'topic', bags.EVENT_TOPIC),
                  'label_topic': getattr(args, 'label_topic', bags.LABEL_TOPIC)}
        if args.source == 'tactilesgnet':
            src = Path(args.src)
            if src.suffix == '.zip':
                import tempfile
                import zipfile
                tmp = tempfile.mkdtemp(prefix='lsn_ros_convert_')
                with zipfile.ZipFile(src) as zf:
                    zf.extractall(tmp)
                inner = [d for d in Path(tmp).iterdir() if d.is_dir()]
                src = inner[0] if len(inner) == 1 else Path(tmp)
            paths = convert_tactilesgnet(src, args.out, storage=args.storage,
                                         bin_duration_s=args.bin_duration, limit=args.limit,
                                         channel_order=args.channel_order, layout=layout,
                                         topics=topics)
        elif args.source == 'aces':
            paths = convert_aces(args.tactile_dir, args.trajectory_dir, args.out,
                                 selection=args.selection, storage=args.storage,
                                 layout=layout, topics=topics)
        else:
            paths = [convert_tactpt(args.tact, args.out, splits_dir=args.splits_dir,
                                    bin_duration_s=args.bin_duration, storage=args.storage,
                                    layout=layout, topics=topics)]
    except (ConvertError, LayoutError, bags.BagError, AdapterError,
            FileNotFoundError) as exc:
        print(f'lsn-ros convert: error: {exc}', file=sys.stderr)
        return 2
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    for p in paths:
        print(p)
    return 0
