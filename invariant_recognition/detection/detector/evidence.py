"""The evidence an exact ellipse must show on its own edgels: arc coverage, normals, ends, polarity."""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:
    from .params import DetectorParams

__all__ = ["GROUP_MAX_ASPECT", "MIXED_HALF_CHORD_PX", "MIN_COUNTED_SHARE", "ArcEvidence", "arc_coverage_deg", "arc_evidence",
           "arc_evidence_and_coverage", "polarity_share"]


#: A grouped ellipse's largest ratio a / b (two arcs of a flatter one are nearly parallel strokes,
#: which a bar's two edges make as well); an ellipse at least this elongated must reach both ends
#: of its major axis.
GROUP_MAX_ASPECT = 5.0


class EllipseFrames(NamedTuple):
    """Edgels in the axis frames of their ellipses (see :func:`_in_ellipse_frames`).

    ``set_of`` (n,): each edgel's ellipse; ``per`` (n, 5): its ellipse row;
    ``cos``, ``sin`` (n,): of its ellipse's angle; ``u``, ``v`` (n,): its
    position along the major and minor axes from the centre (px).
    """

    set_of: np.ndarray
    per: np.ndarray
    cos: np.ndarray
    sin: np.ndarray
    u: np.ndarray
    v: np.ndarray


def _in_ellipse_frames(
    pts: np.ndarray, ellipses: np.ndarray, counts: np.ndarray
) -> EllipseFrames:
    """Edgels in the axis frames of their ellipses (see :func:`arc_evidence` for the arguments)."""
    set_of = np.repeat(np.arange(len(counts)), counts)
    per = ellipses[set_of]
    cos, sin = np.cos(ellipses[:, 4])[set_of], np.sin(ellipses[:, 4])[set_of]  # per ellipse, not per edgel
    dx, dy = pts[:, 0] - per[:, 0], pts[:, 1] - per[:, 1]
    return EllipseFrames(set_of, per, cos, sin, dx * cos + dy * sin, -dx * sin + dy * cos)


class ArcEvidence(NamedTuple):
    """``ok`` (k,): whether each ellipse shows the arc evidence (:func:`arc_evidence`); ``coverage_deg`` (k,):
    its edgels' coverage of its parametric angle (degrees, :func:`arc_coverage_deg`)."""

    ok: np.ndarray
    coverage_deg: np.ndarray


def arc_evidence(
    pts: np.ndarray, normals: np.ndarray, ellipses: np.ndarray, counts: np.ndarray, params: DetectorParams,
    image_shape: tuple[int, int] | None = None,
) -> np.ndarray:
    """(k,) whether each ellipse shows the arc evidence of ``params`` on its edgels (see :func:`arc_evidence_and_coverage`)."""
    return arc_evidence_and_coverage(pts, normals, ellipses, counts, params, image_shape, coverage=False).ok


def arc_evidence_and_coverage(
    pts: np.ndarray, normals: np.ndarray, ellipses: np.ndarray, counts: np.ndarray, params: DetectorParams,
    image_shape: tuple[int, int] | None = None, coverage: bool = True,
) -> ArcEvidence:
    """Whether each of ``k`` ellipses shows the arc evidence of ``params`` on its edgels, and their coverage.

    ``coverage``: compute the coverage (degrees) even where ``params`` has no coverage test (else NaN there).

    ``pts``, ``normals``: (n, 2) positions (px) and unit gradients of the
    edgels of the ``k`` ellipses, set after set (``counts[i]`` for ellipse
    ``i``); ``ellipses``: (k, 5) rows ``cx, cy, a, b, theta``.  Coverage:
    the number of 10-degree bins of the parametric angle (the angle ``t`` of
    ``p = c + R(theta) (a cos t, b sin t)``) holding an edgel.  Normal: the
    ellipse's normal at an edgel is the gradient of its implicit function
    ``(u/a)^2 + (v/b)^2`` in the ellipse frame ``(u, v)``.  ``image_shape``:
    ``(h, w)`` px of the image, when known: an end of an elongated ellipse's
    major axis outside the image (the frame cuts it off) need not be
    reached.
    """
    k = len(counts)
    set_of, per, cos, sin, u, v = _in_ellipse_frames(pts, ellipses, counts)
    a2, b2 = per[:, 2] ** 2, per[:, 3] ** 2
    ok = np.ones(k, dtype=bool)
    degrees = np.full(k, np.nan)
    if params.min_arc_coverage_deg > 0 or coverage:
        degrees = _coverage_deg(set_of, per, u, v, k)
    if params.min_arc_coverage_deg > 0:
        ok &= degrees >= params.min_arc_coverage_deg
    if params.min_normal_agreement > 0:
        # Normal in the ellipse frame (u / a^2, v / b^2), turned back to the image frame.
        nu, nv = u / a2, v / b2
        nx, ny = nu * cos - nv * sin, nu * sin + nv * cos
        norm = np.hypot(nx, ny)
        # Curvature at the edgel's parametric angle: a b / (a^2 sin^2 t + b^2 cos^2 t)^(3/2).
        a, b = per[:, 2], per[:, 3]
        with np.errstate(invalid="ignore", divide="ignore"):
            cos_err = np.abs(nx * normals[:, 0] + ny * normals[:, 1]) / norm
            s2 = (v / b) ** 2 / ((u / a) ** 2 + (v / b) ** 2)
            kappa = a * b / (a2 * s2 + b2 * (1 - s2)) ** 1.5
        tol = np.minimum(np.radians(params.max_normal_error_deg) + np.arctan(_NORMAL_POSITION_PX * kappa), np.pi / 2)
        agree = cos_err >= np.cos(tol)
        # Half the chord along the normal, |g|^3 / (g_u^2 / a^2 + g_v^2 / b^2) with g = (u / a^2, v / b^2):
        # where the opposite edge is nearer than 2 MIXED_HALF_CHORD_PX, blur (the camera's, motion)
        # mixes the two edges' gradients, and the edgel neither agrees nor disagrees.
        with np.errstate(invalid="ignore", divide="ignore"):
            half_chord = norm**3 / (nu * nu / a2 + nv * nv / b2)
        counted = ~(half_chord < max(MIXED_HALF_CHORD_PX, params.fit.thin_minor_axis))
        n_counted = np.bincount(set_of, weights=counted, minlength=k)
        share = np.bincount(set_of, weights=agree & counted, minlength=k) / np.maximum(n_counted, 1)
        # A thin ellipse's gradients are bent by its opposite edge; it has the thin-ellipse rule instead,
        # and so has one most of whose edgels face their opposite edge that near (its normals tell nothing).
        mixed = n_counted < MIN_COUNTED_SHARE * counts
        ok &= (share >= params.min_normal_agreement) | (ellipses[:, 3] < params.fit.thin_minor_axis) | mixed
    # An elongated ellipse must reach both ends of its major axis: short of one, its edgels are a bar's
    # two nearly straight edges and its rounded end, which fit such an ellipse closely.
    elongated = np.nonzero(ellipses[:, 2] >= GROUP_MAX_ASPECT * ellipses[:, 3])[0]
    if len(elongated):
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        reach = u / per[:, 2]
        limit = params.fit.thin_end_reach
        ahead = np.maximum.reduceat(reach, starts) >= limit
        behind = -np.minimum.reduceat(reach, starts) >= limit
        if image_shape is not None:
            ahead |= _outside(ellipses, 1.0, image_shape)
            behind |= _outside(ellipses, -1.0, image_shape)
        ok[elongated] &= (ahead & behind)[elongated]
    return ArcEvidence(ok, degrees)


