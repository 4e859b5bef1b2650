"""Property tests of the PointCloud2 decoder.

Hypothesis draws clouds with random fields (names, offsets, datatypes, counts, duplicates), sizes,
endianness, point_step, row_step, truncated or oversized data, data of odd Python types, and values
including NaN, ±Inf, ±1e30 and signalling-NaN bit patterns. For every draw,
``cloud_to_points`` must either return exactly what an independent per-point ``struct`` decoder
written from the docstring's rules returns, or raise ``MalformedCloudError`` exactly when that
decoder says the message is malformed. Nothing else may escape (no IndexError, ValueError,
TypeError, OverflowError, MemoryError, numpy warnings turned errors).
"""

from __future__ import annotations

import array
import math
import struct
import warnings
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from example_counts import PROPERTY_EXAMPLES
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st
from pipeline_helpers import filter_measurement
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2, PointField

from face_filter.io.pointcloud import MalformedCloudError, cloud_to_points, landmarks_to_cloud

FLOAT32 = PointField.FLOAT32
NAMES = ("x", "y", "z", "var_x", "intensity", "rgb")
SPECIAL_FLOATS = (math.nan, math.inf, -math.inf, 1e30, -1e30, 0.0, -0.0, 3.4e38, 1e-45)
EXAMPLES = PROPERTY_EXAMPLES
PROPERTY_SETTINGS = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


class Malformed(Exception):
    """The reference decoder's verdict."""


# --- the reference: one point at a time, straight from the documented rules ----------------------


def _ref_uint(value: Any) -> int:
    if (
        isinstance(value, (bool, np.bool_))
        or not isinstance(value, (int, np.integer))
        or value < 0
    ):
        raise Malformed
    return int(value)


def _ref_bytes(data: Any) -> bytes:
    if isinstance(data, (bytes, bytearray)):
        return bytes(data)
    if isinstance(data, (memoryview, array.array)):
        view = memoryview(data)
        if view.itemsize != 1 or not view.c_contiguous:
            raise Malformed
        return view.tobytes()
    if isinstance(data, np.ndarray):
        if data.ndim != 1 or (
            data.size and (data.dtype.kind not in "iu" or data.min() < 0 or data.max() > 255)
        ):
            raise Malformed
        return bytes(int(v) for v in data)
    if isinstance(data, (list, tuple)):
        if not all(
            isinstance(v, (int, np.integer)) and not isinstance(v, bool) and 0 <= v <= 255
            for v in data
        ):
            raise Malformed
        return bytes(data)
    raise Malformed


def reference_decode(msg: Any, fields: tuple[str, ...], expected_count: int | None) -> np.ndarray:
    """Points (count, len(fields)) as float64, or raise Malformed."""
    try:
        height, width = _ref_uint(msg.height), _ref_uint(msg.width)
        point_step, row_step = _ref_uint(msg.point_step), _ref_uint(msg.row_step)
        declared = list(msg.fields)
        by_name = {}
        for field in declared:
            if not isinstance(field.name, str) or field.name in by_name:
                raise Malformed
            by_name[field.name] = field
        offsets = []
        for name in fields:
            if name not in by_name:
                raise Malformed
            f = by_name[name]
            if _ref_uint(f.datatype) != FLOAT32 or _ref_uint(f.count) != 1:
                raise Malformed
            offset = _ref_uint(f.offset)
            if offset + 4 > point_step:
                raise Malformed
            offsets.append(offset)
        data = _ref_bytes(msg.data)
        big = msg.is_bigendian
        if not (
            isinstance(big, (bool, np.bool_))
            or (isinstance(big, (int, np.integer)) and big in (0, 1))
        ):
            raise Malformed
    except (AttributeError, TypeError):
        raise Malformed from None
    count = height * width
    if expected_count is not None and count != expected_count:
        raise Malformed
    if (
        (count and point_step == 0)
        or row_step < point_step * width
        or len(data) != row_step * height
    ):
        raise Malformed
    fmt = ">f" if big else "<f"
    out = np.empty((count, len(fields)))
    for row in range(height):
        for col in range(width):
            for j, offset in enumerate(offsets):
                start = row * row_step + col * point_step + offset
                out[row * width + col, j] = struct.unpack(fmt, data[start : start + 4])[0]
    if np.isinf(out).any():
        raise Malformed
    return out


