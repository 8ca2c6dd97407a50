"""``builtin_interfaces/Time`` stamps ⇄ integer nanoseconds.

Every node, the CLI and the bag tools key frames by their stamp as one
integer of nanoseconds since the epoch (exact, comparable, usable as a
dict key); these are the conversions.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the message classes are imported where a Time is made, so importing this is cheap
    from builtin_interfaces.msg import Time
    from std_msgs.msg import Header

__all__ = ["NS_PER_S", "stamp_to_ns", "ns_to_stamp", "header_ns"]

#: Nanoseconds in a second.
NS_PER_S = 1_000_000_000


def stamp_to_ns(stamp: Time) -> int:
    """``stamp`` as nanoseconds since the epoch."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    """A ``Time`` of ``ns`` nanoseconds since the epoch (``ns >= 0``; ``sec`` must fit int32)."""
    from builtin_interfaces.msg import Time

    sec, nanosec = divmod(int(ns), NS_PER_S)
    return Time(sec=sec, nanosec=nanosec)


def header_ns(header: Header) -> int:
    """The stamp of ``header`` as nanoseconds since the epoch."""
    return stamp_to_ns(header.stamp)
