"""Pairing of image and camera_info messages by stamp, with a bounded buffer.

Pure Python (no rclpy), so it is tested without ROS.  Items are paired when
their stamps differ by at most ``slop_ns``; each side waits in a buffer of at
most ``capacity`` items for its partner, and an item pushed out of a full
buffer (or made hopeless by a newer partner) is reported as dropped, with the
reason, so the node can count and log it.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Generic, TypeVar

__all__ = ["Pair", "Dropped", "StampPairer"]

A = TypeVar("A")
B = TypeVar("B")


@dataclass(frozen=True)
class Pair(Generic[A, B]):
    """A primary item (the image) with its secondary (camera_info)."""

    stamp_ns: int
    primary: A
    secondary: B


@dataclass(frozen=True)
class Dropped:
    """An item that will never be paired: which side, its stamp, and why."""

    side: str
    stamp_ns: int
    reason: str


class StampPairer(Generic[A, B]):
    """Pairs primaries with secondaries whose stamps agree within ``slop_ns``.

    ``capacity``: items kept waiting per side (>= 1).  ``slop_ns``: largest
    stamp difference accepted, nanoseconds (0: exact stamps only).  Stamps
    are expected to increase on each side; an item that arrives older than
    the newest paired stamp is dropped as late.
    """

    def __init__(self, capacity: int = 10, slop_ns: int = 0) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be at least 1, got {capacity}")
        if slop_ns < 0:
            raise ValueError(f"slop must not be negative, got {slop_ns} ns")
        self.capacity = capacity
        self.slop_ns = slop_ns
        self._primaries: OrderedDict[int, A] = OrderedDict()
        self._secondaries: OrderedDict[int, B] = OrderedDict()
        self._last_paired = -1

    @property
    def depths(self) -> tuple[int, int]:
        """Items waiting: (primaries, secondaries)."""
        return len(self._primaries), len(self._secondaries)

    def add_primary(self, stamp_ns: int, item: A) -> tuple[list[Pair[A, B]], list[Dropped]]:
        """Offer a primary; returns the pairs now complete and the items dropped."""
        return self._add(stamp_ns, item, self._primaries, self._secondaries, "primary")

    def add_secondary(self, stamp_ns: int, item: B) -> tuple[list[Pair[A, B]], list[Dropped]]:
        """Offer a secondary; returns the pairs now complete and the items dropped."""
        return self._add(stamp_ns, item, self._secondaries, self._primaries, "secondary")

    def clear(self) -> None:
        """Forget everything waiting (e.g. after a jump back in time)."""
        self._primaries.clear()
        self._secondaries.clear()
        self._last_paired = -1

    def _add(self, stamp_ns, item, own: OrderedDict, other: OrderedDict, side: str):
        pairs: list[Pair] = []
        dropped: list[Dropped] = []
        if stamp_ns <= self._last_paired - self.slop_ns and self._last_paired >= 0:
            dropped.append(Dropped(side, stamp_ns, "arrived after a newer pair was formed"))
            return pairs, dropped
        match = self._closest(other, stamp_ns)
        if match is None:
            own[stamp_ns] = item
            while len(own) > self.capacity:
                old, _ = own.popitem(last=False)
                dropped.append(Dropped(side, old, f"no partner within {self.slop_ns} ns before the buffer of {self.capacity} filled"))
            return pairs, dropped
        partner = other.pop(match)
        primary, secondary = (item, partner) if side == "primary" else (partner, item)
        stamp = stamp_ns if side == "primary" else match
        pairs.append(Pair(stamp, primary, secondary))
        self._last_paired = max(self._last_paired, stamp_ns, match)
        # Anything older on either side can no longer be paired.
        for name, buffer in (("primary", self._primaries), ("secondary", self._secondaries)):
            for old in [s for s in buffer if s < self._last_paired - self.slop_ns]:
                del buffer[old]
                dropped.append(Dropped(name, old, "superseded: a newer pair was formed"))
        return pairs, dropped

    def _closest(self, buffer: OrderedDict, stamp_ns: int) -> int | None:
        best = None
        for s in buffer:
            diff = abs(s - stamp_ns)
            if diff <= self.slop_ns and (best is None or diff < abs(best - stamp_ns)):
                best = s
        return best
