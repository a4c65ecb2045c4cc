"""Dataset-facing helpers that training, cross-validation and evaluation share.

* :class:`TensorSet` / :func:`as_tensor_set`: a dataset held as tensors ``x (S, L, C, T)``,
  ``y (S,)`` with the metadata a checkpoint needs (``classes``, ``layout``, ``binning``,
  ``sources``).
* :func:`binning_for` (the task defaults :data:`TASK_DEFAULTS`), :func:`open_bags`,
  :func:`merge_time_bins` / :func:`merged_binning` (coarser time bins),
  :func:`dataset_meta`, :func:`layout_kwargs`, :func:`build_for` (a registry model sized
  for a dataset).
* :func:`load_tactilesgnet`: a TactileSGNet release folder as one :class:`TensorSet`.
* splits and derived sets: :func:`stratified_splits`, :func:`carve_validation`,
  :func:`restrict_classes`, :func:`per_class_subset`.

Imports only :mod:`lsn_ros.snn` and :mod:`lsn_ros.data` (never the training stages).
"""
from __future__ import annotations

import os
from pathlib import Path
import re
from typing import Any, Sequence, TYPE_CHECKING

import numpy as np
import torch
from torch import Tensor

from .snn.base import TactileModel

if TYPE_CHECKING:
    from .data.binning import BinningConfig
    from .data.dataset import BagDataset
    from .data.layout import LayoutLike, SensorLayout

#: per-task binning defaults (NeuTouch preprocessing published with VT-SNN: the object
#: windows bin with threshold 1; ``slip_detection/preprocess_slip_data.py`` uses 0, i.e. a
#: channel fires on any event in its 1 ms bin); slip windows are T = 150 bins from each
#: label (a slip window starts at the slip onset, README "Bags"), however long the episode
TASK_DEFAULTS: dict[str, dict[str, Any]] = {
    'objects': {'bin_duration_s': 0.02, 'threshold': 1},
    'slip': {'bin_duration_s': 0.001, 'threshold': 0, 'n_bins': 150},
}

#: datasets up to this many bytes (as uint8 0/1) are held in memory as one tensor
MATERIALIZE_LIMIT_BYTES = 4 << 30


class TensorSet(torch.utils.data.Dataset):
    """A dataset held as tensors: ``x (S, L, C, T)`` (uint8 0/1 or float) and ``y (S,)``,
    optionally ``y_steps (S, T)``: the class after each prefix of ``t = 1..T`` bins
    (column ``t - 1``; ``-1`` = no loss there), the labels of ``step_loss='prefix'``.

    Carries the metadata of the dataset it came from (``classes``, ``layout``,
    ``binning``, ``sources``) so a :func:`lsn_ros.train.fit` / checkpoint can describe
    itself.
    """

    def __init__(self, x: Tensor, y: Tensor, *, classes: Sequence[str] | None = None,
                 layout: LayoutLike | None = None,
                 binning: BinningConfig | dict[str, Any] | None = None, sources: Any = None,
                 y_steps: Tensor | None = None):
        if x.dim() != 4 or y.dim() != 1 or len(x) != len(y):
            raise ValueError(f'TensorSet: expected x (S, L, C, T) and y (S,), got '
                             f'{tuple(x.shape)} and {tuple(y.shape)}')
        if y_steps is not None and tuple(y_steps.shape) != (len(x), x.shape[-1]):
            raise ValueError(f'TensorSet: expected y_steps (S, T) = {(len(x), x.shape[-1])}, '
                             f'got {tuple(y_steps.shape)}')
        self.x, self.y = x, y.long()
        self.y_steps = None if y_steps is None else y_steps.long()
        self.classes = list(classes) if classes is not None else None
        self.layout, self.binning, self.sources = layout, binning, sources

    def __len__(self) -> int:
        return len(self.y)

    def __getitem__(self, i: int) -> tuple[Tensor, int]:
        return self.x[i].float(), int(self.y[i])

    @property
    def labels(self) -> np.ndarray:
        return self.y.numpy()

    def subset(self, idx: Sequence[int] | np.ndarray | Tensor) -> 'TensorSet':
        idx = torch.as_tensor(np.asarray(idx), dtype=torch.long)
        return TensorSet(self.x[idx], self.y[idx], classes=self.classes, layout=self.layout,
                         binning=self.binning, sources=self.sources,
                         y_steps=None if self.y_steps is None else self.y_steps[idx])


