"""Sensor layouts: where each taxel (location) sits on the sensor, as plain data.

A layout is data, not code: a :class:`SensorLayout` round-trips through
``to_dict()`` / ``from_dict()`` (JSON/YAML-able), so checkpoints carry it and other sensors
(a different pad, an event camera mapped to locations, a pressure array) are described by a
JSON file instead of a new class.

Location order is finger-major (``docs/interfaces.md``): location ``l = finger * 39 +
taxel`` for NeuTouch, and ``coords`` has one row per location.

NeuTouch coordinates
--------------------
The 39 taxel positions of one NeuTouch fingertip (units: mm, pad centre at the origin,
taxel index 0-based in the order of the release's arrays) are the published table in
TactileSGNet's ``to_graph.py`` (``TactileGraph.__init__``, ``tact_coordinates``),
repository clear-nus/TactileSGNet (Gu, Sng, Taunyazov, Soh, IROS 2020), commit
16e3394b90256136af5d76a1d3bdbd8b7783df5c. The same table is used by TactileLSN /
TactileLocNeurons for the location-spiking-neuron graphs (Kang et al.). Taxel 20 (0-based)
is the centre taxel at (0, 0).

For two fingers the second finger's pad is drawn shifted along +x by
``finger_spacing`` (default 20 mm) so the coordinates of the two pads never overlap
(graph builders that connect nearby taxels then never connect across fingers); the
within-finger geometry is identical.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import json
from pathlib import Path
import re
from typing import Any

import numpy as np

# (39, 2) x/y in mm, TactileSGNet to_graph.py ``tact_coordinates`` (see module docstring).
NEUTOUCH_COORDS_MM: tuple[tuple[float, float], ...] = (
    (-6.0, 0.0), (-5.3, -3.0), (-5.3, 3.0), (-4.6, -7.8), (-4.6, 7.8),
    (-3.5, 0.0), (-3.05, -5.2), (-3.05, 5.2), (-3.1, -1.75), (-3.1, 1.75),
    (-1.6, -8.9), (-1.75, -3.0), (-1.6, 8.9), (-1.75, 3.0), (-1.5, 0.0),
    (-0.7, -1.3), (-0.7, 1.3), (0.0, -6.0), (0.0, 6.0), (0.0, -3.5),
    (0.0, 0.0), (0.0, 3.5), (0.8, -1.3), (0.8, 1.3), (1.6, -8.9),
    (1.6, 8.9), (1.5, 0.0), (1.75, 3.0), (1.75, -3.0), (3.05, -5.2),
    (3.1, 1.75), (3.05, 5.2), (3.1, -1.75), (3.6, 0.0), (4.6, -7.8),
    (4.6, 7.8), (5.3, -3.0), (5.3, 3.0), (6.0, 0.0),
)
NEUTOUCH_TAXELS = 39
NEUTOUCH_CENTRE_TAXEL = 20
NEUTOUCH_SOURCE = ('clear-nus/TactileSGNet to_graph.py tact_coordinates '
                   '(commit 16e3394b90256136af5d76a1d3bdbd8b7783df5c)')


class LayoutError(ValueError):
    """A layout description is inconsistent (wrong shape, counts that do not add up)."""


class LayoutMismatch(LayoutError):
    """Two layouts that must be the same sensor differ (a checkpoint's and ``--layout``,
    a bag's stored one and the one it is read with); the CLIs refuse it (exit 3)."""


@dataclass(frozen=True)
class SensorLayout:
    """Positions of the L locations of a tactile sensor.

    Attributes:
        name: layout name, e.g. ``'neutouch-2f'`` (informational: layouts are compared by
            taxel count, fingers and coordinates, :func:`layout_mismatch`).
        coords: (L, 2) float64 taxel x/y (units given by ``units``), finger-major rows;
            ``None`` for a sensor described by its taxel count only (FC models serve it;
            graph models, whose spatial graph is built from the coordinates, refuse it).
        fingers: number of fingers / pads F.
        taxels_per_finger: taxels per pad; ``F * taxels_per_finger == L`` (required when
            ``coords`` is None).
        units: unit of ``coords`` (informational).
        source: where the coordinates come from (citation, file).
        frame_ids: optional ``header.frame_id`` per finger, so an event packet's frame
            names the finger it belongs to (``finger_of_frame``).
        global_frames: the ``header.frame_id`` s whose packets carry global location
            indices ``0..L-1`` (all fingers in one packet, as a driver publishing in its
            TF frame does); default :data:`DEFAULT_GLOBAL_FRAMES`. Disjoint from
            ``frame_ids``.
    """

    name: str
    coords: np.ndarray | None
    fingers: int = 1
    taxels_per_finger: int = 0
    units: str = 'mm'
    source: str = ''
    frame_ids: tuple[str, ...] = field(default_factory=tuple)
    global_frames: tuple[str, ...] = ('tactile',)

    def __post_init__(self) -> None:
        if self.coords is None:
            if int(self.taxels_per_finger) < 1 or int(self.fingers) < 1:
                raise LayoutError(f'layout {self.name!r} without coordinates needs '
                                  f'fingers >= 1 and taxels_per_finger >= 1, got '
                                  f'{self.fingers} and {self.taxels_per_finger}')
            n = int(self.fingers) * int(self.taxels_per_finger)
        else:
            coords = np.asarray(self.coords, dtype=np.float64)
            if coords.ndim != 2 or coords.shape[1] != 2:
                raise LayoutError(f'layout {self.name!r}: coords must be (L, 2), got '
                                  f'{coords.shape}')
            if not np.all(np.isfinite(coords)):
                raise LayoutError(f'layout {self.name!r}: coords contain NaN/inf')
            coords.setflags(write=False)
            object.__setattr__(self, 'coords', coords)
            n = coords.shape[0]
        tpf = self.taxels_per_finger or n // max(self.fingers, 1)
        object.__setattr__(self, 'taxels_per_finger', int(tpf))
        object.__setattr__(self, 'fingers', int(self.fingers))
        if self.fingers < 1 or self.fingers * tpf != n:
            raise LayoutError(
                f'layout {self.name!r}: fingers ({self.fingers}) x taxels_per_finger '
                f'({tpf}) != L ({n})')
        object.__setattr__(self, 'frame_ids', tuple(self.frame_ids))
        if self.frame_ids and len(self.frame_ids) != self.fingers:
            raise LayoutError(f'layout {self.name!r}: {len(self.frame_ids)} frame_ids for '
                              f'{self.fingers} fingers')
        object.__setattr__(self, 'global_frames', check_global_frames(
            self.global_frames, self.frame_ids, f'layout {self.name!r}'))

    @property
    def n_locations(self) -> int:
        """L, the number of locations (all fingers)."""
        if self.coords is None:
            return self.fingers * self.taxels_per_finger
        return int(self.coords.shape[0])

    @property
    def has_coords(self) -> bool:
        """Whether taxel coordinates are known (graph models need them)."""
        return self.coords is not None

    def summary(self) -> str:
        """One phrase: ``'neutouch-2f' (78 taxels, 2 fingers x 39, coordinates)``."""
        return (f'{self.name!r} ({self.n_locations} taxels, {self.fingers} finger'
                f'{"s" if self.fingers != 1 else ""} x {self.taxels_per_finger}, '
                f'{"coordinates" if self.has_coords else "no coordinates"})')

    def location(self, finger: int, taxel: np.ndarray | int) -> np.ndarray | int:
        """Finger-major location index ``finger * taxels_per_finger + taxel``."""
        return finger * self.taxels_per_finger + taxel

    def finger_of_frame(self, frame_id: str) -> int:
        """Finger index named by a packet's ``header.frame_id``.

        Raises:
            LayoutError: the frame is not one of ``frame_ids``.
        """
        if not self.frame_ids:
            if self.fingers == 1:
                return 0
            raise LayoutError(f'layout {self.name!r} has no frame_ids to map '
                              f'{frame_id!r} to a finger')
        try:
            return self.frame_ids.index(frame_id)
        except ValueError:
            raise LayoutError(f'frame_id {frame_id!r} is not one of layout {self.name!r}'
                              f' frames {list(self.frame_ids)}') from None

    def to_dict(self) -> dict[str, Any]:
        """JSON-able description (``from_dict`` inverts it exactly). A layout without
        coordinates has no ``coords`` key but ``n_locations``."""
        d: dict[str, Any] = {'name': self.name}
        if self.coords is not None:
            d['coords'] = self.coords.tolist()
        else:
            d['n_locations'] = self.n_locations
        d.update({'fingers': self.fingers, 'taxels_per_finger': self.taxels_per_finger,
                  'units': self.units, 'source': self.source,
                  'frame_ids': list(self.frame_ids)})
        if self.global_frames != DEFAULT_GLOBAL_FRAMES:
            d['global_frames'] = list(self.global_frames)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> 'SensorLayout':
        """Inverse of :meth:`to_dict`; missing optional keys take their defaults.

        Raises:
            LayoutError: not a dict, a required key missing or a value of the wrong kind.
        """
        if not isinstance(d, dict):
            raise LayoutError(f'layout description must be a mapping, got '
                              f'{type(d).__name__}')
        try:
            coords = d.get('coords')
            tpf = int(d.get('taxels_per_finger') or 0)
            fingers = int(d.get('fingers', 1))
            if coords is None:
                if 'n_locations' not in d:
                    raise KeyError('coords')
                n = int(d['n_locations'])
                tpf = tpf or n // max(fingers, 1)
                if fingers * tpf != n:
                    raise LayoutError(f'layout {d.get("name")!r}: fingers ({fingers}) x '
                                      f'taxels_per_finger ({tpf}) != n_locations ({n})')
            return cls(name=str(d['name']),
                       coords=None if coords is None else np.asarray(coords, np.float64),
                       fingers=fingers, taxels_per_finger=tpf,
                       units=str(d.get('units', 'mm')), source=str(d.get('source', '')),
                       frame_ids=tuple(str(f) for f in (d.get('frame_ids') or ())),
                       global_frames=tuple(str(f) for f in (d.get('global_frames')
                                                            or DEFAULT_GLOBAL_FRAMES)))
        except KeyError as exc:
            raise LayoutError(f'layout description lacks {exc.args[0]!r}') from None
        except LayoutError:
            raise
        except (TypeError, ValueError) as exc:
            raise LayoutError(f'layout description {d.get("name")!r} is malformed '
                              f'({exc})') from None

    def to_json(self) -> str:
        return json.dumps(self.to_dict())

    @classmethod
    def from_json(cls, text: str) -> 'SensorLayout':
        return cls.from_dict(json.loads(text))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SensorLayout):
            return NotImplemented
        if (self.coords is None) != (other.coords is None):
            return False
        same_xy = self.coords is None or (self.coords.shape == other.coords.shape and
                                          bool(np.array_equal(self.coords, other.coords)))
        return (self.name == other.name and self.fingers == other.fingers
                and self.taxels_per_finger == other.taxels_per_finger and same_xy
                and self.frame_ids == other.frame_ids
                and self.global_frames == other.global_frames)

    def __hash__(self) -> int:
        return hash((self.name, self.fingers, self.taxels_per_finger,
                     b'' if self.coords is None else self.coords.tobytes()))


