"""Point clouds read from their CDR bytes: the same tables, header and fields as rclpy's deserialiser gives,
in either byte order; bytes that end early are refused with the place."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header

from invariant_recognition.errors import MessageFormatError
from msg_adapters.cloud_cdr import CloudView, read_cloud
from msg_adapters.conics import CONIC_DTYPE, EDGEL_DTYPE
from msg_adapters.descriptors import DESCRIPTOR_DTYPE
from msg_adapters.pointcloud import pointcloud2_to_structured, structured_to_cloud_bytes, structured_to_pointcloud2
from msg_adapters.stamps import ns_to_stamp


def _table(dtype: np.dtype, rows: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    raw = rng.integers(0, 256, size=rows * dtype.itemsize, dtype=np.uint8)
    table = np.frombuffer(raw.tobytes(), dtype=dtype).copy()
    for name in dtype.names:
        if table.dtype[name].base.kind == "f":
            table[name] = rng.normal(size=table[name].shape)
    return table


def _cloud(dtype: np.dtype, rows: int, seed: int = 0, frame_id: str = "camera_optical_frame") -> PointCloud2:
    return structured_to_pointcloud2(_table(dtype, rows, seed),
                                     Header(stamp=ns_to_stamp(1_700_000_123_456_789_012), frame_id=frame_id))


@pytest.mark.parametrize("dtype, rows", [(CONIC_DTYPE, 29), (EDGEL_DTYPE, 5421), (DESCRIPTOR_DTYPE, 60),
                                         (CONIC_DTYPE, 0), (EDGEL_DTYPE, 1)])
def test_a_serialised_cloud_reads_as_the_message(dtype: np.dtype, rows: int) -> None:
    msg = _cloud(dtype, rows, seed=rows, frame_id="cam/é")
    view = read_cloud(serialize_message(msg))
    assert isinstance(view, CloudView)
    assert (view.header.stamp.sec, view.header.stamp.nanosec, view.header.frame_id) == (
        msg.header.stamp.sec, msg.header.stamp.nanosec, "cam/é")
    assert (view.height, view.width, view.point_step, view.row_step, view.is_bigendian, view.is_dense) == (
        msg.height, msg.width, msg.point_step, msg.row_step, msg.is_bigendian, msg.is_dense)
    assert [(f.name, f.offset, f.datatype, f.count) for f in view.fields] == [
        (f.name, f.offset, f.datatype, f.count) for f in msg.fields]
    assert bytes(view.data) == bytes(msg.data)
    got, want = pointcloud2_to_structured(view), pointcloud2_to_structured(msg)
    assert got.dtype == want.dtype and got.tobytes() == want.tobytes()


def _cdr(msg: PointCloud2, little: bool) -> bytes:
    """``msg`` in plain CDR of either byte order, written field by field (the layout read_cloud reads)."""
    order = "<" if little else ">"
    out = bytearray(b"\x00\x01\x00\x00" if little else b"\x00\x00\x00\x00")

    def align(n: int) -> None:
        out.extend(b"\x00" * (-(len(out) - 4) % n))

    def u32(value: int, fmt: str = "I") -> None:
        align(4)
        out.extend(struct.pack(order + fmt, value))

    def string(text: str) -> None:
        raw = text.encode() + b"\x00"
        u32(len(raw))
        out.extend(raw)

    u32(msg.header.stamp.sec, "i")
    u32(msg.header.stamp.nanosec)
    string(msg.header.frame_id)
    u32(msg.height)
    u32(msg.width)
    u32(len(msg.fields))
    for field in msg.fields:
        string(field.name)
        u32(field.offset)
        out.append(field.datatype)
        u32(field.count)
    out.append(int(msg.is_bigendian))
    u32(msg.point_step)
    u32(msg.row_step)
    u32(len(msg.data))
    out.extend(bytes(msg.data))
    out.append(int(msg.is_dense))
    return bytes(out)


@pytest.mark.parametrize("frame_id", ["", "a", "ab", "abc", "abcd"])  # every alignment after the string
def test_the_hand_written_little_endian_cdr_has_rclpys_layout(frame_id: str) -> None:
    # The same length, and the same bytes where rclpy writes values (its alignment padding is not zeroed).
    msg = _cloud(CONIC_DTYPE, 7, frame_id=frame_id)
    ours, theirs = _cdr(msg, little=True), serialize_message(msg)
    assert len(ours) == len(theirs)
    assert ours[-1 - len(msg.data):] == theirs[-1 - len(msg.data):]


@pytest.mark.parametrize("little", [True, False])
def test_either_byte_order_of_the_encapsulation_reads_the_same_cloud(little: bool) -> None:
    msg = _cloud(EDGEL_DTYPE, 33, seed=3)
    msg.header.stamp.sec = -5  # a signed field read as signed
    view = read_cloud(_cdr(msg, little))
    assert isinstance(view, CloudView)
    assert (view.header.stamp.sec, view.header.stamp.nanosec) == (-5, msg.header.stamp.nanosec)
    assert pointcloud2_to_structured(view).tobytes() == pointcloud2_to_structured(msg).tobytes()


def test_a_view_of_the_data_copies_nothing() -> None:
    serialized = serialize_message(_cloud(EDGEL_DTYPE, 100))
    view = read_cloud(serialized)
    assert isinstance(view, CloudView) and view.data.obj is serialized


@pytest.mark.parametrize("keep", [0, 3, 10, 60, -2])
def test_bytes_that_end_early_are_refused(keep: int) -> None:
    serialized = serialize_message(_cloud(CONIC_DTYPE, 3))
    cut = serialized[:keep] if keep >= 0 else serialized[:len(serialized) + keep - 8 * 89]
    with pytest.raises(MessageFormatError, match="serialised point cloud"):
        read_cloud(cut)


def test_a_frame_id_that_is_not_utf8_is_refused() -> None:
    serialized = bytearray(serialize_message(_cloud(CONIC_DTYPE, 1, frame_id="abc")))
    serialized[16:19] = b"\xff\xfe\xfd"  # the frame_id's characters (after 4 + 8 + 4 bytes)
    with pytest.raises(MessageFormatError, match="not UTF-8"):
        read_cloud(bytes(serialized))


def test_a_field_count_beyond_the_bytes_is_refused() -> None:
    msg = _cloud(CONIC_DTYPE, 1, frame_id="abc")
    serialized = bytearray(serialize_message(msg))
    at = 4 + 8 + 4 + 4 + 8  # encapsulation, stamp, frame_id length and "abc\0", height and width
    serialized[at:at + 4] = struct.pack("<I", 10**6)
    with pytest.raises(MessageFormatError, match="claims 1000000 fields"):
        read_cloud(bytes(serialized))


def test_a_field_list_read_before_is_found_again_and_a_changed_one_is_read() -> None:
    first = _cloud(CONIC_DTYPE, 4, seed=1)
    again = _cloud(CONIC_DTYPE, 9, seed=2)
    changed = _cloud(CONIC_DTYPE, 4, seed=1)
    changed.fields[3].offset += 1  # the same names and count, one offset moved
    for msg in (first, again, changed, first):
        view = read_cloud(serialize_message(msg))
        assert [(f.name, f.offset, f.datatype, f.count) for f in view.fields] == [
            (f.name, f.offset, f.datatype, f.count) for f in msg.fields]
    big = read_cloud(_cdr(first, little=False))
    assert pointcloud2_to_structured(big).tobytes() == pointcloud2_to_structured(first).tobytes()


@pytest.mark.parametrize("frame_id", ["", "a", "ab", "abc", "abcd", "cam/é"])  # every alignment after the string
@pytest.mark.parametrize("dtype, rows", [(CONIC_DTYPE, 29), (EDGEL_DTYPE, 5421), (DESCRIPTOR_DTYPE, 60),
                                         (CONIC_DTYPE, 0), (np.dtype([("b", "u1")]), 3),
                                         (np.dtype([("v", ">f8", (2,)), ("k", "<i2")]), 4)])
def test_written_cloud_bytes_are_the_message_rclpy_serialises(dtype: np.dtype, rows: int, frame_id: str) -> None:
    table = _table(dtype, rows, seed=rows)
    header = Header(stamp=ns_to_stamp(1_700_000_123_456_789_012), frame_id=frame_id)
    msg = structured_to_pointcloud2(table, header)
    written = structured_to_cloud_bytes(table, header)
    # The same length, and the same message back (rclpy's alignment padding is not zeroed, so not its bytes).
    assert len(written) == len(serialize_message(msg))
    assert deserialize_message(written, PointCloud2) == msg
    view = read_cloud(written)
    assert isinstance(view, CloudView) and bytes(view.data) == bytes(msg.data)


def test_a_table_that_is_not_one_structured_row_list_cannot_be_written() -> None:
    from invariant_recognition.errors import InputError

    with pytest.raises(InputError, match="a table must be a 1-D structured array"):
        structured_to_cloud_bytes(np.zeros(3), None)
    with pytest.raises(InputError, match="has no PointField datatype"):
        structured_to_cloud_bytes(np.zeros(2, dtype=[("n", "<u8")]), None)
