"""The sample messages of :mod:`_bag_samples` differ per index and survive CDR."""

from __future__ import annotations

from _bag_samples import camera_info, image, pointcloud, string


def test_samples_differ_per_index_and_survive_cdr():
    from rclpy.serialization import deserialize_message, serialize_message

    for make in (image, camera_info, string, pointcloud):
        a, b = make(0), make(1)
        assert a != b
        assert deserialize_message(serialize_message(a), type(a)) == a