#: a layout or its dict (``SensorLayout.to_dict()``: a checkpoint's ``layout``)
LayoutLike = SensorLayout | dict[str, Any]


def neutouch(fingers: int = 1, finger_spacing: float = 20.0) -> SensorLayout:
    """The NeuTouch fingertip layout: 39 taxels per finger (TactileSGNet coordinates).

    Args:
        fingers: 1 (the Ev-Objects / TactileSGNet release, L = 39) or 2 (VT-SNN, both
            fingers of the gripper, L = 78, finger-major).
        finger_spacing: x offset in mm of finger f's pad (f * finger_spacing).

    Returns:
        The layout; ``frame_ids`` are ``('finger0', ...)``.
    """
    if fingers not in (1, 2):
        raise LayoutError(f'NeuTouch has 1 or 2 fingers, got {fingers}')
    base = np.asarray(NEUTOUCH_COORDS_MM, dtype=np.float64)
    coords = np.concatenate([base + np.array([f * finger_spacing, 0.0])
                             for f in range(fingers)])
    return SensorLayout(name=f'neutouch-{fingers}f', coords=coords, fingers=fingers,
                        taxels_per_finger=NEUTOUCH_TAXELS, units='mm',
                        source=NEUTOUCH_SOURCE,
                        frame_ids=tuple(f'finger{f}' for f in range(fingers)))


