"""A serialised ``sensor_msgs/PointCloud2`` read straight from its CDR bytes, its data not copied; and written.

A node that subscribes to a cloud with ``raw=True`` gets the message as
the bytes the middleware delivered.  :func:`read_cloud` reads the few
scalars and the field list from them and keeps the data as a view into
those bytes, so the cloud's rows become a numpy table
(:func:`~msg_adapters.pointcloud.pointcloud2_to_structured`) without the
Python message object being built and its data copied into it first.
The result, :class:`CloudView`, has the attributes of ``PointCloud2``
that the readers of this package use (``header`` is a ``std_msgs/Header``).

Layout read: XCDR1 (plain CDR, as Fast DDS and Cyclone DDS serialise ROS
messages), little- or big-endian as the 4-byte encapsulation header says;
every primitive aligned to its size, counted from the end of that header.
Bytes of another encapsulation are handed to rclpy's deserialiser
instead (:func:`read_cloud` then returns a ``PointCloud2``).  Truncated or
inconsistent bytes raise
:class:`~invariant_recognition.errors.MessageFormatError`.

:func:`cloud_bytes` writes a cloud the other way, as the bytes rclpy's
serialiser makes of the same ``PointCloud2`` (little-endian XCDR1): a
publisher sends them as they are (``publish`` of ``bytes``), so no
``PointCloud2`` object is built, its data copied into it and converted
again by rclpy.  A field list is serialised once and its bytes reused.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header

from invariant_recognition.errors import MessageFormatError

__all__ = ["CloudField", "CloudView", "cloud_bytes", "read_cloud"]

#: Encapsulation identifiers of plain CDR (XCDR1), big- and little-endian.
_CDR_BE, _CDR_LE = b"\x00\x00", b"\x00\x01"


@dataclass(frozen=True, slots=True)
class CloudField:
    """One ``PointField`` of a cloud: its name, byte offset in a point, datatype code and count."""

    name: str
    offset: int
    datatype: int
    count: int


@dataclass(frozen=True)
class CloudView:
    """The parts of a ``PointCloud2`` that a reader needs; ``data`` is a read-only view into the
    serialised bytes (``len(data)`` bytes)."""

    header: Header
    height: int
    width: int
    fields: tuple[CloudField, ...]
    is_bigendian: bool
    point_step: int
    row_step: int
    data: memoryview
    is_dense: bool


class _Reader:
    """Sequential CDR reading of ``buffer`` after its encapsulation header."""

    __slots__ = ("_buffer", "_pos", "_u32", "_i32", "little")

    def __init__(self, buffer: memoryview, little: bool) -> None:
        self._buffer = buffer
        self._pos = 4
        self.little = little
        order = "<" if little else ">"
        self._u32 = struct.Struct(order + "I")
        self._i32 = struct.Struct(order + "i")

    def _need(self, size: int) -> int:
        start = self._pos
        if start + size > len(self._buffer):
            raise MessageFormatError(f"serialised point cloud ends at byte {len(self._buffer)}, "
                                     f"{size} more bytes were expected at byte {start}")
        self._pos = start + size
        return start

    def _align(self, size: int) -> None:
        self._pos += -(self._pos - 4) % size

    def aligned_position(self) -> int:
        """The position of the next 4-byte value (the padding before it skipped)."""
        self._align(4)
        return self._pos

    @property
    def position(self) -> int:
        return self._pos

    def skip_to(self, position: int) -> None:
        self._pos = position

    def u32(self) -> int:
        self._align(4)
        return self._u32.unpack_from(self._buffer, self._need(4))[0]

    def i32(self) -> int:
        self._align(4)
        return self._i32.unpack_from(self._buffer, self._need(4))[0]

    def u8(self) -> int:
        return self._buffer[self._need(1)]

    def string(self) -> str:
        length = self.u32()  # with the terminating NUL
        if length == 0:
            return ""
        start = self._need(length)
        raw = bytes(self._buffer[start:start + length - 1])
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            raise MessageFormatError(f"serialised point cloud has a string that is not UTF-8: {raw[:40]!r}") from None

    def octets(self) -> memoryview:
        length = self.u32()
        start = self._need(length)
        return self._buffer[start:start + length]


#: Field lists read before: (byte order, their serialised bytes from the field count on) -> the fields.
#: A stream's clouds repeat one list, found again by comparing bytes instead of reading it.
_FIELD_LISTS: dict[tuple[bool, bytes], tuple[CloudField, ...]] = {}
_MAX_FIELD_LISTS = 16


def _fields(reader: _Reader, buffer: memoryview) -> tuple[CloudField, ...]:
    """The field list at the reader's position (read once per distinct list, then found by its bytes)."""
    start = reader.aligned_position()
    for (little, raw), fields in list(_FIELD_LISTS.items()):
        if little is reader.little and buffer[start:start + len(raw)] == raw:
            reader.skip_to(start + len(raw))
            return fields
    count = reader.u32()
    if count > len(buffer):  # every field takes more than a byte
        raise MessageFormatError(f"serialised point cloud claims {count} fields in {len(buffer)} bytes")
    read = []
    for _ in range(count):
        name = reader.string()
        offset = reader.u32()
        datatype = reader.u8()
        read.append(CloudField(name, offset, datatype, reader.u32()))
    fields = tuple(read)
    if len(_FIELD_LISTS) >= _MAX_FIELD_LISTS:
        _FIELD_LISTS.clear()
    _FIELD_LISTS[(reader.little, bytes(buffer[start:reader.position]))] = fields
    return fields


