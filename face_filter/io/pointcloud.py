"""sensor_msgs/PointCloud2 <-> numpy for the landmark messages (docs/DESIGN.md › Message layouts).

Encoding writes the contract layout: height 1, width N, little-endian FLOAT32 fields ``x``, ``y``,
``z`` at offsets 0, 4, 8, then any extra FLOAT32 fields in order. The 2D landmarks of
``landmarks/measured_2d`` have the same layout with FLOAT32 ``u``, ``v`` (pixels) at
offsets 0, 4 (:func:`pixels_to_cloud`, :func:`cloud_to_pixels`); NaN in u, v = not seen. Decoding
is duck-typed (rclpy messages and the objects ``rosbags`` or ``mcap_ros2`` decode alike) and
general: it reads every field at its declared offset and honours ``is_bigendian``, padding inside a
point (``point_step``) and at row ends (``row_step``) and ``height`` > 1. Every defect of a message
raises :class:`MalformedCloudError`, and nothing else.
"""

from __future__ import annotations

import array
import functools
import operator
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import PointCloud2, PointField

FLOAT32 = PointField.FLOAT32
_FLOAT32_SIZE_BYTES = 4
_LITTLE_ENDIAN_FLOAT32 = np.dtype("<f4")
_XYZ = ("x", "y", "z")
PIXEL_FIELDS = ("u", "v")
_NS_PER_S = 1_000_000_000


class MalformedCloudError(ValueError):
    """A PointCloud2 that does not hold the requested float32 points; its text says why."""


def landmarks_to_cloud(
    points_m: np.ndarray,
    stamp: Time | int,
    frame_id: str,
    extra_fields: Mapping[str, np.ndarray] | None = None,
) -> PointCloud2:
    """Encode N landmarks (N, 3) in metres, plus optional per-point FLOAT32 fields, as PointCloud2.

    ``stamp`` is a ``builtin_interfaces/Time`` or integer nanoseconds. NaN rows (occluded
    landmarks) are allowed and make ``is_dense`` false; ±Inf in x, y, z raises ``ValueError``,
    since every reader rejects it. The data buffer is built by one numpy copy, no per-point loop.
    """
    return _encode(points_m, _XYZ, stamp, frame_id, dict(extra_fields or {}))


def pixels_to_cloud(pixels_px: np.ndarray, stamp: Time | int, frame_id: str) -> PointCloud2:
    """Encode N image landmarks (N, 2) in pixels as PointCloud2 with FLOAT32 ``u``, ``v`` at
    offsets 0, 4 (point_step 8), height 1; NaN rows (not seen) allowed, ±Inf raises ``ValueError``.
    """
    return _encode(pixels_px, PIXEL_FIELDS, stamp, frame_id, {})


def cloud_to_pixels(msg: Any, expected_count: int | None = None) -> np.ndarray:
    """Decode ``u``, ``v`` (pixels) of every point, (height·width, 2) float64, by their field
    offsets, with :func:`cloud_to_points`' rules (every defect raises
    :class:`MalformedCloudError`)."""
    return cloud_to_points(msg, PIXEL_FIELDS, expected_count)


def _encode(
    values: np.ndarray,
    base: tuple[str, ...],
    stamp: Time | int,
    frame_id: str,
    extra: dict[str, np.ndarray],
) -> PointCloud2:
    """The contract layout for the ``base`` fields (x, y, z or u, v) followed by ``extra``."""
    names, buffer = _pack_float32(values, base, extra)
    leading = buffer[:, : len(base)]
    is_dense = bool(np.isfinite(leading).all())
    if not is_dense and np.isinf(leading).any():
        raise ValueError(
            f"{'/'.join(base)} contain ±Inf or overflow float32; NaN marks an unknown landmark"
        )
    count, point_step = buffer.shape[0], buffer.itemsize * buffer.shape[1]
    msg = PointCloud2()
    msg.header.stamp = stamp if isinstance(stamp, Time) else _time_from_ns(stamp)
    msg.header.frame_id = frame_id
    msg.height = 1
    msg.width = count
    msg.fields = list(_float32_fields(names))
    msg.is_bigendian = False
    msg.point_step = point_step
    msg.row_step = point_step * count
    msg.data = buffer.tobytes()
    msg.is_dense = is_dense
    return msg


