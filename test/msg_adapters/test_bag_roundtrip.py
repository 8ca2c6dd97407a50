"""BagWriter → BagReader round trips: exact message equality, counts, times, every compression."""

from __future__ import annotations

import logging

import pytest
from sensor_msgs.msg import Image
from std_msgs.msg import String

from invariant_recognition.errors import BagError, InputError
from msg_adapters.bag import COMPRESSIONS, BagDirectoryWriter, BagReader, BagWriter, OfferedQos, read_bag_directory

from _bag_samples import sample_messages


@pytest.mark.parametrize("compression", sorted(COMPRESSIONS))
def test_round_trip_is_exact(tmp_path, compression):
    rows = sample_messages(5)
    path = tmp_path / f"rt_{compression}.mcap"
    with BagWriter(path, compression=compression, chunk_size=2048) as bag:
        for topic, msg, stamp in rows:
            bag.write(topic, msg, stamp)
    reader = BagReader(path)
    got = list(reader.messages())
    assert [(m.topic, m.log_time_ns) for m in got] == [(t, s) for t, _, s in rows]
    assert [m.deserialize() for m in got] == [msg for _, msg, _ in rows]
    assert all(m.publish_time_ns == m.log_time_ns for m in got)
    assert reader.compressions == {compression}
    assert reader.start_ns == rows[0][2]
    assert reader.duration_ns == rows[-1][2] - rows[0][2]
    assert reader.message_count == len(rows)
    assert {t.name: (t.type, t.count) for t in reader.topics()} == {
        "/camera/image_raw": ("sensor_msgs/msg/Image", 5),
        "/camera/camera_info": ("sensor_msgs/msg/CameraInfo", 5),
        "/chatter": ("std_msgs/msg/String", 5),
        "/conics": ("sensor_msgs/msg/PointCloud2", 5),
    }


def test_messages_filters_topics_and_time(tmp_path):
    rows = sample_messages(6)
    path = tmp_path / "filter.mcap"
    with BagWriter(path) as bag:
        for topic, msg, stamp in rows:
            bag.write(topic, msg, stamp)
    reader = BagReader(path)
    start = rows[8][2]  # first message of frame 2
    got = [(m.topic, m.log_time_ns) for m in reader.messages(["/chatter"], start_ns=start)]
    assert got == [(t, s) for t, _, s in rows if t == "/chatter" and s >= start]


def test_write_serialized_keeps_bytes_and_publish_time(tmp_path):
    from rclpy.serialization import serialize_message

    path = tmp_path / "raw.mcap"
    cdr = serialize_message(String(data="raw"))
    with BagWriter(path, compression="none") as bag:
        bag.add_topic("/raw", "std_msgs/msg/String", qos=OfferedQos(reliability="best_effort", depth=5))
        bag.write_serialized("/raw", "std_msgs/msg/String", cdr, 2_000, publish_time_ns=1_500)
    (msg,) = BagReader(path).messages()
    assert (msg.data, msg.log_time_ns, msg.publish_time_ns) == (cdr, 2_000, 1_500)
    assert msg.deserialize() == String(data="raw")
    (topic,) = BagReader(path).topics()
    assert topic.qos_profiles == (OfferedQos(reliability="best_effort", depth=5),)


def test_out_of_order_stamps_are_read_in_log_time_order(tmp_path):
    path = tmp_path / "order.mcap"
    stamps = [30, 10, 20, 50, 40]
    with BagWriter(path, chunk_size=64) as bag:
        for s in stamps:
            bag.write("/s", String(data=str(s)), s)
    reader = BagReader(path)
    assert [m.log_time_ns for m in reader.messages()] == sorted(stamps)
    assert (reader.start_ns, reader.end_ns) == (10, 50)


def test_empty_bag(tmp_path):
    path = tmp_path / "empty.mcap"
    with BagWriter(path):
        pass
    reader = BagReader(path)
    assert (reader.message_count, reader.duration_ns, reader.topics(), list(reader.messages())) == (0, 0, [], [])
    meta = reader.rosbag2_metadata()
    assert meta["message_count"] == 0 and meta["starting_time"]["nanoseconds_since_epoch"] == 2**63 - 1


def test_exception_in_with_block_still_finishes_the_file(tmp_path):
    path = tmp_path / "crash.mcap"
    with pytest.raises(RuntimeError, match="boom"):
        with BagWriter(path) as bag:
            bag.write("/chatter", String(data="before"), 5)
            raise RuntimeError("boom")
    reader = BagReader(path)  # raises BagCorruptError if the file was not finished
    assert [m.deserialize().data for m in reader.messages()] == ["before"]
    assert reader.damage is None


