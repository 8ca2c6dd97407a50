"""Stamps ⇄ integer nanoseconds: exact both ways."""

from __future__ import annotations

from builtin_interfaces.msg import Time
from std_msgs.msg import Header

from msg_adapters.stamps import NS_PER_S, header_ns, ns_to_stamp, stamp_to_ns


def test_a_stamp_is_seconds_and_nanoseconds_since_the_epoch() -> None:
    assert stamp_to_ns(Time(sec=1_700_000_000, nanosec=366_666_667)) == 1_700_000_000_366_666_667
    assert header_ns(Header(stamp=Time(sec=3, nanosec=5))) == 3 * NS_PER_S + 5


def test_nanoseconds_round_trip_exactly() -> None:
    for ns in (0, 1, NS_PER_S - 1, NS_PER_S, 1_700_000_000_366_666_667, (2**31 - 1) * NS_PER_S + NS_PER_S - 1):
        stamp = ns_to_stamp(ns)
        assert 0 <= stamp.nanosec < NS_PER_S
        assert stamp_to_ns(stamp) == ns
