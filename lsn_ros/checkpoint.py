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
``integrity``      sha256 over every tensor of ``state_dict`` and ``train_state``
=================  ==========================================================

Files are written to a temporary file in the destination folder, flushed, fsynced and
renamed over the destination (``os.replace``), so a reader never sees half a checkpoint
and an interrupted save leaves the previous file intact; temp files a killed save left
behind are removed by the next save of the same checkpoint. Loading uses
``torch.load(weights_only=True)``: a checkpoint holds only tensors and plain Python
values, never pickled code.

Loading refuses, with one line naming the file and the field, (a) weights whose content
hash (dtype, shape and bytes of every tensor, in a fixed order) differs from the one stored
at save time, (b) NaN/Inf weights, (c) a config block of the wrong shape (``model`` not a
mapping, ``kwargs`` null, an unknown constructor argument, ``classes`` not a list of names,
``binning``/``layout`` not a mapping, ...). Files of format 1 (no hash) still load, with
one warning line; ``lsn-ros checkpoint reseal FILE`` re-saves them with a hash.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import hashlib
import inspect
import logging
import math
import numbers
import os
from pathlib import Path
import re
import tempfile
import time
from typing import Any, Iterator, Sequence

import torch

from .snn.base import TactileModel
from .snn.registry import model_class, model_from_config

#: 2: ``integrity`` (content hash of the tensors) is required; 1: no hash (legacy)
FORMAT_VERSION = 2
#: the first format whose files must carry ``integrity``
HASHED_SINCE = 2

log = logging.getLogger(__name__)


class CheckpointError(ValueError):
    """A checkpoint file is missing, unreadable or malformed."""


class BagChanged(CheckpointError):
    """A bag named in a checkpoint's provenance has another sha256 than at training."""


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


# --------------------------------------------------------------------------- integrity
#: the parts of a checkpoint whose tensors the content hash covers, in this order
HASHED_PARTS = ('state_dict', 'train_state')


def _walk_tensors(obj: Any, key: str) -> Iterator[tuple[str, torch.Tensor]]:
    """Every tensor inside ``obj`` (nested dicts / lists / tuples) with its key path, in a
    fixed order: dict keys sorted as strings, sequences by index."""
    if isinstance(obj, torch.Tensor):
        yield key, obj
    elif isinstance(obj, dict):
        for k in sorted(obj, key=str):
            yield from _walk_tensors(obj[k], f'{key}/{k}')
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            yield from _walk_tensors(v, f'{key}/{i}')


def tensor_digest(obj: dict[str, Any]) -> tuple[str, int]:
    """sha256 over every tensor of ``obj['state_dict']`` and ``obj['train_state']``.

    Each tensor contributes its key path, dtype, shape and its bytes in row-major order
    (independent of strides and of storage shared between tensors).

    Returns:
        ``(hexdigest, number of tensors)``.
    """
    h = hashlib.sha256()
    n = 0
    for part in HASHED_PARTS:
        if obj.get(part) is None:
            continue
        for key, t in _walk_tensors(obj[part], part):
            h.update(f'{key}\0{t.dtype}\0{tuple(t.shape)}\0'.encode())
            flat = t.detach().cpu().contiguous().reshape(-1)
            h.update(memoryview(flat.view(torch.uint8).numpy()))
            n += 1
    return h.hexdigest(), n


def integrity_block(obj: dict[str, Any]) -> dict[str, Any]:
    """The ``integrity`` entry stored with ``obj`` (see :func:`tensor_digest`)."""
    digest, n = tensor_digest(obj)
    return {'algorithm': 'sha256', 'tensors_sha256': digest, 'n_tensors': n,
            'covers': list(HASHED_PARTS)}


_WARNED_LEGACY: set[str] = set()