def grid(rows: int, cols: int, pitch: float = 1.0, name: str | None = None) -> SensorLayout:
    """A rectangular taxel array (e.g. a pressure or magnetic array, or camera pixels
    pooled to cells), row-major: location = row * cols + col."""
    yy, xx = np.mgrid[0:rows, 0:cols]
    coords = np.stack([xx.ravel() * pitch, yy.ravel() * pitch], axis=1).astype(np.float64)
    return SensorLayout(name=name or f'grid-{rows}x{cols}', coords=coords, fingers=1,
                        taxels_per_finger=rows * cols, units='pitch', source='regular grid')


# --------------------------------------------------------------------------- frames
#: frame id whose packets carry global location indices by default
#: (``lsn_ros.data.bags.GLOBAL_FRAME``); a finger may not be called so unless
#: ``global_frames`` names other frames
RESERVED_FRAME = 'tactile'
#: default ``global_frames`` of a layout, the nodes' ``global_frames`` parameter and
#: ``--global-frames``
DEFAULT_GLOBAL_FRAMES: tuple[str, ...] = (RESERVED_FRAME,)
#: one line for ``--help`` of every command that reads bags
GLOBAL_FRAMES_HELP = ('header.frame_id(s) whose packets carry global taxel indices 0..L-1 '
                      '(both fingers in one packet, e.g. a driver publishing in its TF '
                      'frame tactile_sensor_link); same as the nodes\' global_frames '
                      'parameter. Default: the layout\'s (checkpoint\'s, bags\'), else '
                      'tactile')


