"""The pieces of OMG XCDR1 (the CDR rmw_fastrtps writes) that the raw-message codecs share.

A serialized message is a 4-byte encapsulation header (0x00 0x01 = little-endian CDR,
0x00 0x00 = big-endian; then 2 option bytes, 0 here) and the fields in declaration order, each
primitive aligned to its own size counted from the end of that header; a string is a uint32
length that includes the terminating NUL, the bytes, the NUL; a sequence is a uint32 element
count, then the elements. Every ROS message used here starts with a std_msgs/Header.
"""

from __future__ import annotations

import struct

import numpy as np

from face_filter.io.pointcloud import MalformedCloudError

ENCAPSULATION_LE = b"\x00\x01\x00\x00"
ENCAPSULATION_BE = b"\x00\x00\x00\x00"
HEADER_BYTES = 4


class CdrReader:
    """Sequential reader over a serialized message (alignment counted from the end of the
    encapsulation header); every shortfall or bad string raises MalformedCloudError."""

    def __init__(self, buffer: memoryview) -> None:
        encapsulation = bytes(buffer[:2])
        if encapsulation not in (ENCAPSULATION_LE[:2], ENCAPSULATION_BE[:2]):
            raise MalformedCloudError(
                f"not a plain CDR message (encapsulation {encapsulation.hex() or 'missing'})"
            )
        self.buffer = buffer
        self.position = HEADER_BYTES
        self.order = "<" if encapsulation == ENCAPSULATION_LE[:2] else ">"

    def take(self, size: int, align: int) -> int:
        """Start offset of the next ``size`` bytes aligned to ``align``; advances past them."""
        start = self.position + (-(self.position - HEADER_BYTES) % align)
        end = start + size
        if end > len(self.buffer):
            raise MalformedCloudError(
                f"CDR message ends at byte {len(self.buffer)}, a field needs bytes {start}..{end}"
            )
        self.position = end
        return start

    def uint32(self) -> int:
        return struct.unpack_from(self.order + "I", self.buffer, self.take(4, 4))[0]

    def int32(self) -> int:
        return struct.unpack_from(self.order + "i", self.buffer, self.take(4, 4))[0]

    def uint8(self) -> int:
        return self.buffer[self.take(1, 1)]

    def octets(self, size: int) -> memoryview:
        start = self.take(size, 1)
        return self.buffer[start : start + size]

    def string(self) -> str:
        size = self.uint32()
        raw = self.octets(size)
        if size == 0 or raw[-1] != 0:
            raise MalformedCloudError("CDR string without its terminating NUL")
        try:
            return bytes(raw[:-1]).decode("utf-8")
        except UnicodeDecodeError as err:
            raise MalformedCloudError(f"CDR string is not UTF-8: {err}") from None


class CdrWriter:
    """Little-endian CDR body builder: ``bytes()`` gives the encapsulation header and the body."""

    def __init__(self) -> None:
        self.parts: list[bytes] = [ENCAPSULATION_LE]
        self.size = 0  # body bytes so far (alignment is relative to the body)

    def _put(self, data: bytes, align: int) -> None:
        padding = -self.size % align
        if padding:
            self.parts.append(b"\x00" * padding)
        self.parts.append(data)
        self.size += padding + len(data)

    def uint8(self, value: int) -> None:
        self._put(struct.pack("<B", value), 1)

    def uint32(self, value: int) -> None:
        self._put(struct.pack("<I", value), 4)

    def int32(self, value: int) -> None:
        self._put(struct.pack("<i", value), 4)

    def float64s(self, values) -> None:
        """Consecutive float64 values (a fixed array, or several float64 fields), 8-aligned."""
        values = tuple(float(v) for v in values)
        self._put(struct.pack(f"<{len(values)}d", *values), 8)

    def float32s(self, values) -> None:
        """Consecutive float32 values (a fixed array), 4-aligned."""
        self._put(np.ascontiguousarray(values, dtype="<f4").tobytes(), 4)

    def string(self, text: str) -> None:
        encoded = text.encode("utf-8") + b"\x00"
        self._put(struct.pack("<I", len(encoded)) + encoded, 4)

    def header(self, stamp_sec: int, stamp_nanosec: int, frame_id: str) -> None:
        """std_msgs/Header: stamp (int32 sec, uint32 nanosec), frame_id."""
        self.int32(stamp_sec)
        self.uint32(stamp_nanosec)
        self.string(frame_id)

    def bytes(self) -> bytes:
        return b"".join(self.parts)
