"""Feature tracks and the basis of a point set (Weinshall §2.1).

A *track array* holds the image positions of ``points`` features over
``frames`` views: float, shape ``(frames, points, 2)``, ``(x, y)`` in pixels,
NaN where a feature is not seen in a view.  A :class:`Basis` names four of the
features: the origin ``P0`` and the three points ``Pi, Pj, Pk`` whose vectors
from the origin span 3-D space.  Every other point is described in that
basis.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from ..errors import InputError, shown

__all__ = ["Basis", "check_tracks", "check_view", "relative_view"]

#: Largest number of features a track array may hold.
MAX_POINTS = 100_000


class Basis(NamedTuple):
    """Indices of the origin and the three basis points into a track array's points."""

    origin: int
    i: int
    j: int
    k: int

    @property
    def vectors(self) -> tuple[int, int, int]:
        """The three basis points, in order (the columns of the basis)."""
        return (self.i, self.j, self.k)

    @classmethod
    def of(cls, indices: Any, points: int) -> Basis:
        """A basis from four distinct indices in ``[0, points)`` (origin first).

        Raises InputError for anything else.
        """
        try:
            values = [int(v) for v in indices]
        except (TypeError, ValueError):
            raise InputError(f"a basis is four point indices, got {shown(indices)}") from None
        if len(values) != 4:
            raise InputError(f"a basis is four point indices (origin first), got {len(values)}")
        if len(set(values)) != 4:
            raise InputError(f"the four basis points must be distinct, got {values}")
        if min(values) < 0 or max(values) >= points:
            raise InputError(f"basis indices {values} are outside the {points} points")
        return cls(*values)


def check_tracks(tracks: object, min_frames: int = 1) -> np.ndarray:
    """``tracks`` as float64 ``(frames, points, 2)``; finite or NaN (unseen) coordinates only.

    Raises InputError on a wrong shape, type, an infinite coordinate, a
    feature seen in one coordinate only, fewer than ``min_frames`` views or
    fewer than four points.
    """
    try:
        array = np.asarray(tracks, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"tracks must be a numeric array, got {type(tracks).__name__}") from None
    if array.ndim != 3 or array.shape[2] != 2:
        raise InputError(f"tracks must have shape (frames, points, 2), got {array.shape}")
    frames, points, _ = array.shape
    if frames < min_frames:
        raise InputError(f"tracks hold {frames} views, at least {min_frames} are needed")
    if points < 4:
        raise InputError(f"tracks hold {points} points, a basis needs four")
    if points > MAX_POINTS:
        raise InputError(f"tracks hold {points} points, more than {MAX_POINTS}")
    if np.isinf(array).any():
        raise InputError("tracks hold an infinite coordinate")
    nan = np.isnan(array)
    if (nan[..., 0] != nan[..., 1]).any():
        raise InputError("a tracked point has one coordinate NaN and the other not")
    return array


def check_view(view: object, points: int) -> np.ndarray:
    """One view, ``(points, 2)`` float64 pixels with NaN for unseen points.

    Raises InputError on a wrong shape or type, an infinite coordinate or a
    point seen in one coordinate only.
    """
    try:
        array = np.asarray(view, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"a view must be a numeric array, got {type(view).__name__}") from None
    if array.shape != (points, 2):
        raise InputError(f"a view must have shape ({points}, 2), got {array.shape}")
    return check_tracks(array[None])[0]


def relative_view(view: np.ndarray, basis: Basis) -> np.ndarray | None:
    """Positions relative to the origin ``(points, 2)``, or None when a basis point is unseen."""
    if np.isnan(view[list(basis)]).any():
        return None
    return view - view[basis.origin]
