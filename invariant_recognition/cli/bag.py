"""``invariant-recognition bag info|play|record``: inspect, play and record rosbag2 bags.

The work is done by :class:`msg_adapters.bag.BagReader`/``BagWriter`` and by
:class:`~invariant_recognition.nodes.bag_player.BagPlayer` and
:class:`~invariant_recognition.nodes.bag_recorder.BagRecorder`; this module
parses arguments, owns the rclpy context and turns SIGINT/SIGTERM into a
clean stop.  Exit codes: 0 done, 1 a damaged bag was played up to the damage
(reported on stderr), 2 a package error (bad bag, a bag damaged before its
first message, bad argument).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Iterator

from ..errors import BagCorruptError, BagError

if TYPE_CHECKING:  # rclpy is imported where a command needs it, not at start-up
    from rclpy.executors import Executor
    from rclpy.node import Node

__all__ = ["register", "format_info"]

_NS = 1_000_000_000


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``bag`` and its sub-commands ``info``, ``play``, ``record``."""
    parser = subparsers.add_parser("bag", help="inspect, play and record rosbag2 bags",
                                   description="Inspect and play rosbag2 bags (MCAP or sqlite3, split, compressed); "
                                               "record rosbag2 MCAP bags.")
    commands = parser.add_subparsers(dest="bag_command", metavar="BAG_COMMAND", required=True)

    info = commands.add_parser("info", help="topics, types, counts, duration, size of a bag")
    info.add_argument("bag", type=Path, help="a rosbag2 bag directory, or an .mcap or .db3 file")
    info.set_defaults(func=_info)

    play = commands.add_parser("play", help="publish a bag's messages with their recorded timing")
    play.add_argument("bag", type=Path, help="a rosbag2 bag directory, or an .mcap or .db3 file")
    play.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1.0)")
    play.add_argument("--loop", action="store_true", help="play again and again until interrupted")
    play.add_argument("--loops", type=int, default=None, metavar="N", help="with --loop: stop after N passes")
    play.add_argument("--topics", nargs="+", default=None, metavar="TOPIC", help="play only these topics")
    play.add_argument("--start-offset", type=float, default=0.0, metavar="SEC", help="start SEC seconds into the bag")
    play.add_argument("--clock", type=float, nargs="?", const=40.0, default=None, metavar="HZ",
                      help="publish /clock (rosgraph_msgs/Clock) with the bag time at HZ Hz (default 40)")
    play.add_argument("--remap", nargs="+", default=[], metavar="OLD:=NEW", help="publish topic OLD as NEW")
    play.add_argument("--delay", type=float, default=0.0, metavar="SEC", help="sleep SEC seconds before playing")
    play.add_argument("--wait-for-subscribers", type=int, default=0, metavar="N",
                      help="before playing, wait until every topic has N subscribers (see --wait-timeout)")
    play.add_argument("--wait-for", nargs="+", default=[], metavar="TOPIC=N",
                      help="before playing, wait until published topic TOPIC has N subscribers (instead of "
                      "--wait-for-subscribers for that topic)")
    play.add_argument("--depth", type=int, default=10, metavar="N",
                      help="history depth of the publishers (default 10): a reliable subscriber more than N "
                      "messages behind loses the oldest")
    play.add_argument("--ack-timeout", type=float, default=1.0, metavar="SEC",
                      help="after the last message, wait at most SEC seconds for reliable subscribers to "
                      "acknowledge everything (default 1)")
    play.add_argument("--wait-timeout", type=float, default=5.0, metavar="SEC",
                      help="longest wait for subscribers in seconds (default 5)")
    play.set_defaults(func=_play)

    record = commands.add_parser("record", help="record topics into a new bag")
    record.add_argument("topics", nargs="*", metavar="TOPIC", help="topics to record")
    record.add_argument("-o", "--output", type=Path, required=True, metavar="NAME",
                        help="bag directory to create: NAME/NAME_0.mcap and NAME/metadata.yaml, as ros2 bag record")
    record.add_argument("--all", action="store_true", help="record every (non-hidden) topic")
    record.add_argument("--compression", default="zstd", help="chunk compression: zstd, lz4 or none (default zstd)")
    record.add_argument("--max-duration", type=float, default=None, metavar="SEC", help="stop after SEC seconds")
    record.add_argument("--max-messages", type=int, default=None, metavar="N", help="stop after N messages")
    record.set_defaults(func=_record)


# -- info -------------------------------------------------------------------------------------


def _stamp(ns: int) -> str:
    when = datetime.datetime.fromtimestamp(ns / _NS, tz=datetime.timezone.utc)
    return f"{when:%b %d %Y %H:%M:%S}.{ns % _NS:09d} UTC ({ns // _NS}.{ns % _NS:09d})"


def _size(n_bytes: int) -> str:
    n = float(n_bytes)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n_bytes} B" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n_bytes} B"  # pragma: no cover


def _compression(reader) -> str:
    """rosbag2's compression (file or message) and the MCAP chunks' compression, as stored."""
    parts = []
    if reader.compression_mode:
        parts.append(f"{reader.compression_format} (rosbag2 {reader.compression_mode} compression)")
    if reader.storage_identifier == "mcap" and reader.compression_mode != "file":
        parts.append(f"{', '.join(sorted(reader.compressions)) or 'none'} (MCAP chunks)")
    return "; ".join(parts) or "none"