def _outside(ellipses: np.ndarray, side: float, image_shape: tuple[int, int]) -> np.ndarray:
    """(k,) whether the end ``c + side a (cos theta, sin theta)`` of each ellipse's major axis lies outside the image.

    Outside: beyond the outer edges of the border pixels (pixel centres at integer coordinates).
    """
    h, w = image_shape
    x = ellipses[:, 0] + side * ellipses[:, 2] * np.cos(ellipses[:, 4])
    y = ellipses[:, 1] + side * ellipses[:, 2] * np.sin(ellipses[:, 4])
    return (x < -0.5) | (x > w - 0.5) | (y < -0.5) | (y > h - 0.5)


def arc_coverage_deg(pts: np.ndarray, ellipses: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(k,) how much of each ellipse's parametric angle its edgels cover (degrees, in 10-degree bins).

    ``pts``, ``ellipses``, ``counts``: as in :func:`arc_evidence`.
    """
    set_of, per, _, _, u, v = _in_ellipse_frames(pts, ellipses, counts)
    return _coverage_deg(set_of, per, u, v, len(counts))


def _coverage_deg(set_of: np.ndarray, per: np.ndarray, u: np.ndarray, v: np.ndarray, k: int) -> np.ndarray:
    """(k,) the parametric-angle coverage (degrees) of edgels in their ellipses' axis frames (:class:`EllipseFrames`)."""
    t = np.arctan2(v / per[:, 3], u / per[:, 2])
    bins = np.minimum(((t + np.pi) * (_ARC_BINS / (2 * np.pi))).astype(np.int64), _ARC_BINS - 1)
    hit = np.zeros((k, _ARC_BINS), dtype=bool)
    hit[set_of, bins] = True
    return hit.sum(axis=1) * (360.0 / _ARC_BINS)


# Position error (px) whose angle at the local radius of curvature is added to the normal tolerance:
# on a small or thin ellipse a sub-pixel offset turns the fitted normal by many degrees.
_NORMAL_POSITION_PX = 0.5
#: Half the chord along an edgel's normal (px) below which its gradient is not counted for or against the
#: ellipse: the opposite edge, twice as far, lies within a few px of motion blur (a hand-held camera's over
#: an exposure), which mixes the two edges' gradients and turns them by tens of degrees.
MIXED_HALF_CHORD_PX = 4.0
#: Least share of an ellipse's edgels that must be counted for its normals to be evidence at all.
MIN_COUNTED_SHARE = 1.0 / 3.0
# Bins of the parametric angle for the arc coverage (10 degrees each).
_ARC_BINS = 36


def polarity_share(pts: np.ndarray, normals: np.ndarray, ellipses: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(k,) the larger share of each ellipse's edgels whose gradient points outward, or inward.

    ``pts``, ``normals``, ``ellipses``, ``counts``: as in :func:`arc_evidence`.
    An outline between two regions has one polarity all round; arcs of
    unrelated edges that happen to lie on one ellipse have either.
    """
    k = len(counts)
    set_of, per, cos, sin, u, v = _in_ellipse_frames(pts, ellipses, counts)
    nu, nv = u / per[:, 2] ** 2, v / per[:, 3] ** 2
    outward = (nu * cos - nv * sin) * normals[:, 0] + (nu * sin + nv * cos) * normals[:, 1] > 0
    share = np.bincount(set_of, weights=outward, minlength=k) / np.maximum(counts, 1)
    return np.maximum(share, 1.0 - share)
