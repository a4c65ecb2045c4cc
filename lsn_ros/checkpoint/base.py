"""The checkpoint format's version, its errors, the loaded :class:`Checkpoint` and the
conversions between a checkpoint's plain values and the data-room dataclasses."""
from __future__ import annotations

from dataclasses import dataclass, field
import os
from typing import Any, TYPE_CHECKING

import torch

from ..snn.base import TactileModel

if TYPE_CHECKING:
    from ..data.binning import BinningConfig
    from ..data.layout import SensorLayout

#: 2: ``integrity`` (content hash of the tensors) is required; 1: no hash (legacy)
FORMAT_VERSION = 2
#: the first format whose files must carry ``integrity``
HASHED_SINCE = 2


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


def _as_dict(obj: SensorLayout | BinningConfig | dict[str, Any] | None
             ) -> dict[str, Any] | None:
    """``obj.to_dict()`` for the data-room dataclasses, plain dicts unchanged."""
    if obj is None:
        return None
    if isinstance(obj, dict):
        return dict(obj)
    if hasattr(obj, 'to_dict'):
        return obj.to_dict()
    raise TypeError(f'expected a dict or an object with to_dict(), got {type(obj).__name__}')


def _binning_from_dict(d: dict[str, Any] | None) -> BinningConfig | None:
    if d is None:
        return None
    from ..data.binning import BinningConfig
    return BinningConfig.from_dict(d)


def _layout_from_dict(d: dict[str, Any] | None) -> SensorLayout | None:
    if d is None:
        return None
    from ..data.layout import SensorLayout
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
        layout: ``lsn_ros.data.layout.SensorLayout`` of the training sensor (None when
            the file stores none).
        location_order: location order(s) of the location neurons, or ``None``.
        meta: everything else in the file: ``format_version``, ``provenance`` and, for
            resumable training checkpoints, ``train_state``.
    """

    model: TactileModel
    classes: list[str]
    binning: BinningConfig
    layout: SensorLayout | None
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
