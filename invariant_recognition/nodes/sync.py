"""Pairing of image and camera_info messages by stamp, with a bounded buffer.

Pure Python (no rclpy), so it is tested without ROS.  Items are paired when
their stamps differ by at most ``slop_ns``; each side waits in a buffer of at
most ``capacity`` items for its partner, and an item pushed out of a full
buffer (or made hopeless by a newer partner) is reported as dropped, with the
reason, so the node can count and log it.

Stamps normally increase, but a bag replayed or looped into running nodes,
a restarted driver or a restarted simulation clock sends them back in time.
A stamp older than the newest of its own stream by more than a tolerance
(none by default) is such a jump
(:class:`JumpWatch`): as tf2 clears its buffer when time jumps back, the
pairer then forgets what waits and starts again from the new stamp, so the
frames after the jump are paired.  A frame stamped far in the future costs
only itself: the next ordinary stamp is a jump back from it.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Generic, NamedTuple, TypeVar

__all__ = ["DEFAULT_JUMP_TOLERANCE_NS", "Pair", "Dropped", "TimeJump", "JumpWatch", "Offered", "StampPairer"]

#: A stamp more than this (ns) older than the newest of its stream is a jump back in time.  One
#: topic's stamps do not go back on their own (DDS keeps a writer's order), and a bag looped is
#: often shorter than a second, so any step back is a jump unless a tolerance is set.
DEFAULT_JUMP_TOLERANCE_NS = 0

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


@dataclass(frozen=True)
class TimeJump:
    """Stamps went back: the newest stamp seen before, and the stamp that went back from it (ns)."""

    from_ns: int
    to_ns: int

    @property
    def back_s(self) -> float:
        """How far back, seconds."""
        return (self.from_ns - self.to_ns) * 1e-9

    def describe(self) -> str:
        return f"stamps jumped back {self.back_s:.3f} s (from {self.from_ns} ns to {self.to_ns} ns)"


class JumpWatch:
    """Tells a jump back in time from a late item, per stream.

    Each stream's stamps increase; one older than that stream's newest by
    more than ``tolerance_ns`` is a jump back.  Streams are watched apart so
    that one arriving later than another (a downstream stage's output
    against the camera's own topic) is not taken for a jump; after a jump,
    every stream starts again from the stamp jumped to, so the other streams
    following it back are not jumps of their own.
    """

    def __init__(self, tolerance_ns: int = DEFAULT_JUMP_TOLERANCE_NS) -> None:
        if tolerance_ns < 0:
            raise ValueError(f"the time jump tolerance must not be negative, got {tolerance_ns} ns")
        self.tolerance_ns = tolerance_ns
        self._newest: dict[str, int] = {}

    def observe(self, stamp_ns: int, stream: str = "") -> TimeJump | None:
        """Take one stamp of ``stream``; a :class:`TimeJump` when it jumps back, else None."""
        newest = self._newest.get(stream)
        if newest is not None and stamp_ns < newest - self.tolerance_ns:
            self._newest = dict.fromkeys(self._newest, stamp_ns)
            return TimeJump(newest, stamp_ns)
        if newest is None or stamp_ns > newest:
            self._newest[stream] = stamp_ns
        return None

    def reset(self) -> None:
        self._newest.clear()


class Offered(NamedTuple, Generic[A, B]):
    """What offering one item gave: pairs now complete, items dropped, and the jump back it made, if any."""

    pairs: list[Pair[A, B]]
    dropped: list[Dropped]
    jump: TimeJump | None = None


class StampPairer(Generic[A, B]):
    """Pairs primaries with secondaries whose stamps agree within ``slop_ns``.

    ``capacity``: items kept waiting per side (>= 1).  ``slop_ns``: largest
    stamp difference accepted, nanoseconds (0: exact stamps only).  Stamps
    are expected to increase on each side; an item that arrives older than
    the newest paired stamp is dropped as late, unless it is older than the
    newest stamp seen by more than ``jump_tolerance_ns``: then time jumped
    back, everything waiting is dropped (with that reason) and the item
    starts afresh.
    """

    def __init__(self, capacity: int = 10, slop_ns: int = 0,
                 jump_tolerance_ns: int = DEFAULT_JUMP_TOLERANCE_NS) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be at least 1, got {capacity}")
        if slop_ns < 0:
            raise ValueError(f"slop must not be negative, got {slop_ns} ns")
        self.capacity = capacity
        self.slop_ns = slop_ns
        self._primaries: OrderedDict[int, A] = OrderedDict()
        self._secondaries: OrderedDict[int, B] = OrderedDict()
        self._last_paired = -1
        self._watch = JumpWatch(jump_tolerance_ns)

    @property
    def depths(self) -> tuple[int, int]:
        """Items waiting: (primaries, secondaries)."""
        return len(self._primaries), len(self._secondaries)

    def add_primary(self, stamp_ns: int, item: A) -> Offered[A, B]:
        """Offer a primary; returns the pairs now complete and the items dropped."""
        return self._add(stamp_ns, item, self._primaries, self._secondaries, "primary")

    def add_secondary(self, stamp_ns: int, item: B) -> Offered[A, B]:
        """Offer a secondary; returns the pairs now complete and the items dropped."""
        return self._add(stamp_ns, item, self._secondaries, self._primaries, "secondary")

    def clear(self) -> None:
        """Forget everything waiting (e.g. after a jump back in time)."""
        self._primaries.clear()
        self._secondaries.clear()
        self._last_paired = -1
        self._watch.reset()

    def _add(self, stamp_ns, item, own: OrderedDict, other: OrderedDict, side: str) -> Offered:
        pairs: list[Pair] = []
        dropped: list[Dropped] = []
        jump = self._watch.observe(stamp_ns, side)
        if jump is not None:
            reason = f"cleared: {jump.describe()}"
            dropped += [Dropped(name, old, reason) for name, buffer in
                        (("primary", self._primaries), ("secondary", self._secondaries)) for old in buffer]
            self._primaries.clear()
            self._secondaries.clear()
            self._last_paired = -1
        if stamp_ns <= self._last_paired - self.slop_ns and self._last_paired >= 0:
            dropped.append(Dropped(side, stamp_ns, "arrived after a newer pair was formed"))
            return Offered(pairs, dropped, jump)
        match = self._closest(other, stamp_ns)
        if match is None:
            own[stamp_ns] = item
            while len(own) > self.capacity:
                old, _ = own.popitem(last=False)
                dropped.append(Dropped(side, old, f"no partner within {self.slop_ns} ns before the buffer of {self.capacity} filled"))
            return Offered(pairs, dropped, jump)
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
        return Offered(pairs, dropped, jump)

    def _closest(self, buffer: OrderedDict, stamp_ns: int) -> int | None:
        best = None
        for s in buffer:
            diff = abs(s - stamp_ns)
            if diff <= self.slop_ns and (best is None or diff < abs(best - stamp_ns)):
                best = s
        return best
