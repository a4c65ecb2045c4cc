"""One error family for every bad message, with a stable ``.reason`` code.

The nodes count errors by ``reason`` in /diagnostics, so the codes are part of the
interface (``docs/interfaces.md``); the message says what was wrong and what to do.

Codes: ``missing_field``, ``bad_datatype``, ``size_mismatch``, ``taxel_out_of_range``,
``bad_polarity``, ``bad_time`` (negative or unrepresentable time), ``non_monotonic``
(event times going backwards within a packet), ``non_finite`` (NaN/inf), ``bad_shape``,
``unknown_type``, ``unknown_frame`` (a multi-finger packet whose frame id names no finger
nor ``tactile``), ``stamp_skew`` (offline: a header stamp far from the bag's recording time).
"""
from __future__ import annotations

__all__ = ['AdapterError', 'FieldError', 'SizeError', 'RangeError', 'TimeError',
           'NonFiniteError', 'UnknownTypeError', 'REASONS']

REASONS = ('missing_field', 'bad_datatype', 'size_mismatch', 'taxel_out_of_range',
           'bad_polarity', 'bad_time', 'non_monotonic', 'non_finite', 'bad_shape',
           'unknown_type', 'unknown_frame', 'stamp_skew')


class AdapterError(ValueError):
    """A message cannot be converted.

    Attributes:
        reason: short stable code (one of :data:`REASONS`) for counting.
    """

    reason: str = 'adapter_error'

    def __init__(self, message: str, reason: str | None = None):
        super().__init__(message)
        if reason is not None:
            self.reason = reason


class FieldError(AdapterError):
    """A required field is missing (``missing_field``) or has the wrong datatype/count
    (``bad_datatype``)."""

    reason = 'missing_field'


class SizeError(AdapterError):
    """``point_step`` / ``row_step`` / ``data`` length / dimension sizes disagree."""

    reason = 'size_mismatch'


class RangeError(AdapterError):
    """A value outside its domain: ``taxel_out_of_range``, ``bad_polarity``."""

    reason = 'taxel_out_of_range'


class TimeError(AdapterError):
    """Negative, unrepresentable (``bad_time``) or decreasing (``non_monotonic``) times."""

    reason = 'bad_time'


class NonFiniteError(AdapterError):
    """NaN or inf in times or frame values."""

    reason = 'non_finite'


class UnknownTypeError(AdapterError):
    """A message type the adapters do not handle."""

    reason = 'unknown_type'