def test_unknown_type_is_skipped_with_a_warning(tmp_path, caplog):
    path = tmp_path / "unknown.mcap"
    with caplog.at_level(logging.WARNING):
        with BagWriter(path) as bag:
            bag.write_serialized("/mystery", "no_such_msgs/msg/Thing", b"\x00\x01\x00\x00", 1)
            bag.write("/chatter", String(data="known"), 2)
        reader = BagReader(path)
        got = [m.topic for m in reader.messages()]
    assert got == ["/chatter"]
    assert "skipping topic /mystery" in caplog.text
    assert [m.topic for m in reader.messages(skip_unknown_types=False)] == ["/mystery", "/chatter"]


def test_unknown_compression_is_refused(tmp_path):
    with pytest.raises(BagError, match="unknown compression 'bz2'"):
        BagWriter(tmp_path / "x.mcap", compression="bz2")


def test_topic_type_mismatch_is_refused(tmp_path):
    with BagWriter(tmp_path / "x.mcap") as bag:
        bag.write("/t", String(data="a"), 1)
        with pytest.raises(BagError, match="has type std_msgs/msg/String, cannot write a sensor_msgs/msg/Image"):
            bag.write("/t", Image(), 2)


def test_add_topic_with_another_type_is_refused(tmp_path):
    with BagWriter(tmp_path / "x.mcap") as bag:
        bag.add_topic("/t", "std_msgs/msg/String")
        with pytest.raises(BagError, match="already in .* with type std_msgs/msg/String"):
            bag.add_topic("/t", "sensor_msgs/msg/Image")


def test_negative_stamp_is_refused(tmp_path):
    with BagWriter(tmp_path / "x.mcap") as bag:
        with pytest.raises(InputError, match="stamp_ns must be in"):
            bag.write("/t", String(), -1)


def test_float_stamp_is_refused(tmp_path):
    with BagWriter(tmp_path / "x.mcap") as bag:
        with pytest.raises(InputError, match="integer number of nanoseconds, got 1.5"):
            bag.write("/t", String(), 1.5)


def test_write_after_close_is_refused(tmp_path):
    bag = BagWriter(tmp_path / "x.mcap")
    bag.close()
    with pytest.raises(BagError, match="already closed"):
        bag.write("/t", String(), 1)


def test_non_message_is_refused(tmp_path):
    with BagWriter(tmp_path / "x.mcap") as bag:
        with pytest.raises(BagError, match="is not a ROS 2 message type"):
            bag.write("/t", {"data": 1}, 1)


def test_bad_type_name_is_refused(tmp_path):
    with BagWriter(tmp_path / "x.mcap") as bag:
        with pytest.raises(BagError, match="not a ROS 2 message type name: 'String'"):
            bag.add_topic("/t", "String")


def test_bad_qos_argument_is_refused(tmp_path):
    with BagWriter(tmp_path / "x.mcap") as bag:
        with pytest.raises(InputError, match="qos must be None"):
            bag.add_topic("/t", "std_msgs/msg/String", qos=3)


def test_unwritable_path_is_refused(tmp_path):
    with pytest.raises(BagError, match="cannot create bag .*no_dir"):
        BagWriter(tmp_path / "no_dir" / "x.mcap")


def test_missing_bag_is_refused(tmp_path):
    with pytest.raises(BagError, match="cannot open bag .*absent.mcap"):
        BagReader(tmp_path / "absent.mcap")


def test_bad_on_damage_policy_is_refused(tmp_path):
    with pytest.raises(InputError, match="on_damage must be one of"):
        BagReader(tmp_path / "x.mcap", on_damage="ignore")


def test_directory_writer_lays_out_a_rosbag2_directory(tmp_path):
    with BagDirectoryWriter(tmp_path / "run") as bag:
        for i in range(3):
            bag.write("/chatter", String(data=f"n{i}"), 5_000 + i * 10)
    info = read_bag_directory(tmp_path / "run")
    assert info.files == (tmp_path / "run" / "run_0.mcap",)
    assert (info.message_count, info.start_ns, info.duration_ns) == (3, 5_000, 20)
    assert [(t.name, t.message_count) for t in info.topics] == [("/chatter", 3)]
    assert [m.deserialize().data for m in BagReader(tmp_path / "run").messages()] == ["n0", "n1", "n2"]


def test_directory_writer_refuses_an_existing_path(tmp_path):
    (tmp_path / "taken").mkdir()
    with pytest.raises(BagError, match="taken exists already; not overwriting it"):
        BagDirectoryWriter(tmp_path / "taken")
