"""Recognition of point-set models in one frame of image features (Weinshall §5).

Every ordered four-tuple of the frame's points is a candidate basis (origin,
i, j, k) and every other point a candidate fifth point; each five-tuple is
looked up in the :class:`~.index.PointSetIndex` (the affine tables, then at
each entry the fifth point's residual against the model's ``b`` and the
rigid check of the basis against its ``B``, both within what image noise of
``noise_px`` explains, and ``f_B`` (Eq. 9), ``f_b`` (Eq. 10) at most
``max_f_B``, ``max_f_b``: the verification of §5.1's alignment).  A
model is recognised in a four-tuple when at least ``min_points`` of its
non-basis points are matched there by distinct image points, and when the
match is unlikely to be chance: ``chance``, the expected number of such
detections among points spread at random over the frame's bounding box,
is at most :data:`MAX_CHANCE`.  It is the number of hypotheses tried
(ordered bases times models) times the chance that the basis passes the
rigid test by accident (its acceptance ellipse over the range ``R`` and
``D`` can take at that basis) times, for each matched point, the chance
that one of the other image points falls inside its acceptance disk (the
residual test's, ``CHI2 noise^2 (1 + |b|^2 + (1 - sum b)^2)`` of area
times pi): a model whose basis is nearly coplanar, whose ``b`` are large,
accepts almost anything and earns nothing.  An image point belongs to one
object: detections are taken most significant first (smallest
``chance``) and one that shares a point with a better one is dropped.
The search is ``O(n^5)`` in the number of points ``n``, as the paper says;
:data:`MAX_POINTS` bounds ``n``.
"""

from __future__ import annotations

import functools
import itertools
import math
from typing import NamedTuple

import numpy as np

from ..errors import InputError, shown
from .functions import CHI2_2DOF_999, affine_variance, rigid_variance
from .index import DEFAULT_MAX_F_B, DEFAULT_MAX_F_b, DEFAULT_NOISE_PX, PointSetIndex

__all__ = ["MAX_CHANCE", "MAX_POINTS", "PointDetection", "recognise_points"]

#: Largest expected number of chance detections as good as an accepted one.
MAX_CHANCE = 1.0

#: Most image points one search takes (n (n-1) (n-2) (n-3) (n-4) five-tuples: 95 040 at 12).
MAX_POINTS = 12


class PointDetection(NamedTuple):
    """A recognised point-set model: ``basis``, the image indices of its origin and basis points;
    ``matches``: ``(model point, image point)`` of its other points matched; ``f_B``: the rigid invariant
    of the basis in the image; ``f_b``: the mean affine invariant of the matched points; ``chance``: the number of
    detections as good that the frame's points would give by chance (:func:`recognise_points`)."""

    model_id: int
    label: str
    basis: tuple[int, int, int, int]
    matches: tuple[tuple[int, int], ...]
    f_B: float
    f_b: float
    chance: float

    @property
    def matched(self) -> int:
        """Non-basis model points matched."""
        return len(self.matches)


