"""Pairing of image and camera_info messages by stamp, with a bounded buffer.

Pure Python (no rclpy), so it is tested without ROS.  Items are paired when
their stamps differ by at most ``slop_ns``; each side waits in a buffer of at
most ``capacity`` items for its partner, and an item pushed out of a full
buffer (or made hopeless by a newer partner) is reported as dropped, with the
reason, so the node can count and log it.

Stamps normally increase, but a bag replayed or looped into running nodes,
a restarted driver or a restarted simulation clock sends them back in time.
A stamp older than the newest of its own stream by more than a tolerance
(none by default) is such a jump.  As tf2 clears its buffer when time jumps
back, the pairer forgets what waited from the old time once both streams
have jumped, and pairs the frames after the jump; items of the old time
that arrive after the other stream has already jumped still find their
partners.  A frame stamped far in the future costs only itself: the next
ordinary stamp is a jump back from it.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Generic, NamedTuple, TypeVar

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
    newest stamp of its side by more than ``jump_tolerance_ns``: then time
    jumped back.

    The two sides are separate topics, so around a jump their items arrive
    in either order: the images of the new time may come before the last
    camera_infos of the old.  Each side therefore keeps its own *epoch*, the
    number of jumps it has made, and items pair only within one epoch.  The
    side that jumps first opens the new epoch; the other side stays in the
    old one, so that its late items still find their partners, until it
    jumps too (or at once, when it has nothing to jump back from; or when
    its stamps turn out to be the new time's).  When both sides are in the new
    epoch, what still waits from the old one is dropped with the jump as the
    reason.
    """

    _SIDES = ("primary", "secondary")

    def __init__(self, capacity: int = 10, slop_ns: int = 0,
                 jump_tolerance_ns: int = DEFAULT_JUMP_TOLERANCE_NS) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be at least 1, got {capacity}")
        if slop_ns < 0:
            raise ValueError(f"slop must not be negative, got {slop_ns} ns")
        if jump_tolerance_ns < 0:
            raise ValueError(f"the time jump tolerance must not be negative, got {jump_tolerance_ns} ns")
        self.capacity = capacity
        self.slop_ns = slop_ns
        self.jump_tolerance_ns = jump_tolerance_ns
        self._buffers: dict[str, OrderedDict[tuple[int, int], Any]] = {s: OrderedDict() for s in self._SIDES}
        self._epoch = dict.fromkeys(self._SIDES, 0)
        self._newest: dict[str, int | None] = dict.fromkeys(self._SIDES, None)
        self._last_paired: dict[int, int] = {}
        self._jumps: dict[int, TimeJump] = {}

    @property
    def depths(self) -> tuple[int, int]:
        """Items waiting: (primaries, secondaries)."""
        return len(self._buffers["primary"]), len(self._buffers["secondary"])

    def add_primary(self, stamp_ns: int, item: A) -> Offered[A, B]:
        """Offer a primary; returns the pairs now complete and the items dropped."""
        return self._add(stamp_ns, item, "primary")

    def add_secondary(self, stamp_ns: int, item: B) -> Offered[A, B]:
        """Offer a secondary; returns the pairs now complete and the items dropped."""
        return self._add(stamp_ns, item, "secondary")

    def clear(self) -> None:
        """Forget everything waiting and every stamp seen."""
        for buffer in self._buffers.values():
            buffer.clear()
        self._epoch = dict.fromkeys(self._SIDES, 0)
        self._newest = dict.fromkeys(self._SIDES, None)
        self._last_paired.clear()
        self._jumps.clear()

    def _add(self, stamp_ns: int, item: Any, side: str) -> Offered:
        other = "secondary" if side == "primary" else "primary"
        dropped: list[Dropped] = []
        jump = self._observe(stamp_ns, side, other, dropped)
        epoch, other_epoch = self._epoch[side], self._epoch[other]
        match = self._closest(other, epoch, stamp_ns)
        if match is None and epoch != other_epoch and self._closest(other, other_epoch, stamp_ns) is not None:
            # The sides meet across epochs: the one behind never jumped back, its stamps are the new time's.
            if epoch < other_epoch:
                self._move_to(side, other_epoch, dropped)
            else:
                self._move_to(other, epoch, dropped, carry=True)
            epoch = self._epoch[side]
            match = self._closest(other, epoch, stamp_ns)
        last = self._last_paired.get(epoch, -1)
        if last >= 0 and stamp_ns <= last - self.slop_ns:
            dropped.append(Dropped(side, stamp_ns, "arrived after a newer pair was formed"))
            return Offered([], dropped, jump)
        own = self._buffers[side]
        if match is None:
            own[(epoch, stamp_ns)] = item
            while len(own) > self.capacity:
                (_, old), _ = own.popitem(last=False)
                dropped.append(Dropped(side, old, f"no partner within {self.slop_ns} ns before the buffer of "
                                                  f"{self.capacity} filled"))
            return Offered([], dropped, jump)
        partner = self._buffers[other].pop((epoch, match))
        primary, secondary = (item, partner) if side == "primary" else (partner, item)
        pair = Pair(stamp_ns if side == "primary" else match, primary, secondary)
        last = self._last_paired[epoch] = max(last, stamp_ns, match)
        # Anything older of this epoch, on either side, can no longer be paired.
        for name in self._SIDES:
            buffer = self._buffers[name]
            for key in [k for k in buffer if k[0] == epoch and k[1] < last - self.slop_ns]:
                del buffer[key]
                dropped.append(Dropped(name, key[1], "superseded: a newer pair was formed"))
        return Offered([pair], dropped, jump)

    def _observe(self, stamp_ns: int, side: str, other: str, dropped: list[Dropped]) -> TimeJump | None:
        """Track ``side``'s newest stamp; on a jump back, move it to the next epoch (returned when it is new)."""
        newest = self._newest[side]
        if newest is None or stamp_ns > newest:
            self._newest[side] = stamp_ns
            return None
        if stamp_ns >= newest - self.jump_tolerance_ns:
            return None
        self._newest[side] = stamp_ns
        if self._epoch[side] < self._epoch[other]:  # following the other side into the time it jumped to
            self._move_to(side, self._epoch[other], dropped)
            return None
        jump = TimeJump(newest, stamp_ns)
        self._jumps[self._epoch[side] + 1] = jump
        self._move_to(side, self._epoch[side] + 1, dropped)
        # The other side jumps back too unless it has nothing to jump back from: no stamp newer than this
        # one, or only this very stamp, waiting for its partner.
        other_newest = self._newest[other]
        if other_newest is None or other_newest < stamp_ns or (
                other_newest <= stamp_ns + self.jump_tolerance_ns
                and self._closest(other, self._epoch[other], stamp_ns) is not None):
            self._move_to(other, self._epoch[side], dropped, carry=True)  # nothing to jump back from
        return jump

    def _move_to(self, side: str, epoch: int, dropped: list[Dropped], carry: bool = False) -> None:
        """Put ``side`` in ``epoch``; with ``carry`` its waiting items come too (no jump separates them from it)."""
        if carry:
            buffer = self._buffers[side]
            self._buffers[side] = OrderedDict(((epoch, s), v) for (_, s), v in buffer.items())
        self._epoch[side] = epoch
        self._drop_past_epochs(dropped)

    def _drop_past_epochs(self, dropped: list[Dropped]) -> None:
        floor = min(self._epoch.values())
        for name in self._SIDES:
            buffer = self._buffers[name]
            for key in [k for k in buffer if k[0] < floor]:
                del buffer[key]
                dropped.append(Dropped(name, key[1], f"cleared: {self._jumps[floor].describe()}"))
        for record in (self._last_paired, self._jumps):
            for epoch in [e for e in record if e < floor]:
                del record[epoch]

    def _closest(self, side: str, epoch: int, stamp_ns: int) -> int | None:
        best = None
        for e, s in self._buffers[side]:
            diff = abs(s - stamp_ns)
            if e == epoch and diff <= self.slop_ns and (best is None or diff < abs(best - stamp_ns)):
                best = s
        return best