def as_tensor_set(ds: torch.utils.data.Dataset) -> TensorSet:
    """Materialise any ``(x (L, C, T), y)`` dataset once (bins each sample once).

    0/1 spike tensors are stored as uint8 (4× less memory); anything else as float32.
    """
    if isinstance(ds, TensorSet):
        return ds
    meta = {k: getattr(ds, k, None) for k in ('classes', 'layout', 'binning', 'sources')}
    x, y = getattr(ds, 'x', None), getattr(ds, 'y', None)
    if isinstance(x, Tensor) and isinstance(y, Tensor) and x.dim() == 4 and len(x) == len(y):
        return TensorSet(x, y, **meta)  # e.g. BagDataset: already binned tensors
    n = len(ds)
    if n == 0:
        raise ValueError('empty dataset: no samples to train or evaluate on')
    x0, _ = ds[0]
    x0 = torch.as_tensor(x0)
    if x0.dim() != 3:
        raise ValueError(f'dataset samples must be x of shape (L, C, T), got '
                         f'{tuple(x0.shape)}')
    if n * x0.numel() > MATERIALIZE_LIMIT_BYTES:
        raise ValueError(f'dataset of {n} samples × {tuple(x0.shape)} is too large to '
                         'hold in memory; train on fewer bags or shorter windows')
    xs, ys = [], []
    binary = True
    for i in range(n):
        x, y = ds[i]
        x = torch.as_tensor(x, dtype=torch.float32)
        if binary and not bool(((x == 0) | (x == 1)).all()):
            binary = False
        xs.append(x)
        ys.append(int(y))
    x = torch.stack(xs)
    x = x.to(torch.uint8) if binary else x
    if meta['classes'] is None and hasattr(ds, 'dataset'):  # torch Subset
        meta = {k: getattr(ds.dataset, k, None) for k in meta}
    return TensorSet(x, torch.tensor(ys), **meta)


def binning_for(task: str, *, bin_duration_s: float | None = None,
                threshold: int | None = None, n_bins: int | None = None,
                n_taxels: int | None = None) -> BinningConfig:
    """A ``BinningConfig`` with the task's defaults (objects 20 ms, slip 1 ms)."""
    from .data.binning import BinningConfig
    if task not in TASK_DEFAULTS:
        raise ValueError(f'unknown task {task!r}; use {" or ".join(TASK_DEFAULTS)}')
    d = dict(TASK_DEFAULTS[task])
    if bin_duration_s is not None:
        d['bin_duration_s'] = bin_duration_s
    if threshold is not None:
        d['threshold'] = threshold
    if n_bins is not None:
        d['n_bins'] = n_bins
    if n_taxels is not None:
        d['n_taxels'] = n_taxels
    return BinningConfig(**d)


def merged_binning(binning: BinningConfig | dict[str, Any] | None, k: int
                   ) -> BinningConfig | dict[str, Any] | None:
    """The binning of :func:`merge_time_bins`: ``k`` consecutive bins of ``binning`` as
    one, i.e. bin duration ``k·Δ`` (computed in integer ns), ``T // k`` bins (``None``
    stays ``None``), the same threshold, taxels and polarities.

    Args:
        binning: a ``BinningConfig``, its dict, or ``None`` (returned as is).
        k: bins per merged bin, ``>= 1``; ``1`` returns ``binning`` itself.

    Returns:
        The same kind as ``binning`` (a ``BinningConfig`` or a dict).

    Raises:
        ValueError: ``k < 1``, or a threshold other than 0 (see :func:`merge_time_bins`).
    """
    k = _merge_factor(k)
    if k == 1 or binning is None:
        return binning
    d = dict(binning) if isinstance(binning, dict) else binning.to_dict()
    if int(d.get('threshold', 0)) != 0:
        raise ValueError(f'merging {k} bins needs spikes binned with threshold 0 (a merged '
                         'bin fires when any of its bins did); with threshold '
                         f"{d['threshold']} bin the events at {k} x the bin duration "
                         'instead (--bin-duration)')
    bin_ns = int(round(float(d['bin_duration_s']) * 1e9))
    d['bin_duration_s'] = k * bin_ns / 1e9
    if d.get('n_bins') is not None:
        d['n_bins'] = int(d['n_bins']) // k
    if isinstance(binning, dict):
        return d
    return type(binning).from_dict(d)


