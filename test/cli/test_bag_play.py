"""BagPlayer and ``bag play``: timing, rate, topic filter, start offset, loop, /clock, remap, damage.

Each test plays a short bag (< 0.5 s) into a listener node of its own rclpy
context on a private ROS domain (``ros_env``).  Timing tolerances are 60 ms:
enough for a loaded two-core machine, far below the effects measured.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from invariant_recognition.cli import main
from invariant_recognition.errors import InputError
from invariant_recognition.nodes.bag_player import BagPlayer, PlayOptions, parse_remaps, parse_waits
from msg_adapters.bag import BagReader, BagWriter
from msg_adapters.stamps import stamp_to_ns

from rosbag2_forms import rows, write_form

T0 = 1_700_000_000_000_000_000
STEP_NS = 40_000_000  # 40 ms between messages
N = 11  # 0.4 s of bag
TOLERANCE_S = 0.06
CLI = [sys.executable, "-m", "invariant_recognition"]


class Listener:
    """A node in its own context recording (topic, text, receive time) of String topics and /clock."""

    def __init__(self, topics: list[str], clock: bool = False) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("listener", context=self.context)
        self.received: list[tuple[str, str, float]] = []
        self.clock: list[int] = []
        self._lock = threading.Lock()
        for topic in topics:
            self.node.create_subscription(String, topic, self._on(topic), QoSProfile(depth=100))
        if clock:
            self.node.create_subscription(Clock, "/clock", self._on_clock, QoSProfile(depth=100))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.02)
            except Exception:  # context shut down under us
                return

    def _on(self, topic: str):
        def callback(msg: String) -> None:
            with self._lock:
                self.received.append((topic, msg.data, time.monotonic()))
        return callback

    def _on_clock(self, msg: Clock) -> None:
        with self._lock:
            self.clock.append(stamp_to_ns(msg.clock))

    def wait_for(self, count: int, timeout: float = 5.0) -> list[tuple[str, str, float]]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and len(self.received) < count:
            time.sleep(0.01)
        time.sleep(0.1)  # let stragglers (which would be a bug) arrive
        with self._lock:
            return list(self.received)

    def close(self) -> None:
        self.context.try_shutdown()
        self._thread.join(timeout=2)
        self.node.destroy_node()


@pytest.fixture
def listener_factory(ros_env):
    made: list[Listener] = []

    def make(topics: list[str], clock: bool = False) -> Listener:
        made.append(Listener(topics, clock))
        return made[-1]

    yield make
    for listener in made:
        listener.close()


@pytest.fixture
def player_node(ros_env):
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("player", context=context)
    yield node
    node.destroy_node()
    context.try_shutdown()


def make_bag(path: Path, topics=("/a",), n: int = N) -> Path:
    with BagWriter(path) as bag:
        for i in range(n):
            for k, topic in enumerate(topics):
                bag.write(topic, String(data=f"{topic} {i}"), T0 + i * STEP_NS + k * 1000)
    return path


def _play(node, bag: Path, **options):
    player = BagPlayer(node, BagReader(bag, on_damage="stop"), PlayOptions(wait_for_subscribers=1, **options))
    return player.play()


def _span(received) -> float:
    return received[-1][2] - received[0][2]


@pytest.mark.parametrize("rate", [1.0, 2.0])
def test_rate_scales_the_recorded_timing(tmp_path, listener_factory, player_node, rate):
    bag = make_bag(tmp_path / "timing.mcap")
    listener = listener_factory(["/a"])
    result = _play(player_node, bag, rate=rate)
    got = listener.wait_for(N)
    assert [text for _, text, _ in got] == [f"/a {i}" for i in range(N)]
    assert result.published == N and result.damage is None and result.unacknowledged == []
    expected = (N - 1) * STEP_NS / 1e9 / rate
    assert abs(_span(got) - expected) < TOLERANCE_S, (_span(got), expected)


def test_topics_filter_and_remap(tmp_path, listener_factory, player_node):
    bag = make_bag(tmp_path / "two.mcap", topics=("/a", "/b"), n=4)
    listener = listener_factory(["/a", "/b", "/renamed"])
    result = _play(player_node, bag, topics=["b"], remap=parse_remaps(["/b:=/renamed"]))
    got = listener.wait_for(4)
    assert [(topic, text) for topic, text, _ in got] == [("/renamed", f"/b {i}") for i in range(4)]
    assert result.per_topic == {"/b": 4}


def test_start_offset_skips_the_beginning(tmp_path, listener_factory, player_node):
    bag = make_bag(tmp_path / "offset.mcap")
    listener = listener_factory(["/a"])
    started = time.monotonic()
    _play(player_node, bag, start_offset_s=0.2)  # messages 5..10 remain
    got = listener.wait_for(6)
    assert [text for _, text, _ in got] == [f"/a {i}" for i in range(5, N)]
    # The offset is skipped, not waited: message 5 comes at once, the rest 40 ms apart.
    assert got[0][2] - started < 1.0
    assert abs(_span(got) - 5 * STEP_NS / 1e9) < TOLERANCE_S


def test_bounded_loop_plays_every_pass(tmp_path, listener_factory, player_node):
    bag = make_bag(tmp_path / "loop.mcap", n=3)
    listener = listener_factory(["/a"])
    result = _play(player_node, bag, loop=True, max_loops=3, rate=4.0)
    got = listener.wait_for(9)
    assert [text for _, text, _ in got] == [f"/a {i}" for i in range(3)] * 3
    assert (result.loops, result.published) == (3, 9)


def test_clock_follows_bag_time(tmp_path, listener_factory, player_node):
    bag = make_bag(tmp_path / "clock.mcap")
    listener = listener_factory(["/a"], clock=True)
    result = _play(player_node, bag, clock_hz=100.0)
    listener.wait_for(N)
    clock = list(listener.clock)
    # At 100 Hz for 0.4 s plus one stamp per message: well over 30 clock messages, all in the bag's range.
    assert result.clock_messages >= 30 and len(clock) >= 30
    assert clock == sorted(clock)
    assert T0 <= clock[0] and clock[-1] <= T0 + (N - 1) * STEP_NS
    assert clock[-1] == T0 + (N - 1) * STEP_NS


def test_truncated_bag_plays_the_readable_part(tmp_path, listener_factory, player_node):
    bag = tmp_path / "long.mcap"
    with BagWriter(bag, chunk_size=200) as writer:
        for i in range(40):
            writer.write("/a", String(data=f"/a {i}"), T0 + i * 1_000_000)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(bag.read_bytes()[: bag.stat().st_size // 2])
    listener = listener_factory(["/a"])
    result = _play(player_node, cut)
    got = listener.wait_for(40, timeout=1.0)
    assert 0 < result.published < 40
    assert [text for _, text, _ in got] == [f"/a {i}" for i in range(result.published)]
    assert result.damage is not None and "truncated" in result.damage


def test_topic_of_unknown_type_is_skipped_with_a_warning(tmp_path, listener_factory, player_node, caplog):
    bag = tmp_path / "mixed.mcap"
    with BagWriter(bag) as writer:
        for i in range(3):
            writer.write_serialized("/mystery", "no_such_msgs/msg/Thing", b"\x00\x01\x00\x00", T0 + i)
            writer.write("/a", String(data=f"/a {i}"), T0 + i + 1)
    listener = listener_factory(["/a"])
    with caplog.at_level("WARNING"):
        result = _play(player_node, bag)
    assert [text for _, text, _ in listener.wait_for(3)] == [f"/a {i}" for i in range(3)]
    assert result.per_topic == {"/a": 3}
    assert "not playing /mystery" in caplog.text and "no_such_msgs/msg/Thing" in caplog.text


@pytest.mark.slow
def test_cli_loop_and_clock(tmp_path, listener_factory, ros_env):
    bag = make_bag(tmp_path / "cli_loop.mcap", n=4)
    listener = listener_factory(["/a"], clock=True)
    proc = subprocess.run(CLI + ["bag", "play", str(bag), "--loop", "--loops", "2", "--rate", "2", "--clock", "50",
                                 "--wait-for-subscribers", "1"], env=ros_env, capture_output=True, text=True, timeout=30)
    assert proc.returncode == 0, proc.stderr
    assert "published 8 messages on 1 topics in 2 pass(es)" in proc.stdout
    assert [text for _, text, _ in listener.wait_for(8)] == [f"/a {i}" for i in range(4)] * 2
    assert listener.clock and T0 <= min(listener.clock) and max(listener.clock) == T0 + 3 * STEP_NS


def test_bad_rate_is_refused():
    with pytest.raises(InputError, match="rate must be > 0, got 0"):
        PlayOptions(rate=0)


def test_negative_offset_is_refused():
    with pytest.raises(InputError, match="start offset must be >= 0 s, got -1"):
        PlayOptions(start_offset_s=-1)


def test_negative_delay_is_refused():
    with pytest.raises(InputError, match="delay, settle and ack times must be >= 0 s, got -0.5"):
        PlayOptions(delay_s=-0.5)


def test_bad_clock_rate_is_refused():
    with pytest.raises(InputError, match="clock rate must be > 0 Hz"):
        PlayOptions(clock_hz=0)


def test_bad_remap_is_refused():
    with pytest.raises(InputError, match="remap rule must be old:=new, got '/a=/b'"):
        parse_remaps(["/a=/b"])


def test_per_topic_wait_needs_that_many_subscribers(tmp_path, listener_factory, player_node):
    bag = make_bag(tmp_path / "two.mcap", topics=("/a", "/b"))
    listener_factory(["/a", "/b"])
    player = BagPlayer(player_node, BagReader(bag), PlayOptions(wait_for={"b": 2}))
    assert not player.wait_for_subscribers(1, 1.0, per_topic=player.options.wait_for)  # /b has one subscriber
    listener_factory(["/b"])
    assert player.wait_for_subscribers(1, 10.0, per_topic=player.options.wait_for)
    assert player.play().published == 2 * N


def test_waiting_for_a_topic_that_is_not_played_is_refused(tmp_path, player_node):
    bag = make_bag(tmp_path / "one.mcap")
    with pytest.raises(InputError, match="cannot wait for subscribers of /c: not played"):
        BagPlayer(player_node, BagReader(bag), PlayOptions(wait_for={"/c": 1}))


def test_bad_wait_rule_is_refused():
    assert parse_waits(["/a=2", "b=0"]) == {"/a": 2, "/b": 0}
    for rule in ("/a", "=2", "/a=-1", "/a=two"):
        with pytest.raises(InputError, match="subscriber wait must be TOPIC=N"):
            parse_waits([rule])


def test_publishers_keep_the_depth_asked_for(tmp_path, player_node):
    bag = make_bag(tmp_path / "one.mcap")
    assert BagPlayer(player_node, BagReader(bag)).publisher("/a").qos_profile.depth == 10
    assert BagPlayer(player_node, BagReader(bag), PlayOptions(depth=64)).publisher("/a").qos_profile.depth == 64


_STALLED_LISTENER = """
import rclpy
from rclpy.qos import QoSProfile
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("stalled")
node.create_subscription(String, "/a", lambda m: None, QoSProfile(depth=100))
rclpy.spin(node)
"""


@pytest.mark.slow
def test_subscribers_that_do_not_acknowledge_are_reported(tmp_path, player_node, ros_env):
    bag = make_bag(tmp_path / "one.mcap")
    listener = subprocess.Popen([sys.executable, "-c", _STALLED_LISTENER], env=ros_env)
    try:
        player = BagPlayer(player_node, BagReader(bag), PlayOptions(wait_for_subscribers=1, ack_timeout_s=0.5))
        assert player.wait_for_subscribers(1, 30.0)
        listener.send_signal(signal.SIGSTOP)  # matched, but acknowledges nothing from now on
        result = player.play()
        assert result.published == N and result.unacknowledged == ["/a"]
    finally:
        listener.send_signal(signal.SIGCONT)
        listener.kill()
        listener.wait()


def test_zero_depth_is_refused():
    with pytest.raises(InputError, match="publisher depth must be >= 1, got 0"):
        PlayOptions(depth=0)


def test_negative_wait_count_is_refused():
    with pytest.raises(InputError, match="subscriber counts to wait for must be >= 0"):
        PlayOptions(wait_for={"/a": -1})


@pytest.mark.slow
def test_cli_plays_a_rosbags_written_bag(tmp_path, listener_factory, ros_env):
    """A bag written by rosbags' own rosbag2 writer (a bag directory) plays through ``bag play``."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    bag_dir = tmp_path / "from_rosbags"
    with Writer(bag_dir, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        for i in range(5):
            data = store.serialize_cdr(store.types["std_msgs/msg/String"](data=f"rosbags {i}"), "std_msgs/msg/String")
            writer.write(conn, T0 + i * 10_000_000, data)
    listener = listener_factory(["/chatter"])
    proc = subprocess.run(CLI + ["bag", "play", str(bag_dir), "--wait-for-subscribers", "1"],
                          env=ros_env, capture_output=True, text=True, timeout=30)
    assert proc.returncode == 0, proc.stderr
    assert "published 5 messages" in proc.stdout
    assert [text for _, text, _ in listener.wait_for(5)] == [f"rosbags {i}" for i in range(5)]


def test_cli_reports_a_truncated_bag_and_exits_non_zero(tmp_path, ros_env):
    bag = make_bag(tmp_path / "whole.mcap", n=3)
    cut = tmp_path / "half.mcap"
    cut.write_bytes(bag.read_bytes()[:-100])
    proc = subprocess.run(CLI + ["bag", "play", str(cut)], env=ros_env, capture_output=True, text=True, timeout=30)
    assert proc.returncode == 1
    assert "published 3 messages" in proc.stdout
    assert f"{cut}: damaged bag played up to the damage" in proc.stderr


def test_cli_refuses_a_garbage_file(tmp_path, ros_env):
    path = tmp_path / "garbage.mcap"
    path.write_bytes(os.urandom(100))
    proc = subprocess.run(CLI + ["bag", "play", str(path)], env=ros_env, capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2
    assert f"error: {path}: not an MCAP bag" in proc.stderr


# -- every rosbag2 form; damage before the first message; bad metadata.yaml ----------------------


@pytest.mark.parametrize("storage,compression", [("mcap", "message"), ("sqlite3", "none"), ("sqlite3", "message"),
                                                 ("mcap", "file")])
def test_compressed_and_sqlite3_bags_play_decodable_messages(tmp_path, listener_factory, player_node, storage,
                                                             compression):
    data = rows(6)
    bag = write_form(tmp_path / "bag", storage, compression, data, files=2)
    listener = listener_factory(["/chatter", "/other"])
    result = _play(player_node, bag, rate=4.0)
    got = listener.wait_for(len(data))
    assert sorted((topic, text) for topic, text, _ in got) == sorted((r.topic, r.text) for r in data)
    assert result.published == len(data) and result.damage is None


def _cut_after_header(bag: Path, tmp_path: Path) -> Path:
    """``bag`` cut 10 bytes after its Header record: inside the first chunk, before any message."""
    from mcap.stream_reader import StreamReader

    with open(bag, "rb") as stream:
        next(StreamReader(stream).records)
        end = stream.tell()
    cut = tmp_path / "head.mcap"
    cut.write_bytes(bag.read_bytes()[: end + 10])
    return cut


def test_cli_refuses_a_bag_damaged_before_its_first_message(tmp_path, ros_env, capsys):
    cut = _cut_after_header(make_bag(tmp_path / "whole.mcap", n=3), tmp_path)
    assert main(["bag", "play", str(cut)]) == 2
    err = capsys.readouterr().err
    assert f"error: {cut}: damaged before its first message, nothing to play: truncated" in err


def test_player_reports_damage_found_at_open_when_nothing_is_played(tmp_path, player_node):
    cut = _cut_after_header(make_bag(tmp_path / "whole.mcap", n=3), tmp_path)
    result = BagPlayer(player_node, BagReader(cut, on_damage="stop"), PlayOptions(loop=True)).play()
    assert (result.published, result.loops) == (0, 1)
    assert result.damage is not None and "truncated" in result.damage


def test_cli_refuses_a_bag_directory_with_wrong_value_types(tmp_path, ros_env, capsys):
    bag = write_form(tmp_path / "bag", "mcap", "none", rows(3))
    (bag / "metadata.yaml").write_text((bag / "metadata.yaml").read_text().replace("version: 9", "version: [9]"))
    assert main(["bag", "play", str(bag)]) == 2
    err = capsys.readouterr().err
    assert f"error: {bag}/metadata.yaml: rosbag2_bagfile_information.version must be an integer, got [9]" in err


def test_cli_refuses_a_bag_directory_whose_metadata_is_not_utf8(tmp_path, ros_env, capsys):
    bag = write_form(tmp_path / "bag", "mcap", "none", rows(3))
    (bag / "metadata.yaml").write_bytes(b"\xff\xfe" + (bag / "metadata.yaml").read_bytes())
    assert main(["bag", "play", str(bag)]) == 2
    assert f"error: {bag}/metadata.yaml: not UTF-8 text (byte 0xff at offset 0)" in capsys.readouterr().err