def recognise_points(index: PointSetIndex, points: object, min_points: int = 3, noise_px: float = DEFAULT_NOISE_PX,
                     max_f_B: float = DEFAULT_MAX_F_B, max_f_b: float = DEFAULT_MAX_F_b) -> list[PointDetection]:
    """The models of ``index`` recognised among image ``points`` ``(n, 2)`` (pixels) whose positions carry noise
    of ``noise_px`` (px per coordinate), the least likely by chance first.

    Raises InputError for more than :data:`MAX_POINTS` points, non-finite
    coordinates, ``min_points`` below 1 or a noise that is not > 0.
    """
    array = np.asarray(points, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 2 or not np.isfinite(array).all():
        raise InputError(f"points must be a finite (n, 2) array, got shape {array.shape}")
    if len(array) > MAX_POINTS:
        raise InputError(f"{len(array)} points: a search takes at most {MAX_POINTS}")
    if isinstance(min_points, bool) or not isinstance(min_points, int) or min_points < 1:
        raise InputError(f"min_points must be an integer >= 1, got {shown(min_points)}")
    if not (np.isfinite(noise_px) and noise_px > 0):
        raise InputError(f"noise_px must be finite and > 0, got {shown(noise_px)}")
    n = len(array)
    if n < 5:
        return []
    tuples = _five_tuples(n)  # origin, i, j, k, fifth
    rel = array[tuples] - array[tuples[:, :1]]
    hits = index.lookup(rel[:, 1:4, 0], rel[:, 1:4, 1], rel[:, 4], noise_px, max_f_B, max_f_b)
    found: dict[tuple[tuple[int, ...], int], dict[int, tuple[int, float]]] = {}
    rigid: dict[tuple[tuple[int, ...], int], float] = {}
    for query, model_id, point, rigid_value, affine in zip(hits.query.tolist(), hits.model_id.tolist(),
                                                           hits.point.tolist(), hits.f_B.tolist(), hits.f_b.tolist()):
        basis = tuple(tuples[query, :4].tolist())
        key = (basis, model_id)
        matches = found.setdefault(key, {})
        image = int(tuples[query, 4])
        if point not in matches and all(image != i for i, _ in matches.values()):
            matches[point] = (image, affine)
        rigid[key] = rigid_value
    span = array.max(axis=0) - array.min(axis=0)
    area = max(float(span[0] * span[1]), 1.0)  # px^2: where chance points would fall
    hypotheses = float(n * (n - 1) * (n - 2) * (n - 3) * max(len(index), 1))
    detections = []
    for (basis, model_id), matches in found.items():
        if len(matches) >= min_points:
            b = index.shape_of(model_id)[sorted(matches)]
            disks = math.pi * CHI2_2DOF_999 * noise_px**2 * affine_variance(b)
            chance = hypotheses * _rigid_chance(index.unit_B_of(model_id), array, basis, noise_px) \
                * float(np.prod(np.minimum((n - 4) * disks / area, 1.0)))
            if chance > MAX_CHANCE:
                continue
            pairs = tuple(sorted((m, i) for m, (i, _) in matches.items()))
            detections.append(PointDetection(model_id, index.label_of(model_id), basis, pairs,  # type: ignore[arg-type]
                                             rigid[(basis, model_id)], float(np.mean([v for _, v in matches.values()])),
                                             chance))
    detections.sort(key=lambda d: (d.chance, -d.matched, d.model_id, d.basis))
    accepted: list[PointDetection] = []
    used: set[int] = set()
    for detection in detections:  # an image point belongs to one object: the better-ranked one
        own = set(detection.basis) | {i for _, i in detection.matches}
        if not own & used:
            accepted.append(detection)
            used |= own
    return accepted


def _rigid_chance(unit_B: np.ndarray, points: np.ndarray, basis: tuple[int, ...], noise_px: float) -> float:
    """The chance that a basis with this image spread passes the rigid test by accident: the test's ellipse
    in ``(R, D)`` (semi-axes ``sqrt(CHI2) sigma_R`` and twice that) over the box ``R`` and ``D`` can fill at
    this basis (``|R| <= |Bx| |y|``, ``|D| <= |Bx| |x| + |By| |y|``)."""
    rel = points[list(basis[1:])] - points[basis[0]]
    x, y = rel[:, 0], rel[:, 1]
    bx, by = unit_B @ x, unit_B @ y
    sigma2 = noise_px**2 * float(rigid_variance(unit_B, x[None], y[None])[0])
    box = float(4 * np.linalg.norm(bx) * np.linalg.norm(y) * (np.linalg.norm(bx) * np.linalg.norm(x)
                                                               + np.linalg.norm(by) * np.linalg.norm(y)))
    return min(1.0, 2 * math.pi * CHI2_2DOF_999 * sigma2 / box) if box > 0 else 1.0


@functools.lru_cache(maxsize=MAX_POINTS + 1)
def _five_tuples(n: int) -> np.ndarray:
    tuples = np.array(list(itertools.permutations(range(n), 5)), dtype=np.int64)
    tuples.setflags(write=False)
    return tuples
