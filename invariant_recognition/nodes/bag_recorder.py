"""Record ROS topics into a rosbag2 MCAP bag (a file, or a bag directory with ``metadata.yaml``).

:class:`BagRecorder` discovers the requested topics (or all of them) in the
ROS graph, learns each one's type and its publishers' offered QoS, and
subscribes with a *serialised* subscription (``raw=True``) whose QoS matches
every publisher (:func:`msg_adapters.bag.recording_qos`).  Each message is
written as it arrives through a :class:`msg_adapters.bag.BagWriter` (or
:class:`~msg_adapters.bag.BagDirectoryWriter`): log time =
receive time on the node's clock (ns), publish time = the source timestamp
DDS reports.  Discovery repeats every ``discovery_period_s`` so topics that
appear later are recorded too.  :meth:`BagRecorder.run` stops when a stop
event is set (the CLI sets it on SIGINT/SIGTERM) or a limit is reached; the
caller then closes the writer, which leaves a complete bag.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Sequence

from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.subscription import Subscription

from invariant_recognition.errors import BagError, InputError
from msg_adapters.bag import BagWriter, message_class, recording_qos
from msg_adapters.bag.qos import offered_qos_from_rclpy

__all__ = ["RecordOptions", "RecordResult", "BagRecorder"]

_LOG = logging.getLogger(__name__)


@dataclass
class RecordOptions:
    """What to record and when to stop.

    ``topics``: topic names (relative names are made absolute); ``all_topics``:
    every topic in the graph except hidden ones (a ``/_`` segment);
    ``max_duration_s``: stop after this many seconds (None = no limit);
    ``max_messages``: stop after this many messages in total (None = no limit);
    ``discovery_period_s``: seconds between looks at the graph.
    """

    topics: Sequence[str] = ()
    all_topics: bool = False
    max_duration_s: float | None = None
    max_messages: int | None = None
    discovery_period_s: float = 0.1

    def __post_init__(self) -> None:
        if not self.topics and not self.all_topics:
            raise InputError("name at least one topic to record, or ask for all topics")
        if self.max_duration_s is not None and not self.max_duration_s > 0:
            raise InputError(f"max duration must be > 0 s, got {self.max_duration_s}")
        if self.max_messages is not None and self.max_messages < 1:
            raise InputError(f"max messages must be >= 1, got {self.max_messages}")
        if not self.discovery_period_s > 0:
            raise InputError(f"discovery period must be > 0 s, got {self.discovery_period_s}")


@dataclass
class RecordResult:
    """What a recording did: messages written (per topic) and why it stopped."""

    messages: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)
    reason: str = ""
    wall_duration_s: float = 0.0


def _absolute(name: str) -> str:
    return name if name.startswith("/") else "/" + name


class BagRecorder:
    """Subscribes ``node`` to topics and writes what arrives into ``writer``."""

    def __init__(self, node: Node, writer: BagWriter, options: RecordOptions) -> None:
        self.node = node
        self.writer = writer
        self.options = options
        self._wanted = {_absolute(t) for t in options.topics}
        self._subscriptions: dict[str, Subscription] = {}
        self._refused: set[str] = set()
        self.result = RecordResult()
        self._full = threading.Event()

    @property
    def subscribed(self) -> dict[str, str]:
        """Topic → type of every topic being recorded."""
        return dict(self.writer.topics)

    def discover(self) -> list[str]:
        """Look at the graph once and subscribe to newly found topics; returns their names."""
        new = []
        for name, types in self.node.get_topic_names_and_types():
            if name in self._subscriptions or name in self._refused:
                continue
            if self.options.all_topics:
                if "/_" in name:
                    continue
            elif name not in self._wanted:
                continue
            publishers = self.node.get_publishers_info_by_topic(name)
            if not publishers:
                continue  # only subscribers so far: wait for a publisher to learn the offered QoS
            if len(types) != 1:
                _LOG.warning("not recording %s: it has several types %s", name, types)
                self._refused.add(name)
                continue
            try:
                cls = message_class(types[0])
            except BagError as exc:
                _LOG.warning("not recording %s: %s", name, exc)
                self._refused.add(name)
                continue
            offers = [offered_qos_from_rclpy(p.qos_profile) for p in publishers]
            self.writer.add_topic(name, types[0], qos=offers)
            self._subscriptions[name] = self.node.create_subscription(
                cls, name, self._callback(name, types[0]), recording_qos(offers), raw=True
            )
            self.result.per_topic[name] = 0
            new.append(name)
            _LOG.info("recording %s (%s)", name, types[0])
        return new

    def _callback(self, topic: str, type_name: str):
        def on_message(data: bytes, info: dict) -> None:
            limit = self.options.max_messages
            if limit is not None and self.result.messages >= limit:
                self._full.set()
                return
            stamp = self.node.get_clock().now().nanoseconds
            sent = int(info.get("source_timestamp", 0) or 0) if isinstance(info, dict) else 0
            self.writer.write_serialized(topic, type_name, data, stamp, publish_time_ns=sent if sent > 0 else stamp)
            self.result.messages += 1
            self.result.per_topic[topic] += 1
            if limit is not None and self.result.messages >= limit:
                self._full.set()

        return on_message

    def run(self, executor: Executor, stop: threading.Event | None = None) -> RecordResult:
        """Spin ``executor`` (which must hold ``node``) until stopped or a limit is reached."""
        stop = stop or threading.Event()
        began = time.monotonic()
        next_discovery = began
        max_duration = self.options.max_duration_s
        while True:
            now = time.monotonic()
            if stop.is_set():
                self.result.reason = "stopped"
                break
            if self._full.is_set():
                self.result.reason = f"reached {self.options.max_messages} messages"
                break
            if max_duration is not None and now - began >= max_duration:
                self.result.reason = f"reached {max_duration:g} s"
                break
            if now >= next_discovery:
                self.discover()
                next_discovery = now + self.options.discovery_period_s
            executor.spin_once(timeout_sec=0.02)
        self.result.wall_duration_s = time.monotonic() - began
        return self.result

    def destroy(self) -> None:
        """Destroy the subscriptions this recorder created."""
        for subscription in self._subscriptions.values():
            self.node.destroy_subscription(subscription)
        self._subscriptions.clear()
