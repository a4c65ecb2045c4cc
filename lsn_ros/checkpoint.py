"""Self-describing, atomically written model checkpoints.

One file holds everything needed to serve or continue a model (ARCHITECTURE "Checkpoint"):

=================  ==========================================================
``format_version`` integer, bumped on incompatible changes (:data:`FORMAT_VERSION`)
``model``          ``model.config``: registry name + constructor kwargs
``state_dict``     the weights
``classes``        class names, index = class id
``binning``        ``BinningConfig.to_dict()`` (bin duration, threshold, T, ...)
``layout``         ``SensorLayout.to_dict()`` (taxel coordinates, fingers)
``location_order`` the location order(s) the location neurons visit, or ``None``
``provenance``     bags + hashes, seed, versions, command, metrics, ...
``train_state``    optional: optimizer / scheduler / RNG / epoch for ``--resume``
=================  ==========================================================

Files are written to a temporary file in the destination folder, flushed, fsynced and
renamed over the destination (``os.replace``), so a reader never sees half a checkpoint
and an interrupted save leaves the previous file intact. Loading uses
``torch.load(weights_only=True)``: a checkpoint holds only tensors and plain Python
values, never pickled code.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import os
from pathlib import Path
import tempfile
from typing import Any

import torch

from .snn.base import TactileModel
from .snn.registry import model_from_config

FORMAT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint file is missing, unreadable or malformed."""


class CheckpointMismatch(ValueError):
    """A checkpoint does not fit the sensor / binning / classes it is asked to serve.

    Attributes:
        differences: ``[(what, in_checkpoint, requested)]`` one row per mismatch.
    """

    def __init__(self, path: str | os.PathLike, differences: list[tuple[str, Any, Any]],
                 advice: str):
        self.path = str(path)
        self.differences = differences
        lines = [f'checkpoint {self.path} does not match the requested setting:']
        for what, have, want in differences:
            lines.append(f'  - {what}: checkpoint has {have}, requested {want}')
        lines.append(advice)
        super().__init__('\n'.join(lines))


def _as_dict(obj: Any) -> dict[str, Any] | None:
    """``obj.to_dict()`` for the data-room dataclasses, plain dicts unchanged."""
    if obj is None:
        return None
    if isinstance(obj, dict):
        return dict(obj)
    if hasattr(obj, 'to_dict'):
        return obj.to_dict()
    raise TypeError(f'expected a dict or an object with to_dict(), got {type(obj).__name__}')


def _binning_from_dict(d: dict[str, Any] | None) -> Any:
    if d is None:
        return None
    try:
        from .data.binning import BinningConfig
    except ImportError:  # pragma: no cover - data room not installed
        return d
    return BinningConfig.from_dict(d)


def _layout_from_dict(d: dict[str, Any] | None) -> Any:
    if d is None:
        return None
    try:
        from .data.layout import SensorLayout
    except ImportError:  # pragma: no cover - data room not installed
        return d
    return SensorLayout.from_dict(d)


def _plain(obj: Any) -> Any:
    """Convert numpy scalars/arrays, tuples and paths into types ``weights_only`` loads."""
    try:
        import numpy as np
    except ImportError:  # pragma: no cover
        np = None
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if isinstance(obj, str) and type(obj) is not str:  # e.g. torch's TorchVersion
        return str(obj)
    if np is not None:
        if isinstance(obj, np.ndarray):
            return obj.tolist()
        if isinstance(obj, np.generic):
            return obj.item()
    return obj


@dataclass
class Checkpoint:
    """A loaded checkpoint.

    Attributes:
        model: the rebuilt model with its weights, in eval mode.
        classes: class names (index = class id).
        binning: ``lsn_ros.data.binning.BinningConfig`` the model was trained with.
        layout: ``lsn_ros.data.layout.SensorLayout`` of the training sensor.
        location_order: location order(s) of the location neurons, or ``None``.
        meta: everything else in the file: ``format_version``, ``provenance`` and, for
            resumable training checkpoints, ``train_state``.
    """

    model: TactileModel
    classes: list[str]
    binning: Any
    layout: Any
    location_order: Any
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def provenance(self) -> dict[str, Any]:
        return self.meta.get('provenance', {})

    @property
    def train_state(self) -> dict[str, Any] | None:
        return self.meta.get('train_state')