def merge_time_bins(ds: TensorSet, k: int) -> TensorSet:
    r"""``ds`` with every ``k`` consecutive time bins merged into one (coarser time).

    .. math::
        x'_{l,c,j} = \max_{0 \le i < k} x_{l,c,jk+i}, \qquad j = 0 .. \lfloor T/k
        \rfloor - 1

    A merged bin fires when any of its ``k`` bins fired; the last ``T mod k`` bins are
    dropped (as binning drops a window's partial last bin). On spikes binned with
    threshold 0 this is exactly binning the same events with bin duration ``k·Δ`` and
    threshold 0 (a channel has an event in the merged bin iff it has one in one of its
    bins), which is the binning recorded (:func:`merged_binning`): a checkpoint trained
    on the merged set is served by the live engine binning 100 ms bins for ``k = 5``
    on 20 ms data.

    Args:
        ds: a 0/1 spike set ``x (S, L, C, T)`` binned with threshold 0 (e.g. the
            TactileSGNet release, :func:`load_tactilesgnet`; bags with ``--threshold 0``).
        k: bins per merged bin, ``1 <= k <= T``; ``1`` returns ``ds`` itself.

    Returns:
        A :class:`TensorSet` ``(S, L, C, T // k)`` of the same dtype, labels, classes,
        layout and sources, with the merged binning.

    Raises:
        ValueError: ``k`` outside ``1..T``, ``x`` not 0/1, or the set's binning has a
            threshold other than 0 (the OR of thresholded bins is no binning of the
            events: bin them at ``k·Δ`` instead).
    """
    k = _merge_factor(k)
    if k == 1:
        return ds
    T = int(ds.x.shape[-1])
    if k > T:
        raise ValueError(f'cannot merge {k} bins: the windows have only T = {T}')
    binning = merged_binning(ds.binning, k)
    x = ds.x[..., :T // k * k]
    if not bool(((x == 0) | (x == 1)).all()):
        raise ValueError('merging bins needs 0/1 spike tensors')
    x = x.reshape(*x.shape[:-1], T // k, k).amax(-1)
    return TensorSet(x.contiguous(), ds.y, classes=ds.classes, layout=ds.layout,
                     binning=binning, sources=ds.sources)


def merge_to_binning(ds: TensorSet, binning: BinningConfig | dict[str, Any] | None
                     ) -> TensorSet:
    """``ds`` merged (:func:`merge_time_bins`) to ``binning`` when that is its binning with
    ``k >= 2`` bins in one (a checkpoint trained with ``--merge-bins k``, evaluated on the
    release it was trained on); otherwise ``ds`` itself (a checkpoint's loader then
    accepts or refuses the pair as before).

    Args:
        ds: a spike set with its binning (``ds.binning``).
        binning: the wanted binning (a ``BinningConfig``, its dict, or ``None``).
    """
    if binning is None or ds.binning is None:
        return ds
    want = dict(binning) if isinstance(binning, dict) else binning.to_dict()
    have = dict(ds.binning) if isinstance(ds.binning, dict) else ds.binning.to_dict()
    have_ns = int(round(float(have['bin_duration_s']) * 1e9))
    want_ns = int(round(float(want['bin_duration_s']) * 1e9))
    if have_ns <= 0 or want_ns % have_ns:
        return ds
    k = want_ns // have_ns
    if k < 2 or int(have.get('threshold', 0)) != 0 or int(ds.x.shape[-1]) < k or \
            merged_binning(have, k) != want:
        return ds
    return merge_time_bins(ds, k)


def _merge_factor(k: Any) -> int:
    if isinstance(k, bool) or int(k) != k or int(k) < 1:
        raise ValueError(f'bins to merge must be an integer >= 1, got {k!r}')
    return int(k)


#: ``--merge-bins`` help (train, crossval)
MERGE_BINS_HELP = ('merge every K consecutive input bins into one (a merged bin fires when '
                   'any of its bins did; needs threshold 0): 20 ms bins -> K x 20 ms, T -> '
                   'T // K; the checkpoint records the merged binning, which the live '
                   'engine serves (1: off)')


def open_bags(bags: Sequence[str | os.PathLike], *, task: str = 'objects',
              binning: BinningConfig | None = None, topic: str | None = None,
              cache_dir: str | os.PathLike | None = None,
              layout: SensorLayout | None = None,
              layout_what: str = '--layout', layout_advice: str | None = None,
              label_topic: str | None = None, max_window_s: float | None = None,
              skip_out_of_range: bool = False,
              global_frames: Sequence[str] | None = None) -> BagDataset:
    """``BagDataset`` over ``bags`` with the task's binning (or ``binning``).

    ``label_topic`` (default ``/tactile/label``), ``max_window_s`` (None: the dataset's
    default bound, ``inf``: unbounded), ``skip_out_of_range`` and ``global_frames``
    (frame ids of packets with global taxels; None: the layout's) go to ``BagDataset``
    (:func:`add_bag_flags` makes them CLI flags).

    ``layout`` (a ``SensorLayout``; default: the one stored in the bags, else NeuTouch by
    the largest taxel) is the sensor the bags are read with; a bag that stores another
    one is refused (``LayoutMismatch`` naming the bag and ``layout_what``, then
    ``layout_advice``).
    """
    from .data.dataset import BagDataset
    if not bags:
        raise ValueError('no bags given (--bags BAG...)')
    for b in bags:
        if not Path(b).exists():
            raise FileNotFoundError(f'bag {b} not found')
    cfg = binning if binning is not None else binning_for(task)
    kw: dict[str, Any] = {}
    if topic:
        kw['topic'] = topic
    if cache_dir:
        kw['cache_dir'] = cache_dir
    if label_topic:
        kw['label_topic'] = label_topic
    if max_window_s is not None:
        kw['max_window_s'] = None if max_window_s == float('inf') else max_window_s
    if skip_out_of_range:
        kw['skip_out_of_range'] = True
    if global_frames:
        kw['global_frames'] = list(global_frames)
    if layout is not None:
        _check_bag_layouts(bags, layout, layout_what, layout_advice)
        kw['layout'] = layout
    return BagDataset([str(b) for b in bags], cfg, **kw)


def add_bag_flags(p: Any) -> None:
    """``--label-topic``, ``--max-window-s``, ``--skip-out-of-range``,
    ``--global-frames`` (train, eval, crossval, energy); :func:`bag_flags` reads them
    back as :func:`open_bags` keywords."""
    p.add_argument('--label-topic', default=None, metavar='TOPIC',
                   help='label topic in the bags (default /tactile/label; e.g. '
                        '/left/tactile/label for bags recorded under a namespace)')
    p.add_argument('--max-window-s', type=float, default=None, metavar='S',
                   help='without --n-bins, a window longer than this (no end marker: it '
                        'ends at the next label or the bag\'s last event) is skipped and '
                        'reported (default 60; inf: unbounded)')
    p.add_argument('--skip-out-of-range', action='store_true',
                   help='use bags whose packets carry taxels beyond the layout, without '
                        'those packets (counted in the report); default: refuse such a bag')
    from .data.layout import GLOBAL_FRAMES_HELP
    p.add_argument('--global-frames', nargs='+', default=None, metavar='NAME',
                   help=GLOBAL_FRAMES_HELP)


def bag_flags(args: Any) -> dict[str, Any]:
    """The :func:`add_bag_flags` values as :func:`open_bags` keywords."""
    return {'label_topic': getattr(args, 'label_topic', None),
            'max_window_s': getattr(args, 'max_window_s', None),
            'skip_out_of_range': bool(getattr(args, 'skip_out_of_range', False)),
            'global_frames': getattr(args, 'global_frames', None)}


def _check_bag_layouts(bags: Sequence[str | os.PathLike], layout: LayoutLike | None,
                       what: str, advice: str | None = None) -> None:
    """Every bag that stores its sensor layout stores ``layout``'s (frame ids included)."""
    from .data.bags import find_bags, read_layout
    from .data.layout import check_bag_layout
    dirs = [b for b in bags if not str(b).endswith(('.yaml', '.yml'))]
    for p in (find_bags(dirs) if dirs else []):
        if (Path(p) / 'metadata.yaml').is_file():
            check_bag_layout(p, read_layout(p), layout, layout_what=what,
                             **({'advice': advice} if advice else {}))


def dataset_meta(ds: Any) -> dict[str, Any]:
    """``classes``, ``layout``, ``binning``, ``sources`` of a dataset (with fallbacks)."""
    out = {k: getattr(ds, k, None) for k in ('classes', 'layout', 'binning', 'sources')}
    if out['classes'] is None:
        raise ValueError('the dataset has no .classes; name the classes')
    return out


def layout_kwargs(layout: LayoutLike | None) -> dict[str, Any]:
    """Model kwargs a sensor layout provides: ``coords`` (L, 2) and ``taxels_per_finger``
    (the spatial graph and the per-pad location order need them)."""
    if layout is None:
        return {}
    d = layout.to_dict() if hasattr(layout, 'to_dict') else dict(layout)
    out: dict[str, Any] = {}
    if d.get('coords') is not None:
        out['coords'] = np.asarray(d['coords'], dtype=np.float64).tolist()
    if d.get('taxels_per_finger'):
        out['taxels_per_finger'] = int(d['taxels_per_finger'])
    return out


def build_for(name: str, ds: Any, model_kwargs: dict[str, Any] | None = None,
              seed: int = 0) -> TactileModel:
    """Build registry model ``name`` sized for dataset ``ds`` (L, C, T, K), seeded.

    The dataset's layout supplies ``coords`` / ``taxels_per_finger`` to models that take
    them (models that do not are built without them).
    """
    from .snn.registry import build_model
    x0, _ = ds[0]
    L, C, T = tuple(torch.as_tensor(x0).shape)
    sizes = dict(n_locations=L, n_channels=C, n_steps=T, n_classes=len(ds.classes))
    user = dict(model_kwargs or {})
    geo = {k: v for k, v in layout_kwargs(getattr(ds, 'layout', None)).items()
           if k not in user}
    if geo and len(geo.get('coords', [None] * L)) != L:
        geo = {}
    torch.manual_seed(seed)
    try:
        return build_model(name, **{**geo, **user, **sizes})
    except TypeError:
        if not geo:
            raise
    except ValueError as exc:   # a graph model meeting a layout without coordinates
        layout = getattr(ds, 'layout', None)
        if 'coords' in user or 'coords' not in str(exc) or layout is None:
            raise
        from .data.layout import require_coords
        require_coords(layout, name)
        raise
    torch.manual_seed(seed)
    return build_model(name, **{**user, **sizes})


def stratified_splits(labels: np.ndarray, n_splits: int = 5, test_frac: float = 0.2,
                      seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """Stratified train/test splits; the data room's implementation when present."""
    try:
        from .data.dataset import stratified_splits as data_splits
    except ImportError:
        data_splits = None
    if data_splits is not None:
        return [(np.asarray(a), np.asarray(b))
                for a, b in data_splits(labels, n_splits=n_splits, test_frac=test_frac,
                                        seed=seed)]
    labels = np.asarray(labels)
    out = []
    for k in range(n_splits):
        rng = np.random.default_rng([seed, k])
        tr, te = [], []
        for c in np.unique(labels):
            idx = rng.permutation(np.flatnonzero(labels == c))
            n_te = max(1, int(round(test_frac * len(idx))))
            te.extend(idx[:n_te])
            tr.extend(idx[n_te:])
        out.append((np.sort(np.array(tr)), np.sort(np.array(te))))
    return out


def carve_validation(labels: np.ndarray, frac: float, seed: int
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Split *training* indices ``0..len(labels)-1`` into (train, validation), stratified:
    ``round(frac · n_c)`` samples of each class c (at least 1 when the class has ≥ 2)."""
    if not 0.0 < frac < 1.0:
        raise ValueError(f'validation fraction must be in (0, 1), got {frac}')
    labels = np.asarray(labels)
    rng = np.random.default_rng([int(seed), 7919])
    tr, va = [], []
    for c in np.unique(labels):
        idx = rng.permutation(np.flatnonzero(labels == c))
        n_va = int(round(frac * len(idx)))
        if len(idx) >= 2:
            n_va = min(max(n_va, 1), len(idx) - 1)
        else:
            n_va = 0
        va.extend(idx[:n_va])
        tr.extend(idx[n_va:])
    return np.sort(np.array(tr, dtype=np.int64)), np.sort(np.array(va, dtype=np.int64))


_TSG_NAME = re.compile(r'sample_(\d+)_label_(\d+)\.npy$')


def load_tactilesgnet(folder: str | os.PathLike, layout: SensorLayout | None = None
                      ) -> TensorSet:
    """A TactileSGNet release folder (``sample_<i>_label_<k>.npy``, (L, C, T) 0/1 arrays,
    in ``folder`` and/or its ``train/``, ``test/``) as one pooled :class:`TensorSet`.

    Metadata: classes ``'00'..'K-1'`` (zero-padded label ids, as ``lsn-ros convert``
    names them; the release has no names), ``layout`` (default NeuTouch; the arrays must
    have its L taxels), binning 20 ms / threshold 0 (one event per active cell, see
    interfaces.md).
    """
    folder = Path(folder)

    def index(f: Path) -> int:
        m = _TSG_NAME.search(f.name)
        return int(m.group(1)) if m else -1
    # the order lsn-ros convert writes bags in (train/, then test/, by sample index), so
    # a crossval over the folder and one over the converted bags draw the same splits
    subs = [folder / d for d in ('train', 'test') if (folder / d).is_dir()] or [folder]
    files = [f for d in subs for f in sorted(d.glob('sample_*_label_*.npy'), key=index)]
    if not files:
        raise FileNotFoundError(f'no sample_<i>_label_<k>.npy files under {folder}')
    xs, ys, names = [], [], []
    for f in files:
        m = _TSG_NAME.search(f.name)
        if m is None:
            continue
        a = np.load(f)
        if a.ndim != 3:
            raise ValueError(f'{f}: expected an (L, C, T) array, got shape {a.shape}')
        xs.append(torch.from_numpy((a > 0).astype(np.uint8)))
        ys.append(int(m.group(2)))
        names.append(str(f.relative_to(folder)))
    shapes = {tuple(x.shape) for x in xs}
    if len(shapes) != 1:
        raise ValueError(f'{folder}: samples of different shapes {sorted(shapes)}')
    L, C, T = shapes.pop()
    n_cls = max(ys) + 1
    binning = None
    if layout is not None and layout.n_locations != L:
        from .data.layout import LayoutError
        raise LayoutError(f'{folder}: the arrays have {L} taxels, layout '
                          f'{layout.summary()} has {layout.n_locations}; pass the '
                          "--layout of the sensor the arrays come from")
    try:
        from .data.layout import neutouch
        layout = layout or neutouch(fingers=max(1, L // 39))
    except (ImportError, TypeError, ValueError):
        pass
    try:
        from .data.binning import BinningConfig
        binning = BinningConfig(bin_duration_s=0.02, threshold=0, n_bins=T, n_taxels=L,
                                n_polarities=C)
    except ImportError:
        binning = {'bin_duration_s': 0.02, 'threshold': 0, 'n_bins': T, 'n_taxels': L,
                   'n_polarities': C}
    # class names as lsn-ros convert writes them into bags ('00', '01', ...), so a model
    # trained from the folder and one trained from the converted bags agree
    return TensorSet(torch.stack(xs), torch.tensor(ys), classes=[f'{k:02d}' for k in
                                                                 range(n_cls)],
                     layout=layout, binning=binning,
                     sources={'tactilesgnet_folder': str(folder), 'n_files': len(files)})


def restrict_classes(ds: TensorSet, class_ids: Sequence[int]) -> TensorSet:
    """The samples of ``class_ids`` only, relabelled ``0..len(class_ids)-1`` in the order
    given (class names kept), e.g. a harder half of Objects-v0's classes.

    Raises:
        ValueError: on an unknown, repeated or empty class list.
    """
    ids = [int(c) for c in class_ids]
    n_cls = len(ds.classes) if ds.classes is not None else int(ds.y.max()) + 1
    if not ids or len(set(ids)) != len(ids) or min(ids) < 0 or max(ids) >= n_cls:
        raise ValueError(f'class subset must be distinct ids in 0..{n_cls - 1}, got {ids}')
    remap = torch.full((n_cls,), -1, dtype=torch.long)
    remap[torch.tensor(ids)] = torch.arange(len(ids))
    keep = torch.nonzero(remap[ds.y] >= 0).flatten()
    names = [ds.classes[i] for i in ids] if ds.classes is not None else None
    sources = {'parent': ds.sources, 'class_subset': ids}
    return TensorSet(ds.x[keep], remap[ds.y[keep]], classes=names, layout=ds.layout,
                     binning=ds.binning, sources=sources)


def per_class_subset(labels: np.ndarray, n: int, seed: int) -> np.ndarray:
    """Indices of ``n`` samples per class (all of a class that has fewer), a seeded
    permutation per class; sorted."""
    if n < 1:
        raise ValueError(f'train-per-class must be >= 1, got {n}')
    labels = np.asarray(labels)
    rng = np.random.default_rng([int(seed), 104729])
    out = [rng.permutation(np.flatnonzero(labels == c))[:n] for c in np.unique(labels)]
    return np.sort(np.concatenate(out)).astype(np.int64)
