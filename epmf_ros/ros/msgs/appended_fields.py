"""A PointCloud2 with fields appended to the input's layout: every input byte kept, in its order.

The output's points are the input's `point_step` bytes as they came (every field at its offset, padding
gaps, the byte order of `is_bigendian`, an organised cloud's width and height), followed by the new fields,
each aligned to its size, the point step rounded up to 4. Rows may be selected (a filtered cloud is then
unorganised, width = its point count). Rule for a name clash: an input field named like an appended one is
left out of the output's field list (its bytes stay, as a gap) and the appended field is the one named;
`clashes` says which, so the caller can warn. Vectorised: one copy of the input's bytes, no per-point loop.
"""

from __future__ import annotations

import array
from collections.abc import Mapping
from typing import Any

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.ros.msgs.pointcloud import (
    DATATYPE_OF,
    DATATYPES,
    CloudBuffer,
    Field,
    make_pointcloud2,
    structured,
)

STEP_ALIGN = 4  # the output's point step is a multiple of this (as PCL and RViz expect of float fields)


def clashes(msg: Any, names: Mapping[str, Any] | list[str]) -> list[str]:
    """The input's fields named like one of `names` (their bytes stay, unnamed, in the output)."""
    return [f.name for f in msg.fields if f.name in names]


def appended_layout(msg: Any, columns: Mapping[str, np.ndarray]) -> tuple[tuple[Field, ...], int]:
    """The output's fields (the input's, less clashing names, then one per column) and its point step."""
    kept = [Field(f.name, int(f.offset), int(f.datatype), int(f.count)) for f in msg.fields
            if f.name not in columns]
    offset = int(msg.point_step)
    added = []
    for name, values in columns.items():
        code = DATATYPE_OF.get(np.dtype(np.asarray(values).dtype.type))
        if code is None:
            raise InputError(f"column {name!r}: dtype {np.asarray(values).dtype} has no PointField datatype")
        size = DATATYPES[code].itemsize
        offset = -(-offset // size) * size
        added.append(Field(name, offset, code))
        offset += size
    return tuple(kept + added), -(-offset // STEP_ALIGN) * STEP_ALIGN


def with_fields(msg: Any, columns: Mapping[str, np.ndarray], rows: np.ndarray | None = None,
                typestore: Any = None) -> Any:
    """`msg`'s points (all, or those of the bool/index array `rows`) with `columns` (N values each, N the
    input's point count) appended, under `msg`'s header and is_dense."""
    table = structured(msg)  # checks the layout; row padding (row_step) is dropped
    step, n = int(msg.point_step), len(table)
    old = np.ascontiguousarray(table).view(np.uint8).reshape(n, step)
    fields, point_step = appended_layout(msg, columns)
    if rows is not None:
        old = old[rows]
        columns = {name: np.asarray(values)[rows] for name, values in columns.items()}
    count = len(old)
    data = array.array("B", [0]) * (count * point_step)  # zeroed: the gaps before the new fields are 0
    out = np.frombuffer(data, np.uint8) if count else np.zeros(0, np.uint8)
    out = out.reshape(count, point_step)
    out[:, :step] = old
    order = ">" if msg.is_bigendian else "<"
    added = fields[len(fields) - len(columns):]
    dtype = np.dtype({"names": [f.name for f in added],
                      "formats": [DATATYPES[f.datatype].newbyteorder(order) for f in added],
                      "offsets": [f.offset for f in added], "itemsize": point_step})
    view = out.reshape(-1).view(dtype)
    for name, values in columns.items():
        view[name] = values
    width, height = (int(msg.width), int(msg.height)) if rows is None else (count, 1)
    buffer = CloudBuffer(fields, point_step, data, width, height, big_endian=bool(msg.is_bigendian))
    return make_pointcloud2(buffer, msg.header, is_dense=bool(msg.is_dense), typestore=typestore)
