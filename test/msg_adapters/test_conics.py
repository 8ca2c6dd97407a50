"""``conics`` and ``~/edges`` clouds: exact round trips of real detections, one test per rejection."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header

from invariant_recognition.detection.detector import detect_conics
from invariant_recognition.detection.edges import INDEX_MAP_PAD, detect_edges
from invariant_recognition.errors import GeometryError, MessageFormatError
from invariant_recognition.frame import describe
from msg_adapters.conics import (
    CONIC_DTYPE,
    EDGEL_DTYPE,
    conics_to_pointcloud2,
    edgels_to_pointcloud2,
    pointcloud2_to_conics,
    pointcloud2_to_edgel_rows,
    pointcloud2_to_edgels,
)
from msg_adapters.pointcloud import pointcloud2_to_structured, structured_to_pointcloud2


def _image() -> np.ndarray:
    """Two filled ellipses on grey, 160x120 px."""
    img = np.full((120, 160), 60, np.uint8)
    cv2.ellipse(img, (55, 60), (30, 20), 15, 0, 360, 200, -1, cv2.LINE_AA)
    cv2.ellipse(img, (118, 58), (18, 26), -20, 0, 360, 170, -1, cv2.LINE_AA)
    return img


@pytest.fixture(scope="module")
def found():
    return detect_conics(_image())


def _cdr(msg: PointCloud2) -> PointCloud2:
    return deserialize_message(serialize_message(msg), PointCloud2)


def test_conics_round_trip_exactly_and_give_the_same_descriptors(found) -> None:
    assert len(found.conics) >= 2
    header = Header(frame_id="cam")
    header.stamp.sec, header.stamp.nanosec = 12, 345
    msg = _cdr(conics_to_pointcloud2(header, found.conics))
    assert (msg.header.frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec) == ("cam", 12, 345)
    back = pointcloud2_to_conics(msg)
    assert len(back) == len(found.conics)
    for a, b in zip(found.conics, back):
        np.testing.assert_array_equal(a.matrix, b.matrix)  # a..f in float64: bit-exact
        np.testing.assert_array_equal(a.covariance, b.covariance)
        assert (a.support, a.curve_id, a.kind) == (b.support, b.curve_id, b.kind)
        assert b.rms == pytest.approx(a.rms, rel=1e-6)  # float32 field
    expected = describe(found.conics)
    assert expected and describe(back) == expected


def test_conic_centres_are_the_ellipse_centres(found) -> None:
    table = pointcloud2_to_structured(conics_to_pointcloud2(None, found.conics))
    for row, conic in zip(table, found.conics):
        assert (row["x"], row["y"], row["z"]) == pytest.approx((conic.ellipse.cx, conic.ellipse.cy, 0.0), abs=1e-4)


def test_conics_without_an_ellipse_get_their_centre_or_nan(found) -> None:
    # A hyperbola (centre (3, -2)) and a parabola (no centre) among real ellipses.
    hyperbola = np.array([[1.0, 0.0, -3.0], [0.0, -1.0, -2.0], [-3.0, -2.0, 4.0]])
    parabola = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -0.5], [0.0, -0.5, 0.0]])
    extra = [dataclasses.replace(found.conics[0], matrix=m / np.linalg.norm(m), ellipse=None, kind="invariant_fit")
             for m in (hyperbola, parabola)]
    conics = [found.conics[0], *extra, found.conics[1]]
    table = pointcloud2_to_structured(conics_to_pointcloud2(None, conics))
    assert (table["x"][1], table["y"][1]) == pytest.approx((3.0, -2.0), abs=1e-6)
    assert math.isnan(table["x"][2]) and math.isnan(table["y"][2])
    for k in (0, 3):
        assert (table["x"][k], table["y"][k]) == pytest.approx((conics[k].ellipse.cx, conics[k].ellipse.cy), abs=1e-4)
    back = pointcloud2_to_conics(_cdr(conics_to_pointcloud2(None, conics)))
    for a, b in zip(conics, back):
        np.testing.assert_array_equal(a.matrix, b.matrix)
    assert [b.kind for b in back] == ["exact", "invariant_fit", "invariant_fit", "exact"]


def test_a_non_finite_conic_matrix_cannot_be_written(found) -> None:
    bad = dataclasses.replace(found.conics[0], matrix=np.full((3, 3), np.nan))
    with pytest.raises(GeometryError, match="NaN or infinite"):
        conics_to_pointcloud2(None, [found.conics[0], bad])


def test_a_cloud_with_only_the_design_fields_reads_as_exact_conics(found) -> None:
    full = pointcloud2_to_structured(conics_to_pointcloud2(None, found.conics))
    names = [n for n in CONIC_DTYPE.names if n not in ("kind", "cov")]
    slim = np.zeros(len(full), dtype=[(n, CONIC_DTYPE[n]) for n in names])
    for n in names:
        slim[n] = full[n]
    back = pointcloud2_to_conics(structured_to_pointcloud2(slim))
    assert all(c.kind == "exact" and np.all(np.isnan(c.covariance)) for c in back)
    np.testing.assert_array_equal(back[0].matrix, found.conics[0].matrix)


def _table(found) -> np.ndarray:
    return pointcloud2_to_structured(conics_to_pointcloud2(None, found.conics)).copy()


def test_nan_coefficients_are_refused(found) -> None:
    table = _table(found)
    table["d"][1] = math.nan
    with pytest.raises(MessageFormatError, match="conics row 1 has non-finite coefficients"):
        pointcloud2_to_conics(structured_to_pointcloud2(table))


def test_an_all_zero_conic_is_refused(found) -> None:
    table = _table(found)
    for n in "abcdef":
        table[n][0] = 0.0
    with pytest.raises(MessageFormatError, match="conics row 0 has all coefficients zero"):
        pointcloud2_to_conics(structured_to_pointcloud2(table))


def test_an_unknown_conic_kind_is_refused(found) -> None:
    table = _table(found)
    table["kind"][0] = 9
    with pytest.raises(MessageFormatError, match="conics row 0 has unknown kind 9"):
        pointcloud2_to_conics(structured_to_pointcloud2(table))


def _with_field(layout: np.dtype, name: str, spec: tuple) -> np.dtype:
    """``layout`` with field ``name`` of another type or count, ``spec`` as in a dtype list: (type,) or (type, shape)."""
    return np.dtype([(n, *spec) if n == name else (n, layout[n].base.str, layout[n].shape) for n in layout.names])


def test_a_coefficient_of_count_three_is_refused() -> None:
    table = np.ones(2, dtype=_with_field(CONIC_DTYPE, "c", ("<f8", (3,))))
    with pytest.raises(MessageFormatError, match="conics cloud field 'c' has count 3, expected 1"):
        pointcloud2_to_conics(structured_to_pointcloud2(table))


def test_a_curve_id_of_float_type_is_refused() -> None:
    table = np.ones(2, dtype=_with_field(CONIC_DTYPE, "curve_id", ("<f4",)))
    with pytest.raises(MessageFormatError, match="field 'curve_id' is of type float32, expected an integer type"):
        pointcloud2_to_conics(structured_to_pointcloud2(table))


def test_edgel_pixels_of_count_two_are_refused() -> None:
    table = np.ones(2, dtype=_with_field(EDGEL_DTYPE, "px", ("<u2", (2,))))
    with pytest.raises(MessageFormatError, match="edges cloud field 'px' has count 2, expected 1"):
        pointcloud2_to_edgel_rows(structured_to_pointcloud2(table))


def test_a_conics_cloud_without_coefficients_is_refused() -> None:
    table = np.zeros(2, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    with pytest.raises(MessageFormatError, match="lacks field"):
        pointcloud2_to_conics(structured_to_pointcloud2(table))


def test_edgels_round_trip_exactly() -> None:
    edgels = detect_edges(_image())
    back = pointcloud2_to_edgels(_cdr(edgels_to_pointcloud2(None, edgels)), edgels.index_map.shape)
    np.testing.assert_array_equal(back.positions, edgels.positions)
    np.testing.assert_array_equal(back.normals, edgels.normals)
    np.testing.assert_array_equal(back.pixels, edgels.pixels)
    np.testing.assert_array_equal(back.index_map, edgels.index_map)
    np.testing.assert_allclose(back.magnitude, edgels.magnitude, rtol=1e-6)


def test_edgel_rows_read_without_the_image_size_give_the_same_edgels() -> None:
    # What the recognizer does: read the cloud on arrival, make the edge map once camera_info gives the size.
    edgels = detect_edges(_image())
    msg = _cdr(edgels_to_pointcloud2(None, edgels))
    rows = pointcloud2_to_edgel_rows(msg)
    back, direct = rows.edgels(edgels.index_map.shape), pointcloud2_to_edgels(msg, edgels.index_map.shape)
    for name in ("positions", "normals", "pixels", "index_map", "magnitude"):
        np.testing.assert_array_equal(getattr(back, name), getattr(direct, name))
    np.testing.assert_array_equal(back.index_map, edgels.index_map)
    # The edge map is made inside verification's border: no second image-sized copy for it.
    assert np.shares_memory(back.padded_index_map(INDEX_MAP_PAD), back.index_map)
    with pytest.raises(MessageFormatError, match="outside the 100x100 image"):
        rows.edgels((100, 100))
    with pytest.raises(MessageFormatError, match="need an image size"):
        rows.edgels((120, 0))


def test_an_empty_edges_cloud_reads_as_no_edgels() -> None:
    table = pointcloud2_to_structured(edgels_to_pointcloud2(None, detect_edges(_image())))[:0]
    edgels = pointcloud2_to_edgel_rows(structured_to_pointcloud2(table)).edgels((120, 160))
    assert edgels.positions.shape == (0, 2) and edgels.pixels.shape == (0, 2) and len(edgels.magnitude) == 0
    assert edgels.index_map.shape == (120, 160) and np.all(edgels.index_map == -1)


def test_an_edgel_outside_the_image_is_refused() -> None:
    edgels = detect_edges(_image())
    with pytest.raises(MessageFormatError, match="outside the 100x100 image"):
        pointcloud2_to_edgels(edgels_to_pointcloud2(None, edgels), (100, 100))


def test_non_finite_edgels_are_refused() -> None:
    table = pointcloud2_to_structured(edgels_to_pointcloud2(None, detect_edges(_image()))).copy()
    table["nx"][3] = math.inf
    with pytest.raises(MessageFormatError, match="non-finite positions or normals"):
        pointcloud2_to_edgels(structured_to_pointcloud2(table), (120, 160))


def test_an_edges_cloud_without_normals_is_refused() -> None:
    table = np.zeros(1, dtype=[("u", "f8"), ("v", "f8")])
    with pytest.raises(MessageFormatError, match="lacks field"):
        pointcloud2_to_edgels(structured_to_pointcloud2(table), (10, 10))


def test_edges_need_an_image_size() -> None:
    with pytest.raises(MessageFormatError, match="need an image size"):
        pointcloud2_to_edgels(edgels_to_pointcloud2(None, detect_edges(_image())), (0, 160))


def test_the_serialised_conics_and_edges_are_the_messages_rclpy_serialises(found) -> None:
    from msg_adapters.cloud_cdr import read_cloud
    from msg_adapters.conics import conics_to_cloud_bytes, edgels_to_cloud_bytes

    header = Header(frame_id="camera_optical_frame")
    header.stamp.sec, header.stamp.nanosec = 1_700_000_000, 999_999_999
    written = conics_to_cloud_bytes(header, found.conics)
    assert deserialize_message(written, PointCloud2) == conics_to_pointcloud2(header, found.conics)
    back = pointcloud2_to_conics(read_cloud(written))
    for a, b in zip(found.conics, back, strict=True):
        np.testing.assert_array_equal(a.matrix, b.matrix)
    edgels = detect_edges(_image())
    for given in (edgels, dataclasses.replace(edgels, positions=edgels.positions[:0], pixels=edgels.pixels[:0],
                                              normals=edgels.normals[:0], magnitude=edgels.magnitude[:0])):
        written = edgels_to_cloud_bytes(None, given)
        assert deserialize_message(written, PointCloud2) == edgels_to_pointcloud2(None, given)
        assert len(written) == len(serialize_message(edgels_to_pointcloud2(None, given)))
    assert deserialize_message(conics_to_cloud_bytes(header, []), PointCloud2) == conics_to_pointcloud2(header, [])