def check_global_frames(frames: Any, frame_ids: Any = (), where: str = 'global_frames'
                        ) -> tuple[str, ...]:
    """Validated ``global_frames``: a non-empty sequence of distinct non-empty strings,
    none of them a finger's frame id.

    Args:
        frames: the frame ids (a list or tuple of str).
        frame_ids: the layout's per-finger frame ids.
        where: what to name in the message.

    Returns:
        ``frames`` as a tuple.

    Raises:
        LayoutError: one line saying what is wrong.
    """
    if isinstance(frames, str) or not isinstance(frames, (list, tuple)) or not frames or \
            not all(isinstance(f, str) and f.strip() for f in frames):
        raise LayoutError(f'{where}: global_frames must be a non-empty list of frame ids '
                          f'(non-empty strings), got {frames!r}')
    frames = tuple(frames)
    if len(set(frames)) != len(frames):
        raise LayoutError(f'{where}: global_frames {list(frames)} repeat a name')
    both = [f for f in frames if f in tuple(frame_ids)]
    if both:
        raise LayoutError(f'{where}: frame id {both[0]!r} is both a finger\'s (frame_ids '
                          f'{list(frame_ids)}) and one of global_frames {list(frames)}: a '
                          'packet has per-finger or global taxels, not both; name them '
                          'apart')
    return frames


def with_global_frames(layout: 'SensorLayout | None', frames: Any) -> 'SensorLayout | None':
    """``layout`` with ``global_frames = frames`` (unchanged when ``frames`` is None).

    Raises:
        LayoutError: ``frames`` is not valid for the layout (:func:`check_global_frames`).
    """
    if layout is None or frames is None:
        return layout
    from dataclasses import replace
    return replace(layout, global_frames=check_global_frames(
        list(frames), layout.frame_ids, f'layout {layout.name!r}'))


# --------------------------------------------------------------------------- by name / file

#: built-in layouts, by the name ``--layout`` / the nodes' ``layout`` parameter take
BUILTIN_LAYOUTS: dict[str, str] = {
    'neutouch': 'NeuTouch, 1 finger, 39 taxels (Ev-Objects / TactileSGNet)',
    'neutouch2': 'NeuTouch, 2 fingers, 78 taxels (VT-SNN)',
    'grid-<R>x<C>': 'a rectangular R x C array, 1 pad, unit pitch',
}
_ALIASES = {'neutouch': 1, 'neutouch-1f': 1, 'neutouch1': 1,
            'neutouch2': 2, 'neutouch-2f': 2}
