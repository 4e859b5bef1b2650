"""Malformed landmark messages for the live fuzz (``test_fuzz_live``, ``make reliability``'s
fuzz part: ``bench/reliability/scenarios.py``).

``malformed_cloud(rng)`` returns a ``sensor_msgs/PointCloud2`` that the filter node must reject
(docs/DESIGN.md › Message semantics: missing or non-FLOAT32 x/y/z, data length ≠
width·height·point_step, a point count other than N, Inf), drawn from :data:`KINDS`, and the kind's
name. Every message is checked against the node's own step before it is returned, so a generator
bug cannot turn into a false "identical to the clean run" pass: a message the step would accept is
never handed out. Only wire-representable values are used (the fields are uint8/uint32 on the
wire).
"""

from __future__ import annotations

import random
from collections.abc import Callable

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2, PointField

from bench.common import filter_measurement
from face_filter.core.filters import make_filter
from face_filter.core.filters.models import FilterConfig
from face_filter.core.tracker import LandmarkTracker
from face_filter.io.pointcloud import MalformedCloudError, landmarks_to_cloud

N = 54
FLOAT32 = PointField.FLOAT32
OTHER_DATATYPES = (
    PointField.INT8,
    PointField.UINT8,
    PointField.INT16,
    PointField.UINT16,
    PointField.INT32,
    PointField.UINT32,
    PointField.FLOAT64,
    0,
    9,
    255,
)


def _base(rng: random.Random, count: int = N) -> PointCloud2:
    points = np.random.default_rng(rng.getrandbits(32)).normal(0.0, 0.05, (count, 3)) + [
        0.0,
        0.0,
        0.6,
    ]
    extra = {"var_x": np.full(count, 1e-6)} if rng.random() < 0.3 else None
    stamp_ns = rng.randrange(0, 2**62)
    return landmarks_to_cloud(points, stamp_ns, "camera_optical_frame", extra)


def _fields(msg: PointCloud2) -> list[PointField]:
    return [
        PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count)
        for f in msg.fields
    ]


def _victim(rng: random.Random, fields: list[PointField]) -> PointField:
    return rng.choice([f for f in fields if f.name in "xyz"])


def missing_field(rng: random.Random) -> PointCloud2:
    msg = _base(rng)
    fields = _fields(msg)
    fields.remove(_victim(rng, fields))
    msg.fields = fields
    return msg


def renamed_field(rng: random.Random) -> PointCloud2:
    msg = _base(rng)
    fields = _fields(msg)
    _victim(rng, fields).name = rng.choice(["X", "x ", "", "xyz", "\u00e9", "\x00x"])
    msg.fields = fields
    return msg


def wrong_datatype(rng: random.Random) -> PointCloud2:
    msg = _base(rng)
    fields = _fields(msg)
    _victim(rng, fields).datatype = rng.choice(OTHER_DATATYPES)
    msg.fields = fields
    return msg


def wrong_field_count(rng: random.Random) -> PointCloud2:
    msg = _base(rng)
    fields = _fields(msg)
    _victim(rng, fields).count = rng.choice([0, 2, 3, 2**32 - 1])
    msg.fields = fields
    return msg


def offset_outside_point(rng: random.Random) -> PointCloud2:
    msg = _base(rng)
    fields = _fields(msg)
    _victim(rng, fields).offset = (
        msg.point_step - rng.randint(0, 3) + rng.choice([0, 1, 1000, 2**31])
    )
    msg.fields = fields
    return msg


def duplicate_field(rng: random.Random) -> PointCloud2:
    msg = _base(rng)
    fields = _fields(msg)
    victim = _victim(rng, fields)
    fields.insert(
        rng.randrange(len(fields) + 1),
        PointField(name=victim.name, offset=0, datatype=FLOAT32, count=1),
    )
    msg.fields = fields
    return msg


def no_fields(rng: random.Random) -> PointCloud2:
    msg = _base(rng)
    msg.fields = []
    return msg


def truncated_data(rng: random.Random) -> PointCloud2:
    msg = _base(rng)
    data = bytes(msg.data)
    msg.data = data[: rng.randrange(len(data))]
    return msg


