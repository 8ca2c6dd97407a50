"""Our bags open in tools nobody here wrote (rosbags, mcap-ros2-support), and theirs open in ours."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap_ros2.reader import read_ros2_messages
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader as Rosbag2Reader
from rosbags.rosbag2 import StoragePlugin, Writer as Rosbag2Writer
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import String

from msg_adapters.bag import BagReader, BagWriter

from _bag_samples import sample_messages

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


@pytest.fixture(scope="module")
def our_bag(tmp_path_factory) -> tuple[Path, list]:
    rows = sample_messages(3)
    path = tmp_path_factory.mktemp("interop") / "ours.mcap"
    with BagWriter(path, compression="zstd", chunk_size=1024) as bag:
        for topic, msg, stamp in rows:
            bag.write(topic, msg, stamp)
    return path, rows


def _check_fields(topic: str, theirs, ours) -> None:
    """Compare a message decoded by another tool with the rclpy message we wrote."""
    if topic == "/camera/image_raw":
        assert (theirs.width, theirs.height, theirs.encoding) == (ours.width, ours.height, ours.encoding)
        assert bytes(theirs.data) == bytes(ours.data)
    elif topic == "/camera/camera_info":
        np.testing.assert_array_equal(np.asarray(theirs.k), np.asarray(ours.k))
        np.testing.assert_array_equal(np.asarray(theirs.d), np.asarray(ours.d))
        assert theirs.distortion_model == ours.distortion_model
    elif topic == "/chatter":
        assert theirs.data == ours.data
    else:
        assert [f.name for f in theirs.fields] == ["x", "y", "z"]
        assert bytes(theirs.data) == bytes(ours.data)
    if topic != "/chatter":
        assert (theirs.header.stamp.sec, theirs.header.stamp.nanosec, theirs.header.frame_id) == (
            ours.header.stamp.sec, ours.header.stamp.nanosec, ours.header.frame_id)


def test_rosbags_anyreader_decodes_our_bag(our_bag):
    path, rows = our_bag
    with AnyReader([path], default_typestore=TYPESTORE) as reader:
        got = [(c.topic, c.msgtype, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]
        assert reader.message_count == len(rows)
        assert reader.duration == rows[-1][2] - rows[0][2] + 1  # rosbags counts the end inclusively
    assert [(t, s) for t, _, s in rows] == [(t, s) for t, _, s, _ in got]
    for (topic, msg, _), (_, msgtype, _, decoded) in zip(rows, got):
        assert msgtype == type_name(msg)
        _check_fields(topic, decoded, msg)


def type_name(msg) -> str:
    module = type(msg).__module__.split(".")
    return f"{module[0]}/{module[1]}/{type(msg).__name__}"


def test_rosbags_reader_sees_qos_and_type_hash(our_bag):
    path, _ = our_bag
    with Rosbag2Reader(path) as reader:
        conns = {c.topic: c for c in reader.connections}
    image = conns["/camera/image_raw"]
    assert image.msgtype == "sensor_msgs/msg/Image"
    assert image.ext.serialization_format == "cdr"
    (qos,) = image.ext.offered_qos_profiles
    assert (qos.depth, qos.reliability.name, qos.durability.name, qos.deadline.sec) == (10, "RELIABLE", "VOLATILE", 9223372036)


def test_topic_type_hash_is_the_rihs01_rosbags_computes(our_bag):
    """rosbags computes RIHS01 from the type description itself: an independent check of the hash we store."""
    path, rows = our_bag
    hashes = BagReader(path).type_hashes()
    assert hashes == {topic: TYPESTORE.hash_rihs01(type_name(msg)) for topic, msg, _ in rows}


def test_rosbags_typestore_parses_our_schemas(our_bag):
    """The ros2msg definitions we store are what rosbags' msg parser builds types from."""
    from mcap.reader import make_reader
    from rosbags.typesys import get_types_from_msg

    path, _ = our_bag
    with open(path, "rb") as stream:
        schemas = make_reader(stream).get_summary().schemas.values()
    for schema in schemas:
        assert schema.encoding == "ros2msg"
        root = schema.data.decode().split("=" * 80)[0]
        types = get_types_from_msg(root, schema.name)
        assert schema.name in types


def test_mcap_ros2_decodes_our_bag(our_bag):
    path, rows = our_bag
    decoded = list(read_ros2_messages(str(path)))
    assert [(m.channel.topic, m.log_time_ns) for m in decoded] == [(t, s) for t, _, s in rows]
    for (topic, msg, _), got in zip(rows, decoded):
        assert got.schema.name == type_name(msg)
        _check_fields(topic, got.ros_msg, msg)


def test_we_read_a_bag_written_by_rosbags(tmp_path):
    bag_dir = tmp_path / "rosbags_bag"
    strings = TYPESTORE.types["std_msgs/msg/String"]
    with Rosbag2Writer(bag_dir, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=TYPESTORE)
        for i in range(4):
            writer.write(conn, 1_000 + i * 250, TYPESTORE.serialize_cdr(strings(data=f"n{i}"), "std_msgs/msg/String"))
    for path in (bag_dir, next(bag_dir.glob("*.mcap"))):
        reader = BagReader(path)
        assert [(t.name, t.type, t.count) for t in reader.topics()] == [("/chatter", "std_msgs/msg/String", 4)]
        got = [(m.log_time_ns, m.deserialize()) for m in reader.messages()]
        assert got == [(1_000 + i * 250, String(data=f"n{i}")) for i in range(4)]
        assert (reader.start_ns, reader.duration_ns) == (1_000, 750)
