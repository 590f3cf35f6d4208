"""sensor_msgs/PointCloud2 <-> numpy, for any field layout.

Duck-typed: a message is anything with the PointCloud2 attributes (rclpy's generated classes, rosbags'
dataclasses), and `data` anything with the buffer protocol (array.array, bytes, a numpy uint8 array).
Decoding views the data through one structured dtype (`np.frombuffer`, no copy); only the N x 4 float32
points the pipeline needs are a new array, and none at all when the layout already is x, y, z, intensity
float32 back to back.
"""

from __future__ import annotations

import array
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.base.system import NS_PER_S

# sensor_msgs/PointField datatypes.
INT8, UINT8, INT16, UINT16, INT32, UINT32, FLOAT32, FLOAT64 = range(1, 9)
DATATYPES: dict[int, np.dtype] = {
    INT8: np.dtype(np.int8), UINT8: np.dtype(np.uint8), INT16: np.dtype(np.int16), UINT16: np.dtype(np.uint16),
    INT32: np.dtype(np.int32), UINT32: np.dtype(np.uint32), FLOAT32: np.dtype(np.float32),
    FLOAT64: np.dtype(np.float64),
}
DATATYPE_OF: dict[np.dtype, int] = {dtype: code for code, dtype in DATATYPES.items()}
INTENSITY_NAMES = ("intensity", "i", "reflectivity", "reflectance")  # drivers disagree on the name


@dataclass(frozen=True)
class Field:
    """One sensor_msgs/PointField."""

    name: str
    offset: int
    datatype: int
    count: int = 1


@dataclass(frozen=True)
class Cloud:
    """A decoded cloud: N x 4 float32 (x, y, z, intensity), row-major over an organised cloud's rows, and
    the requested extra fields by name. Intensity is 0 where the cloud has none."""

    points: np.ndarray
    extras: dict[str, np.ndarray]
    width: int
    height: int
    is_dense: bool


@dataclass(frozen=True)
class CloudBuffer:
    """What a PointCloud2 needs besides its header: the fields, the point step and the packed bytes."""

    fields: tuple[Field, ...]
    point_step: int
    data: array.array  # uint8 ('B'): what rclpy's messages hold, and a buffer numpy and rosbags read in place
    width: int
    height: int = 1
    big_endian: bool = False  # the byte order of `data` (build_cloud writes little-endian)

    @property
    def row_step(self) -> int:
        return self.point_step * self.width


def stamp_ns(header: Any) -> int:
    """A std_msgs/Header's stamp in nanoseconds."""
    return int(header.stamp.sec) * NS_PER_S + int(header.stamp.nanosec)


def point_dtype(fields: Sequence[Any], point_step: int, big_endian: bool) -> np.dtype:
    """The structured dtype of one point, with the fields at their offsets and the padding kept."""
    order = ">" if big_endian else "<"
    names, formats, offsets = [], [], []
    for f in fields:
        if not f.name:
            raise InputError(f"PointCloud2 field at offset {f.offset} has an empty name")
        if f.datatype not in DATATYPES:
            raise InputError(f"PointCloud2 field {f.name!r}: unknown datatype {f.datatype}")
        base = DATATYPES[f.datatype].newbyteorder(order)
        count = max(int(f.count), 1)
        # Checked before numpy sees it: a count of 2**32 - 1 is no layout, and numpy's complaint names no field.
        if f.offset < 0 or f.offset + base.itemsize * count > point_step:
            size = f"count {count} x {base.itemsize} bytes" if count > 1 else f"{base.itemsize} bytes"
            raise InputError(f"PointCloud2 field {f.name!r} ({size} at offset {f.offset}) overruns point_step "
                             f"{point_step}")
        dtype = base if count == 1 else np.dtype((base, (count,)))
        if f.name in names:
            raise InputError(f"PointCloud2 field {f.name!r} appears twice")
        names.append(f.name)
        formats.append(dtype)
        offsets.append(int(f.offset))
    _check_overlaps(names, formats, offsets)
    try:
        return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step})
    except (ValueError, TypeError) as error:
        raise InputError(f"PointCloud2 fields do not make a valid layout: {error}") from None


