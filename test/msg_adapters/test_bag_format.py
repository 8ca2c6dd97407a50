"""The bytes on disk are what rosbag2's MCAP storage plugin (Jazzy) writes.

Checked with the mcap library directly: Header profile, ros2msg schemas built
from the share directory's .msg files, channel metadata (offered_qos_profiles
in rosbag2 Jazzy's YAML, topic_type_hash), Statistics, and the rosbag2
metadata record.
"""

from __future__ import annotations

import pytest
import yaml
from mcap.reader import make_reader
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from std_msgs.msg import String

from invariant_recognition.errors import BagError
from msg_adapters.bag import BagWriter, OfferedQos, message_definition, qos_profiles_from_yaml, qos_profiles_to_yaml
from msg_adapters.bag.qos import INFINITE_NS, playback_qos, recording_qos
from msg_adapters.bag.schema import share_directory

from _bag_samples import image

DELIMITER = "=" * 80


def _msg_file(package: str, name: str) -> str:
    return (share_directory(package) / "msg" / f"{name}.msg").read_text()


def test_image_definition_is_root_then_dependencies_depth_first():
    expected = (
        _msg_file("sensor_msgs", "Image")
        + f"\n{DELIMITER}\nMSG: std_msgs/Header\n" + _msg_file("std_msgs", "Header")
        + f"\n{DELIMITER}\nMSG: builtin_interfaces/Time\n" + _msg_file("builtin_interfaces", "Time")
    )
    definition = message_definition("sensor_msgs/msg/Image")
    assert (definition.encoding, definition.text) == ("ros2msg", expected)


def test_each_dependency_appears_once_in_sorted_order():
    text = message_definition("sensor_msgs/msg/PointCloud2").text
    names = [line[5:] for line in text.splitlines() if line.startswith("MSG: ")]
    # PointCloud2 uses Header and PointField; Header brings in Time (once, after Header).
    assert names == ["sensor_msgs/PointField", "std_msgs/Header", "builtin_interfaces/Time"]


def test_unqualified_field_types_resolve_in_the_same_package():
    names = [line[5:] for line in message_definition("geometry_msgs/msg/PoseStamped").text.splitlines() if line.startswith("MSG: ")]
    assert names == ["geometry_msgs/Pose", "geometry_msgs/Point", "geometry_msgs/Quaternion", "std_msgs/Header",
                     "builtin_interfaces/Time"]


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    path = tmp_path_factory.mktemp("format") / "format.mcap"
    with BagWriter(path, compression="zstd") as bag:
        bag.add_topic("/camera/image_raw", "sensor_msgs/msg/Image", qos=qos_profile_sensor_data)
        for i in range(3):
            bag.write("/camera/image_raw", image(i), 100 + i)
        bag.write("/chatter", String(data="x"), 200)
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        header, summary = reader.get_header(), reader.get_summary()
        metadata = list(reader.iter_metadata())
    return path, header, summary, metadata


def test_header_profile_is_ros2(written):
    assert written[1].profile == "ros2"


def test_channels_and_schemas(written):
    _, _, summary, _ = written
    channels = {c.topic: c for c in summary.channels.values()}
    assert set(channels) == {"/camera/image_raw", "/chatter"}
    for channel in channels.values():
        schema = summary.schemas[channel.schema_id]
        assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
        assert schema.data.decode() == message_definition(schema.name).text
        assert channel.metadata["topic_type_hash"].startswith("RIHS01_") and len(channel.metadata["topic_type_hash"]) == 71
    image_qos = channels["/camera/image_raw"].metadata["offered_qos_profiles"]
    assert image_qos.startswith("- history: keep_last\n  depth: 5\n  reliability: best_effort\n  durability: volatile\n")
    assert qos_profiles_from_yaml(image_qos) == [OfferedQos(depth=5, reliability="best_effort", liveliness="system_default")]


def test_statistics_record(written):
    stats = written[2].statistics
    assert (stats.message_count, stats.channel_count, stats.schema_count) == (4, 2, 2)
    assert (stats.message_start_time, stats.message_end_time) == (100, 200)
    assert written[2].chunk_indexes and all(ci.compression == "zstd" for ci in written[2].chunk_indexes)


