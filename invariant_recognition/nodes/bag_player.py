"""Play a rosbag2 bag (any form :class:`msg_adapters.bag.BagReader` reads) on ROS topics with its recorded timing.

:class:`BagPlayer` publishes the CDR bytes of every message as it was
recorded (no deserialisation), each at ``wall_start + (log_time - t0) / rate``
where ``t0`` is the bag's start plus the start offset.  Publishers use the QoS
the bag recorded (``offered_qos_profiles``, see
:func:`msg_adapters.bag.playback_qos`); topics may be filtered and remapped.
With a clock rate it also publishes ``/clock`` (``rosgraph_msgs/Clock``) with
the bag time being played, so nodes with ``use_sim_time`` follow the bag.

Before the first message it waits ``delay_s`` and, if asked, until every
publisher has ``wait_for_subscribers`` matched subscriptions (or the
count ``wait_for`` gives its topic; at most ``wait_timeout_s``), so that short bags are not published before anyone
listens.  After the last message it waits (bounded) for reliable subscribers
to acknowledge everything.  A damaged bag is played up to the damage; the
result carries the damage description.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Sequence

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile

from invariant_recognition.errors import BagError, InputError
from msg_adapters.bag import BagReader, message_class, playback_qos
from msg_adapters.stamps import ns_to_stamp

__all__ = ["PlayOptions", "PlayResult", "BagPlayer", "parse_remaps", "parse_waits"]

_LOG = logging.getLogger(__name__)
_NS = 1_000_000_000


@dataclass
class PlayOptions:
    """How to play a bag.

    ``rate``: playback speed factor (2.0 = twice as fast); ``loop`` with
    ``max_loops`` (None = until stopped); ``topics``: bag topics to play (None
    = all); ``start_offset_s``: seconds into the bag to start from;
    ``clock_hz``: publish ``/clock`` at this rate in Hz (None = not);
    ``remap``: bag topic → published topic; ``delay_s``: seconds to sleep
    before playing; ``wait_for_subscribers``: matched subscriptions every
    publisher must have before playing, and ``wait_for``: published topic →
    matched subscriptions that topic must have instead (a camera_info read
    by two nodes needs 2, the image 1), waited for at most ``wait_timeout_s``,
    then ``settle_s`` more seconds: a publisher sees a subscription match
    before the subscriber has matched the publisher, and messages sent in
    between arrive late (reliable) or never (best effort).  After the last
    message, reliable publishers wait at most ``ack_timeout_s`` (in all) for
    their subscribers' acknowledgements.  ``depth``: history depth of every
    publisher (keep last): a reliable subscriber that falls more than
    ``depth`` messages behind loses the oldest, so a replay that must deliver
    every message to a slow pipeline needs a depth of the bag's length.
    """

    rate: float = 1.0
    loop: bool = False
    max_loops: int | None = None
    topics: Sequence[str] | None = None
    start_offset_s: float = 0.0
    clock_hz: float | None = None
    remap: dict[str, str] = field(default_factory=dict)
    delay_s: float = 0.0
    wait_for_subscribers: int = 0
    wait_for: dict[str, int] = field(default_factory=dict)
    wait_timeout_s: float = 5.0
    settle_s: float = 0.25
    ack_timeout_s: float = 1.0
    depth: int = 10

    def __post_init__(self) -> None:
        if not self.rate > 0:
            raise InputError(f"rate must be > 0, got {self.rate}")
        if self.start_offset_s < 0:
            raise InputError(f"start offset must be >= 0 s, got {self.start_offset_s}")
        if self.clock_hz is not None and not self.clock_hz > 0:
            raise InputError(f"clock rate must be > 0 Hz, got {self.clock_hz}")
        if self.delay_s < 0 or self.settle_s < 0 or self.ack_timeout_s < 0:
            raise InputError(f"delay, settle and ack times must be >= 0 s, got {self.delay_s}, {self.settle_s}, "
                             f"{self.ack_timeout_s}")
        if self.wait_for_subscribers < 0:
            raise InputError(f"wait_for_subscribers must be >= 0, got {self.wait_for_subscribers}")
        self.wait_for = {_absolute(topic): count for topic, count in self.wait_for.items()}
        bad = {topic: count for topic, count in self.wait_for.items() if count < 0}
        if bad:
            raise InputError(f"subscriber counts to wait for must be >= 0, got {bad}")
        if self.depth < 1:
            raise InputError(f"publisher depth must be >= 1, got {self.depth}")
        if self.max_loops is not None and self.max_loops < 1:
            raise InputError(f"max_loops must be >= 1, got {self.max_loops}")


@dataclass
class PlayResult:
    """What a :meth:`BagPlayer.play` did: messages published (per bag topic), passes, damage, stop.

    ``unacknowledged``: published topics whose reliable subscribers had not
    acknowledged every message when ``ack_timeout_s`` ran out (what they
    miss is lost once the player goes away).
    """

    published: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)
    loops: int = 0
    clock_messages: int = 0
    damage: str | None = None
    stopped: bool = False
    wall_duration_s: float = 0.0
    unacknowledged: list[str] = field(default_factory=list)


def parse_waits(rules: Sequence[str]) -> dict[str, int]:
    """``["topic=N", ...]`` → ``{"/topic": N}`` (names made absolute).

    Raises :class:`InputError` for a rule without ``=``, an empty topic or a
    count that is not an integer >= 0.
    """
    out: dict[str, int] = {}
    for rule in rules:
        topic, sep, count = rule.rpartition("=")
        if not sep or not topic or not count.isdigit():
            raise InputError(f"subscriber wait must be TOPIC=N with N >= 0, got {rule!r}")
        out[_absolute(topic)] = int(count)
    return out


def parse_remaps(rules: Sequence[str]) -> dict[str, str]:
    """``["old:=new", ...]`` → ``{"/old": "/new"}`` (names made absolute).

    Raises :class:`InputError` for a rule without ``:=`` or with an empty side.
    """
    out: dict[str, str] = {}
    for rule in rules:
        old, sep, new = rule.partition(":=")
        if not sep or not old or not new:
            raise InputError(f"remap rule must be old:=new, got {rule!r}")
        out[_absolute(old)] = _absolute(new)
    return out


def _absolute(name: str) -> str:
    return name if name.startswith("/") else "/" + name


class BagPlayer:
    """Publishes the messages of ``reader`` from ``node``.

    Publishers are created at construction (so subscribers can match while
    the caller waits); topics whose message type cannot be imported are left
    out with a warning.
    """

    def __init__(
        self,
        node: Node,
        reader: BagReader,
        options: PlayOptions | None = None,
    ) -> None:
        self.node = node
        self.reader = reader
        self.options = options or PlayOptions()
        self._now = time.monotonic
        bag_topics = {t.name: t for t in reader.topics()}
        wanted = bag_topics if self.options.topics is None else {_absolute(t): None for t in self.options.topics}
        missing = sorted(set(wanted) - set(bag_topics))
        if missing:
            _LOG.warning("%s: topics not in the bag: %s", reader.path, ", ".join(missing))
        self._publishers = {}
        for name in sorted(set(wanted) & set(bag_topics)):
            info = bag_topics[name]
            try:
                cls = message_class(info.type)
            except BagError as exc:
                _LOG.warning("%s: not playing %s: %s", reader.path, name, exc)
                continue
            qos: QoSProfile = playback_qos(info.qos_profiles, depth=self.options.depth)
            self._publishers[name] = node.create_publisher(cls, self.options.remap.get(name, name), qos)
        self._clock_publisher = None
        if self.options.clock_hz is not None:
            from rosgraph_msgs.msg import Clock

            self._clock_publisher = node.create_publisher(Clock, "/clock", QoSProfile(depth=1))
        unknown = sorted(set(self.options.wait_for) - {pub.topic_name for pub in self._publishers.values()})
        if unknown:
            raise InputError(f"cannot wait for subscribers of {', '.join(unknown)}: not played "
                             f"(played: {', '.join(sorted(self.topics.values())) or 'nothing'})")

    @property
    def topics(self) -> dict[str, str]:
        """Bag topic → topic it is published on, for every topic being played."""
        return {name: pub.topic_name for name, pub in self._publishers.items()}

    def publisher(self, bag_topic: str):
        """The rclpy publisher of ``bag_topic``."""
        return self._publishers[bag_topic]

    def wait_for_subscribers(self, count: int, timeout_s: float, stop: threading.Event | None = None,
                             per_topic: dict[str, int] | None = None) -> bool:
        """Wait until every publisher has ``count`` matched subscriptions; False on timeout.

        ``per_topic``: published topic → the count that topic needs instead.
        """
        stop = stop or threading.Event()
        needed = [(p, (per_topic or {}).get(p.topic_name, count)) for p in self._publishers.values()]
        deadline = self._now() + timeout_s
        while True:
            if all(p.get_subscription_count() >= n for p, n in needed):
                return True
            if self._now() >= deadline or stop.is_set():
                return False
            stop.wait(0.01)

    def play(self, stop: threading.Event | None = None) -> PlayResult:
        """Play the bag (and its loops); returns when done, damaged or ``stop`` is set."""
        opts = self.options
        stop = stop or threading.Event()
        result = PlayResult(per_topic={name: 0 for name in self._publishers})
        began = self._now()
        if opts.delay_s > 0:
            stop.wait(opts.delay_s)
        waiting = opts.wait_for_subscribers > 0 or any(n > 0 for n in opts.wait_for.values())
        if waiting and not self.wait_for_subscribers(opts.wait_for_subscribers, opts.wait_timeout_s, stop,
                                                     opts.wait_for):
            _LOG.warning("not every topic has its subscribers (%d each%s) after %.1f s; playing anyway",
                         opts.wait_for_subscribers, "".join(f", {t}: {n}" for t, n in opts.wait_for.items()),
                         opts.wait_timeout_s)
        elif waiting:
            stop.wait(opts.settle_s)
        t0 = self.reader.start_ns + int(round(opts.start_offset_s * _NS))
        while not stop.is_set():
            self._play_once(t0, stop, result)
            result.loops += 1
            if result.damage is not None or not opts.loop or not self._publishers:
                break
            if opts.max_loops is not None and result.loops >= opts.max_loops:
                break
        result.stopped = stop.is_set()
        result.unacknowledged = self._wait_acked()
        result.wall_duration_s = self._now() - began
        return result

    def _play_once(self, t0: int, stop: threading.Event, result: PlayResult) -> None:
        rate = self.options.rate
        clock_period = None if self.options.clock_hz is None else 1.0 / self.options.clock_hz
        wall0 = self._now()
        next_clock = wall0
        self._last_clock_ns = 0
        topics = list(self._publishers)
        if not topics:  # nothing to play: a damage found at open is still the result's
            result.damage = self.reader.damage
            return
        for msg in self.reader.messages(topics, start_ns=t0, on_damage="stop"):
            due = wall0 + (msg.log_time_ns - t0) / _NS / rate
            while True:
                now = self._now()
                if clock_period is not None and now >= next_clock:
                    self._publish_clock(min(t0 + int((now - wall0) * rate * _NS), msg.log_time_ns), result)
                    next_clock += clock_period * max(1, int((now - next_clock) / clock_period) + 1)
                if now >= due or stop.is_set():
                    break
                wake = due if clock_period is None else min(due, next_clock)
                stop.wait(max(0.0, wake - now))
            if stop.is_set():
                return
            if clock_period is not None:
                self._publish_clock(msg.log_time_ns, result)
            self._publishers[msg.topic].publish(msg.data)
            result.published += 1
            result.per_topic[msg.topic] += 1
        if self.reader.damage is not None:
            result.damage = self.reader.damage

    def _publish_clock(self, stamp_ns: int, result: PlayResult) -> None:
        from rosgraph_msgs.msg import Clock

        # Bag time never runs backwards within a pass.
        stamp_ns = max(stamp_ns, self._last_clock_ns)
        self._last_clock_ns = stamp_ns
        clock = Clock()
        clock.clock = ns_to_stamp(max(stamp_ns, 0))
        if self._clock_publisher is not None:  # made whenever a clock is asked for
            self._clock_publisher.publish(clock)
        result.clock_messages += 1

    def _wait_acked(self) -> list[str]:
        """Wait (``ack_timeout_s`` in all) for every reliable subscriber's acknowledgements; topics still short."""
        deadline = self._now() + self.options.ack_timeout_s
        short = []
        for publisher in self._publishers.values():
            left = max(deadline - self._now(), 0.0)
            try:
                if not publisher.wait_for_all_acked(Duration(nanoseconds=int(left * _NS))):
                    short.append(publisher.topic_name)
            except Exception as exc:  # not every rmw implements it
                _LOG.debug("wait_for_all_acked on %s: %s", publisher.topic_name, exc)
        return short

    def destroy(self) -> None:
        """Destroy the publishers this player created."""
        for publisher in self._publishers.values():
            self.node.destroy_publisher(publisher)
        if self._clock_publisher is not None:
            self.node.destroy_publisher(self._clock_publisher)
        self._publishers.clear()
        self._clock_publisher = None
