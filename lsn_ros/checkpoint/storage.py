"""Saving a checkpoint (:func:`save_checkpoint`), reading it back checked
(:func:`read_raw`) and rebuilding its model (:func:`load_checkpoint`)."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, TYPE_CHECKING

import torch

from ..snn.base import TactileModel
from ..snn.registry import model_from_config
from .base import _as_dict, _binning_from_dict, _layout_from_dict, _plain, Checkpoint, \
    CheckpointError, FORMAT_VERSION, model_location_order
from .config import _EDITED, check_compatible, validate_config
from .integrity import _non_finite, check_finite, integrity_block, verify_integrity
from .tempfiles import atomic_torch_save

if TYPE_CHECKING:
    from ..data.binning import BinningConfig
    from ..data.layout import SensorLayout


def save_checkpoint(path: str | os.PathLike, *, model: TactileModel, classes: list[str],
                    binning: BinningConfig | dict[str, Any],
                    layout: SensorLayout | dict[str, Any] | None, location_order: Any = None,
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
        first = (str(exc).strip().splitlines() or [''])[0]   # torch's text runs on
        raise CheckpointError(f'checkpoint {path} is not a readable lsn_ros checkpoint '
                              f'({type(exc).__name__}: {first})') from exc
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


def load_checkpoint(path: str | os.PathLike, *,
                    layout: SensorLayout | dict[str, Any] | None = None,
                    binning: BinningConfig | dict[str, Any] | None = None,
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