def pack_float32_points(
    points_m: np.ndarray, extra: dict[str, np.ndarray]
) -> tuple[tuple[str, ...], np.ndarray]:
    """Field names and the (N, 3 + len(extra)) little-endian float32 buffer of x, y, z, extras."""
    return _pack_float32(points_m, _XYZ, extra)


def _pack_float32(
    values: np.ndarray, base: tuple[str, ...], extra: dict[str, np.ndarray]
) -> tuple[tuple[str, ...], np.ndarray]:
    """Field names and the (N, len(base) + len(extra)) little-endian float32 buffer of base,
    extras."""
    values = np.asarray(values)
    if values.ndim != 2 or values.shape[1] != len(base):
        raise ValueError(f"points must have shape (N, {len(base)}), got {values.shape}")
    names = (*base, *extra)
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate field names in {names}")
    count = values.shape[0]
    buffer = np.empty((count, len(names)), dtype="<f4")
    buffer[:, : len(base)] = values
    for column, (name, column_values) in enumerate(extra.items(), start=len(base)):
        column_values = np.asarray(column_values)
        if column_values.shape != (count,):
            raise ValueError(
                f"extra field {name!r} must have shape ({count},), got {column_values.shape}"
            )
        buffer[:, column] = column_values
    return names, buffer


def cloud_to_points(
    msg: Any,
    fields: Sequence[str] = _XYZ,
    expected_count: int | None = None,
) -> np.ndarray:
    """Decode the named FLOAT32 fields of all points: a (height·width, len(fields)) float64 array.

    Raises :class:`MalformedCloudError` for: a missing or duplicated field name, a requested field
    that is not FLOAT32 with count 1 or does not fit inside ``point_step``, ``point_step`` 0 in a
    cloud with points, ``row_step`` <
    ``point_step``·``width``, ``len(data)`` ≠ ``row_step``·``height``, a point count other than
    ``expected_count``, ±Inf in a requested field, or any attribute of the wrong kind.
    NaN (an occluded landmark) is returned as NaN.
    """
    known = _known_layout_points(msg, fields, expected_count)
    if known is not None:
        return known
    height = _uint_attr(msg, "height")
    width = _uint_attr(msg, "width")
    point_step = _uint_attr(msg, "point_step")
    row_step = _uint_attr(msg, "row_step")
    count = height * width
    if expected_count is not None and count != expected_count:
        raise MalformedCloudError(f"cloud has {count} points, expected {expected_count}")
    offsets = _field_offsets(_attr(msg, "fields"), fields, point_step)
    if count and not point_step:  # zero-byte points: the count would be bounded by nothing
        raise MalformedCloudError(f"point_step is 0 in a cloud of {count} points")
    if row_step < point_step * width:
        raise MalformedCloudError(f"row_step {row_step} < point_step {point_step} · width {width}")
    data = _data_as_uint8(_attr(msg, "data"))
    if data.size != row_step * height:
        raise MalformedCloudError(
            f"data has {data.size} bytes, expected row_step {row_step} · height {height}"
        )
    dtype = np.dtype(">f4") if _bool_attr(msg, "is_bigendian") else _LITTLE_ENDIAN_FLOAT32
    if count == 0:
        return np.empty((0, len(fields)))
    points = _gather(data, dtype, (height, width), (row_step, point_step), offsets)
    if np.isinf(points).any():
        raise MalformedCloudError("cloud contains ±Inf (NaN marks an unknown landmark)")
    return points


def _known_layout_points(
    msg: Any, fields: Sequence[str], expected_count: int | None
) -> np.ndarray | None:
    """The shortcut for a cloud that :mod:`face_filter.io.pointcloud_cdr` recognised as one of this
    package's own layouts (``msg.layout_names``: consecutive FLOAT32 fields from offset 0): one
    strided view when every check of the general path plainly holds; None otherwise, so that the
    general path decides and raises (the cold costs of both: bench/analysis.md)."""
    names = getattr(msg, "layout_names", None)
    if names is None or tuple(fields) != names[: len(fields)]:
        return None
    width, point_step = msg.width, msg.point_step
    plain = (
        msg.height == 1
        and not msg.is_bigendian
        and point_step == _FLOAT32_SIZE_BYTES * len(names)
        and msg.row_step == point_step * width
        and len(msg.data) == msg.row_step
        and width > 0
        and (expected_count is None or width == expected_count)
    )
    if not plain:
        return None
    offsets = range(0, _FLOAT32_SIZE_BYTES * len(fields), _FLOAT32_SIZE_BYTES)
    points = _gather(
        msg.data, _LITTLE_ENDIAN_FLOAT32, (1, width), (msg.row_step, point_step), offsets
    )
    return None if np.isinf(points).any() else points


