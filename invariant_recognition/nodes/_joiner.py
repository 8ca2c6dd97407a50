"""Joining several topics of one frame by stamp, with a bounded buffer.

Pure Python (no rclpy).  The recognizer needs, for each image stamp, the
``descriptors``, ``conics`` and (optionally) ``edges`` published from that
image — all carry the image's exact stamp — plus the ``camera_info`` whose
stamp is nearest within ``slop_ns``.  :class:`StampJoiner` collects the
exact-stamp parts of each frame; a frame is complete when all of them are
there and a camera_info lies within the slop.  At most ``capacity``
incomplete frames wait; the oldest is dropped (with the parts it was
missing as the reason) when a newer one needs room, and camera_infos are
kept for the last ``capacity`` stamps (one camera_info may serve several
frames).  The joiner never holds a frame back because of stamp order, so
a jump back in time (a bag replayed or looped, a restarted clock) needs no
clearing: frames of the old time still in flight complete as usual, and
those of the new time join from their own parts.  A jump is still
reported (:class:`~.sync.JumpWatch`), for the node to log and count.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, NamedTuple

from .sync import DEFAULT_JUMP_TOLERANCE_NS, JumpWatch, TimeJump

__all__ = ["Joined", "JoinDropped", "JoinOffered", "StampJoiner"]


@dataclass(frozen=True)
class Joined:
    """A complete frame: its stamp, its exact-stamp parts by stream name, and its camera_info."""

    stamp_ns: int
    parts: dict[str, Any]
    camera_info: Any


@dataclass(frozen=True)
class JoinDropped:
    """A frame that will not be completed: its stamp and why."""

    stamp_ns: int
    reason: str


class JoinOffered(NamedTuple):
    """What offering one part gave: frames now complete, frames dropped, and the jump back it made, if any."""

    done: list[Joined]
    dropped: list[JoinDropped]
    jump: TimeJump | None = None


class StampJoiner:
    """Joins the exact-stamp ``streams`` of a frame with the nearest camera_info.

    ``capacity``: incomplete frames (and camera_infos) kept, >= 1.
    ``slop_ns``: largest stamp difference between a frame and its
    camera_info, nanoseconds.  ``jump_tolerance_ns``: a stamp older than
    the newest of its stream by more than this is reported as a jump back.
    """

    def __init__(self, streams: Iterable[str], capacity: int = 10, slop_ns: int = 0,
                 jump_tolerance_ns: int = DEFAULT_JUMP_TOLERANCE_NS) -> None:
        self.streams = tuple(streams)
        if not self.streams:
            raise ValueError("a joiner needs at least one stream")
        if capacity < 1:
            raise ValueError(f"capacity must be at least 1, got {capacity}")
        if slop_ns < 0:
            raise ValueError(f"slop must not be negative, got {slop_ns} ns")
        self.capacity = capacity
        self.slop_ns = slop_ns
        self._frames: OrderedDict[int, dict[str, Any]] = OrderedDict()
        self._infos: OrderedDict[int, Any] = OrderedDict()
        self._watch = JumpWatch(jump_tolerance_ns)

    @property
    def depth(self) -> int:
        """Incomplete frames waiting."""
        return len(self._frames)

    def add(self, stream: str, stamp_ns: int, item: Any) -> JoinOffered:
        """Offer one part of a frame; returns frames now complete and frames dropped."""
        if stream not in self.streams:
            raise KeyError(f"unknown stream {stream!r}; known: {list(self.streams)}")
        jump = self._watch.observe(stamp_ns, stream)
        parts = self._frames.get(stamp_ns)
        if parts is None:
            parts = self._frames[stamp_ns] = {}
        parts[stream] = item
        dropped = self._trim()
        return JoinOffered(self._complete(), dropped, jump)

    def add_camera_info(self, stamp_ns: int, item: Any) -> JoinOffered:
        """Offer a camera_info; returns frames now complete."""
        jump = self._watch.observe(stamp_ns, "camera_info")
        self._infos[stamp_ns] = item
        self._infos.move_to_end(stamp_ns)
        while len(self._infos) > self.capacity:
            self._infos.popitem(last=False)
        return JoinOffered(self._complete(), [], jump)

    def clear(self) -> None:
        self._frames.clear()
        self._infos.clear()
        self._watch.reset()

    def _trim(self) -> list[JoinDropped]:
        dropped = []
        while len(self._frames) > self.capacity:
            stamp, parts = self._frames.popitem(last=False)
            missing = [s for s in self.streams if s not in parts]
            why = f"missing {', '.join(missing)}" if missing else f"no camera_info within {self.slop_ns} ns"
            dropped.append(JoinDropped(stamp, f"{why} before the buffer of {self.capacity} frames filled"))
        return dropped

    def _complete(self) -> list[Joined]:
        out = []
        for stamp in list(self._frames):
            parts = self._frames[stamp]
            if len(parts) < len(self.streams):
                continue
            info = self._nearest_info(stamp)
            if info is None:
                continue
            del self._frames[stamp]
            out.append(Joined(stamp, parts, info))
        return out

    def _nearest_info(self, stamp_ns: int) -> Any:
        best, best_diff = None, None
        for s, info in self._infos.items():
            diff = abs(s - stamp_ns)
            if diff <= self.slop_ns and (best_diff is None or diff < best_diff):
                best, best_diff = info, diff
        return best
