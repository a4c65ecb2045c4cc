"""Output messages the nodes publish: class label, class scores, slip alarm, and the
stamped decisions (slip onset, final class).

Builders take the message classes as arguments (rclpy's or a rosbags typestore's).

Scores convention: ``std_msgs/Float32MultiArray`` with one dimension of size K whose
``label`` is the class names joined by ``','`` (names must not contain a comma), data =
the K scores in class order.

Stamped final class (common_interfaces only, no custom message): a
``diagnostic_msgs/DiagnosticArray`` whose ``header`` = (window end, frame id) and whose one
``DiagnosticStatus`` has ``message`` = the label, ``level`` OK for a complete window (T
bins) and WARN for a partial one, and KeyValues ``label``, ``window_start``,
``window_end`` (``'<sec>.<9-digit nanosec>'``, sensor time), ``n_bins``, ``window_bins``,
``complete`` (``'true'``/``'false'``) and ``score.<class>`` per class. Read it back with
:func:`diagnostic_array_to_final_class`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from .errors import FieldError, NonFiniteError, SizeError, TimeError

__all__ = ['label_to_string_msg', 'scores_to_multiarray_msg', 'multiarray_msg_to_scores',
           'slip_to_bool_msg', 'CLASS_SEPARATOR', 'stamp_to_time_msg', 'time_msg_to_ns',
           'stamp_to_header_msg', 'format_stamp', 'parse_stamp', 'FinalClass',
           'final_class_to_diagnostic_array', 'diagnostic_array_to_final_class']

CLASS_SEPARATOR = ','


def label_to_string_msg(label: str, String: Any) -> Any:
    """``std_msgs/String`` carrying the predicted class name."""
    return String(data=str(label))


def slip_to_bool_msg(flag: bool, Bool: Any) -> Any:
    """``std_msgs/Bool`` slip alarm (True = slipping)."""
    return Bool(data=bool(flag))


def scores_to_multiarray_msg(scores: Sequence[float], class_names: Sequence[str],
                             Float32MultiArray: Any, MultiArrayDimension: Any,
                             MultiArrayLayout: Any = None) -> Any:
    """Class scores as ``Float32MultiArray`` (dimension label = class names).

    Args:
        scores: (K,) scores.
        class_names: K names without commas.
        Float32MultiArray, MultiArrayDimension: message classes.
        MultiArrayLayout: the layout class; optional for rclpy (found from a default
            message), required for rosbags classes.

    Raises:
        SizeError: len(scores) != len(class_names); ValueError: a name has a comma;
        NonFiniteError: NaN/inf scores.
    """
    arr = np.asarray(scores, dtype=np.float32).reshape(-1)
    names = [str(c) for c in class_names]
    if arr.shape[0] != len(names):
        raise SizeError(f'{arr.shape[0]} scores for {len(names)} class names',
                        'size_mismatch')
    if any(CLASS_SEPARATOR in c for c in names):
        raise ValueError(f'class names must not contain {CLASS_SEPARATOR!r}: {names}')
    if not np.all(np.isfinite(arr)):
        raise NonFiniteError('scores contain NaN/inf', 'non_finite')
    dim = MultiArrayDimension(label=CLASS_SEPARATOR.join(names), size=len(names),
                              stride=len(names))
    if MultiArrayLayout is None:
        msg = Float32MultiArray()  # rclpy messages are default-constructible
        msg.layout.dim = [dim]
        msg.layout.data_offset = 0
        import array
        data = array.array('f')
        data.frombytes(arr.tobytes())
        msg.data = data
        return msg
    layout = MultiArrayLayout(dim=[dim], data_offset=0)
    try:
        return Float32MultiArray(layout=layout, data=arr)
    except TypeError:
        msg = Float32MultiArray(layout=layout)
        msg.data = arr.tolist()
        return msg


def multiarray_msg_to_scores(msg: Any) -> tuple[np.ndarray, list[str]]:
    """Inverse of :func:`scores_to_multiarray_msg`.

    Returns:
        ``(scores (K,) float32, class_names)``.

    Raises:
        FieldError: no dimension (``missing_field``); SizeError: sizes disagree.
    """
    dims = list(msg.layout.dim)
    if not dims:
        raise FieldError('scores message has no layout dimension carrying class names',
                         'missing_field')
    names = dims[0].label.split(CLASS_SEPARATOR) if dims[0].label else []
    data = msg.data
    arr = np.asarray(data, dtype=np.float32).reshape(-1) if isinstance(data, np.ndarray) \
        else np.frombuffer(data, dtype=np.float32) if hasattr(data, 'typecode') \
        else np.asarray(data, dtype=np.float32)
    off = int(msg.layout.data_offset)
    k = int(dims[0].size)
    if len(names) != k or arr.shape[0] < off + k:
        raise SizeError(f'scores message: {len(names)} names, dim size {k}, '
                        f'{arr.shape[0]} values', 'size_mismatch')
    return arr[off:off + k].copy(), names


# --------------------------------------------------------------------------- stamps
def stamp_to_time_msg(t_ns: int, Time: Any) -> Any:
    """``builtin_interfaces/Time`` for an absolute time in ns.

    Raises:
        TimeError: a negative time (``bad_time``).
    """
    t_ns = int(t_ns)
    if t_ns < 0:
        raise TimeError(f'cannot stamp a negative time ({t_ns} ns)', 'bad_time')
    sec, nsec = divmod(t_ns, 1_000_000_000)
    return Time(sec=sec, nanosec=nsec)


def time_msg_to_ns(stamp: Any) -> int:
    """Inverse of :func:`stamp_to_time_msg`."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def stamp_to_header_msg(t_ns: int, frame_id: str, Header: Any, Time: Any) -> Any:
    """``std_msgs/Header`` (the ``~/slip_onset`` message): stamp = ``t_ns``."""
    return Header(stamp=stamp_to_time_msg(t_ns, Time), frame_id=str(frame_id))


