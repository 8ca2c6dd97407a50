"""BagRecorder and ``bag record``: everything published is in a valid bag after SIGINT/SIGTERM or a limit.

Publishers and recorders run on a private ROS domain (``ros_env``); every bag
is checked by reading it back (message by message against what was sent).
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from invariant_recognition.cli import main
from invariant_recognition.errors import InputError
from invariant_recognition.nodes.bag_player import BagPlayer, PlayOptions
from invariant_recognition.nodes.bag_recorder import BagRecorder, RecordOptions
from msg_adapters.bag import BagReader, BagWriter

CLI = [sys.executable, "-m", "invariant_recognition"]


@pytest.fixture
def talker(ros_env):
    """A node (own context) publishing String on /chatter, reliable, depth 100."""
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("talker", context=context)
    publisher = node.create_publisher(String, "/chatter", QoSProfile(depth=100))
    yield node, publisher
    node.destroy_node()
    context.try_shutdown()


def _wait_matched(publisher, timeout: float = 10.0) -> None:
    """Until the recorder's subscription has matched ``publisher``.

    The recorder subscribes only once its graph shows the publisher, so its
    reader pairs with the known writer as it is created; the publisher then
    counts the reader once the reader's announcement arrives, and from then
    on both ends are matched.
    """
    deadline = time.monotonic() + timeout
    while publisher.get_subscription_count() < 1:
        assert time.monotonic() < deadline, "recorder never subscribed"
        time.sleep(0.02)


def _publish(publisher, texts: list[str], period: float = 0.01) -> None:
    for text in texts:
        publisher.publish(String(data=text))
        time.sleep(period)


def _wait_acknowledged(publisher, timeout_s: float = 20.0) -> None:
    """Until every subscriber has acknowledged every message ``publisher`` sent.

    The recorder's reader acknowledges what it holds; acknowledgements from
    another process come with the writer's next heartbeat (seconds).
    """
    assert publisher.wait_for_all_acked(Duration(seconds=timeout_s)), "the recorder did not acknowledge every message"


def _texts(path: Path, topic: str = "/chatter") -> list[str]:
    return [m.deserialize().data for m in BagReader(path).messages([topic])]


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_cli_record_keeps_everything_on_signal(tmp_path, talker, ros_env, sig):
    _, publisher = talker
    out = tmp_path / "recorded"
    proc = subprocess.Popen(CLI + ["bag", "record", "-o", str(out), "/chatter"], env=ros_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_matched(publisher)
        sent = [f"hello {i}" for i in range(25)]
        _publish(publisher, sent)
        _wait_acknowledged(publisher)
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=20)
    finally:
        proc.kill()
    assert proc.returncode == 0, stderr
    assert "recorded 25 messages on 1 topics" in stdout and "(stopped)" in stdout
    assert _texts(out) == sent
    reader = BagReader(out)
    assert reader.damage is None and reader.compressions == {"zstd"}
    (topic,) = reader.topics()
    assert (topic.name, topic.type, topic.count) == ("/chatter", "std_msgs/msg/String", 25)
    # The talker's offer as the graph reports it: reliable, volatile.
    assert [(q.reliability, q.durability) for q in topic.qos_profiles] == [("reliable", "volatile")]
    # A rosbag2 directory, as ros2 bag record -o recorded writes it, which rosbags reads from its metadata.yaml.
    assert sorted(p.name for p in out.iterdir()) == ["metadata.yaml", "recorded_0.mcap"]
    from rosbags.rosbag2 import Reader

    with Reader(out) as theirs:
        assert theirs.message_count == 25 and theirs.storage.files[0]["path"] == "recorded_0.mcap"
        assert [(c.topic, c.msgtype, c.msgcount) for c in theirs.connections] == [("/chatter", "std_msgs/msg/String", 25)]
        assert theirs.start_time == reader.start_ns and theirs.end_time == reader.end_ns + 1  # rosbags' end is exclusive


def test_cli_record_stops_at_max_messages(tmp_path, talker, ros_env):
    _, publisher = talker
    out = tmp_path / "limited"
    proc = subprocess.Popen(CLI + ["bag", "record", "-o", str(out), "chatter", "--max-messages", "5",
                                   "--compression", "none"], env=ros_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_matched(publisher)
        _publish(publisher, [f"m{i}" for i in range(12)])
        stdout, stderr = proc.communicate(timeout=20)
    finally:
        proc.kill()
    assert proc.returncode == 0, stderr
    assert "(reached 5 messages)" in stdout
    assert _texts(out) == [f"m{i}" for i in range(5)]
    assert BagReader(out).compressions == {"none"}


def test_recorder_stops_at_max_duration_with_a_valid_bag(tmp_path, ros_env):
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("recorder", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        with BagWriter(tmp_path / "timed.mcap") as writer:
            result = BagRecorder(node, writer, RecordOptions(topics=["/nothing"], max_duration_s=0.3)).run(executor)
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
    assert result.reason == "reached 0.3 s" and 0.3 <= result.wall_duration_s < 1.0
    assert BagReader(tmp_path / "timed.mcap").message_count == 0


def test_rosbags_bag_played_and_recorded_round_trips(tmp_path, ros_env):
    """rosbags writes a bag; BagPlayer plays it; BagRecorder records it; the CDR bytes survive unchanged."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    source = tmp_path / "rosbags_src"
    with Writer(source, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        for i in range(8):
            data = store.serialize_cdr(store.types["std_msgs/msg/String"](data=f"via rosbags {i}"), "std_msgs/msg/String")
            writer.write(conn, 1_000_000_000 + i * 5_000_000, data)

    contexts = [rclpy.Context(), rclpy.Context()]
    for context in contexts:
        rclpy.init(context=context)
    rec_node = rclpy.create_node("recorder", context=contexts[0])
    play_node = rclpy.create_node("player", context=contexts[1])
    executor = SingleThreadedExecutor(context=contexts[0])
    executor.add_node(rec_node)
    out = tmp_path / "rerecorded.mcap"
    stop = threading.Event()
    try:
        with BagWriter(out) as bag:
            recorder = BagRecorder(rec_node, bag, RecordOptions(all_topics=True, max_messages=8))
            player = BagPlayer(play_node, BagReader(source), PlayOptions(wait_for_subscribers=1))
            thread = threading.Thread(target=recorder.run, args=(executor, stop))
            thread.start()
            result = player.play()
            thread.join(timeout=10)
            stop.set()
            thread.join()
    finally:
        executor.shutdown()
        for node in (rec_node, play_node):
            node.destroy_node()
        for context in contexts:
            context.try_shutdown()
    assert result.published == 8
    original = [m.data for m in BagReader(source).messages()]
    assert [m.data for m in BagReader(out).messages(["/chatter"])] == original
    assert recorder.result.reason == "reached 8 messages"


def test_best_effort_offer_is_recorded_and_matched(tmp_path, ros_env):
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("both", context=context)
    node.create_publisher(String, "/lossy", QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT))
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        with BagWriter(tmp_path / "lossy.mcap") as writer:
            recorder = BagRecorder(node, writer, RecordOptions(topics=["/lossy"]))
            deadline = time.monotonic() + 5
            while not recorder.discover() and time.monotonic() < deadline:
                time.sleep(0.05)
            qos = recorder._subscriptions["/lossy"].qos_profile
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
    assert qos.reliability == ReliabilityPolicy.BEST_EFFORT  # a reliable subscription would not match
    (topic,) = BagReader(tmp_path / "lossy.mcap").topics()
    assert [q.reliability for q in topic.qos_profiles] == ["best_effort"]


def test_record_without_topics_is_refused():
    with pytest.raises(InputError, match="name at least one topic"):
        RecordOptions()


def test_bad_max_messages_is_refused():
    with pytest.raises(InputError, match="max messages must be >= 1, got 0"):
        RecordOptions(topics=["/a"], max_messages=0)


def test_bad_max_duration_is_refused():
    with pytest.raises(InputError, match="max duration must be > 0 s, got -2"):
        RecordOptions(topics=["/a"], max_duration_s=-2)


def test_cli_refuses_to_overwrite_a_bag(tmp_path, capsys):
    out = tmp_path / "exists.mcap"
    out.write_bytes(b"keep me")
    assert main(["bag", "record", "-o", str(out), "/chatter"]) == 2
    assert f"{out} exists already" in capsys.readouterr().err
    assert out.read_bytes() == b"keep me"
