"""Feature tracks through an image stream: ``cv2.goodFeaturesToTrack`` and pyramidal Lucas-Kanade.

The tracker family the paper's real sequences came from (Tomasi's).  Each
feature gets an id when it is first found and keeps it while it is
followed; a feature is dropped when Lucas-Kanade loses it, when tracking it
back to the previous frame misses its start by more than
``max_backtrack_px`` (the forward-backward check), or when it leaves the
image.  When fewer than ``redetect_ratio`` of ``max_features`` are left,
new corners are found away from the ones followed and get new ids.  With
``keep_history`` (offline use), :meth:`FeatureTracker.tracks` gives the
track array of everything seen so far, ``(frames, ids, 2)`` with NaN where
a feature was not followed; a tracker running on a live stream keeps only
the last frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np

from ..errors import InputError, shown

__all__ = ["FeatureTracker", "TrackerParams", "TrackedFrame"]


@dataclass(frozen=True)
class TrackerParams:
    """``max_features``: corners followed at most; ``quality``: ``goodFeaturesToTrack``'s quality level
    (fraction of the best corner's score); ``min_distance_px``: between corners; ``window_px``: Lucas-Kanade
    window side; ``levels``: pyramid levels above the image; ``max_backtrack_px``: largest forward-backward
    error kept; ``redetect_ratio``: look for new corners when fewer than this share of ``max_features`` remain."""

    max_features: int = 100
    quality: float = 0.05
    min_distance_px: float = 8.0
    window_px: int = 21
    levels: int = 3
    max_backtrack_px: float = 1.0
    redetect_ratio: float = 0.7

    def __post_init__(self) -> None:
        if isinstance(self.max_features, bool) or not isinstance(self.max_features, int) or not 4 <= self.max_features <= 10_000:
            raise InputError(f"max_features must be an integer in [4, 10000], got {shown(self.max_features)}")
        if not 0 < self.quality < 1:
            raise InputError(f"quality must be in (0, 1), got {shown(self.quality)}")
        if not self.min_distance_px > 0 or not self.max_backtrack_px > 0:
            raise InputError("min_distance_px and max_backtrack_px must be > 0")
        if isinstance(self.window_px, bool) or not isinstance(self.window_px, int) or not 5 <= self.window_px <= 101:
            raise InputError(f"window_px must be an integer in [5, 101], got {shown(self.window_px)}")
        if isinstance(self.levels, bool) or not isinstance(self.levels, int) or not 0 <= self.levels <= 8:
            raise InputError(f"levels must be an integer in [0, 8], got {shown(self.levels)}")
        if not 0 <= self.redetect_ratio <= 1:
            raise InputError(f"redetect_ratio must be in [0, 1], got {shown(self.redetect_ratio)}")


class TrackedFrame(NamedTuple):
    """The features followed in one frame: ``ids`` ``(n,)`` and ``positions`` ``(n, 2)`` pixels."""

    ids: np.ndarray
    positions: np.ndarray


class FeatureTracker:
    """Follows corners from frame to frame (see the module docstring)."""

    def __init__(self, params: TrackerParams | None = None, keep_history: bool = True) -> None:
        self.params = TrackerParams() if params is None else params
        self.keep_history = keep_history
        self.reset()

    def reset(self) -> None:
        """Forget the features and the history: the next frame starts afresh (any size)."""
        self._previous: np.ndarray | None = None
        self._ids = np.empty(0, dtype=np.int64)
        self._points = np.empty((0, 2), dtype=np.float32)
        self._next_id = 0
        self._history: list[TrackedFrame] = []
        self.frames = 0

    def track(self, grey: np.ndarray) -> TrackedFrame:
        """Follow the features into ``grey`` (uint8 ``(h, w)``); the same size as the frames before it."""
        image = np.asarray(grey)
        if image.dtype != np.uint8 or image.ndim != 2 or min(image.shape) < 16:
            raise InputError(f"the tracker takes uint8 grey images of at least 16x16, got {image.dtype} {image.shape}")
        if self._previous is not None and self._previous.shape != image.shape:
            raise InputError(f"frame size changed from {self._previous.shape} to {image.shape}; reset the tracker")
        p = self.params
        if self._previous is not None and len(self._points):
            window, criteria = (p.window_px, p.window_px), (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
            moved, status, _ = cv2.calcOpticalFlowPyrLK(self._previous, image, self._points, None, winSize=window,
                                                        maxLevel=p.levels, criteria=criteria)
            back, status_back, _ = cv2.calcOpticalFlowPyrLK(image, self._previous, moved, None, winSize=window,
                                                            maxLevel=p.levels, criteria=criteria)
            h, w = image.shape
            ok = ((status.ravel() == 1) & (status_back.ravel() == 1)
                  & (np.linalg.norm(back - self._points, axis=1) <= p.max_backtrack_px)
                  & (moved[:, 0] >= 0) & (moved[:, 1] >= 0) & (moved[:, 0] <= w - 1) & (moved[:, 1] <= h - 1))
            self._ids, self._points = self._ids[ok], moved[ok].astype(np.float32)
        if len(self._points) < p.redetect_ratio * p.max_features or self._previous is None:
            self._detect(image)
        self._previous = image.copy()
        frame = TrackedFrame(self._ids.copy(), self._points.astype(np.float64))
        self.frames += 1
        if self.keep_history:
            self._history.append(frame)
        return frame

    def tracks(self) -> tuple[np.ndarray, np.ndarray]:
        """``(ids, tracks)``: every id seen, and the track array ``(frames, len(ids), 2)`` (NaN: not followed).

        Raises InputError for a tracker made without ``keep_history``.
        """
        if not self.keep_history:
            raise InputError("this tracker keeps no history (keep_history=False)")
        ids = np.unique(np.concatenate([f.ids for f in self._history])) if self._history else np.empty(0, np.int64)
        array = np.full((len(self._history), len(ids), 2), np.nan)
        for k, frame in enumerate(self._history):
            array[k, np.searchsorted(ids, frame.ids)] = frame.positions
        return ids, array

    def _detect(self, image: np.ndarray) -> None:
        p = self.params
        wanted = p.max_features - len(self._points)
        if wanted <= 0:
            return
        mask = np.full(image.shape, 255, dtype=np.uint8)
        for x, y in self._points:
            cv2.circle(mask, (int(round(x)), int(round(y))), int(np.ceil(p.min_distance_px)), 0, -1)
        corners = cv2.goodFeaturesToTrack(image, wanted, p.quality, p.min_distance_px, mask=mask)
        if corners is None:
            return
        found = corners.reshape(-1, 2).astype(np.float32)
        criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
        found = cv2.cornerSubPix(image, found.reshape(-1, 1, 2), (5, 5), (-1, -1), criteria).reshape(-1, 2)
        new_ids = np.arange(self._next_id, self._next_id + len(found), dtype=np.int64)
        self._next_id += len(found)
        self._ids = np.concatenate([self._ids, new_ids])
        self._points = np.concatenate([self._points, found.astype(np.float32)])