def oversized_data(rng: random.Random) -> PointCloud2:
    msg = _base(rng)
    msg.data = bytes(msg.data) + rng.randbytes(rng.choice([1, 3, 4, msg.point_step, 1000]))
    return msg


def padded_rows(rng: random.Random) -> PointCloud2:
    """row_step > point_step·width with matching data: a valid generic cloud, refused on input."""
    msg = _base(rng)
    pad = rng.choice([1, 4, 16])
    data = bytes(msg.data) + bytes(pad)
    msg.row_step, msg.data = msg.row_step + pad, data
    return msg


def short_row_step(rng: random.Random) -> PointCloud2:
    msg = _base(rng)
    msg.row_step = rng.randrange(msg.row_step)
    return msg


def bad_point_step(rng: random.Random) -> PointCloud2:
    msg = _base(rng)
    msg.point_step = rng.choice([0, 4, 8, 11, 2**32 - 1])
    return msg


def wrong_point_count(rng: random.Random) -> PointCloud2:
    count = rng.choice([0, 1, N - 1, N + 1, 2 * N])
    return _base(rng, count)


def wrong_width_for_data(rng: random.Random) -> PointCloud2:
    msg = _base(rng)
    msg.width = rng.choice([0, N - 1, N + 1, 2**32 - 1])
    return msg


def inf_values(rng: random.Random) -> PointCloud2:
    msg = _base(rng)
    values = np.frombuffer(bytes(msg.data), "<f4").copy().reshape(N, -1)
    for _ in range(rng.randint(1, 5)):
        values[rng.randrange(N), rng.randrange(3)] = rng.choice([np.inf, -np.inf])
    msg.data = values.tobytes()
    return msg


def nanosec_out_of_range(rng: random.Random) -> PointCloud2:
    """A stamp's nanosec beyond 1e9 - 1 (the wire's uint32 allows up to 2**32 - 1)."""
    msg = _base(rng)
    msg.header.stamp.nanosec = rng.choice([10**9, 10**9 + 1, 2**32 - 1])
    return msg


def garbage(rng: random.Random) -> PointCloud2:
    """Random layout and random bytes (kept only when the step rejects them)."""
    msg = PointCloud2()
    msg.height, msg.width = rng.choice([0, 1, 2, 54]), rng.choice([0, 1, 27, 54, 1000])
    msg.fields = [
        PointField(
            name=rng.choice(["x", "y", "z", "w", ""]),
            offset=rng.randrange(64),
            datatype=rng.randrange(256),
            count=rng.randrange(4),
        )
        for _ in range(rng.randrange(6))
    ]
    msg.point_step, msg.row_step = rng.randrange(64), rng.randrange(4096)
    msg.is_bigendian = rng.random() < 0.5
    msg.data = rng.randbytes(rng.randrange(4096))
    return msg


KINDS: dict[str, Callable[[random.Random], PointCloud2]] = {
    f.__name__: f
    for f in (
        missing_field,
        renamed_field,
        wrong_datatype,
        wrong_field_count,
        offset_outside_point,
        duplicate_field,
        no_fields,
        truncated_data,
        oversized_data,
        padded_rows,
        short_row_step,
        bad_point_step,
        wrong_point_count,
        wrong_width_for_data,
        inf_values,
        nanosec_out_of_range,
        garbage,
    )
}

_CHECKER = LandmarkTracker(make_filter("ekf", FilterConfig(), N))


def rejected_by_the_node_step(msg: PointCloud2) -> bool:
    """True when the filter node's step raises MalformedCloudError for ``msg`` as the node receives
    it: after a CDR round trip (which, e.g., cuts a field name at its first NUL)."""
    _CHECKER.reset()
    try:
        filter_measurement(_CHECKER, deserialize_message(serialize_message(msg), PointCloud2), N)
    except MalformedCloudError:
        return True
    return False


def malformed_cloud(rng: random.Random) -> tuple[PointCloud2, str]:
    """One message the filter node must reject, and the name of its defect."""
    while True:
        kind = rng.choice(list(KINDS))
        msg = KINDS[kind](rng)
        if rejected_by_the_node_step(msg):
            return msg, kind
        # a defect of the contract's list that the node would accept: a node bug
        if kind != "garbage":
            raise AssertionError(f"the filter node's step accepts a {kind} message: {msg}")