def test_rosbag2_metadata_record(written):
    path, _, _, metadata = written
    (record,) = [m for m in metadata if m.name == "rosbag2"]
    assert set(record.metadata) == {"serialized_metadata"}
    meta = yaml.safe_load(record.metadata["serialized_metadata"])
    assert (meta["version"], meta["storage_identifier"], meta["ros_distro"]) == (9, "mcap", "jazzy")
    assert (meta["duration"]["nanoseconds"], meta["starting_time"]["nanoseconds_since_epoch"]) == (100, 100)
    assert meta["message_count"] == 4 and meta["relative_file_paths"] == [path.name]
    assert meta["files"] == [{"path": path.name, "starting_time": {"nanoseconds_since_epoch": 100},
                              "duration": {"nanoseconds": 100}, "message_count": 4}]
    topics = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    assert topics["/camera/image_raw"]["message_count"] == 3
    qos = topics["/camera/image_raw"]["topic_metadata"]["offered_qos_profiles"]
    assert qos[0]["reliability"] == "best_effort" and qos[0]["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    assert (meta["compression_format"], meta["compression_mode"], meta["custom_data"]) == ("", "", None)


def test_default_qos_yaml_is_rosbag2_jazzy_text():
    infinite = "    sec: 9223372036\n    nsec: 854775807\n"
    assert qos_profiles_to_yaml([OfferedQos()]) == (
        "- history: keep_last\n  depth: 10\n  reliability: reliable\n  durability: volatile\n"
        f"  deadline:\n{infinite}  lifespan:\n{infinite}  liveliness: automatic\n"
        f"  liveliness_lease_duration:\n{infinite}  avoid_ros_namespace_conventions: false"
    )


def test_version8_integer_qos_and_foxy_infinities_are_read():
    text = ("- history: 3\n  depth: 0\n  reliability: 2\n  durability: 1\n  deadline:\n    sec: 2147483647\n"
            "    nsec: 4294967295\n  lifespan:\n    sec: 10\n    nsec: 5\n  liveliness: 1\n"
            "  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n  avoid_ros_namespace_conventions: false")
    assert qos_profiles_from_yaml(text) == [OfferedQos(
        history="unknown", depth=0, reliability="best_effort", durability="transient_local", deadline_ns=INFINITE_NS,
        lifespan_ns=10_000_000_005, liveliness="automatic", liveliness_lease_duration_ns=0)]


def test_unknown_qos_policy_is_refused():
    with pytest.raises(BagError, match="unknown reliability policy 'sometimes'"):
        qos_profiles_from_yaml([OfferedQos().to_dict() | {"reliability": "sometimes"}])


def test_qos_without_a_field_is_refused():
    profile = OfferedQos().to_dict()
    del profile["depth"]
    with pytest.raises(BagError, match="profile lacks 'depth'"):
        qos_profiles_from_yaml([profile])


def test_qos_not_a_sequence_is_refused():
    with pytest.raises(BagError, match="offered_qos_profiles is not a sequence"):
        qos_profiles_from_yaml("history: keep_last")


def test_playback_qos_follows_a_consistent_offer():
    latched = OfferedQos(reliability="best_effort", durability="transient_local")
    profile = playback_qos([latched, latched])
    assert (profile.reliability.name, profile.durability.name, profile.depth) == ("BEST_EFFORT", "TRANSIENT_LOCAL", 10)
    mixed = playback_qos([latched, OfferedQos()])
    assert (mixed.reliability, mixed.durability) == (QoSProfile(depth=10).reliability, QoSProfile(depth=10).durability)


def test_recording_qos_matches_every_publisher():
    assert recording_qos([OfferedQos(), OfferedQos()]).reliability.name == "RELIABLE"
    assert recording_qos([OfferedQos(), OfferedQos(reliability="best_effort")]).reliability.name == "BEST_EFFORT"
    assert recording_qos([OfferedQos(durability="transient_local")]).durability.name == "TRANSIENT_LOCAL"


def test_share_directory_through_the_ament_index(monkeypatch):
    """In a sourced workspace (AMENT_PREFIX_PATH set) definitions come from ament_index_python."""
    import sys
    from pathlib import Path

    monkeypatch.setenv("AMENT_PREFIX_PATH", sys.prefix)
    share_directory.cache_clear()
    try:
        assert share_directory("sensor_msgs") == Path(sys.prefix) / "share" / "sensor_msgs"
    finally:
        share_directory.cache_clear()


def test_unknown_package_is_refused():
    with pytest.raises(BagError, match="package 'no_such_pkg_msgs' not found"):
        share_directory("no_such_pkg_msgs")


def test_unknown_type_gets_an_empty_unknown_schema(caplog):
    message_definition.cache_clear()  # the warning is logged once per type
    definition = message_definition("no_such_pkg_msgs/msg/Thing")
    assert (definition.encoding, definition.text) == ("unknown", "")
    assert "no definition found for message type no_such_pkg_msgs/msg/Thing" in caplog.text