_GRID_RE = re.compile(r'grid-(\d+)x(\d+)$')

#: the keys of a layout YAML file (and of ``SensorLayout.to_dict()``, so a dumped layout
#: loads back)
YAML_KEYS = ('name', 'taxels', 'fingers', 'taxels_per_finger', 'coordinates', 'units',
             'frame_ids', 'global_frames', 'source', 'coords', 'n_locations')

#: one line for ``--help`` of every command that takes ``--layout``
LAYOUT_HELP = ('sensor layout: a built-in name (neutouch = 39 taxels, neutouch2 = 2 x 39, '
               'grid-<R>x<C>) or a YAML file (taxels, fingers, coordinates [[x, y] mm per '
               'taxel], frame_ids; docs/interfaces.md "Sensor layouts")')


def layout_names() -> list[str]:
    """The built-in layout names (``grid-<R>x<C>`` is a pattern)."""
    return list(BUILTIN_LAYOUTS)


def builtin_layout(name: str) -> SensorLayout | None:
    """The built-in layout called ``name`` (None if there is none)."""
    key = name.strip().lower()
    if key in _ALIASES:
        return neutouch(_ALIASES[key])
    m = _GRID_RE.match(key)
    if m and int(m.group(1)) > 0 and int(m.group(2)) > 0:
        return grid(int(m.group(1)), int(m.group(2)))
    return None


def resolve_layout(spec: str | Path | SensorLayout | None) -> SensorLayout | None:
    """The layout named by ``--layout`` or a node's ``layout`` parameter.

    Args:
        spec: a built-in name (:data:`BUILTIN_LAYOUTS`), a YAML/JSON file (see
            :func:`load_layout_file`), a :class:`SensorLayout`, or ``None`` / ``''``.

    Returns:
        The layout, or None for an empty spec (= take the layout from elsewhere: the
        bags, the checkpoint).

    Raises:
        LayoutError: an unknown name, a missing file, or a file that is not a valid
            layout (one line naming the file and what is wrong).
    """
    if spec is None or isinstance(spec, SensorLayout):
        return spec
    text = str(spec).strip()
    if not text:
        return None
    lay = builtin_layout(text)
    if lay is not None:
        return lay
    path = Path(text).expanduser()
    if path.is_file():
        return load_layout_file(path)
    if path.suffix.lower() in ('.yaml', '.yml', '.json') or '/' in text:
        raise LayoutError(f'layout file {text} not found')
    raise LayoutError(f'unknown layout {text!r}: give a built-in name '
                      f'({", ".join(layout_names())}) or a YAML file')


def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def layout_from_yaml_dict(doc: object, where: str = 'layout') -> SensorLayout:
    """Validate a layout document (the parsed YAML) and build the layout.

    The document::

        name: skin-108          # optional (default: the file name)
        taxels: 108             # L, all fingers (or taxels_per_finger)
        fingers: 2              # optional, default 1; taxels split evenly, finger-major
        units: mm               # optional
        coordinates:            # optional: one [x, y] per taxel, finger-major
          - [0.0, 0.0]
          - ...
        frame_ids: [left, right]  # optional: header.frame_id of each finger's packets
                                  # (default finger0, finger1, ...)
        global_frames: [tactile_sensor_link]  # optional: frame ids whose packets carry
                                  # global taxel indices 0..L-1 (default [tactile])

    Args:
        doc: the parsed document.
        where: what to name in messages (the file).

    Raises:
        LayoutError: one line ``<where>: <what is wrong>`` for the first problem found.
    """
    def bad(what: str) -> LayoutError:
        return LayoutError(f'{where}: {what}')

    if not isinstance(doc, dict):
        raise bad(f'a layout is a mapping (taxels: ..., fingers: ..., coordinates: ...), '
                  f'got {type(doc).__name__}')
    unknown = [str(k) for k in doc if k not in YAML_KEYS]
    if unknown:
        raise bad(f'unknown key {unknown[0]!r} (known: {", ".join(YAML_KEYS[:9])})')
    name = doc.get('name', Path(where).stem)
    if not isinstance(name, str) or not name.strip():
        raise bad(f'name must be a non-empty string, got {name!r}')
    fingers = doc.get('fingers', 1)
    if not _is_int(fingers) or fingers < 1:
        raise bad(f'fingers must be a whole number >= 1, got {fingers!r}')
    try:
        per, coords = _yaml_geometry(doc, fingers)
        frames, glob = _yaml_frames(doc, int(fingers))
    except LayoutError as exc:
        raise bad(str(exc)) from None
    for key in ('units', 'source'):
        if key in doc and not isinstance(doc[key], str):
            raise bad(f'{key} must be a string, got {doc[key]!r}')
    return SensorLayout(name=name.strip(), coords=coords, fingers=int(fingers),
                        taxels_per_finger=int(per), units=doc.get('units', 'mm'),
                        source=doc.get('source', where), frame_ids=tuple(frames),
                        global_frames=glob)