def _check_overlaps(names: list[str], formats: list[np.dtype], offsets: list[int]) -> None:
    """Two fields sharing bytes would both decode, each from the other's bytes: a broken layout, not data."""
    ends = [offset + dtype.itemsize for offset, dtype in zip(offsets, formats, strict=True)]
    spans = sorted(zip(offsets, ends, names, strict=True))
    # sorted by start, any overlap shows between neighbours
    for (start, end, name), (next_start, next_end, next_name) in zip(spans, spans[1:], strict=False):
        if next_start < end:
            raise InputError(f"PointCloud2 field {next_name!r} (bytes {next_start}-{next_end - 1}) overlaps field "
                             f"{name!r} (bytes {start}-{end - 1})")


def structured(msg: Any) -> np.ndarray:
    """The cloud's points as a structured array (a view of `msg.data` where the rows have no padding)."""
    width, height, point_step = int(msg.width), int(msg.height), int(msg.point_step)
    row_step = int(msg.row_step) or width * point_step
    n = width * height
    if point_step <= 0:
        raise InputError(f"PointCloud2 point_step is {point_step}")
    if row_step < width * point_step:
        raise InputError(f"PointCloud2 row_step {row_step} is less than width {width} x point_step {point_step}")
    dtype = point_dtype(msg.fields, point_step, bool(msg.is_bigendian))
    raw = np.frombuffer(msg.data, dtype=np.uint8)
    if len(raw) != row_step * height:
        raise InputError(
            f"PointCloud2 data is {len(raw)} bytes, expected {row_step * height} "
            f"(width {width} x height {height} x point_step {point_step}, row_step {row_step})"
        )
    if n == 0:
        return np.zeros(0, dtype)
    if row_step != width * point_step:
        raw = np.ascontiguousarray(raw.reshape(height, row_step)[:, : width * point_step])  # row padding
    return raw.reshape(-1).view(dtype)


def from_pointcloud2(msg: Any, extras: Sequence[str] = ()) -> Cloud:
    """Decode a PointCloud2 to N x 4 float32 points plus the named extra fields (e.g. `label`, `ring`)."""
    names = [f.name for f in msg.fields]
    for axis in ("x", "y", "z"):
        if axis not in names:
            raise InputError(f"PointCloud2 has no {axis!r} field (fields: {', '.join(names) or 'none'})")
    missing = [name for name in extras if name not in names]
    if missing:
        raise InputError(f"PointCloud2 has no {missing[0]!r} field (fields: {', '.join(names)})")
    table = structured(msg)
    intensity = next((name for name in INTENSITY_NAMES if name in names), None)
    columns = ["x", "y", "z"] + ([intensity] if intensity else [])
    points = _packed_float32(table, columns)
    if points is None:
        points = np.zeros((len(table), 4), np.float32)
        for k, name in enumerate(columns):
            if table.dtype[name].shape:
                raise InputError(f"PointCloud2 field {name!r} has count {table.dtype[name].shape[0]}, expected 1")
            points[:, k] = table[name]
    return Cloud(
        points=points,
        extras={name: np.asarray(table[name]) for name in extras},
        width=int(msg.width),
        height=int(msg.height),
        is_dense=bool(msg.is_dense),
    )


def _packed_float32(table: np.ndarray, columns: list[str]) -> np.ndarray | None:
    """A zero-copy N x 4 view when x, y, z, intensity are native float32 at offsets 0, 4, 8, 12 of 16."""
    dtype = table.dtype
    if len(columns) != 4 or dtype.itemsize != 16:
        return None
    native = np.dtype(np.float32)
    for k, name in enumerate(columns):
        field_dtype, offset = dtype.fields[name][:2]
        if field_dtype != native or offset != 4 * k:
            return None
    return table.view(np.float32).reshape(-1, 4)


