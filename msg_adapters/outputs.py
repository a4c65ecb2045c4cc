"""Output messages the nodes publish: class label, class scores, slip alarm.

Builders take the message classes as arguments (rclpy's or a rosbags typestore's).

Scores convention: ``std_msgs/Float32MultiArray`` with one dimension of size K whose
``label`` is the class names joined by ``','`` (names must not contain a comma), data =
the K scores in class order.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from .errors import FieldError, NonFiniteError, SizeError

__all__ = ['label_to_string_msg', 'scores_to_multiarray_msg', 'multiarray_msg_to_scores',
           'slip_to_bool_msg', 'CLASS_SEPARATOR']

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
