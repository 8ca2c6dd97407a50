"""``descriptors`` clouds: exact round trips of every kind, one test per rejection."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2

from invariant_recognition.invariants.descriptor import Descriptor, DescriptorKind
from invariant_recognition.errors import MessageFormatError
from msg_adapters.descriptors import (DESCRIPTOR_DTYPE, UNUSED_FEATURE, descriptors_to_pointcloud2,
                                      pointcloud2_to_descriptors)
from msg_adapters.pointcloud import pointcloud2_to_structured, structured_to_pointcloud2

DESCRIPTORS = [
    Descriptor(DescriptorKind.CONIC_PAIR, (0, 3), (4.47, 5.46, 9.93, 4.47 * 5.46), (0.01, 0.02, 0.03, 0.04), (10.5, 20.25)),
    Descriptor(DescriptorKind.FIVE_POINTS, (1, 2, 3, 4, 5), (0.25, -1.5)),
    Descriptor(DescriptorKind.CROSS_RATIO, (7, 8, 9, 10), (1.0 / 3.0,), (1e-3,), (1.0, 2.0)),
]


def _table() -> np.ndarray:
    return pointcloud2_to_structured(descriptors_to_pointcloud2(None, DESCRIPTORS)).copy()


def test_descriptors_round_trip_exactly_through_cdr() -> None:
    msg = deserialize_message(serialize_message(descriptors_to_pointcloud2(None, DESCRIPTORS)), PointCloud2)
    back = pointcloud2_to_descriptors(msg)
    assert [d.kind for d in back] == [d.kind for d in DESCRIPTORS]
    assert [d.features for d in back] == [d.features for d in DESCRIPTORS]
    assert [d.values for d in back] == [d.values for d in DESCRIPTORS]
    for a, b in zip(DESCRIPTORS, back):
        np.testing.assert_array_equal(a.sigmas, b.sigmas)  # NaN where unknown, kept
        np.testing.assert_allclose(a.position, b.position, rtol=1e-7)  # float32 display position


def _many() -> list[Descriptor]:
    """A frame's worth of descriptors: 60 conic pairs, then the other kinds, then conic pairs again."""
    rng = np.random.default_rng(5)
    pairs = [Descriptor(DescriptorKind.CONIC_PAIR, (int(i), int(i) + 1 + int(j)), tuple(rng.normal(3.0, 1.0, 4)),
                        tuple(rng.uniform(0.0, 0.1, 4)), tuple(rng.uniform(0.0, 640.0, 2)))
             for i, j in rng.integers(0, 40, (80, 2))]
    return pairs[:60] + DESCRIPTORS + pairs[60:]


def test_many_descriptors_of_one_shape_come_back_equal_with_their_own_values() -> None:
    many = _many()
    back = pointcloud2_to_descriptors(deserialize_message(serialize_message(descriptors_to_pointcloud2(None, many)),
                                                          PointCloud2))
    assert len(back) == len(many)
    for a, b in zip(many, back):
        assert type(b) is Descriptor and b.kind is a.kind
        assert (b.features, b.values) == (a.features, a.values)
        assert all(type(f) is int for f in b.features) and all(type(v) is float for v in b.values + b.sigmas)
        np.testing.assert_array_equal(a.sigmas, b.sigmas)
        np.testing.assert_allclose(a.position, b.position, rtol=1e-7)  # float32 display position
    assert len({id(d.values) for d in back}) == len(back)  # no row shares another's values


def test_a_bad_row_among_many_of_one_shape_is_refused_by_its_number() -> None:
    table = pointcloud2_to_structured(descriptors_to_pointcloud2(None, _many())).copy()
    table["values"][37, 0] = math.inf
    with pytest.raises(MessageFormatError, match="descriptors row 37 has non-finite invariant values"):
        pointcloud2_to_descriptors(structured_to_pointcloud2(table))
    table["values"][37, 0] = 1.0
    table["n_features"][41] = 3
    with pytest.raises(MessageFormatError, match="descriptors row 41: CONIC_PAIR takes 2 features, got 3"):
        pointcloud2_to_descriptors(structured_to_pointcloud2(table))


def test_unused_slots_are_marked() -> None:
    row = _table()[0]
    assert (row["n_features"], row["n_values"]) == (2, 4)
    assert list(row["features"][2:]) == [UNUSED_FEATURE] * 3
    assert row["z"] == 0.0


def test_non_finite_values_are_refused() -> None:
    table = _table()
    table["values"][0, 1] = math.nan
    with pytest.raises(MessageFormatError, match="descriptors row 0 has non-finite invariant values"):
        pointcloud2_to_descriptors(structured_to_pointcloud2(table))


def test_counts_that_disagree_with_the_kind_are_refused() -> None:
    table = _table()
    table["n_features"][0] = 3
    with pytest.raises(MessageFormatError, match="descriptors row 0: CONIC_PAIR takes 2 features, got 3"):
        pointcloud2_to_descriptors(structured_to_pointcloud2(table))


def test_counts_beyond_the_layout_are_refused() -> None:
    table = _table()
    table["n_values"][1] = 9
    with pytest.raises(MessageFormatError, match="descriptors row 1 claims 5 features and 9 values"):
        pointcloud2_to_descriptors(structured_to_pointcloud2(table))


def test_an_unknown_kind_is_refused() -> None:
    table = _table()
    table["kind"][2] = 42
    with pytest.raises(MessageFormatError, match="descriptors row 2: 42 is not a valid DescriptorKind"):
        pointcloud2_to_descriptors(structured_to_pointcloud2(table))


def test_a_cloud_without_the_descriptor_fields_is_refused() -> None:
    table = np.zeros(1, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    with pytest.raises(MessageFormatError, match="lacks field"):
        pointcloud2_to_descriptors(structured_to_pointcloud2(table))


def test_a_cloud_with_other_slot_counts_is_refused() -> None:
    table = np.zeros(1, dtype=[("kind", "u1"), ("n_features", "u1"), ("n_values", "u1"), ("features", "<u4", (2,)),
                               ("values", "<f8", (4,)), ("sigmas", "<f8", (4,))])
    with pytest.raises(MessageFormatError, match="descriptors cloud field 'features' has count 2, expected 5"):
        pointcloud2_to_descriptors(structured_to_pointcloud2(table))


def test_a_count_field_of_float_type_is_refused() -> None:
    layout = [(n, "<f4") if n == "n_values" else (n, DESCRIPTOR_DTYPE[n].base.str, DESCRIPTOR_DTYPE[n].shape)
              for n in DESCRIPTOR_DTYPE.names]
    table = np.zeros(1, dtype=layout)
    with pytest.raises(MessageFormatError, match="field 'n_values' is of type float32, expected an integer type"):
        pointcloud2_to_descriptors(structured_to_pointcloud2(table))


def test_the_serialised_descriptors_are_the_message_rclpy_serialises() -> None:
    from std_msgs.msg import Header

    from msg_adapters.cloud_cdr import read_cloud
    from msg_adapters.descriptors import descriptors_to_cloud_bytes

    header = Header(frame_id="cam")
    header.stamp.sec, header.stamp.nanosec = 7, 11
    for given in (DESCRIPTORS, _many(), []):
        written = descriptors_to_cloud_bytes(header, given)
        assert deserialize_message(written, PointCloud2) == descriptors_to_pointcloud2(header, given)
        # repr: NaN sigmas compare unequal to themselves, their text does not.
        assert repr(pointcloud2_to_descriptors(read_cloud(written))) == repr(pointcloud2_to_descriptors(
            descriptors_to_pointcloud2(header, given)))