def model_location_order(model: TactileModel) -> Any:
    """The location order a model uses, read from its config (``None`` if it has none)."""
    kw = model.config.get('kwargs', {})
    for key in ('location_order', 'order'):
        if key in kw:
            return _plain(kw[key])
    order = getattr(model, 'location_order', None)
    if isinstance(order, torch.Tensor):
        return order.tolist()
    return _plain(order)


def atomic_torch_save(obj: Any, path: str | os.PathLike) -> Path:
    """``torch.save`` to a temp file beside ``path``, fsync, then rename over ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f'.{path.name}.', suffix='.tmp', dir=path.parent)
    try:
        with os.fdopen(fd, 'wb') as fh:
            torch.save(obj, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    try:  # make the rename itself durable
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:  # pragma: no cover - e.g. filesystems without directory fsync
        pass
    return path


def save_checkpoint(path: str | os.PathLike, *, model: TactileModel, classes: list[str],
                    binning: Any, layout: Any, location_order: Any = None,
                    provenance: dict[str, Any] | None = None,
                    train_state: dict[str, Any] | None = None) -> Path:
    """Write a self-describing checkpoint atomically.

    Args:
        path: destination file (its folder is created).
        model: any :class:`TactileModel` (a DDP wrapper's ``.module``, not the wrapper).
        classes: ``K`` class names; must match ``model.n_classes``.
        binning: ``BinningConfig`` (or its dict) the inputs were binned with.
        layout: ``SensorLayout`` (or its dict) of the sensor.
        location_order: the location order(s); defaults to what the model's config says.
        provenance: bags + hashes, seed, versions, metrics (plain JSON-like values).
        train_state: optimizer/scheduler/RNG/epoch state for ``--resume`` (optional).

    Returns:
        The path written.

    Raises:
        ValueError: if ``classes`` does not have ``model.n_classes`` entries.
    """
    classes = [str(c) for c in classes]
    if len(classes) != model.n_classes:
        raise ValueError(f'{len(classes)} class names for a model with '
                         f'{model.n_classes} outputs')
    if location_order is None:
        location_order = model_location_order(model)
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    obj = {
        'format_version': FORMAT_VERSION,
        'model': _plain(model.config),
        'state_dict': state,
        'classes': classes,
        'binning': _plain(_as_dict(binning)),
        'layout': _plain(_as_dict(layout)),
        'location_order': _plain(location_order),
        'provenance': _plain(provenance or {}),
    }
    if train_state is not None:
        obj['train_state'] = train_state
    return atomic_torch_save(obj, path)


def read_raw(path: str | os.PathLike) -> dict[str, Any]:
    """The checkpoint file as a dict (no model built, no checks but the format)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f'checkpoint {path} not found')
    try:
        obj = torch.load(path, map_location='cpu', weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many types for bad files
        raise CheckpointError(f'checkpoint {path} is not a readable lsn_ros checkpoint '
                              f'({type(exc).__name__}: {exc})') from exc
    if not isinstance(obj, dict) or 'format_version' not in obj:
        raise CheckpointError(f'{path} is not an lsn_ros checkpoint (no format_version)')
    ver = obj['format_version']
    if not isinstance(ver, int) or ver > FORMAT_VERSION:
        raise CheckpointError(
            f'checkpoint {path} has format_version {ver}; this lsn_ros reads up to '
            f'{FORMAT_VERSION}: upgrade lsn_ros or re-train with this version')
    for key in ('model', 'state_dict', 'classes', 'binning', 'layout'):
        if key not in obj:
            raise CheckpointError(f'checkpoint {path} lacks the {key!r} entry')
    return obj


def _layout_summary(d: dict[str, Any] | None) -> str:
    if not d:
        return 'none'
    n = len(d.get('coords', [])) or d.get('n_locations')
    return f"{n} taxels ({d.get('name', '?')}, {d.get('fingers', '?')} finger(s))"


def check_compatible(raw: dict[str, Any], path: str | os.PathLike, *, layout: Any = None,
                     binning: Any = None, classes: list[str] | None = None) -> None:
    """Raise :class:`CheckpointMismatch` if the checkpoint cannot serve this setting.

    Compared: number of taxels (and their coordinates), T / bin duration / threshold /
    taxels / polarities of the binning, and the class names (same names, same order).
    """
    diffs: list[tuple[str, Any, Any]] = []
    advice: list[str] = []
    kw = raw['model'].get('kwargs', {})
    if layout is not None:
        want = _as_dict(layout)
        have = raw['layout'] or {}
        n_want, n_have = len(want.get('coords', [])), len(have.get('coords', []))
        if n_want != n_have:
            diffs.append(('taxels (sensor layout)', _layout_summary(have),
                          _layout_summary(want)))
        elif want.get('coords') is not None and have.get('coords') is not None:
            a = torch.tensor(want['coords'], dtype=torch.float64)
            b = torch.tensor(have['coords'], dtype=torch.float64)
            if a.shape != b.shape or not torch.allclose(a, b, atol=1e-6):
                diffs.append(('taxel coordinates', f"layout {have.get('name')!r}",
                              f"layout {want.get('name')!r} (same count, other positions)"))
        if diffs:
            advice.append('Train a model for this sensor (lsn-ros train --bags <bags '
                          'recorded with it> ...) or load a checkpoint made for it.')
    if binning is not None:
        want = _as_dict(binning)
        have = raw['binning'] or {}
        n0 = len(diffs)
        for key, what in (('n_bins', 'T (time bins per window)'),
                          ('bin_duration_s', 'bin duration [s]'),
                          ('threshold', 'binning threshold (events per bin)'),
                          ('n_taxels', 'taxels per window'),
                          ('n_polarities', 'polarities (channels)')):
            if key in want and key in have and want[key] != have[key]:
                if isinstance(want[key], float) or isinstance(have[key], float):
                    if abs(float(want[key]) - float(have[key])) <= 1e-12:
                        continue
                diffs.append((what, have[key], want[key]))
        if len(diffs) > n0:
            advice.append('Bin the input exactly as at training time (use the binning '
                          'stored in the checkpoint: Checkpoint.binning) or re-train with '
                          'the new binning (lsn-ros train --bin-duration/--n-bins/'
                          '--threshold ...).')
    if classes is not None:
        want = [str(c) for c in classes]
        have = list(raw['classes'])
        if want != have:
            if sorted(want) == sorted(have):
                diffs.append(('class order', have, want))
            else:
                missing = sorted(set(want) - set(have))
                extra = sorted(set(have) - set(want))
                diffs.append(('classes', f'{len(have)} classes'
                              + (f' (lacks {missing[:8]})' if missing else ''),
                              f'{len(want)} classes'
                              + (f' (checkpoint also has {extra[:8]})' if extra else '')))
            advice.append('Evaluate on bags labelled with the checkpoint\'s classes, or '
                          're-train on the new label set (lsn-ros train ...).')
    if kw.get('n_classes') is not None and kw['n_classes'] != len(raw['classes']):
        diffs.append(('model outputs vs class names', kw['n_classes'], len(raw['classes'])))
        advice.append('The file is inconsistent; re-create it with lsn-ros train.')
    if diffs:
        raise CheckpointMismatch(path, diffs, ' '.join(advice))


def load_checkpoint(path: str | os.PathLike, *, layout: Any = None, binning: Any = None,
                    classes: list[str] | None = None,
                    map_location: str | torch.device = 'cpu') -> Checkpoint:
    """Load a checkpoint, checking it against the setting it will serve.

    Args:
        path: checkpoint file.
        layout: the sensor's ``SensorLayout`` (or dict); checked if given.
        binning: the ``BinningConfig`` (or dict) inputs will be binned with; checked.
        classes: the class names expected (e.g. those of an evaluation set); checked.
        map_location: device for the weights.

    Returns:
        :class:`Checkpoint` with the model rebuilt from its config, in eval mode.

    Raises:
        CheckpointError: unreadable file, unknown format, or weights that do not fit the
            stored model config.
        CheckpointMismatch: taxels, binning (T, bin duration, threshold) or classes differ;
            the message lists each difference and what to do.
    """
    raw = read_raw(path)
    check_compatible(raw, path, layout=layout, binning=binning, classes=classes)
    try:
        model = model_from_config(raw['model'])
    except ValueError as exc:
        raise CheckpointError(f'checkpoint {path}: cannot rebuild model: {exc}') from exc
    try:
        model.load_state_dict(raw['state_dict'])
    except RuntimeError as exc:
        raise CheckpointError(f'checkpoint {path}: weights do not fit model '
                              f"{raw['model'].get('name')!r}: {exc}") from exc
    model.to(map_location).eval()
    meta = {k: v for k, v in raw.items()
            if k not in ('model', 'state_dict', 'classes', 'binning', 'layout',
                         'location_order')}
    meta['model_config'] = raw['model']
    return Checkpoint(model=model, classes=list(raw['classes']),
                      binning=_binning_from_dict(raw['binning']),
                      layout=_layout_from_dict(raw['layout']),
                      location_order=raw.get('location_order'), meta=meta)
