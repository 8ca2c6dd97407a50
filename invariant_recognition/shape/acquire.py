"""Model acquisition from a track array and scoring of a model on another one (Weinshall §4.1, §4.2.2).

:func:`acquire_point_set`: the linear algorithm of §4.1 on tracks: choose
(or take) a basis, solve ``B`` over the views that see it, ``b`` of every
point seen in at least two of them, and keep the points whose ``b`` is
determined.  :func:`score_point_set`: per view of another track array with
the same point numbering, ``f_B`` of the basis and the mean ``f_b`` of the
other points seen (Eq. 9, 10).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..errors import GeometryError, InputError
from .affine import AffineShapeEstimator
from .basis import choose_basis
from .functions import f_B, f_b
from .model_file import PointSetSpec
from .refine import refine_affine
from .rigid import RigidShapeEstimator
from .tracks import Basis, check_tracks, relative_view

__all__ = ["ViewScore", "acquire_point_set", "score_point_set"]


class ViewScore(NamedTuple):
    """One view's scores: ``f_B`` (NaN when a basis point is unseen), the mean ``f_b`` over the ``points``
    other model points seen (NaN when none is)."""

    frame: int
    f_B: float
    f_b: float
    points: int


def acquire_point_set(tracks: object, label: str, basis: object | None = None, units: str = "px",
                      projection: str = "weak_perspective", frames: slice | None = None,
                      refine: bool = True) -> PointSetSpec:
    """A point-set model of ``tracks`` ``(frames, points, 2)``; ``basis`` (origin first) or chosen by :func:`choose_basis`.

    ``frames``: the views to learn from (all by default).  ``refine``: after
    the linear algorithm, fit every view's affine camera and every point's
    ``b`` to all the points (:func:`~.refine.refine_affine`) and solve ``B``
    from the cameras, which reads each view's basis through every point
    instead of four; the rigidity residual is then that of the cameras.  Raises
    InputError on bad tracks or basis, GeometryError when the views do not
    determine ``B``, ``B`` is not positive definite (the views do not fit
    one rigid basis), or fewer than one point beyond the basis is
    determined.
    """
    array = check_tracks(tracks, min_frames=2)
    used = array if frames is None else array[frames]
    chosen = choose_basis(used) if basis is None else Basis.of(basis, array.shape[1])
    rigid = RigidShapeEstimator(array.shape[1], chosen, projection=projection)
    affine = AffineShapeEstimator(array.shape[1], chosen)
    for view in used:
        rel = relative_view(view, chosen)
        if rel is not None:
            rigid.add_coordinates(rel[list(chosen.vectors)])
            affine._add(rel, np.isnan(rel[:, 0]))
    first = affine.shape()
    kept = np.flatnonzero(first.determined)
    if len(kept) < 5:
        raise GeometryError(f"only the basis has a determined affine shape in the {rigid.views} views that see it")
    position = {int(p): n for n, p in enumerate(kept)}
    model_basis = Basis(*(position[p] for p in chosen))
    b = first.b[kept]
    if refine:
        fit = refine_affine(used[:, kept], b, list(model_basis))
        b = fit.b
        rigid = RigidShapeEstimator(len(kept), model_basis, projection=projection)
        for camera in fit.cameras:
            if np.isfinite(camera).all():
                rigid.add_coordinates(camera[1:])
    shape = rigid.shape()
    if not shape.positive_definite:
        raise GeometryError(f"B of basis {list(chosen)} is not positive definite: the {shape.views} views do not fit "
                            "one rigid basis under weak perspective")
    return PointSetSpec(label, units, projection, model_basis, shape.B, b, kept.astype(np.int64),
                        shape.residual_px, shape.views)


def score_point_set(spec: PointSetSpec, tracks: object) -> list[ViewScore]:
    """``f_B`` and mean ``f_b`` of ``spec`` on every view of ``tracks`` (numbered like the model's ``track_points``).

    Raises InputError on bad tracks, or when they hold fewer points than
    the model's numbering needs.
    """
    array = check_tracks(tracks)
    if array.shape[1] <= int(spec.track_points.max()):
        raise InputError(f"the tracks hold {array.shape[1]} points, the model numbers up to {int(spec.track_points.max())}")
    views = array[:, spec.track_points]
    basis = spec.basis
    others = [p for p in range(len(spec.b)) if p not in set(basis)]
    scores = []
    for frame, view in enumerate(views):
        rel = relative_view(view, basis)
        if rel is None:
            scores.append(ViewScore(frame, math.nan, math.nan, 0))
            continue
        x, y = rel[list(basis.vectors), 0], rel[list(basis.vectors), 1]
        rigid = float(f_B(spec.B, x, y))
        seen = [p for p in others if not np.isnan(rel[p, 0])]
        values = [float(f_b(spec.b[p], x, y, rel[p])) for p in seen]
        affine = float(np.mean(values)) if values else math.nan
        scores.append(ViewScore(frame, rigid, affine, len(values)))
    return scores
