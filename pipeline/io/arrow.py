"""Arrow arrays from numpy arrays and plain Python values, without importing pandas.

pyarrow imports pandas (when it is installed) the first time ``pa.array``, ``pa.table``
or ``pa.scalar`` is handed anything but an arrow array, to check whether it is a pandas
object: 0.25 to 0.3 s, a seventh of a default run's wall time, for a run that never
uses pandas. The store's tables are therefore built from arrow arrays made here from
their buffers (:meth:`pyarrow.Array.from_buffers`): numbers and booleans from numpy
arrays, and text, integers, floats, booleans, UTC timestamps and lists of these from
Python values, ``None`` as null. The arrays equal what ``pa.array`` makes of the same input,
value for value and bit for bit (``tests/io/test_arrow.py``); any other type or value
goes to ``pa.array`` itself.
"""

from __future__ import annotations

from datetime import datetime, timedelta, timezone
from typing import Any, Sequence

import numpy as np
import pyarrow as pa

_EPOCH = datetime(1970, 1, 1, tzinfo=timezone.utc)
_MICROSECOND = timedelta(microseconds=1)


def _validity(present: np.ndarray) -> pa.Buffer | None:
    """The validity bitmap of ``present`` (bool, shape (n,)); None when all are present."""
    if present.all():
        return None
    return pa.py_buffer(np.packbits(present, bitorder="little"))


def _bits(values: np.ndarray) -> pa.Buffer:
    return pa.py_buffer(np.packbits(values.astype(bool, copy=False), bitorder="little"))


def from_numpy(values: np.ndarray, kind: pa.DataType) -> pa.Array:
    """A one-dimensional numpy array of numbers or booleans as an arrow array of
    ``kind`` (NaN stays NaN, as ``pa.array`` keeps it); any other dtype through
    ``pa.array``.

    Parameters
    ----------
    values : ndarray, shape (n,)
    kind : pyarrow.DataType
        The column's type; the values are cast to it as ``pa.array(values, type=kind)``
        casts them (safely).
    """
    values = np.asarray(values)
    if values.ndim != 1 or values.dtype.kind not in "biuf":
        return pa.array(values, type=kind)
    if values.dtype.kind == "b":
        array = pa.Array.from_buffers(pa.bool_(), values.size, [None, _bits(values)])
    else:
        values = np.ascontiguousarray(values)
        array = pa.Array.from_buffers(pa.from_numpy_dtype(values.dtype), values.size, [None, pa.py_buffer(values)])
    return array if array.type == kind else array.cast(kind)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _scalars(values: Sequence[Any], kind: pa.DataType) -> pa.Array | None:
    """Python values (None: null) of a scalar ``kind`` as an array, None when some value
    is not one this module converts (the caller then hands them to ``pa.array``)."""
    present = np.array([v is not None for v in values], dtype=bool)
    given = [v for v in values if v is not None]
    n = len(values)
    if pa.types.is_string(kind):
        if not all(isinstance(v, str) for v in given):
            return None
        encoded = [v.encode("utf-8") if v is not None else b"" for v in values]
        offsets = np.zeros(n + 1, dtype=np.int32)
        np.cumsum([len(b) for b in encoded], out=offsets[1:])
        return pa.Array.from_buffers(kind, n, [_validity(present), pa.py_buffer(offsets),
                                               pa.py_buffer(b"".join(encoded))])
    if pa.types.is_boolean(kind):
        if not all(isinstance(v, (bool, np.bool_)) for v in given):
            return None
        data = np.array([bool(v) if v is not None else False for v in values], dtype=bool)
        return pa.Array.from_buffers(kind, n, [_validity(present), _bits(data)])
    if pa.types.is_integer(kind):
        if not all(isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)) for v in given):
            return None
        dtype = np.dtype(f"{'u' if pa.types.is_unsigned_integer(kind) else ''}int{kind.bit_width}")
        data = np.array([int(v) if v is not None else 0 for v in values], dtype=dtype)
        return pa.Array.from_buffers(kind, n, [_validity(present), pa.py_buffer(data)])
    if pa.types.is_float64(kind) or pa.types.is_float32(kind):
        if not all(_is_number(v) for v in given):
            return None
        dtype = np.float64 if pa.types.is_float64(kind) else np.float32
        data = np.array([float(v) if v is not None else 0.0 for v in values], dtype=dtype)
        return pa.Array.from_buffers(kind, n, [_validity(present), pa.py_buffer(data)])
    if pa.types.is_timestamp(kind) and kind.unit == "us" and kind.tz in ("UTC", "+00:00"):
        if not all(isinstance(v, datetime) and v.tzinfo is not None for v in given):
            return None
        data = np.array([(v - _EPOCH) // _MICROSECOND if v is not None else 0 for v in values], dtype=np.int64)
        return pa.Array.from_buffers(kind, n, [_validity(present), pa.py_buffer(data)])
    return None


def from_values(values: Sequence[Any], kind: pa.DataType) -> pa.Array:
    """Python values (None: null) as an arrow array of ``kind``: text, integers, float64
    and float32, booleans, UTC timestamps in microseconds, and lists of the scalar ones;
    anything else through ``pa.array``.

    Parameters
    ----------
    values : sequence
        One value per row.
    kind : pyarrow.DataType
        The column's type.
    """
    values = list(values)
    if pa.types.is_list(kind):
        if all(v is None or isinstance(v, (list, tuple)) for v in values):
            items = [item for v in values if v is not None for item in v]
            inner = _scalars(items, kind.value_type)
            if inner is not None:
                offsets = np.zeros(len(values) + 1, dtype=np.int32)
                np.cumsum([len(v) if v is not None else 0 for v in values], out=offsets[1:])
                present = np.array([v is not None for v in values], dtype=bool)
                return pa.Array.from_buffers(kind, len(values), [_validity(present), pa.py_buffer(offsets)],
                                             children=[inner])
        return pa.array(values, type=kind)
    array = _scalars(values, kind)
    return array if array is not None else pa.array(values, type=kind)


__all__ = ["from_numpy", "from_values"]
