"""Structured arrays ⇄ PointCloud2: exact round trips, foreign layouts, one test per rejection."""

from __future__ import annotations

import array
import struct

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

from invariant_recognition.errors import InputError, MessageFormatError
from msg_adapters.pointcloud import pointcloud2_to_structured, structured_to_pointcloud2

RNG = np.random.default_rng(7)

#: The ``conics`` table's leading fields (msg_adapters.conics).
CONICS = np.dtype(
    [("x", "f4"), ("y", "f4"), ("z", "f4")]
    + [(name, "f8") for name in "abcdef"]
    + [("rms", "f4"), ("support", "u4"), ("curve_id", "u4")]
)


def _through_cdr(msg: PointCloud2) -> PointCloud2:
    return deserialize_message(serialize_message(msg), PointCloud2)


def _random_table(dtype: np.dtype, n: int) -> np.ndarray:
    table = np.zeros(n, dtype=dtype)
    for name in dtype.names:
        column = table[name]
        if column.dtype.kind == "f":
            column[...] = RNG.normal(0.0, 100.0, column.shape)
        else:
            info = np.iinfo(column.dtype)
            column[...] = RNG.integers(info.min, info.max, column.shape, endpoint=True)
    return table


def _cloud(fields: list[tuple[str, int, int, int]], point_step: int, width: int, data: bytes,
           height: int = 1, row_step: int | None = None, big: bool = False) -> PointCloud2:
    msg = PointCloud2(
        height=height, width=width, point_step=point_step, is_bigendian=big,
        row_step=point_step * width if row_step is None else row_step,
        fields=[PointField(name=n, offset=o, datatype=t, count=c) for n, o, t, c in fields],
    )
    msg.data = array.array("B", data)
    return msg


def test_conics_table_round_trips_exactly_and_reads_without_copy() -> None:
    table = _random_table(CONICS, 25)
    header = Header(frame_id="camera_optical_frame")
    header.stamp.sec = 42
    msg = _through_cdr(structured_to_pointcloud2(table, header))
    assert (msg.height, msg.width, msg.point_step, msg.row_step) == (1, 25, 72, 72 * 25)
    assert not msg.is_bigendian and msg.is_dense
    assert (msg.header.frame_id, msg.header.stamp.sec) == ("camera_optical_frame", 42)
    layout = [(f.name, f.offset, f.datatype, f.count) for f in msg.fields]
    assert layout == (
        [("x", 0, PointField.FLOAT32, 1), ("y", 4, PointField.FLOAT32, 1), ("z", 8, PointField.FLOAT32, 1)]
        + [(name, 12 + 8 * i, PointField.FLOAT64, 1) for i, name in enumerate("abcdef")]
        + [("rms", 60, PointField.FLOAT32, 1), ("support", 64, PointField.UINT32, 1),
           ("curve_id", 68, PointField.UINT32, 1)]
    )
    out = pointcloud2_to_structured(msg)
    assert out.dtype.names == CONICS.names and out.shape == (25,)
    for name in CONICS.names:
        assert out[name].dtype == CONICS[name] and np.array_equal(out[name], table[name])
    assert np.shares_memory(out, msg.data)


def test_every_datatype_and_sub_array_fields_round_trip() -> None:
    dtype = np.dtype([
        ("i8", "i1"), ("u8", "u1"), ("i16", "i2"), ("u16", "u2"), ("i32", "i4"),
        ("u32", "u4"), ("f32", "f4"), ("f64", "f8"), ("invariants", "f8", (3,)), ("ids", "u2", (2,)),
    ])
    table = _random_table(dtype, 9)
    msg = _through_cdr(structured_to_pointcloud2(table))
    counts = {f.name: (f.datatype, f.count) for f in msg.fields}
    assert counts["invariants"] == (PointField.FLOAT64, 3) and counts["ids"] == (PointField.UINT16, 2)
    assert [counts[n][0] for n in dtype.names[:8]] == list(range(1, 9))  # INT8 .. FLOAT64
    out = pointcloud2_to_structured(msg)
    for name in dtype.names:
        assert out[name].shape == table[name].shape and np.array_equal(out[name], table[name])


def test_aligned_dtype_keeps_its_padding_in_point_step() -> None:
    dtype = np.dtype([("kind", "u1"), ("value", "f8")], align=True)
    table = _random_table(dtype, 4)
    msg = structured_to_pointcloud2(table)
    assert msg.point_step == 16 and [f.offset for f in msg.fields] == [0, 8]
    out = pointcloud2_to_structured(msg)
    assert np.array_equal(out["kind"], table["kind"]) and np.array_equal(out["value"], table["value"])


def test_big_endian_array_is_written_little_endian() -> None:
    table = _random_table(np.dtype([("a", ">f8"), ("b", ">u4")]), 3)
    msg = structured_to_pointcloud2(table)
    assert not msg.is_bigendian
    assert struct.unpack_from("<d", bytes(msg.data), 0)[0] == table["a"][0]
    assert np.array_equal(pointcloud2_to_structured(msg)["b"], table["b"])


def test_empty_table_is_a_valid_cloud() -> None:
    msg = _through_cdr(structured_to_pointcloud2(np.zeros(0, CONICS)))
    assert (msg.width, msg.row_step, len(msg.data)) == (0, 0, 0) and len(msg.fields) == 12
    out = pointcloud2_to_structured(msg)
    assert out.shape == (0,) and out.dtype.names == CONICS.names