# --- strategies ----------------------------------------------------------------------------------

odd_values = st.sampled_from([None, -1, 1.5, "7", True, 2**64, float("nan"), b"\x07", [7]])
DEFECTS = (
    "field_name",
    "field_offset",
    "field_datatype",
    "field_count",
    "field_missing",
    "field_duplicate",
    "point_step",
    "row_step",
    "data_truncated",
    "data_oversized",
    "data_random",
    "data_container",
    "attribute_odd",
    "attribute_missing",
)


@st.composite
def float_pool(draw, count: int) -> list[float]:
    """``count`` float32 values: a drawn pool of up to 8 (specials, any float32 including NaN and
    ±Inf) spread over random positions, the rest ordinary values."""
    pool = draw(
        st.lists(
            st.sampled_from(SPECIAL_FLOATS) | st.floats(width=32, allow_nan=True),
            min_size=1,
            max_size=8,
        )
    )
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    values = rng.uniform(-1.0, 1.0, count).astype(np.float32).astype(float)
    if count and draw(st.booleans()):
        positions = rng.integers(0, count, len(pool))
        values[positions] = pool
    return values.tolist()


def float_bytes(values: list[float], big: bool) -> bytes:
    return struct.pack((">" if big else "<") + "f" * len(values), *values)


@st.composite
def clouds(draw) -> SimpleNamespace:
    """A duck-typed cloud: a consistent layout (random field order, extra fields, padding inside
    points and at row ends, either endianness), then none, one or a few drawn defects."""
    defects = (
        set(draw(st.lists(st.sampled_from(DEFECTS), max_size=3))) if draw(st.booleans()) else set()
    )
    height, width = draw(st.integers(0, 4)), draw(st.integers(0, 6))
    names = list(draw(st.permutations(NAMES)))[: draw(st.integers(3, len(NAMES)))]
    slots = draw(st.permutations(range(len(names) + 2)))  # two spare slots: padding inside a point
    fields = [
        SimpleNamespace(name=n, offset=4 * slots[i], datatype=FLOAT32, count=1)
        for i, n in enumerate(names)
    ]
    point_step = 4 * (max(slots[: len(names)]) + 1) + draw(st.sampled_from([0, 0, 2, 4]))
    row_step = point_step * width + draw(st.sampled_from([0, 0, 4, 7]))
    victim = fields[draw(st.integers(0, len(fields) - 1))]
    if "field_name" in defects:
        victim.name = draw(odd_values | st.text(max_size=3))
    if "field_offset" in defects:
        victim.offset = draw(st.integers(point_step - 3, point_step + 8) | odd_values)
    if "field_datatype" in defects:
        victim.datatype = draw(st.sampled_from([0, 1, 2, 3, 4, 5, 6, 8, 9, 255]) | odd_values)
    if "field_count" in defects:
        victim.count = draw(st.sampled_from([0, 2, 3]) | odd_values)
    if "field_missing" in defects:
        fields.remove(victim)
    if "field_duplicate" in defects:
        fields.append(SimpleNamespace(**vars(victim)))
    if "point_step" in defects:
        point_step = draw(st.integers(0, 40))
    if "row_step" in defects:
        row_step = point_step * width + draw(st.sampled_from([-1, -point_step, -3]))
    big = draw(st.booleans())
    size = max(row_step * height, 0)
    data = float_bytes(draw(float_pool(size // 4)), big) + bytes(size % 4)
    if "data_truncated" in defects:
        data = data[: draw(st.integers(0, max(len(data) - 1, 0)))]
    if "data_oversized" in defects:
        data += draw(st.binary(min_size=1, max_size=9))
    if "data_random" in defects:
        data = draw(
            st.binary(min_size=size, max_size=size) | st.binary(max_size=120)
        )  # signalling NaNs too
    container = draw(st.sampled_from(["bytes", "array", "bytearray", "numpy", "list"]))
    payload: Any = {
        "bytes": data,
        "array": array.array("B", data),
        "bytearray": bytearray(data),
        "numpy": np.frombuffer(data, np.uint8),
        "list": list(data),
    }[container]
    if "data_container" in defects:
        odd = [
            None,
            "abc",
            3,
            [1.0, 2.0],
            [300],
            [-1],
            [True],
            np.zeros((2, 2), np.uint8),
            np.zeros(4, np.float32),
            memoryview(np.zeros(2, np.float32)),
            memoryview(bytes(range(12)))[::2],
            np.arange(12, dtype=np.int64),
        ]
        payload = odd[draw(st.integers(0, len(odd) - 1))]
    msg = SimpleNamespace(
        height=height,
        width=width,
        fields=fields,
        is_bigendian=big,
        point_step=point_step,
        row_step=row_step,
        data=payload,
    )
    if "attribute_odd" in defects:
        setattr(msg, draw(st.sampled_from(sorted(vars(msg)))), draw(odd_values))
    if "attribute_missing" in defects:
        delattr(msg, draw(st.sampled_from(sorted(vars(msg)))))
    return msg


def decode_or_malformed(decoder, *args) -> np.ndarray | None:
    """The decoder's array, or None when it says malformed; anything else propagates."""
    try:
        return decoder(*args)
    except (MalformedCloudError, Malformed):
        return None


def check_against_reference(
    msg: Any, fields: tuple[str, ...], expected_count: int | None
) -> np.ndarray | None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a numpy warning would be a defect too
        warnings.filterwarnings("ignore", "invalid value encountered in cast")  # sNaN → float64
        got = decode_or_malformed(cloud_to_points, msg, fields, expected_count)
    want = decode_or_malformed(reference_decode, msg, fields, expected_count)
    event("malformed" if want is None else "decoded")
    if want is None:
        assert got is None, f"decoded a malformed cloud: {msg}"
        return None
    assert got is not None, f"rejected a valid cloud: {msg}"
    assert got.dtype == np.float64 and got.shape == want.shape == (
        msg.height * msg.width,
        len(fields),
    )
    assert not np.isinf(got).any()
    np.testing.assert_array_equal(got, want)  # NaN where NaN, bit-exact otherwise
    return got


# --- properties ----------------------------------------------------------------------------------


@PROPERTY_SETTINGS
@given(
    msg=clouds(),
    fields=st.sampled_from([("x", "y", "z"), ("x", "y", "z"), ("z", "x"), ("var_x",), ()]),
    expected=st.sampled_from(["count", "count", None, 0, 1, 4, 6, 12]),
)
@example(
    msg=SimpleNamespace(
        height=2**40,
        width=2**40,
        fields=[],
        is_bigendian=False,
        point_step=0,
        row_step=0,
        data=b"",
    ),
    fields=(),
    expected=None,
)
def test_decoder_equals_reference_or_raises_malformed_only(msg, fields, expected):
    if expected == "count":  # the count the cloud declares, when it declares one
        expected = (
            msg.height * msg.width
            if isinstance(getattr(msg, "height", None), int)
            and isinstance(getattr(msg, "width", None), int)
            else None
        )
    check_against_reference(msg, fields, expected)


WIRE_DEFECTS = (
    "count",
    "field_offset",
    "field_datatype",
    "field_count",
    "field_missing",
    "field_duplicate",
    "point_step",
    "row_step_short",
    "row_padding",
    "data_short",
    "data_long",
    "inf",
)


@st.composite
def wire_clouds(draw) -> tuple[PointCloud2, set[str]]:
    """Real sensor_msgs/PointCloud2 messages (every value representable on the wire) around the
    landmark layout (54 points, x y z first, maybe var_* after), with none or some wire-level
    defects; serialised and deserialised as the filter node receives them."""
    defects = (
        set(draw(st.lists(st.sampled_from(WIRE_DEFECTS), max_size=2)))
        if draw(st.booleans())
        else set()
    )
    msg = PointCloud2()
    msg.height, msg.width = 1, 54
    if "count" in defects:
        msg.height, msg.width = draw(
            st.sampled_from([(0, 0), (1, 53), (1, 55), (2, 27), (54, 1), (1, 0)])
        )
    names = ["x", "y", "z"] + (["var_x", "var_y", "var_z"] if draw(st.booleans()) else [])
    fields = [
        PointField(name=n, offset=4 * i, datatype=FLOAT32, count=1) for i, n in enumerate(names)
    ]
    point_step = 4 * len(names)
    victim = fields[draw(st.integers(0, 2))]
    if "field_offset" in defects:
        victim.offset = draw(st.sampled_from([point_step - 3, point_step, 2**32 - 1, 1, 13]))
    if "field_datatype" in defects:
        victim.datatype = draw(st.sampled_from([0, 1, 2, 3, 4, 5, 6, 8, 9, 255]))
    if "field_count" in defects:
        victim.count = draw(st.sampled_from([0, 2, 3, 2**32 - 1]))
    if "field_missing" in defects:
        fields.remove(victim)
    if "field_duplicate" in defects:
        fields.append(PointField(name=victim.name, offset=0, datatype=FLOAT32, count=1))
    if "point_step" in defects:
        point_step = draw(st.sampled_from([0, 4, 11, 2**32 - 1]))
    row_step = point_step * msg.width
    if "row_step_short" in defects:
        row_step = max(row_step - draw(st.sampled_from([1, 4, point_step])), 0)
    if "row_padding" in defects:
        row_step += draw(st.sampled_from([4, 8]))
    msg.fields, msg.point_step, msg.row_step = fields, point_step, row_step % 2**32
    msg.is_bigendian = draw(st.booleans())
    size = msg.row_step * msg.height
    values = draw(float_pool(size // 4)) if size <= 1 << 16 else []
    if "inf" in defects and values:
        values[draw(st.integers(0, len(values) - 1))] = draw(
            st.sampled_from([math.inf, -math.inf])
        )
    data = float_bytes(values, msg.is_bigendian) + bytes(size % 4 if size <= 1 << 16 else 0)
    if "data_short" in defects:
        data = data[: -draw(st.integers(1, max(len(data), 1)))] if data else data
    if "data_long" in defects:
        data += bytes(draw(st.integers(1, 12)))
    msg.data = data
    return deserialize_message(serialize_message(msg), PointCloud2), defects


@PROPERTY_SETTINGS
@given(drawn=wire_clouds(), expected=st.sampled_from([54, 54, None]))
def test_wire_messages_decode_like_the_reference(drawn, expected):
    msg, _ = drawn
    check_against_reference(msg, ("x", "y", "z"), expected)


@settings(max_examples=max(EXAMPLES * 2 // 3, 1), deadline=None)
@given(
    points=st.lists(
        st.tuples(
            *[st.sampled_from([math.nan, 1e30, -1e30, 0.0]) | st.floats(-10, 10, width=32)] * 3
        ),
        min_size=0,
        max_size=60,
    ),
    extra=st.booleans(),
)
def test_encoded_clouds_round_trip_nan_and_large_values(points, extra):
    pts = np.array(points, dtype=float).reshape(-1, 3)
    fields = {"var_x": np.arange(len(pts), dtype=float)} if extra else None
    msg = deserialize_message(
        serialize_message(landmarks_to_cloud(pts, 5, "cam", fields)), PointCloud2
    )
    got = check_against_reference(msg, ("x", "y", "z"), len(pts))
    np.testing.assert_array_equal(got, pts.astype(np.float32))
    assert msg.is_dense == bool(np.isfinite(pts).all())


@PROPERTY_SETTINGS
@given(drawn=wire_clouds())
def test_filter_step_rejects_only_with_malformed_and_leaves_the_state(drawn):
    """The node's step (decoder + unpadded-rows rule + tracker) on the same hostile messages:
    either an estimate or MalformedCloudError, and a rejected message never touches the state."""
    from face_filter.core.filters import make_filter
    from face_filter.core.filters.models import FilterConfig
    from face_filter.core.tracker import LandmarkTracker

    msg, _ = drawn
    n = 54
    tracker = LandmarkTracker(make_filter("ukf", FilterConfig(), n))
    tracker.process(np.zeros((n, 3)), -1)  # a tracked state to protect (the message is stamped 0)
    before = (tracker.filter.x.copy(), tracker.filter.P.copy(), tracker.last_stamp_ns)
    try:
        outcome, estimate = filter_measurement(tracker, msg, n)
    except MalformedCloudError:
        np.testing.assert_array_equal(tracker.filter.x, before[0])
        np.testing.assert_array_equal(tracker.filter.P, before[1])
        assert tracker.last_stamp_ns == before[2]
        return
    event(outcome.status)
    assert estimate is not None and estimate.width == n
    assert len(msg.data) == msg.width * msg.height * msg.point_step


if __name__ == "__main__":
    pytest.main([__file__, "-q"])