def read_cloud(serialized: bytes) -> CloudView | PointCloud2:
    """The cloud in ``serialized`` (a ``PointCloud2`` as a raw subscription delivers it).

    A :class:`CloudView` for plain CDR; for another encapsulation the
    ``PointCloud2`` rclpy deserialises.  Raises MessageFormatError for
    bytes that end early or hold a string that is not UTF-8.
    """
    buffer = memoryview(serialized).cast("B")
    if len(buffer) < 4:
        raise MessageFormatError(f"serialised point cloud of {len(buffer)} bytes has no encapsulation header")
    kind = bytes(buffer[:2])
    if kind not in (_CDR_LE, _CDR_BE):
        return deserialize_message(bytes(serialized), PointCloud2)
    reader = _Reader(buffer, little=kind == _CDR_LE)
    sec, nanosec = reader.i32(), reader.u32()
    frame_id = reader.string()
    height, width = reader.u32(), reader.u32()
    fields = _fields(reader, buffer)
    is_bigendian = bool(reader.u8())
    point_step, row_step = reader.u32(), reader.u32()
    data = reader.octets()
    is_dense = bool(reader.u8())
    header = Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=frame_id)
    return CloudView(header, height, width, tuple(fields), is_bigendian, point_step, row_step, data, is_dense)


_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_SIZES = struct.Struct("<II")


def _string_bytes(text: str, position: int) -> bytes:
    """A CDR string (its length with the NUL, the UTF-8 bytes, the NUL) written at ``position`` (counted
    from the end of the encapsulation header), preceded by the padding that aligns its length."""
    raw = text.encode("utf-8") + b"\x00"
    return b"\x00" * (-position % 4) + _U32.pack(len(raw)) + raw


@lru_cache(maxsize=64)
def _field_list_bytes(fields: tuple[tuple[str, int, int, int], ...]) -> bytes:
    """The serialised field list ``(name, offset, datatype, count)``, from a 4-aligned position (where it
    always starts: after ``height`` and ``width``), so its bytes do not depend on what comes before."""
    out = bytearray(_U32.pack(len(fields)))
    for name, offset, datatype, count in fields:
        out += _string_bytes(name, len(out))
        out += b"\x00" * (-len(out) % 4) + _U32.pack(offset) + bytes([datatype])
        out += b"\x00" * (-len(out) % 4) + _U32.pack(count)
    return bytes(out)


def cloud_bytes(stamp_sec: int, stamp_nanosec: int, frame_id: str, fields: Sequence[tuple[str, int, int, int]],
                width: int, point_step: int, data: memoryview | bytes, is_dense: bool) -> bytes:
    """The serialised ``PointCloud2`` (little-endian XCDR1) of ``height = 1``, ``width`` points of
    ``point_step`` bytes laid out by ``fields`` ``(name, offset, datatype, count)``, little-endian ``data``
    (``width * point_step`` bytes), under the header ``stamp_sec``/``stamp_nanosec``/``frame_id``."""
    head = bytearray(_CDR_LE + b"\x00\x00")
    head += _STAMP.pack(stamp_sec, stamp_nanosec)
    head += _string_bytes(frame_id, len(head) - 4)
    head += b"\x00" * (-(len(head) - 4) % 4) + _SIZES.pack(1, width)
    head += _field_list_bytes(tuple(fields))
    head.append(0)  # is_bigendian
    head += b"\x00" * (-(len(head) - 4) % 4)
    size = width * point_step
    head += _SIZES.pack(point_step, size) + _U32.pack(size)
    return b"".join((head, data, b"\x01" if is_dense else b"\x00"))