def _gather(
    data: np.ndarray | memoryview,
    dtype: np.dtype,
    shape: tuple[int, int],
    strides_bytes: tuple[int, int],
    offsets: Sequence[int],
) -> np.ndarray:
    """(height·width, len(offsets)) float64 copy of the scalar at each offset inside every point,
    read through one strided view per field (row_step, point_step) — no per-point loop."""
    count = shape[0] * shape[1]
    if offsets and list(offsets) == list(
        range(offsets[0], offsets[0] + 4 * len(offsets), 4)
    ):  # side by side
        view = np.ndarray(
            shape + (len(offsets),),
            dtype=dtype,
            buffer=data,
            offset=offsets[0],
            strides=strides_bytes + (4,),
        )
        return view.reshape(count, len(offsets)).astype(float)
    points = np.empty((count, len(offsets)))
    for column, offset in enumerate(offsets):
        view = np.ndarray(shape, dtype=dtype, buffer=data, offset=offset, strides=strides_bytes)
        points[:, column] = view.reshape(count)
    return points


def cloud_stamp_ns(msg: Any) -> int:
    """Header stamp of a (duck-typed) message in integer nanoseconds, ``sec·1e9 + nanosec``.

    MalformedCloudError if there is no stamp or ``nanosec`` is outside [0, 1e9): the wire's uint32
    holds up to 4.29e9, and such a stamp, taken as it is, lies up to 4.3 s ahead of the frame, so
    the next valid frame would look older and be dropped as stale (builtin_interfaces/Time:
    "nanosec ... must be in [0, 1e9)").
    """
    try:
        stamp = msg.header.stamp
        sec, nanosec = operator.index(stamp.sec), operator.index(stamp.nanosec)
    except (AttributeError, TypeError) as err:
        raise MalformedCloudError(f"message has no valid header.stamp: {err}") from None
    if not 0 <= nanosec < _NS_PER_S:
        raise MalformedCloudError(
            f"header.stamp.nanosec = {nanosec} is outside [0, 1e9) (sec = {sec})"
        )
    return sec * _NS_PER_S + nanosec


def _time_from_ns(stamp_ns: int) -> Time:
    """``builtin_interfaces/Time`` for integer nanoseconds (nanosec always in [0, 1e9))."""
    sec, nanosec = divmod(operator.index(stamp_ns), _NS_PER_S)
    return Time(sec=sec, nanosec=nanosec)


@functools.lru_cache(maxsize=32)
def _float32_fields(names: tuple[str, ...]) -> tuple[PointField, ...]:
    """Consecutive FLOAT32 PointFields (count 1) at offsets 0, 4, 8, ...

    Cached: building PointFields is a large part of an encode. Messages share these
    instances, so treat ``msg.fields`` of an encoded cloud as read-only.
    """
    return tuple(
        PointField(name=name, offset=_FLOAT32_SIZE_BYTES * i, datatype=FLOAT32, count=1)
        for i, name in enumerate(names)
    )


def _attr(msg: Any, name: str) -> Any:
    """``msg.<name>``, or MalformedCloudError when the message lacks it."""
    try:
        return getattr(msg, name)
    except AttributeError:
        raise MalformedCloudError(f"message has no attribute {name!r}") from None


def _uint(value: Any, what: str) -> int:
    """``value`` as a non-negative Python int (numpy integers accepted; bool and float are not)."""
    if isinstance(value, (bool, np.bool_)):
        raise MalformedCloudError(f"{what} must be an integer, got {value!r}")
    try:
        number = operator.index(value)
    except TypeError:
        raise MalformedCloudError(f"{what} must be an integer, got {value!r}") from None
    if number < 0:
        raise MalformedCloudError(f"{what} must be >= 0, got {number}")
    return number


def _uint_attr(msg: Any, name: str) -> int:
    """A non-negative integer attribute of the message."""
    return _uint(_attr(msg, name), name)