def format_info(reader) -> str:
    """The text ``bag info`` prints for an open :class:`~msg_adapters.bag.BagReader`.

    Frequency per topic is ``(count - 1) / (last - first log time)`` in Hz.
    """
    first: dict[str, int] = {}
    last: dict[str, int] = {}
    for msg in reader.messages(on_damage="stop", skip_unknown_types=False):
        first.setdefault(msg.topic, msg.log_time_ns)
        last[msg.topic] = msg.log_time_ns
    lines = [
        "Files:             " + "\n                   ".join(str(f) for f in reader.files),
        f"Bag size:          {_size(reader.size_bytes)}",
        f"Storage id:        {reader.storage_identifier}",
    ]
    if reader.profile:
        lines += [f"Profile:           {reader.profile}", f"Library:           {reader.library}"]
    lines += [
        f"Compression:       {_compression(reader)}",
        f"Duration:          {reader.duration_ns / _NS:.9f}s",
    ]
    if reader.message_count:
        lines += [f"Start:             {_stamp(reader.start_ns)}", f"End:               {_stamp(reader.end_ns)}"]
    lines.append(f"Messages:          {reader.message_count}")
    topics = reader.topics()
    width = max((len(t.name) for t in topics), default=0)
    for k, topic in enumerate(topics):
        span = last.get(topic.name, 0) - first.get(topic.name, 0)
        freq = f"{(topic.count - 1) / (span / _NS):.3f} Hz" if topic.count > 1 and span > 0 else "-"
        head = "Topic information: " if k == 0 else " " * 19
        lines.append(f"{head}Topic: {topic.name:<{width}} | Type: {topic.type} | Count: {topic.count} | "
                     f"Frequency: {freq} | Serialization Format: cdr")
    if not topics:
        lines.append("Topic information:")
    return "\n".join(lines)


def _info(args: argparse.Namespace) -> int:
    from msg_adapters.bag import BagReader

    reader = BagReader(args.bag, on_damage="stop")
    print(format_info(reader))
    if reader.damage is not None:
        raise BagCorruptError(f"{reader.path}: {reader.damage}")
    return 0


# -- ROS plumbing -----------------------------------------------------------------------------


@contextlib.contextmanager
def _ros_node(name: str) -> Iterator[tuple[Node, Executor]]:
    """An rclpy context, node and executor of their own, shut down on exit."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(name, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()


# -- play -------------------------------------------------------------------------------------


def _play(args: argparse.Namespace) -> int:
    from msg_adapters.bag import BagReader

    from ..nodes._node_base import stop_on_signals
    from ..nodes.bag_player import BagPlayer, PlayOptions, parse_remaps, parse_waits

    options = PlayOptions(
        rate=args.rate, loop=args.loop, max_loops=args.loops, topics=args.topics, start_offset_s=args.start_offset,
        clock_hz=args.clock, remap=parse_remaps(args.remap), delay_s=args.delay,
        wait_for_subscribers=args.wait_for_subscribers, wait_for=parse_waits(args.wait_for),
        wait_timeout_s=args.wait_timeout, depth=args.depth, ack_timeout_s=args.ack_timeout,
    )
    reader = BagReader(args.bag, on_damage="stop")
    if reader.damage is not None and reader.message_count == 0:
        raise BagCorruptError(f"{reader.path}: damaged before its first message, nothing to play: {reader.damage}")
    with stop_on_signals() as stop, _ros_node("bag_player") as (node, _):
        player = BagPlayer(node, reader, options)
        result = player.play(stop)
        player.destroy()
    print(f"published {result.published} messages on {len(result.per_topic)} topics in {result.loops} pass(es)"
          + (f", {result.clock_messages} /clock messages" if options.clock_hz else "")
          + (" (interrupted)" if result.stopped else ""))
    if result.unacknowledged:
        print(f"invariant-recognition bag play: subscribers of {', '.join(result.unacknowledged)} had not "
              f"acknowledged every message after {options.ack_timeout_s:g} s (raise --ack-timeout)", file=sys.stderr)
    if result.damage is not None:
        print(f"invariant-recognition bag play: {reader.path}: damaged bag played up to the damage: {result.damage}",
              file=sys.stderr)
        return 1
    return 0


# -- record -----------------------------------------------------------------------------------


def _record(args: argparse.Namespace) -> int:
    from msg_adapters.bag import BagDirectoryWriter

    from ..nodes._node_base import stop_on_signals
    from ..nodes.bag_recorder import BagRecorder, RecordOptions

    options = RecordOptions(topics=args.topics, all_topics=args.all, max_duration_s=args.max_duration,
                            max_messages=args.max_messages)
    if args.output.exists():
        raise BagError(f"{args.output} exists already; not overwriting it")
    with stop_on_signals() as stop, _ros_node("bag_recorder") as (node, executor):
        with BagDirectoryWriter(args.output, compression=args.compression) as writer:
            recorder = BagRecorder(node, writer, options)
            try:
                result = recorder.run(executor, stop)
            finally:
                recorder.destroy()
    print(f"recorded {result.messages} messages on {len(result.per_topic)} topics to {args.output} ({result.reason})",
          flush=True)
    return 0