def test_non_finite_floats_clear_is_dense() -> None:
    table = _random_table(CONICS, 3)
    table["rms"][1] = np.nan
    assert not structured_to_pointcloud2(table).is_dense


def test_pcl_style_cloud_with_gaps_and_padded_rows() -> None:
    # PCL's PointXYZRGB: x, y, z at 0, 4, 8, rgb at 16, point_step 32; here 2 rows of 3
    # points with 8 bytes of padding after each row.
    points = [(float(i), 2.0 * i, -0.5 * i, 1000.0 + i) for i in range(6)]
    rows = []
    for r in range(2):
        row = b"".join(struct.pack("<3f4xf12x", *p) for p in points[3 * r:3 * r + 3])
        rows.append(row + b"\xab" * 8)
    fields = [("x", 0, PointField.FLOAT32, 1), ("y", 4, PointField.FLOAT32, 1),
              ("z", 8, PointField.FLOAT32, 1), ("rgb", 16, PointField.FLOAT32, 1)]
    msg = _through_cdr(_cloud(fields, 32, 3, b"".join(rows), height=2, row_step=3 * 32 + 8))
    out = pointcloud2_to_structured(msg)
    assert out.shape == (6,) and out.dtype.itemsize == 32
    assert [tuple(map(float, row)) for row in out[["x", "y", "z", "rgb"]]] == points


def test_big_endian_cloud_comes_back_in_native_order() -> None:
    values = [(1.25, 70000, -3), (-2.5, 1, 300)]
    data = b"".join(struct.pack(">dIh2x", *v) for v in values)
    fields = [("v", 0, PointField.FLOAT64, 1), ("n", 8, PointField.UINT32, 1), ("s", 12, PointField.INT16, 1)]
    out = pointcloud2_to_structured(_cloud(fields, 16, 2, data, big=True))
    assert all(out.dtype[name].isnative for name in ("v", "n", "s"))
    assert [tuple(row) for row in out.tolist()] == values


# --- pointcloud2_to_structured rejections --------------------------------------------------


def test_rejects_data_length_mismatch() -> None:
    with pytest.raises(MessageFormatError, match=r"23 bytes, expected row_step\*height = 24\*1 = 24"):
        pointcloud2_to_structured(_cloud([("x", 0, PointField.FLOAT64, 1)], 8, 3, bytes(23)))


def test_rejects_field_beyond_point_step() -> None:
    with pytest.raises(MessageFormatError, match="'y' .*ends at byte 12, beyond point_step 8"):
        pointcloud2_to_structured(
            _cloud([("x", 0, PointField.FLOAT32, 1), ("y", 4, PointField.FLOAT64, 1)], 8, 1, bytes(8))
        )


def test_rejects_sub_array_beyond_point_step() -> None:
    with pytest.raises(MessageFormatError, match=r"'inv' \(offset 0, 3 x float64\) ends at byte 24, beyond point_step 16"):
        pointcloud2_to_structured(_cloud([("inv", 0, PointField.FLOAT64, 3)], 16, 1, bytes(16)))


def test_rejects_unknown_datatype() -> None:
    with pytest.raises(MessageFormatError, match="'x' has unknown datatype 9"):
        pointcloud2_to_structured(_cloud([("x", 0, 9, 1)], 8, 1, bytes(8)))


def test_rejects_duplicate_field_name() -> None:
    with pytest.raises(MessageFormatError, match="duplicate field name 'x'"):
        pointcloud2_to_structured(
            _cloud([("x", 0, PointField.FLOAT32, 1), ("x", 4, PointField.FLOAT32, 1)], 8, 1, bytes(8))
        )


def test_rejects_empty_field_name() -> None:
    with pytest.raises(MessageFormatError, match="field with an empty name"):
        pointcloud2_to_structured(_cloud([("", 0, PointField.FLOAT32, 1)], 4, 1, bytes(4)))


def test_rejects_zero_count() -> None:
    with pytest.raises(MessageFormatError, match="'x' has count 0"):
        pointcloud2_to_structured(_cloud([("x", 0, PointField.FLOAT32, 0)], 4, 1, bytes(4)))


def test_rejects_row_step_smaller_than_a_row() -> None:
    with pytest.raises(MessageFormatError, match=r"row_step 10 is smaller than width\*point_step = 3\*4 = 12"):
        pointcloud2_to_structured(_cloud([("x", 0, PointField.FLOAT32, 1)], 4, 3, bytes(20), height=2, row_step=10))


# --- structured_to_pointcloud2 rejections --------------------------------------------------


def test_rejects_plain_array() -> None:
    with pytest.raises(InputError, match=r"1-D structured array, got shape \(3,\) dtype float64"):
        structured_to_pointcloud2(np.zeros(3))


def test_rejects_two_dimensional_table() -> None:
    with pytest.raises(InputError, match=r"1-D structured array, got shape \(2, 2\)"):
        structured_to_pointcloud2(np.zeros((2, 2), CONICS))


def test_rejects_field_type_without_pointfield_datatype() -> None:
    with pytest.raises(InputError, match="field 'id' of type uint64 has no PointField datatype"):
        structured_to_pointcloud2(np.zeros(2, [("x", "f4"), ("id", "u8")]))