def verify_integrity(raw: dict[str, Any], path: str | os.PathLike) -> bool:
    """Check the stored content hash against the loaded tensors.

    Returns:
        True if verified; False for a legacy file (format 1, no hash), after one warning.

    Raises:
        CheckpointError: the hash differs (a damaged or edited tensor) or a file of format
            >= 2 has no usable ``integrity`` entry.
    """
    block = raw.get('integrity')
    if block is None and raw['format_version'] < HASHED_SINCE:
        key = os.path.realpath(path)
        if key in _WARNED_LEGACY:  # one warning per file and process
            return False
        _WARNED_LEGACY.add(key)
        log.warning('%s: saved without a content hash (format_version %s): damage to its '
                    'weights cannot be detected; re-save it with `lsn-ros checkpoint '
                    'reseal %s`', path, raw['format_version'], path)
        return False
    if not isinstance(block, dict) or not isinstance(block.get('tensors_sha256'), str):
        raise CheckpointError(f'{path}: the content hash of its weights is missing or '
                              'malformed (damaged or edited): retrain or restore it')
    digest, _ = tensor_digest(raw)
    if digest != block['tensors_sha256']:
        raise CheckpointError(f'{path}: weights do not match their stored hash (damaged or '
                              'edited): retrain or restore it')
    return True


def _non_finite(state_dict: dict[str, Any]) -> str:
    """``'1 in 'fc.weight', ...'`` for the NaN/Inf values of ``state_dict`` ('' if none)."""
    bad = []
    for key, t in _walk_tensors(state_dict, 'state_dict'):
        if t.is_floating_point() or t.is_complex():
            n = int((~torch.isfinite(t)).sum())
            if n:
                bad.append((key.split('/', 1)[1], n))
    return ', '.join(f'{n} in {k!r}' for k, n in bad[:3]) + \
        (f' and {len(bad) - 3} more tensors' if len(bad) > 3 else '')


def check_finite(raw: dict[str, Any], path: str | os.PathLike) -> None:
    """Raise :class:`CheckpointError` if a weight of ``state_dict`` is NaN or infinite."""
    what = _non_finite(raw['state_dict'])
    if what:
        raise CheckpointError(f'{path}: weights hold NaN/Inf values ({what}): the training '
                              'diverged or the file was edited; retrain or restore it')


# --------------------------------------------------------------------------- temp files
_TEMP_CHARS = '[a-z0-9_]{8}'  # tempfile.mkstemp's random part


def _process_start_time() -> float:
    """Wall-clock start of this process (``/proc``), else the import of this module."""
    try:
        with open('/proc/self/stat') as fh:
            ticks = int(fh.read().rsplit(')', 1)[1].split()[19])  # field 22: starttime
        with open('/proc/uptime') as fh:
            uptime = float(fh.read().split()[0])
        # both on the boot clock (``btime`` + ticks drifts from the wall clock by seconds)
        age = uptime - ticks / os.sysconf('SC_CLK_TCK')
        return min(_IMPORTED_AT, time.time() - max(age, 0.0))
    except (OSError, ValueError, IndexError):
        return _IMPORTED_AT


_IMPORTED_AT = time.time()


def temp_pattern(path: str | os.PathLike) -> re.Pattern[str]:
    """The names :func:`atomic_torch_save` gives the temp files of ``path``."""
    return re.compile(rf'\.{re.escape(Path(path).name)}\.{_TEMP_CHARS}\.tmp')


def clean_stale_temps(path: str | os.PathLike) -> list[Path]:
    """Remove temp files an interrupted save of ``path`` left behind (kill -9, power loss).

    Only files named like our own temp files of this very checkpoint
    (``.<name>.XXXXXXXX.tmp`` beside it) and last modified before this process started
    are removed: a save still running in another process keeps its temp file.

    Returns:
        The files removed (each logged on one line).
    """
    path = Path(path)
    if not path.parent.is_dir():
        return []
    pat, since, removed = temp_pattern(path), _process_start_time(), []
    for f in path.parent.iterdir():
        if not pat.fullmatch(f.name):
            continue
        try:
            if f.is_file() and not f.is_symlink() and f.stat().st_mtime < since:
                f.unlink()
                removed.append(f)
        except FileNotFoundError:  # removed by someone else meanwhile
            continue
    if removed:
        log.warning('%s: removed %d temp file(s) left by an interrupted save: %s', path,
                    len(removed), ', '.join(f.name for f in removed))
    return removed


