"""The config block of a checkpoint: its shape (:func:`validate_config`) and whether it
fits the sensor, binning and classes it is asked to serve (:func:`check_compatible`)."""
from __future__ import annotations

import inspect
import math
import numbers
import os
from typing import Any, TYPE_CHECKING

import torch

from ..snn.registry import model_class
from .base import _as_dict, _binning_from_dict, _layout_from_dict, CheckpointError, \
    CheckpointMismatch

if TYPE_CHECKING:
    from ..data.binning import BinningConfig
    from ..data.layout import SensorLayout

_CORE_KWARGS = ('n_locations', 'n_channels', 'n_steps', 'n_classes')
_EDITED = 'the config block is damaged or hand-edited: restore the file or retrain'


def _kind(v: Any) -> str:
    return 'null' if v is None else f'{type(v).__name__} {v!r}'[:80]


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_real(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def _bad(path: str | os.PathLike, field: str, problem: str) -> CheckpointError:
    """The one-line refusal of checkpoint field ``field`` of ``path``."""
    return CheckpointError(f'{path}: checkpoint field {field!r} {problem}; {_EDITED}')


def _check_model(raw: dict[str, Any], path: str | os.PathLike) -> None:
    """``model``: a mapping with a registered ``name`` and the constructor ``kwargs``."""
    _check_model_config(raw['model'], path, 'model')


def _check_model_config(model: Any, path: str | os.PathLike, field: str) -> None:
    """One model config at ``field``; an ensemble's ``kwargs.members`` each one too."""
    if not isinstance(model, dict):
        raise _bad(path, field, f'is {_kind(model)}, expected a mapping with name and '
                                'kwargs')
    name, kw = model.get('name'), model.get('kwargs')
    if not isinstance(name, str):
        raise _bad(path, f'{field}.name', f'is {_kind(name)}, expected a registry name')
    try:
        cls = model_class(name)
    except ValueError as exc:  # hand-edited, or a plugin model whose module is not imported
        raise CheckpointError(f"{path}: checkpoint field '{field}.name': {exc}: import the "
                              'module that registers it, or restore the file') from None
    if not isinstance(kw, dict):
        raise _bad(path, f'{field}.kwargs', f'is {_kind(kw)}, expected a mapping of '
                                            'constructor arguments')
    for key in _CORE_KWARGS:
        if not _is_int(kw.get(key)) or kw[key] <= 0:
            raise _bad(path, f'{field}.kwargs.{key}', f'is {_kind(kw.get(key))}, expected '
                                                      'a positive integer')
    params = inspect.signature(cls.__init__).parameters
    if not any(p.kind is p.VAR_KEYWORD for p in params.values()):
        unknown = sorted(set(kw) - set(params))
        if unknown:
            raise _bad(path, f'{field}.kwargs.{unknown[0]}',
                       f'is not a parameter of model {name!r}')
    if 'members' in params:
        members = kw.get('members')
        if not isinstance(members, list) or not members:
            raise _bad(path, f'{field}.kwargs.members', f'is {_kind(members)}, expected a '
                                                        'non-empty list of model configs')
        for i, member in enumerate(members):
            _check_model_config(member, path, f'{field}.kwargs.members[{i}]')


def _check_weights_and_classes(raw: dict[str, Any], path: str | os.PathLike) -> None:
    """``state_dict``: names to tensors; ``classes``: distinct class names."""
    if not isinstance(raw['state_dict'], dict) or not all(
            isinstance(k, str) and isinstance(v, torch.Tensor)
            for k, v in raw['state_dict'].items()):
        raise _bad(path, 'state_dict', 'is not a mapping of names to tensors')
    classes = raw['classes']
    if not isinstance(classes, list) or not classes or \
            not all(isinstance(c, str) for c in classes):
        raise _bad(path, 'classes', f'is {_kind(classes)}, expected a list of class names')
    if len(set(classes)) != len(classes):
        raise _bad(path, 'classes', 'names a class twice')


def _check_binning(raw: dict[str, Any], path: str | os.PathLike) -> None:
    """``binning``: a valid ``BinningConfig`` mapping (bin duration > 0, whole counts)."""
    b = raw['binning']
    if not isinstance(b, dict):
        raise _bad(path, 'binning', f'is {_kind(b)}, expected a mapping (bin_duration_s, '
                                    'threshold, n_bins, ...)')
    bd = b.get('bin_duration_s')
    if not _is_real(bd) or not math.isfinite(bd) or bd <= 0:
        raise _bad(path, 'binning.bin_duration_s', f'is {_kind(bd)}, expected seconds > 0')
    for key, need in (('threshold', 0), ('n_taxels', 1), ('n_polarities', 1),
                      ('n_bins', 1)):
        if key in b and not (key == 'n_bins' and b[key] is None) and \
                (not _is_int(b[key]) or b[key] < need):
            raise _bad(path, f'binning.{key}', f'is {_kind(b[key])}, expected an integer '
                                               f'>= {need}')
    try:
        _binning_from_dict(b)
    except (ValueError, TypeError) as exc:
        raise _bad(path, 'binning', f'is not a valid binning ({exc})') from None


def _check_layout(raw: dict[str, Any], path: str | os.PathLike) -> None:
    """``layout``: None or a valid ``SensorLayout`` mapping (taxel coordinates, or the
    taxel count alone)."""
    lay = raw['layout']
    if lay is None:
        return
    if not isinstance(lay, dict):
        raise _bad(path, 'layout', f'is {_kind(lay)}, expected a mapping (name, coords, '
                                   'fingers, ...)')
    coords = lay.get('coords')
    if coords is None and _is_int(lay.get('n_locations')) and lay['n_locations'] > 0:
        pass  # a layout without coordinates (FC models): its taxel count only
    elif not isinstance(coords, list) or not coords or not all(
            isinstance(c, (list, tuple)) and len(c) in (2, 3) and all(map(_is_real, c))
            for c in coords):
        raise _bad(path, 'layout.coords', 'is not a list of taxel coordinates [x, y]')
    for key in ('fingers', 'taxels_per_finger'):
        if key in lay and (not _is_int(lay[key]) or lay[key] < 0):
            raise _bad(path, f'layout.{key}', f'is {_kind(lay[key])}, expected an integer')
    try:
        _layout_from_dict(lay)
    except (ValueError, TypeError) as exc:
        raise _bad(path, 'layout', f'is not a valid sensor layout ({exc})') from None


def _check_rest(raw: dict[str, Any], path: str | os.PathLike) -> None:
    """``location_order``, ``provenance`` and ``train_state``: of the right kind."""
    order = raw.get('location_order')
    if order is not None and not isinstance(order, (str, list)):
        raise _bad(path, 'location_order', f'is {_kind(order)}, expected a name or a list')
    prov = raw.get('provenance', {})
    if not isinstance(prov, dict):
        raise _bad(path, 'provenance', f'is {_kind(prov)}, expected a mapping')
    if raw.get('train_state') is not None and not isinstance(raw['train_state'], dict):
        raise _bad(path, 'train_state', f'is {_kind(raw["train_state"])}, expected a '
                                        'mapping')


def validate_config(raw: dict[str, Any], path: str | os.PathLike) -> None:
    """Check the shape of a checkpoint's config block (``model``, ``classes``,
    ``binning``, ``layout``, ``location_order``, ``provenance``, ``state_dict``).

    Raises:
        CheckpointError: one line naming the file and the first bad field.
    """
    _check_model(raw, path)
    _check_weights_and_classes(raw, path)
    _check_binning(raw, path)
    _check_layout(raw, path)
    _check_rest(raw, path)


def _n_taxels(d: dict[str, Any]) -> int:
    """Taxels of a stored layout: its coordinates, or ``n_locations`` without them."""
    coords = d.get('coords')
    return len(coords) if coords is not None else int(d.get('n_locations') or 0)


def _layout_summary(d: dict[str, Any] | None) -> str:
    if not d:
        return 'none'
    n = _n_taxels(d)
    return f"{n} taxels ({d.get('name', '?')}, {d.get('fingers', '?')} finger(s))"


def check_compatible(raw: dict[str, Any], path: str | os.PathLike, *,
                     layout: SensorLayout | dict[str, Any] | None = None,
                     binning: BinningConfig | dict[str, Any] | None = None,
                     classes: list[str] | None = None) -> None:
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