def _yaml_geometry(doc: dict, fingers: int) -> tuple[int, np.ndarray | None]:
    """``(taxels_per_finger, coords (L, 2) or None)`` of a layout document.

    Raises:
        LayoutError: what is wrong with them (without the file; the caller adds it).
    """
    if 'coordinates' in doc and 'coords' in doc:
        raise LayoutError("give either 'coordinates' or 'coords', not both")
    xy = doc.get('coordinates', doc.get('coords'))
    total = _yaml_total(doc, fingers)
    if xy is not None:
        total = _yaml_check_coords(xy, total, fingers)
    if total is None:
        raise LayoutError('taxels (the number of taxels, all fingers) is required')
    if total % fingers:
        raise LayoutError(f'taxels ({total}) is not a multiple of fingers ({fingers})')
    per = total // fingers
    coords = None
    if xy is not None:
        coords = np.asarray(xy, dtype=np.float64)
        _check_pad_positions(coords, fingers, per)
    return per, coords


def _yaml_total(doc: dict, fingers: int) -> int | None:
    """The taxel count ``taxels`` / ``n_locations`` / ``taxels_per_finger`` give (None:
    none of them).

    Raises:
        LayoutError: a count that is no whole number >= 1, or counts that disagree.
    """
    for key in ('taxels', 'n_locations', 'taxels_per_finger'):
        v = doc.get(key)
        if v is not None and (not _is_int(v) or v < 1):
            raise LayoutError(f'{key} must be a whole number >= 1, got {v!r}')
    total = doc.get('taxels', doc.get('n_locations'))
    if doc.get('taxels') is not None and doc.get('n_locations') is not None \
            and doc['taxels'] != doc['n_locations']:
        raise LayoutError(f"taxels ({doc['taxels']}) and n_locations ({doc['n_locations']}) "
                          'differ')
    per = doc.get('taxels_per_finger')
    if per is not None:
        if total is not None and per * fingers != total:
            raise LayoutError(f'taxels ({total}) is not fingers ({fingers}) x '
                              f'taxels_per_finger ({per})')
        total = per * fingers
    return total


def _yaml_check_coords(xy: Any, total: int | None, fingers: int) -> int:
    """The taxel count of coordinate rows ``xy`` (``total`` when given, checked).

    Raises:
        LayoutError: ``xy`` is not one finite ``[x, y]`` per taxel.
    """
    if not isinstance(xy, (list, tuple)) or not xy:
        raise LayoutError('coordinates must be a list of [x, y] pairs, one per taxel')
    for i, row in enumerate(xy):
        if not isinstance(row, (list, tuple)) or len(row) != 2 \
                or not all(_is_num(v) for v in row):
            raise LayoutError(f'coordinates[{i}] must be [x, y] (two numbers), got {row!r}')
        if not all(np.isfinite(float(v)) for v in row):
            raise LayoutError(f'coordinates[{i}] is not finite: {row!r}')
    if total is None:
        return len(xy)
    if len(xy) != total:
        raise LayoutError(f'coordinates has {len(xy)} rows; the layout has {total} taxels '
                          f'({fingers} finger(s)): give one [x, y] per taxel, finger-major')
    return total


