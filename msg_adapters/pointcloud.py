"""PointCloud2 <-> numpy structured arrays, with strict layout validation.

``sensor_msgs_py.point_cloud2`` is not shipped with the pip ROS wheels, so the (small) layout
logic is written here: a PointCloud2 is ``height * width`` records of ``point_step`` bytes, each
field at ``offset`` with a ``PointField`` datatype; rows are ``row_step`` bytes apart.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence

import numpy as np
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

from .errors import CloudFormatError

# PointField datatype -> numpy scalar type (REP / sensor_msgs/PointField.msg constants).
POINTFIELD_DTYPES: dict[int, type] = {
    PointField.INT8: np.int8,
    PointField.UINT8: np.uint8,
    PointField.INT16: np.int16,
    PointField.UINT16: np.uint16,
    PointField.INT32: np.int32,
    PointField.UINT32: np.uint32,
    PointField.FLOAT32: np.float32,
    PointField.FLOAT64: np.float64,
}
_DATATYPE_FOR_NUMPY = {np.dtype(v): k for k, v in POINTFIELD_DTYPES.items()}
DATATYPE_NAMES = {
    PointField.INT8: "int8",
    PointField.UINT8: "uint8",
    PointField.INT16: "int16",
    PointField.UINT16: "uint16",
    PointField.INT32: "int32",
    PointField.UINT32: "uint32",
    PointField.FLOAT32: "float32",
    PointField.FLOAT64: "float64",
}
#: (datatype, byte order) -> numpy dtype, built once (``newbyteorder`` costs ~1 us per call)
_ORDERED_DTYPES = {
    (k, order): np.dtype(v).newbyteorder(order)
    for k, v in POINTFIELD_DTYPES.items()
    for order in "<>"
}
INTEGER_32 = (PointField.INT32, PointField.UINT32)
FLOATS = (PointField.FLOAT32, PointField.FLOAT64)


def _type_name(datatype: int) -> str:
    return DATATYPE_NAMES.get(datatype, f"unknown datatype {datatype}")


def read_fields(msg: PointCloud2, required: Mapping[str, Sequence[int]]) -> np.ndarray:
    """Structured array (one record per point) holding the ``required`` fields of ``msg``.

    ``required`` maps field name -> allowed PointField datatypes. Raises CloudFormatError on a
    missing field, a field of another type or count, a field outside ``point_step``, or data whose
    length does not match ``row_step * height``. An empty cloud gives an empty array.
    """
    by_name = {f.name: f for f in msg.fields}
    formats, offsets, names = [], [], []
    order = ">" if msg.is_bigendian else "<"
    for name, allowed in required.items():
        field = by_name.get(name)
        if field is None:
            raise CloudFormatError(
                f"cloud lacks field '{name}' (has {sorted(by_name) or 'no fields'})"
            )
        if field.datatype not in allowed:
            raise CloudFormatError(
                f"field '{name}' is {_type_name(field.datatype)}, expected one of "
                f"{[_type_name(a) for a in allowed]}"
            )
        if field.count != 1:
            raise CloudFormatError(f"field '{name}' has count {field.count}, expected 1")
        dtype = _ORDERED_DTYPES[field.datatype, order]
        if field.offset + dtype.itemsize > msg.point_step:
            raise CloudFormatError(
                f"field '{name}' (offset {field.offset}, {dtype.itemsize} bytes) does not fit in "
                f"point_step {msg.point_step}"
            )
        names.append(name)
        formats.append(dtype)
        offsets.append(field.offset)
    n_points = int(msg.height) * int(msg.width)
    if msg.row_step < msg.width * msg.point_step:
        raise CloudFormatError(
            f"row_step {msg.row_step} < width {msg.width} * point_step {msg.point_step}"
        )
    expected = int(msg.row_step) * int(msg.height)
    raw = _bytes_view(msg.data)
    if raw.size != expected:
        raise CloudFormatError(
            f"data has {raw.size} bytes, expected row_step {msg.row_step} * height {msg.height}"
            f" = {expected} (truncated or padded cloud)"
        )
    record = _record_dtype(
        tuple(names), tuple(formats), tuple(offsets), max(int(msg.point_step), 1)
    )
    if n_points == 0:
        return np.zeros(0, dtype=record)
    rows = raw.reshape(int(msg.height), int(msg.row_step))[:, : msg.width * msg.point_step]
    return np.ascontiguousarray(rows).view(record).reshape(-1)


def _bytes_view(data) -> np.ndarray:
    """uint8 view of a message's ``data`` (``array.array('B')`` in rclpy, or bytes / a list
    where a message was built by hand): no copy where the buffer protocol allows it."""
    try:
        return np.frombuffer(data, dtype=np.uint8)
    except (TypeError, ValueError):
        return np.frombuffer(bytes(data), dtype=np.uint8)


@functools.lru_cache(maxsize=256)
def _record_dtype(names: tuple, formats: tuple, offsets: tuple, itemsize: int) -> np.dtype:
    """Structured record dtype of a cloud layout, built once per layout (~10 us each)."""
    return np.dtype(
        {
            "names": list(names),
            "formats": list(formats),
            "offsets": list(offsets),
            "itemsize": itemsize,
        }
    )


def write_cloud(arrays: Mapping[str, np.ndarray], header: Header | None = None) -> PointCloud2:
    """Dense, unorganised (height 1) little-endian PointCloud2 with one field per array.

    Each array must be 1-D, of equal length, and of a PointField-representable dtype.
    """
    names = list(arrays)
    columns = [np.asarray(arrays[n]).reshape(-1) for n in names]
    if len({len(c) for c in columns}) > 1:
        raise CloudFormatError("all cloud fields must have the same number of points")
    fields, formats, offset = [], [], 0
    for name, col in zip(names, columns):
        dtype = np.dtype(col.dtype).newbyteorder("<")
        datatype = _DATATYPE_FOR_NUMPY.get(np.dtype(col.dtype))
        if datatype is None:
            raise CloudFormatError(f"field '{name}': dtype {col.dtype} has no PointField type")
        fields.append(PointField(name=name, offset=offset, datatype=datatype, count=1))
        formats.append(dtype)
        offset += dtype.itemsize
    n = len(columns[0]) if columns else 0
    record = np.dtype({"names": names, "formats": formats})
    packed = np.zeros(n, dtype=record)
    for name, col in zip(names, columns):
        packed[name] = col
    msg = PointCloud2()
    msg.header = header if header is not None else Header()
    msg.height, msg.width = 1, n
    msg.fields = fields
    msg.is_bigendian = False
    msg.point_step = record.itemsize
    msg.row_step = record.itemsize * n
    msg.data = packed.tobytes()
    msg.is_dense = bool(all(np.all(np.isfinite(c)) for c in columns if c.dtype.kind == "f"))
    return msg
