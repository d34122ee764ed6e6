"""Stereo keypoint clouds <-> (ids, pixels).

Layout (docs/nodes.md, "Topics"): one point per matched keypoint, fields ``id`` (int32 or uint32, landmark id)
and ``u_l, v_l, u_r, v_r`` (float32 or float64, rectified pixels of the left and right image).
"""

from __future__ import annotations

import struct

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header

from .errors import CloudFormatError
from .pointcloud import FLOATS, INTEGER_32, read_fields, write_cloud

PIXEL_FIELDS = ("u_l", "v_l", "u_r", "v_r")
KEYPOINT_FIELDS = {"id": INTEGER_32, **{name: FLOATS for name in PIXEL_FIELDS}}


def keypoints_from_cloud(msg: PointCloud2) -> tuple[np.ndarray, np.ndarray]:
    """``(ids (N,) int64, pixels (N, 4) float64 [u_l, v_l, u_r, v_r])`` of a keypoint cloud.

    Raises CloudFormatError when the layout is wrong; values (NaN, unknown ids) are not judged here.
    """
    records = read_fields(msg, KEYPOINT_FIELDS)
    ids = records["id"].astype(np.int64)
    pixels = np.empty((len(records), 4))
    for k, name in enumerate(PIXEL_FIELDS):
        pixels[:, k] = records[name]  # float32 or float64, either byte order -> float64
    return ids, pixels


class _Field:
    """The four members of a ``sensor_msgs/PointField`` that :func:`read_fields` reads."""

    __slots__ = ("name", "offset", "datatype", "count")

    def __init__(self, name: str, offset: int, datatype: int, count: int) -> None:
        self.name, self.offset, self.datatype, self.count = name, offset, datatype, count


class _Header:
    __slots__ = ("stamp", "frame_id")

    def __init__(self, stamp: Time, frame_id: str) -> None:
        self.stamp, self.frame_id = stamp, frame_id


class CloudView:
    """A serialised PointCloud2 read into the members :func:`keypoints_from_cloud` and the
    stereo node use (``header``, ``height``, ``width``, ``fields``, ``is_bigendian``,
    ``point_step``, ``row_step``, ``data``, ``is_dense``); built by :func:`cloud_view_from_cdr`."""

    __slots__ = (
        "header",
        "height",
        "width",
        "fields",
        "is_bigendian",
        "point_step",
        "row_step",
        "data",
        "is_dense",
    )


_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_FIELD_TAIL = struct.Struct("<IB3xI")  # offset, datatype, (padding to 4), count


def cloud_view_from_cdr(buffer: bytes) -> CloudView | None:
    """The PointCloud2 in ``buffer`` (little-endian plain CDR, as rmw serialises it: 4-byte
    encapsulation header, members aligned to their size from there), or None where ``buffer``
    is anything else or does not parse to its end (the caller then deserialises it with
    rclpy, which reports what is wrong). The same values as ``deserialize_message``."""
    b = memoryview(buffer)
    if len(b) < 4 or b[0] != 0 or b[1] != 1:
        return None
    body = b[4:]
    size = len(body)

    def string(pos: int) -> tuple[str, int]:
        pos = (pos + 3) & ~3
        (n,) = _U32.unpack_from(body, pos)
        end = pos + 4 + n
        if n == 0 or end > size or body[end - 1] != 0:
            raise ValueError("not a NUL-terminated string")
        text = bytes(body[pos + 4 : end - 1])
        if b"\x00" in text:
            raise ValueError("embedded NUL")
        return text.decode("utf-8"), end

    try:
        sec, nanosec = _STAMP.unpack_from(body, 0)
        frame_id, pos = string(8)
        pos = (pos + 3) & ~3
        height, width, n_fields = struct.unpack_from("<III", body, pos)
        pos += 12
        if n_fields > size:
            return None
        fields = []
        for _ in range(n_fields):
            name, pos = string(pos)
            pos = (pos + 3) & ~3
            offset, datatype, count = _FIELD_TAIL.unpack_from(body, pos)
            pos += _FIELD_TAIL.size
            fields.append(_Field(name, offset, datatype, count))
        bigendian = body[pos]
        pos = ((pos + 1) + 3) & ~3
        point_step, row_step, n_data = struct.unpack_from("<III", body, pos)
        pos += 12
        end = pos + n_data
        if end + 1 > size or bigendian > 1 or body[end] > 1:
            return None
    except (struct.error, ValueError, IndexError, UnicodeDecodeError):
        return None
    view = CloudView()
    view.header = _Header(Time(sec=sec, nanosec=nanosec), frame_id)
    view.height, view.width, view.fields = height, width, fields
    view.is_bigendian, view.point_step, view.row_step = bool(bigendian), point_step, row_step
    view.data, view.is_dense = body[pos:end], bool(body[end])
    return view


def cloud_from_keypoints(
    ids,
    pixels,
    stamp: Time | None = None,
    frame_id: str = "",
    float_type=np.float32,
    id_type=np.int32,
    points=None,
) -> PointCloud2:
    """Keypoint cloud for ``ids`` (N,) and ``pixels`` (N, 4); inverse of keypoints_from_cloud.

    ``points`` (N, 3), optional: x, y, z float32 fields (e.g. the triangulated points in the
    left camera frame, NaN where invalid) so that RViz / Foxglove can draw the cloud; the nodes
    read only id and the pixels."""
    ids = np.asarray(ids).reshape(-1)
    pixels = np.asarray(pixels, dtype=float).reshape(-1, 4)
    if len(ids) != len(pixels):
        raise CloudFormatError(f"{len(ids)} ids but {len(pixels)} pixel rows")
    if np.dtype(id_type) not in (np.dtype(np.int32), np.dtype(np.uint32)):
        raise CloudFormatError("keypoint ids must be int32 or uint32")
    if np.dtype(float_type) not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise CloudFormatError("keypoint pixels must be float32 or float64")
    columns = {"id": ids.astype(id_type)}
    for k, name in enumerate(PIXEL_FIELDS):
        columns[name] = pixels[:, k].astype(float_type)
    if points is not None:
        xyz = np.asarray(points, dtype=float).reshape(-1, 3)
        if len(xyz) != len(ids):
            raise CloudFormatError(f"{len(ids)} ids but {len(xyz)} points")
        for k, name in enumerate(("x", "y", "z")):
            columns[name] = xyz[:, k].astype(np.float32)
    header = Header(frame_id=frame_id)
    if stamp is not None:
        header.stamp = stamp
    return write_cloud(columns, header)