def format_stamp(t_ns: int) -> str:
    """``'<sec>.<9-digit nanosec>'``: exact, and a float for a quick look."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return f'{sec}.{nsec:09d}'


def parse_stamp(text: str) -> int:
    """Inverse of :func:`format_stamp` (ns).

    Raises:
        FieldError: not ``<sec>.<9 digits>`` (``bad_datatype``).
    """
    sec, _, nsec = str(text).partition('.')
    if not sec.isdigit() or len(nsec) != 9 or not nsec.isdigit():
        raise FieldError(f'stamp {text!r} is not <sec>.<9-digit nanosec>',
                         'bad_datatype')
    return int(sec) * 1_000_000_000 + int(nsec)


# --------------------------------------------------------------------------- final class
@dataclass(frozen=True)
class FinalClass:
    """A stamped final class as read back from its ``DiagnosticArray``.

    Attributes:
        label: the class.
        scores: ``{class: score}`` (time-weighted decision vector).
        t_start_ns, t_end_ns: sensor time of the window's first bin start and last bin end.
        n_bins: bins the decision used; ``window_bins``: the model's T.
        complete: ``n_bins == window_bins`` (False: the window was cut short).
        frame_id: the header's frame id (the input frame).
        level: the status level (0 OK = complete, 1 WARN = partial).
    """

    label: str
    scores: dict[str, float]
    t_start_ns: int
    t_end_ns: int
    n_bins: int
    window_bins: int
    complete: bool
    frame_id: str
    level: int


def final_class_to_diagnostic_array(
        label: str, scores: Sequence[float], class_names: Sequence[str], *,
        t_start_ns: int, t_end_ns: int, n_bins: int, window_bins: int, frame_id: str,
        name: str, hardware_id: str, DiagnosticArray: Any, DiagnosticStatus: Any,
        KeyValue: Any, Header: Any, Time: Any) -> Any:
    """The stamped final class (module docstring): header stamp = ``t_end_ns``.

    Raises:
        SizeError: ``len(scores) != len(class_names)``; NonFiniteError: NaN/inf scores;
        TimeError: ``t_end_ns < t_start_ns`` or a negative time (``bad_time``);
        ValueError: ``n_bins`` outside ``1..window_bins``.
    """
    arr = np.asarray(scores, dtype=np.float64).reshape(-1)
    names = [str(c) for c in class_names]
    if arr.shape[0] != len(names):
        raise SizeError(f'{arr.shape[0]} scores for {len(names)} class names',
                        'size_mismatch')
    if not np.all(np.isfinite(arr)):
        raise NonFiniteError('scores contain NaN/inf', 'non_finite')
    if int(t_end_ns) < int(t_start_ns):
        raise TimeError(f'window ends ({t_end_ns}) before it starts ({t_start_ns})',
                        'bad_time')
    if not 1 <= int(n_bins) <= int(window_bins):
        raise ValueError(f'n_bins {n_bins} outside 1..{window_bins}')
    complete = int(n_bins) == int(window_bins)
    kv = [('label', str(label)), ('window_start', format_stamp(t_start_ns)),
          ('window_end', format_stamp(t_end_ns)), ('n_bins', str(int(n_bins))),
          ('window_bins', str(int(window_bins))), ('complete', 'true' if complete else 'false')]
    kv += [(f'score.{c}', f'{float(v):.7g}') for c, v in zip(names, arr)]
    st = DiagnosticStatus(
        level=DiagnosticStatus.OK if complete else DiagnosticStatus.WARN,
        name=str(name), message=str(label), hardware_id=str(hardware_id),
        values=[KeyValue(key=k, value=v) for k, v in kv])
    return DiagnosticArray(header=stamp_to_header_msg(t_end_ns, frame_id, Header, Time),
                           status=[st])


def diagnostic_array_to_final_class(msg: Any) -> FinalClass:
    """Inverse of :func:`final_class_to_diagnostic_array`.

    Raises:
        FieldError: no status or a missing key (``missing_field``), a malformed stamp.
    """
    if not list(msg.status):
        raise FieldError('final class message has no status', 'missing_field')
    st = msg.status[0]
    kv = {v.key: v.value for v in st.values}
    for key in ('label', 'window_start', 'window_end', 'n_bins', 'window_bins', 'complete'):
        if key not in kv:
            raise FieldError(f'final class status lacks {key!r}', 'missing_field')
    level = st.level
    level = int.from_bytes(level, 'little') if isinstance(level, bytes) else int(level)
    return FinalClass(
        label=kv['label'],
        scores={k[len('score.'):]: float(v) for k, v in kv.items() if k.startswith('score.')},
        t_start_ns=parse_stamp(kv['window_start']), t_end_ns=parse_stamp(kv['window_end']),
        n_bins=int(kv['n_bins']), window_bins=int(kv['window_bins']),
        complete=kv['complete'] == 'true', frame_id=str(msg.header.frame_id), level=level)