def _bool_attr(msg: Any, name: str) -> bool:
    """A boolean attribute of the message (bool, numpy bool, or integer 0/1)."""
    value = _attr(msg, name)
    if isinstance(value, (bool, np.bool_, int, np.integer)) and value in (0, 1):
        return bool(value)
    raise MalformedCloudError(f"{name} must be a boolean, got {value!r}")


def _field_offsets(msg_fields: Any, wanted: Sequence[str], point_step: int) -> list[int]:
    """Byte offsets of the ``wanted`` fields, after checking the layout describes them exactly.

    Immutable field descriptions (the named tuples of :mod:`face_filter.io.pointcloud_cdr`) are
    checked once per layout and the verdict cached: a stream repeats one layout, and the check is
    a third of a decode."""
    try:
        return list(_cached_field_offsets(msg_fields, tuple(wanted), point_step))
    except TypeError:  # unhashable (rclpy's list of PointField): check every time
        return _checked_field_offsets(msg_fields, wanted, point_step)


@functools.lru_cache(maxsize=256)
def _cached_field_offsets(
    msg_fields: tuple, wanted: tuple[str, ...], point_step: int
) -> tuple[int, ...]:
    """``_checked_field_offsets`` of a hashable layout; errors are raised, not cached."""
    return tuple(_checked_field_offsets(msg_fields, wanted, point_step))


def _checked_field_offsets(msg_fields: Any, wanted: Sequence[str], point_step: int) -> list[int]:
    """The check behind ``_field_offsets``."""
    try:
        declared = list(msg_fields)
    except TypeError:
        raise MalformedCloudError(f"fields is not a sequence: {msg_fields!r}") from None
    by_name: dict[str, Any] = {}
    for field in declared:
        name = _attr(field, "name")
        if not isinstance(name, str):
            raise MalformedCloudError(f"field name must be a string, got {name!r}")
        if name in by_name:
            raise MalformedCloudError(f"duplicate field {name!r}")
        by_name[name] = field
    return [_float32_offset(by_name, name, point_step) for name in wanted]


def _float32_offset(by_name: Mapping[str, Any], name: str, point_step: int) -> int:
    """Offset of one required FLOAT32 scalar field that fits inside a point."""
    field = by_name.get(name)
    if field is None:
        raise MalformedCloudError(f"missing field {name!r} (have {sorted(by_name)})")
    datatype = _uint(_attr(field, "datatype"), f"field {name!r} datatype")
    if datatype != FLOAT32:
        raise MalformedCloudError(f"field {name!r} has datatype {datatype}, expected FLOAT32 (7)")
    count = _uint(_attr(field, "count"), f"field {name!r} count")
    if count != 1:
        raise MalformedCloudError(f"field {name!r} has count {count}, expected 1")
    offset = _uint(_attr(field, "offset"), f"field {name!r} offset")
    if offset + _FLOAT32_SIZE_BYTES > point_step:
        raise MalformedCloudError(
            f"field {name!r} at offset {offset} does not fit in point_step {point_step}"
        )
    return offset


def _data_as_uint8(data: Any) -> np.ndarray:
    """The ``data`` payload as a contiguous 1-D uint8 array, without copying where possible.

    Accepts bytes-likes (bytes, bytearray, memoryview, ``array('B')`` as rclpy gives), a uint8
    numpy array (as rosbags gives) or a sequence of ints in [0, 255].
    """
    if isinstance(data, (bytes, bytearray, memoryview, array.array)):
        view = memoryview(data)
        if view.itemsize != 1 or not view.c_contiguous:
            raise MalformedCloudError("data must be a contiguous buffer of bytes")
        return np.frombuffer(view, dtype=np.uint8)
    if isinstance(data, np.ndarray) and data.dtype == np.uint8 and data.ndim == 1:
        return np.ascontiguousarray(data)
    try:
        values = np.asarray(data)
    except (TypeError, ValueError):
        raise MalformedCloudError("data is not a byte sequence") from None
    valid = values.ndim == 1 and (
        values.size == 0
        or (values.dtype.kind in "iu" and values.min() >= 0 and values.max() <= 255)
    )
    if not valid:
        raise MalformedCloudError("data is not a sequence of bytes")
    return values.astype(np.uint8)