def _check_pad_positions(coords: np.ndarray, fingers: int, per: int) -> None:
    """Raise :class:`LayoutError` if two taxels of one pad share a position."""
    for f in range(fingers):
        pad = coords[f * per:(f + 1) * per]
        _, first, counts = np.unique(pad, axis=0, return_index=True, return_counts=True)
        if np.any(counts > 1):
            j = int(first[np.argmax(counts > 1)])
            k = int(np.flatnonzero(np.all(pad == pad[j], axis=1))[1])
            raise LayoutError(f'taxels {f * per + j} and {f * per + k} (finger {f}) share '
                              f'the position {pad[j].tolist()}: every taxel of a pad needs '
                              'its own')


def _yaml_frames(doc: dict, fingers: int) -> tuple[list[str], tuple[str, ...]]:
    """``(frame_ids, global_frames)`` of a layout document (defaults filled in).

    Raises:
        LayoutError: what is wrong with them (without the file; the caller adds it).
    """
    frames = doc.get('frame_ids')
    if frames is None:
        frames = [f'finger{f}' for f in range(fingers)]
    if not isinstance(frames, (list, tuple)) or \
            not all(isinstance(f, str) and f.strip() for f in frames):
        raise LayoutError(f'frame_ids must be a list of non-empty strings, got {frames!r}')
    if len(frames) != fingers:
        raise LayoutError(f'{len(frames)} frame_ids for {fingers} finger(s): give one per finger')
    if len(set(frames)) != len(frames):
        raise LayoutError(f'frame_ids {list(frames)} repeat a name')
    glob = doc.get('global_frames', list(DEFAULT_GLOBAL_FRAMES))
    if not isinstance(glob, (list, tuple)) or \
            not all(isinstance(f, str) and f.strip() for f in glob) or not glob:
        raise LayoutError(f'global_frames must be a non-empty list of frame ids, got {glob!r}')
    if tuple(glob) == DEFAULT_GLOBAL_FRAMES and RESERVED_FRAME in frames:
        raise LayoutError(f'frame id {RESERVED_FRAME!r} is reserved for packets of global '
                          'locations (global_frames); name the fingers otherwise')
    try:
        glob = check_global_frames(list(glob), frames, 'global_frames')
    except LayoutError as exc:
        raise LayoutError(str(exc).split(': ', 1)[1]) from None
    return list(frames), glob


def load_layout_file(path: str | Path) -> SensorLayout:
    """A layout from a YAML (or JSON) file (format: :func:`layout_from_yaml_dict`).

    Raises:
        LayoutError: the file is missing, unreadable, not YAML, or not a valid layout;
            one line naming the file.
    """
    import yaml
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise LayoutError(f'layout file {path} not found') from None
    except (OSError, UnicodeDecodeError) as exc:
        raise LayoutError(f'layout file {path} is unreadable ({exc})') from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        at = f' at line {mark.line + 1}' if mark is not None else ''
        why = getattr(exc, 'problem', None) or type(exc).__name__
        raise LayoutError(f'{path}: not valid YAML{at} ({why})') from None
    lay = layout_from_yaml_dict(doc, str(path))
    return lay


def layout_to_yaml(layout: SensorLayout) -> str:
    """The YAML text of ``layout`` in the file format (loads back equal)."""
    import yaml
    doc: dict[str, Any] = {'name': layout.name, 'taxels': layout.n_locations,
                           'fingers': layout.fingers, 'units': layout.units}
    if layout.coords is not None:
        doc['coordinates'] = layout.coords.tolist()
    if layout.frame_ids:
        doc['frame_ids'] = list(layout.frame_ids)
    if layout.global_frames != DEFAULT_GLOBAL_FRAMES:
        doc['global_frames'] = list(layout.global_frames)
    if layout.source:
        doc['source'] = layout.source
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)


# --------------------------------------------------------------------------- comparing
def as_layout(obj: LayoutLike | None) -> SensorLayout | None:
    """A :class:`SensorLayout` from a layout or its dict (a checkpoint's ``layout``)."""
    if obj is None or isinstance(obj, SensorLayout):
        return obj
    return SensorLayout.from_dict(obj)


