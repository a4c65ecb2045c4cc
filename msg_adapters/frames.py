"""Dense tactile frames (``std_msgs/Float32MultiArray``) → events by send-on-delta.

For non-event sensors (pressure, magnetic arrays) published at a fixed rate: each taxel
keeps the value at its last event; when the current value differs from it by more than
``threshold``, the taxel emits one event (polarity 1 = up, 0 = down) at the frame's time
and its reference becomes the current value. The first frame (or the first after
``reset``) only sets the references. The same models then run on such sensors.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from .errors import NonFiniteError, SizeError
from .events import EVENT_DTYPE, empty_events

__all__ = ['multiarray_to_frame', 'frame_to_multiarray', 'SendOnDeltaEncoder']


def multiarray_to_frame(msg: Any, *, n_taxels: int | None = None) -> np.ndarray:
    """A ``Float32MultiArray`` frame as a flat float32 array.

    ``layout.dim`` (if present) gives the shape; ``layout.data_offset`` is honoured; the
    frame is flattened row-major to (L,).

    Args:
        msg: ``std_msgs/Float32MultiArray`` (rclpy or rosbags).
        n_taxels: expected L, if known.

    Returns:
        frame: (L,) float32 (a copy; never aliases the message).

    Raises:
        SizeError: data shorter than the layout says, or L != n_taxels (``size_mismatch``).
        NonFiniteError: NaN/inf values (``non_finite``).
    """
    data = msg.data
    arr = data if isinstance(data, np.ndarray) else None
    if arr is None:
        try:
            arr = np.frombuffer(data, dtype=np.float32) if getattr(data, 'typecode', 'f') == 'f' \
                else np.asarray(data, dtype=np.float32)
        except TypeError:
            arr = np.asarray(data, dtype=np.float32)
    arr = np.asarray(arr, dtype=np.float32).reshape(-1)
    layout = msg.layout
    dims = list(layout.dim)
    offset = int(layout.data_offset)
    if dims:
        size = 1
        for d in dims:
            size *= int(d.size)
        if arr.shape[0] < offset + size:
            raise SizeError(f'Float32MultiArray has {arr.shape[0]} values; layout needs '
                            f'data_offset {offset} + {size}', 'size_mismatch')
        frame = arr[offset:offset + size]
    else:
        frame = arr[offset:]
    if n_taxels is not None and frame.shape[0] != n_taxels:
        raise SizeError(f'frame has {frame.shape[0]} values, expected {n_taxels} taxels',
                        'size_mismatch')
    if not np.all(np.isfinite(frame)):
        raise NonFiniteError(f'{int(np.sum(~np.isfinite(frame)))} of {frame.shape[0]} frame '
                             'values are NaN/inf', 'non_finite')
    return frame.copy()


def frame_to_multiarray(frame: np.ndarray, types: Any, *, label: str = 'taxels') -> Any:
    """Build a flat ``Float32MultiArray`` from an (L,) frame (sensor simulators, tests)."""
    frame = np.asarray(frame, dtype=np.float32).reshape(-1)
    dim = types.MultiArrayDimension(label=label, size=frame.shape[0], stride=frame.shape[0])
    return types.Float32MultiArray(layout=types.MultiArrayLayout(dim=[dim], data_offset=0),
                                   data=types.float32_data(frame))


class SendOnDeltaEncoder:
    r"""Send-on-delta encoder: frames (L,) at times t → events.

    .. math::
        e_l(t) = \begin{cases} (t, l, 1) & u_l(t) - r_l > \theta \\
                 (t, l, 0) & r_l - u_l(t) > \theta \end{cases}, \qquad
        r_l \leftarrow u_l(t) \text{ when } e_l(t) \text{ fires}

    Args:
        n_taxels: L.
        threshold: θ > 0 in the sensor's units.
    """

    def __init__(self, n_taxels: int, threshold: float):
        if n_taxels <= 0:
            raise ValueError(f'n_taxels must be positive, got {n_taxels}')
        if not np.isfinite(threshold) or threshold <= 0:
            raise ValueError(f'threshold must be a positive finite number, got {threshold}')
        self.n_taxels = int(n_taxels)
        self.threshold = float(threshold)
        self.reset()

    def reset(self) -> None:
        """Forget the references; the next frame only initialises them."""
        self.ref: np.ndarray | None = None
        self.last_t: int | None = None

    def encode(self, frame: np.ndarray, t_ns: int) -> np.ndarray:
        """Encode one frame.

        Args:
            frame: (L,) values.
            t_ns: the frame's absolute time in ns (non-decreasing across calls).

        Returns:
            events: (E,) :data:`EVENT_DTYPE`, all at ``t_ns``, sorted by taxel.

        Raises:
            SizeError: wrong L; NonFiniteError: NaN/inf; TimeError: time going back.
        """
        from .errors import TimeError
        frame = np.asarray(frame, dtype=np.float64).reshape(-1)
        if frame.shape[0] != self.n_taxels:
            raise SizeError(f'frame has {frame.shape[0]} values, expected {self.n_taxels}',
                            'size_mismatch')
        if not np.all(np.isfinite(frame)):
            raise NonFiniteError('frame contains NaN/inf', 'non_finite')
        t_ns = int(t_ns)
        if t_ns < 0:
            raise TimeError(f'negative frame time {t_ns} ns', 'bad_time')
        if self.last_t is not None and t_ns < self.last_t:
            raise TimeError(f'frame time {t_ns} ns < previous {self.last_t} ns',
                            'non_monotonic')
        self.last_t = t_ns
        if self.ref is None:
            self.ref = frame.copy()
            return empty_events()
        delta = frame - self.ref
        up = delta > self.threshold
        down = delta < -self.threshold
        fired = np.flatnonzero(up | down)
        ev = np.empty(fired.shape[0], dtype=EVENT_DTYPE)
        ev['t'] = t_ns
        ev['taxel'] = fired
        ev['polarity'] = up[fired]
        self.ref[fired] = frame[fired]
        return ev