def atomic_torch_save(obj: Any, path: str | os.PathLike) -> Path:
    """``torch.save`` to a temp file beside ``path``, fsync, then rename over ``path``
    (stale temp files of ``path`` from an interrupted earlier save are removed first)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_temps(path)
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
        CheckpointError: NaN/Inf weights (nothing is written).
    """
    classes = [str(c) for c in classes]
    if len(classes) != model.n_classes:
        raise ValueError(f'{len(classes)} class names for a model with '
                         f'{model.n_classes} outputs')
    if location_order is None:
        location_order = model_location_order(model)
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    bad = _non_finite(state)
    if bad:  # it could never be loaded: say so now, not when it is served
        raise CheckpointError(f'{path}: not saved: weights hold NaN/Inf values ({bad}): the '
                              'training diverged; lower --lr or check the input binning')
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
    obj['integrity'] = integrity_block(obj)
    return atomic_torch_save(obj, path)


# --------------------------------------------------------------------------- config block
_CORE_KWARGS = ('n_locations', 'n_channels', 'n_steps', 'n_classes')
_EDITED = 'the config block is damaged or hand-edited: restore the file or retrain'


def _kind(v: Any) -> str:
    return 'null' if v is None else f'{type(v).__name__} {v!r}'[:80]


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_real(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def validate_config(raw: dict[str, Any], path: str | os.PathLike) -> None:
    """Check the shape of a checkpoint's config block (``model``, ``classes``,
    ``binning``, ``layout``, ``location_order``, ``provenance``, ``state_dict``).

    Raises:
        CheckpointError: one line naming the file and the first bad field.
    """
    def bad(field: str, problem: str) -> CheckpointError:
        return CheckpointError(f'{path}: checkpoint field {field!r} {problem}; {_EDITED}')

    model = raw['model']
    if not isinstance(model, dict):
        raise bad('model', f'is {_kind(model)}, expected a mapping with name and kwargs')
    name, kw = model.get('name'), model.get('kwargs')
    if not isinstance(name, str):
        raise bad('model.name', f'is {_kind(name)}, expected a registry name')
    try:
        cls = model_class(name)
    except ValueError as exc:  # hand-edited, or a plugin model whose module is not imported
        raise CheckpointError(f"{path}: checkpoint field 'model.name': {exc}: import the "
                              'module that registers it, or restore the file') from None
    if not isinstance(kw, dict):
        raise bad('model.kwargs', f'is {_kind(kw)}, expected a mapping of constructor '
                                  'arguments')
    for key in _CORE_KWARGS:
        if not _is_int(kw.get(key)) or kw[key] <= 0:
            raise bad(f'model.kwargs.{key}', f'is {_kind(kw.get(key))}, expected a '
                                             'positive integer')
    params = inspect.signature(cls.__init__).parameters
    if not any(p.kind is p.VAR_KEYWORD for p in params.values()):
        unknown = sorted(set(kw) - set(params))
        if unknown:
            raise bad(f'model.kwargs.{unknown[0]}', f'is not a parameter of model {name!r}')
    if not isinstance(raw['state_dict'], dict) or not all(
            isinstance(k, str) and isinstance(v, torch.Tensor)
            for k, v in raw['state_dict'].items()):
        raise bad('state_dict', 'is not a mapping of names to tensors')
    classes = raw['classes']
    if not isinstance(classes, list) or not classes or \
            not all(isinstance(c, str) for c in classes):
        raise bad('classes', f'is {_kind(classes)}, expected a list of class names')
    if len(set(classes)) != len(classes):
        raise bad('classes', 'names a class twice')
    b = raw['binning']
    if not isinstance(b, dict):
        raise bad('binning', f'is {_kind(b)}, expected a mapping (bin_duration_s, '
                             'threshold, n_bins, ...)')
    bd = b.get('bin_duration_s')
    if not _is_real(bd) or not math.isfinite(bd) or bd <= 0:
        raise bad('binning.bin_duration_s', f'is {_kind(bd)}, expected seconds > 0')
    for key, need in (('threshold', 0), ('n_taxels', 1), ('n_polarities', 1),
                      ('n_bins', 1)):
        if key in b and not (key == 'n_bins' and b[key] is None) and \
                (not _is_int(b[key]) or b[key] < need):
            raise bad(f'binning.{key}', f'is {_kind(b[key])}, expected an integer >= {need}')
    try:
        _binning_from_dict(b)
    except (ValueError, TypeError) as exc:
        raise bad('binning', f'is not a valid binning ({exc})') from None
    lay = raw['layout']
    if lay is not None:
        if not isinstance(lay, dict):
            raise bad('layout', f'is {_kind(lay)}, expected a mapping (name, coords, '
                                'fingers, ...)')
        coords = lay.get('coords')
        if coords is None and _is_int(lay.get('n_locations')) and lay['n_locations'] > 0:
            pass  # a layout without coordinates (FC models): its taxel count only
        elif not isinstance(coords, list) or not coords or not all(
                isinstance(c, (list, tuple)) and len(c) in (2, 3) and all(map(_is_real, c))
                for c in coords):
            raise bad('layout.coords', 'is not a list of taxel coordinates [x, y]')
        for key in ('fingers', 'taxels_per_finger'):
            if key in lay and (not _is_int(lay[key]) or lay[key] < 0):
                raise bad(f'layout.{key}', f'is {_kind(lay[key])}, expected an integer')
        try:
            _layout_from_dict(lay)
        except (ValueError, TypeError) as exc:
            raise bad('layout', f'is not a valid sensor layout ({exc})') from None
    order = raw.get('location_order')
    if order is not None and not isinstance(order, (str, list)):
        raise bad('location_order', f'is {_kind(order)}, expected a name or a list')
    prov = raw.get('provenance', {})
    if not isinstance(prov, dict):
        raise bad('provenance', f'is {_kind(prov)}, expected a mapping')
    if raw.get('train_state') is not None and not isinstance(raw['train_state'], dict):
        raise bad('train_state', f'is {_kind(raw["train_state"])}, expected a mapping')


def read_raw(path: str | os.PathLike) -> dict[str, Any]:
    """The checkpoint file as a dict, checked but not built into a model.

    Checked: the format version, the content hash of the tensors (:func:`verify_integrity`),
    the config block (:func:`validate_config`) and finite weights (:func:`check_finite`).
    ``raw['integrity_verified']`` says whether the hash was there to check (False: a
    legacy file, loaded after a warning).

    Raises:
        CheckpointError: missing, unreadable, damaged, edited or malformed file.
    """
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
    verified = verify_integrity(obj, path)
    validate_config(obj, path)
    check_finite(obj, path)
    obj['integrity_verified'] = verified
    return obj


def _n_taxels(d: dict[str, Any]) -> int:
    """Taxels of a stored layout: its coordinates, or ``n_locations`` without them."""
    coords = d.get('coords')
    return len(coords) if coords is not None else int(d.get('n_locations') or 0)


def _layout_summary(d: dict[str, Any] | None) -> str:
    if not d:
        return 'none'
    n = _n_taxels(d)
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
        n_want, n_have = _n_taxels(want), _n_taxels(have)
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
    except (ValueError, TypeError, KeyError, AttributeError, IndexError) as exc:
        msg = ' '.join(str(exc).split())
        raise CheckpointError(f"{path}: cannot rebuild model {raw['model']['name']!r} from "
                              f"checkpoint field 'model.kwargs' ({msg}); {_EDITED}") from exc
    try:
        model.load_state_dict(raw['state_dict'])
    except (RuntimeError, KeyError, TypeError) as exc:
        raise CheckpointError(f'checkpoint {path}: weights do not fit model '
                              f"{raw['model'].get('name')!r}: {exc}") from exc
    model.to(map_location).eval()
    meta = {k: v for k, v in raw.items()
            if k not in ('model', 'state_dict', 'classes', 'binning', 'layout',
                         'location_order', 'integrity')}
    meta['model_config'] = raw['model']
    return Checkpoint(model=model, classes=list(raw['classes']),
                      binning=_binning_from_dict(raw['binning']),
                      layout=_layout_from_dict(raw['layout']),
                      location_order=raw.get('location_order'), meta=meta)


# --------------------------------------------------------------------------- bag provenance
def _recorded_sources(provenance: dict[str, Any] | None) -> list[dict[str, str]]:
    """The ``[{path, sha256}]`` bags a checkpoint's provenance records (other forms, e.g.
    a TactileSGNet folder, record no bags: ``[]``)."""
    src = (provenance or {}).get('sources')
    if isinstance(src, dict) and isinstance(src.get('parent'), list):  # a class subset
        src = src['parent']
    if not isinstance(src, list):
        return []
    return [s for s in src if isinstance(s, dict) and isinstance(s.get('path'), str)
            and isinstance(s.get('sha256'), str)]


def _same_path(a: str, b: str) -> bool:
    if a == b:
        return True
    try:
        return os.path.realpath(a) == os.path.realpath(b)
    except (OSError, ValueError):  # pragma: no cover
        return False


def _short(h: str) -> str:
    return h[:12]


def verify_sources(provenance: dict[str, Any] | None, current: Sequence[dict[str, Any]] | None,
                   path: str | os.PathLike, *, same_set: bool = False,
                   advice: str = 'restore the bag or retrain', escape: str = '') -> None:
    """Check that the bags a checkpoint was trained on did not change since.

    ``current`` are the ``[{path, sha256}]`` of the bags opened now (``BagDataset.sources``).

    * ``same_set=False`` (evaluation): a bag opened now is compared with the recorded bag
      of the same path, or - when that recorded path no longer exists here (bags moved) -
      of the same name; another hash means it changed since training. Bags the checkpoint
      never saw are not checked.
    * ``same_set=True`` (``--resume``, ``--heldout``): the bags must be the recorded ones,
      same count, same order, same hashes.

    Args:
        advice: what to do, said after the bag that changed.
        escape: appended in parentheses (e.g. the CLI flag that skips this check).

    Raises:
        BagChanged: one line naming the bag that changed and the checkpoint.
    """
    rec = _recorded_sources(provenance)
    cur = [s for s in (current or []) if isinstance(s, dict) and 'sha256' in s]
    if not rec or not cur:
        return
    tail = f' ({escape})' if escape else ''
    if same_set:
        if [r['sha256'] for r in rec] == [c['sha256'] for c in cur]:
            return
        if sorted(r['sha256'] for r in rec) == sorted(c['sha256'] for c in cur):
            names = ' '.join(Path(r['path']).name for r in rec)
            raise BagChanged(f'{path}: the same bags in another order: pass them in the '
                             f'recorded order ({names}){tail}')
        if len(rec) != len(cur):
            raise BagChanged(f'{path}: recorded {len(rec)} bag(s), {len(cur)} given: pass '
                             f'the bags it was made from '
                             f"({' '.join(r['path'] for r in rec)}){tail}")
    for i, c in enumerate(cur):
        match = next((r for r in rec if _same_path(r['path'], str(c['path']))), None)
        if match is None:
            match = next((r for r in rec if Path(r['path']).name == Path(c['path']).name
                          and not os.path.exists(r['path'])), None)
        if match is None and same_set:
            match = rec[i]
        if match is not None and match['sha256'] != c['sha256']:
            raise BagChanged(
                f"{c['path']}: bag changed since {path} was made from it (sha256 "
                f"{_short(match['sha256'])}... then, {_short(c['sha256'])}... now): "
                f'{advice}{tail}')


# --------------------------------------------------------------------------- reseal
def reseal(path: str | os.PathLike, out: str | os.PathLike | None = None) -> Path:
    """Re-save a checkpoint through :func:`save_checkpoint`, so it carries the content hash
    of this format (a legacy file of format 1 gets one). Nothing is retrained: the model,
    classes, binning, layout, location order, provenance and training state are kept; the
    result is checked to hold the same tensors and config.

    Args:
        path: the checkpoint to re-save (it must pass every load check).
        out: destination (default: ``path`` itself, replaced atomically).
    """
    raw = read_raw(path)
    ck = load_checkpoint(path)
    if _plain(ck.model.config) != raw['model']:
        raise CheckpointError(f'{path}: the rebuilt model config differs from the stored '
                              'one; not re-saved')
    dst = Path(out) if out is not None else Path(path)
    save_checkpoint(dst, model=ck.model, classes=raw['classes'], binning=raw['binning'],
                    layout=raw['layout'], location_order=raw.get('location_order'),
                    provenance=raw.get('provenance') or {},
                    train_state=raw.get('train_state'))
    new = read_raw(dst)
    for key in ('model', 'classes', 'binning', 'layout', 'location_order', 'provenance'):
        if new.get(key) != raw.get(key):
            raise CheckpointError(f'{dst}: re-saved {key!r} differs from {path}')
    old_sd, new_sd = raw['state_dict'], new['state_dict']
    if old_sd.keys() != new_sd.keys() or not all(
            old_sd[k].dtype == new_sd[k].dtype and torch.equal(old_sd[k], new_sd[k])
            for k in old_sd):
        raise CheckpointError(f'{dst}: re-saved weights differ from {path}')
    return dst


def add_arguments(p: Any) -> None:
    """``lsn-ros checkpoint {verify,reseal} FILE...``."""
    p.add_argument('action', choices=('verify', 'reseal'),
                   help='verify: every load check (content hash, config block, finite '
                        'weights), one line per file; reseal: re-save (format 1 -> 2) with '
                        'the content hash, same weights and metadata')
    p.add_argument('files', nargs='+', metavar='CKPT')


def run(args: Any, prog: str = 'lsn-ros checkpoint') -> int:
    """Exit 0 if every file passed, 2 otherwise (one ``error:`` line per bad file)."""
    import sys
    rc = 0  # warnings (a format-1 file) reach stderr through logging's last-resort handler
    for f in args.files:
        try:
            if args.action == 'reseal':
                reseal(f)
                print(f'{f}: re-saved with a content hash')
            else:
                raw = read_raw(f)
                load_checkpoint(f)
                n = raw['integrity']['n_tensors'] if raw['integrity_verified'] else 'no'
                print(f'{f}: ok ({n} hashed tensors)')
        except (CheckpointError, CheckpointMismatch) as exc:
            print(f'{prog} {args.action}: error: {exc}', file=sys.stderr)
            rc = 2
    return rc


def main(argv: list[str] | None = None) -> int:
    """``python -m lsn_ros.checkpoint {verify,reseal} FILE...`` (= ``lsn-ros checkpoint``)."""
    import argparse
    p = argparse.ArgumentParser(prog='python -m lsn_ros.checkpoint')
    add_arguments(p)
    return run(p.parse_args(argv), prog='python -m lsn_ros.checkpoint')


if __name__ == '__main__':  # pragma: no cover
    raise SystemExit(main())
