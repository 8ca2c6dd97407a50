"""Recognition of point-set models in one frame of image features (Weinshall §5).

Every ordered four-tuple of the frame's points is a candidate basis (origin,
i, j, k) and every other point a candidate fifth point; each five-tuple is
looked up in the :class:`~.index.PointSetIndex` (the affine tables, then the
rigid check ``f_B`` at each entry).  The matches are then verified as in
§5.1's alignment: each matched point's affine invariant ``f_b`` (Eq. 10),
from the model's ``b`` and the image basis, must be at most ``max_f_b``.  A
model is recognised in a four-tuple when at least ``min_points`` of its
non-basis points are matched there by distinct image points.  An image
point belongs to one object: detections are taken best first (most points
matched, then smallest ``f_b + f_B``) and one that shares a point with a
better one is dropped.  The search is ``O(n^5)`` in the number of points
``n``, as the paper says; :data:`MAX_POINTS` bounds ``n``.
"""

from __future__ import annotations

import functools
import itertools
from typing import NamedTuple

import numpy as np

from ..errors import InputError, shown
from .functions import f_b
from .index import DEFAULT_MAX_F_B, PointSetIndex

__all__ = ["DEFAULT_MAX_F_b", "MAX_POINTS", "PointDetection", "recognise_points"]

#: Largest affine invariant ``f_b`` of a verified match.
DEFAULT_MAX_F_b = 0.1

#: Most image points one search takes (n (n-1) (n-2) (n-3) (n-4) five-tuples: 95 040 at 12).
MAX_POINTS = 12


class PointDetection(NamedTuple):
    """A recognised point-set model: ``basis``, the image indices of its origin and basis points;
    ``matches``: ``(model point, image point)`` of its other points matched; ``f_B``: the rigid invariant
    of the basis in the image; ``f_b``: the mean affine invariant of the matched points."""

    model_id: int
    label: str
    basis: tuple[int, int, int, int]
    matches: tuple[tuple[int, int], ...]
    f_B: float
    f_b: float

    @property
    def matched(self) -> int:
        """Non-basis model points matched."""
        return len(self.matches)


def recognise_points(index: PointSetIndex, points: object, min_points: int = 3, max_f_B: float = DEFAULT_MAX_F_B,
                     max_f_b: float = DEFAULT_MAX_F_b) -> list[PointDetection]:
    """The models of ``index`` recognised among image ``points`` ``(n, 2)`` (pixels), most points matched first.

    Raises InputError for more than :data:`MAX_POINTS` points, non-finite
    coordinates or ``min_points`` below 1.
    """
    array = np.asarray(points, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 2 or not np.isfinite(array).all():
        raise InputError(f"points must be a finite (n, 2) array, got shape {array.shape}")
    if len(array) > MAX_POINTS:
        raise InputError(f"{len(array)} points: a search takes at most {MAX_POINTS}")
    if isinstance(min_points, bool) or not isinstance(min_points, int) or min_points < 1:
        raise InputError(f"min_points must be an integer >= 1, got {shown(min_points)}")
    n = len(array)
    if n < 5:
        return []
    tuples = _five_tuples(n)  # origin, i, j, k, fifth
    rel = array[tuples] - array[tuples[:, :1]]
    hits = index.lookup(rel[:, 1:4, 0], rel[:, 1:4, 1], rel[:, 4], max_f_B)
    found: dict[tuple[tuple[int, ...], int], dict[int, int]] = {}
    rigid: dict[tuple[tuple[int, ...], int], float] = {}
    labels: dict[int, str] = {}
    for hit in hits:
        basis = tuple(int(v) for v in tuples[hit.query, :4])
        key = (basis, hit.model_id)
        matches = found.setdefault(key, {})
        image = int(tuples[hit.query, 4])
        if hit.point not in matches and image not in matches.values():
            matches[hit.point] = image
        rigid[key] = hit.f_B
        labels[hit.model_id] = hit.label
    detections = []
    for (basis, model_id), matches in found.items():
        if len(matches) < min_points:
            continue
        b = index.shape_of(model_id)
        rel = array - array[basis[0]]
        x, y = rel[list(basis[1:]), 0], rel[list(basis[1:]), 1]
        values = {m: float(f_b(b[m], x, y, rel[i])) for m, i in matches.items()}
        checked = {m: i for m, i in matches.items() if values[m] <= max_f_b}
        if len(checked) >= min_points:
            affine = float(np.mean([values[m] for m in checked]))
            detections.append(PointDetection(model_id, labels[model_id], basis, tuple(sorted(checked.items())),  # type: ignore[arg-type]
                                             rigid[(basis, model_id)], affine))
    detections.sort(key=lambda d: (-d.matched, d.f_b + d.f_B, d.model_id, d.basis))
    accepted: list[PointDetection] = []
    used: set[int] = set()
    for detection in detections:  # an image point belongs to one object: the better-ranked one
        own = set(detection.basis) | {i for _, i in detection.matches}
        if not own & used:
            accepted.append(detection)
            used |= own
    return accepted


@functools.lru_cache(maxsize=MAX_POINTS + 1)
def _five_tuples(n: int) -> np.ndarray:
    tuples = np.array(list(itertools.permutations(range(n), 5)), dtype=np.int64)
    tuples.setflags(write=False)
    return tuples