def layout_mismatch(have: LayoutLike | None, want: LayoutLike | None, atol: float = 1e-6
                    ) -> str | None:
    """How layout ``want`` differs from ``have`` in what a model depends on, or None.

    Compared: the taxel count, the fingers (pads) and, when both have them, the taxel
    coordinates. Not compared: the name, units, source and frame ids (the wiring of the
    packets, not of the model).
    """
    a, b = as_layout(have), as_layout(want)
    if a is None or b is None:
        return None
    if a.n_locations != b.n_locations:
        return f'{b.n_locations} taxels instead of {a.n_locations}'
    if a.fingers != b.fingers:
        return f'{b.fingers} finger(s) instead of {a.fingers}'
    if a.coords is not None and b.coords is not None:
        d = np.abs(a.coords - b.coords).max(axis=1)
        if np.any(d > atol):
            i = int(np.argmax(d > atol))
            return (f'other taxel coordinates (taxel {i}: {b.coords[i].tolist()} instead '
                    f'of {a.coords[i].tolist()})')
    return None


def check_same_layout(have: LayoutLike | None, want: LayoutLike | None, *, have_what: str,
                      want_what: str, advice: str = '') -> None:
    """Raise one-line :class:`LayoutMismatch` if ``want`` differs from ``have``.

    Args:
        have, want: layouts (or their dicts); nothing is checked when either is None.
        have_what, want_what: what each is, e.g. ``"checkpoint m.pt's layout"``,
            ``'--layout skin.yaml'``.
        advice: what to do, appended after ``': '``.
    """
    why = layout_mismatch(have, want)
    if why is None:
        return
    a, b = as_layout(have), as_layout(want)
    raise LayoutMismatch(f'{want_what} {b.summary()} differs from {have_what} '
                         f'{a.summary()}: {why}' + (f'; {advice}' if advice else ''))


def served_layout(trained: LayoutLike | None, given: LayoutLike | None
                  ) -> SensorLayout | None:
    """The layout a model is served with: the one it was trained with (its coordinates),
    named by ``given``'s frame ids when ``given`` has them (and its ``global_frames``
    when they are not the default). Check the two first
    (:func:`check_same_layout`): ``given`` may change the wiring, not the sensor."""
    a, b = as_layout(trained), as_layout(given)
    if a is None or b is None:
        return a if b is None else b
    from dataclasses import replace
    if b.global_frames != DEFAULT_GLOBAL_FRAMES:   # the given wiring names them
        a = replace(a, global_frames=b.global_frames)
    if not b.frame_ids or b.frame_ids == a.frame_ids:
        return a
    return replace(a, frame_ids=tuple(b.frame_ids))


def check_bag_layout(bag: str | Path, stored: LayoutLike | None, layout: LayoutLike | None,
                     *, layout_what: str,
                     advice: str = 'read the bag with the layout it was recorded with'
                     ) -> None:
    """Raise one-line :class:`LayoutMismatch` if a bag that stores its sensor layout is
    read with another one: other taxels, fingers or coordinates, or (several fingers)
    other frame ids, which would put a finger's packets on the wrong locations.

    Args:
        bag: the bag (named in the message).
        stored: the layout in the bag's metadata (None: nothing to check).
        layout: the layout it is to be read with.
        layout_what: what ``layout`` is, e.g. ``'--layout skin.yaml'``.
        advice: what to do, appended to the message.
    """
    a, b = as_layout(stored), as_layout(layout)
    if a is None or b is None:
        return
    check_same_layout(a, b, have_what=f'the layout stored in bag {bag}',
                      want_what=layout_what, advice=advice)
    if b.fingers > 1 and a.frame_ids and tuple(a.frame_ids) != tuple(b.frame_ids):
        raise LayoutMismatch(f'bag {bag} names its fingers\' packets {list(a.frame_ids)}, '
                             f'{layout_what} {b.name!r} names them {list(b.frame_ids)}: give '
                             "a layout with the bag's frame_ids")


def require_coords(layout: LayoutLike | None, model: str) -> None:
    """Raise one-line :class:`LayoutError` if a graph model meets a layout without
    coordinates (its spatial graph, the MST per pad, is built from them)."""
    lay = as_layout(layout)
    if lay is not None and lay.coords is None:
        raise LayoutError(f'model {model!r} builds its spatial graph from the taxel '
                          f'coordinates, and layout {lay.summary()} has none: add '
                          "'coordinates:' (one [x, y] per taxel) to the layout file, or "
                          'train a model without a graph (e.g. hybrid_srm_fc)')
