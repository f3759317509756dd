"""Store tables as plain columns, so that many runs' rows become one table in one go.

A run's tables (:meth:`pipeline.study.StudyResult.to_columns`) are first dicts of
columns: numpy arrays, :class:`Categorical` (integer codes into a few labels) and
:class:`Nullable` (floats whose NaN is stored as null). :func:`build_table` makes a
pyarrow table of a pinned schema from one such dict; :func:`concat_columns` joins the
dicts of many runs first, which is what a batch does for each row group (one arrow
conversion per column and chunk of points instead of one per point: the conversions'
fixed cost was a fifth of a batch point's time).
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from pipeline.core.columns import Categorical, Nullable


def _to_arrow(column, field: pa.Field) -> pa.Array:
    if isinstance(column, Categorical):
        array = pa.DictionaryArray.from_arrays(column.codes.astype(np.int32, copy=False),
                                               pa.array(list(column.levels), pa.string()))
        return array if pa.types.is_dictionary(field.type) else array.dictionary_decode().cast(field.type)
    if isinstance(column, Nullable):
        return pa.array(column.values, type=field.type, mask=~np.isfinite(column.values))
    return pa.array(np.asarray(column), type=field.type)


def build_table(columns: dict, schema: pa.Schema) -> pa.Table:
    """The table of ``schema`` from a dict of columns (every field of the schema)."""
    return pa.Table.from_arrays([_to_arrow(columns[f.name], f) for f in schema], schema=schema)
