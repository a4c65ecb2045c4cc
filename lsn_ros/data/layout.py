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


@dataclass(frozen=True)
class SensorLayout:
    """Positions of the L locations of a tactile sensor.

    Attributes:
        name: layout name, e.g. ``'neutouch-2f'``; compared by checkpoints.
        coords: (L, 2) float64 taxel x/y (units given by ``units``), finger-major rows.
        fingers: number of fingers / pads F.
        taxels_per_finger: taxels per pad; ``F * taxels_per_finger == L``.
        units: unit of ``coords`` (informational).
        source: where the coordinates come from (citation, file).
        frame_ids: optional ``header.frame_id`` per finger, so an event packet's frame
            names the finger it belongs to (``finger_of_frame``).
    """

    name: str
    coords: np.ndarray
    fingers: int = 1
    taxels_per_finger: int = 0
    units: str = 'mm'
    source: str = ''
    frame_ids: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        coords = np.asarray(self.coords, dtype=np.float64)
        if coords.ndim != 2 or coords.shape[1] != 2:
            raise LayoutError(f'layout {self.name!r}: coords must be (L, 2), got '
                              f'{coords.shape}')
        if not np.all(np.isfinite(coords)):
            raise LayoutError(f'layout {self.name!r}: coords contain NaN/inf')
        coords.setflags(write=False)
        object.__setattr__(self, 'coords', coords)
        tpf = self.taxels_per_finger or coords.shape[0] // max(self.fingers, 1)
        object.__setattr__(self, 'taxels_per_finger', int(tpf))
        if self.fingers < 1 or self.fingers * tpf != coords.shape[0]:
            raise LayoutError(
                f'layout {self.name!r}: fingers ({self.fingers}) x taxels_per_finger '
                f'({tpf}) != L ({coords.shape[0]})')
        object.__setattr__(self, 'frame_ids', tuple(self.frame_ids))
        if self.frame_ids and len(self.frame_ids) != self.fingers:
            raise LayoutError(f'layout {self.name!r}: {len(self.frame_ids)} frame_ids for '
                              f'{self.fingers} fingers')

    @property
    def n_locations(self) -> int:
        """L, the number of locations (all fingers)."""
        return int(self.coords.shape[0])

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
        """JSON-able description (``from_dict`` inverts it exactly)."""
        return {'name': self.name, 'coords': self.coords.tolist(), 'fingers': self.fingers,
                'taxels_per_finger': self.taxels_per_finger, 'units': self.units,
                'source': self.source, 'frame_ids': list(self.frame_ids)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> 'SensorLayout':
        """Inverse of :meth:`to_dict`; missing optional keys take their defaults."""
        try:
            return cls(name=str(d['name']), coords=np.asarray(d['coords'], np.float64),
                       fingers=int(d.get('fingers', 1)),
                       taxels_per_finger=int(d.get('taxels_per_finger', 0)),
                       units=str(d.get('units', 'mm')), source=str(d.get('source', '')),
                       frame_ids=tuple(d.get('frame_ids', ())))
        except KeyError as exc:
            raise LayoutError(f'layout description lacks {exc.args[0]!r}') from None

    def to_json(self) -> str:
        return json.dumps(self.to_dict())

    @classmethod
    def from_json(cls, text: str) -> 'SensorLayout':
        return cls.from_dict(json.loads(text))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SensorLayout):
            return NotImplemented
        return (self.name == other.name and self.fingers == other.fingers
                and self.taxels_per_finger == other.taxels_per_finger
                and self.coords.shape == other.coords.shape
                and bool(np.array_equal(self.coords, other.coords))
                and self.frame_ids == other.frame_ids)

    def __hash__(self) -> int:
        return hash((self.name, self.fingers, self.taxels_per_finger,
                     self.coords.tobytes()))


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