def build_cloud(columns: Mapping[str, np.ndarray], width: int | None = None, height: int = 1) -> CloudBuffer:
    """Pack named columns (N, or N x count) into PointCloud2 fields and little-endian bytes.

    Each field sits at an offset aligned to its element size, in the given order, and the point step is
    padded to the largest alignment, as PCL and RViz like it. Column dtypes pick the PointField datatype.
    """
    if not columns:
        raise InputError("a PointCloud2 needs at least one field")
    arrays = {name: np.asarray(values) for name, values in columns.items()}
    n = len(next(iter(arrays.values())))
    fields, formats, offset, align = [], [], 0, 1
    for name, values in arrays.items():
        if len(values) != n:
            raise InputError(f"column {name!r} has {len(values)} rows, expected {n}")
        code = DATATYPE_OF.get(np.dtype(values.dtype.type))
        if code is None:
            raise InputError(f"column {name!r}: dtype {values.dtype} has no PointField datatype")
        count = int(np.prod(values.shape[1:])) if values.ndim > 1 else 1
        size = DATATYPES[code].itemsize
        offset = -(-offset // size) * size
        fields.append(Field(name, offset, code, count))
        formats.append((name, DATATYPES[code].newbyteorder("<"), (count,) if count > 1 else ()))
        offset += size * count
        align = max(align, size)
    point_step = -(-offset // align) * align
    dtype = np.dtype({
        "names": [f[0] for f in formats],
        "formats": [np.dtype((f[1], f[2])) if f[2] else f[1] for f in formats],
        "offsets": [f.offset for f in fields],
        "itemsize": point_step,
    })
    width = n if width is None else width
    if width * height != n:
        raise InputError(f"width {width} x height {height} is not the {n} points given")
    data = array.array("B", [0]) * (n * point_step)  # zeroed; repetition is ~10x faster than from bytes
    table = np.frombuffer(data, dtype) if n else np.zeros(0, dtype)  # written in place: no copy afterwards
    for name, values in arrays.items():
        table[name] = values.reshape(table[name].shape)
    return CloudBuffer(tuple(fields), point_step, data, width, height)


def pack_rgb(colors: np.ndarray) -> np.ndarray:
    """N x 3 uint8 RGB to PCL's float32-packed rgb (0x00RRGGBB read as a float)."""
    colors = np.asarray(colors, dtype=np.uint32)
    packed = (colors[:, 0] << 16) | (colors[:, 1] << 8) | colors[:, 2]
    return packed.astype(np.uint32).view(np.float32)


def unpack_rgb(rgb: np.ndarray) -> np.ndarray:
    packed = np.asarray(rgb, dtype=np.float32).view(np.uint32)
    return np.stack([(packed >> 16) & 255, (packed >> 8) & 255, packed & 255], axis=1).astype(np.uint8)


def make_pointcloud2(buffer: CloudBuffer, header: Any, is_dense: bool = True, typestore: Any = None) -> Any:
    """A PointCloud2 message: rclpy's class when `typestore` is None, else the rosbags typestore's."""
    if typestore is None:
        from sensor_msgs.msg import PointCloud2, PointField

        data: Any = buffer.data
    else:
        PointCloud2 = typestore.types["sensor_msgs/msg/PointCloud2"]
        PointField = typestore.types["sensor_msgs/msg/PointField"]
        data = np.frombuffer(buffer.data, np.uint8)
    return PointCloud2(
        header=header,
        height=buffer.height,
        width=buffer.width,
        fields=[PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count) for f in buffer.fields],
        is_bigendian=buffer.big_endian,
        point_step=buffer.point_step,
        row_step=buffer.row_step,
        data=data,
        is_dense=is_dense,
    )


def make_header(stamp: int, frame_id: str, typestore: Any = None) -> Any:
    """A std_msgs/Header (rclpy's, or the rosbags typestore's) with a stamp in nanoseconds."""
    if typestore is None:
        from builtin_interfaces.msg import Time
        from std_msgs.msg import Header
    else:
        Time = typestore.types["builtin_interfaces/msg/Time"]
        Header = typestore.types["std_msgs/msg/Header"]
    return Header(stamp=Time(sec=stamp // NS_PER_S, nanosec=stamp % NS_PER_S), frame_id=frame_id)
