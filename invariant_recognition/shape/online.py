"""Learning a point-set model frame by frame from features with track ids (what the ``shape_acquisition`` node runs).

The first ``warmup_frames`` frames are kept.  Then the model's points are
fixed: the ids seen in at least ``min_seen`` of those frames; the basis is
the four given ids or the one :func:`~.basis.choose_basis` picks, and the kept
frames go into the incremental estimators of ``B`` and ``b``.  From then on
each frame is one update of both (its cost does not grow with the frames
before it), and the current state gives ``B``, the rigidity residual and
the Cartesian shape ``Q b``.  Features that appear after the warm-up are
not part of the model; :meth:`OnlineShape.reset` starts again.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..errors import GeometryError, InputError, shown
from .affine import AffineShapeEstimator
from .basis import choose_basis
from .depth import cartesian_shape
from .model_file import PointSetSpec
from .rigid import RigidShape, RigidShapeEstimator
from .tracks import Basis

__all__ = ["OnlineShape", "ShapeState"]


class ShapeState(NamedTuple):
    """The learner after a frame.  ``phase``: ``warmup`` (frames kept so far in ``frames``) or ``learning``;
    ``ids``: the model's track ids (empty while warming up); ``rigid``: the current ``B`` with its
    rigidity figures, or None before ``B`` is solvable; ``shape``: ``(len(ids), 3)`` ``Q b`` (NaN rows for
    points not yet determined), or None; ``nearest``: ``B`` was not positive definite (the shape is of the
    nearest positive-definite matrix)."""

    phase: str
    frames: int
    ids: np.ndarray
    rigid: RigidShape | None
    shape: np.ndarray | None
    nearest: bool


class OnlineShape:
    """The frame-by-frame learner (see the module docstring)."""

    def __init__(self, warmup_frames: int = 10, min_seen: float = 0.9, basis_ids: tuple[int, int, int, int] | None = None,
                 projection: str = "weak_perspective") -> None:
        if isinstance(warmup_frames, bool) or not isinstance(warmup_frames, int) or not 3 <= warmup_frames <= 10_000:
            raise InputError(f"warmup_frames must be an integer in [3, 10000], got {shown(warmup_frames)}")
        if not 0 < min_seen <= 1:
            raise InputError(f"min_seen must be in (0, 1], got {shown(min_seen)}")
        if basis_ids is not None and len(set(basis_ids)) != 4:
            raise InputError(f"basis_ids must be four distinct track ids, got {shown(basis_ids)}")
        self.warmup_frames = warmup_frames
        self.min_seen = min_seen
        self.basis_ids = basis_ids
        self.projection = projection
        self.reset()

    def reset(self) -> None:
        """Forget everything: the next frame starts a new warm-up."""
        self._kept: list[tuple[np.ndarray, np.ndarray]] = []
        self._ids = np.empty(0, dtype=np.int64)
        self._rigid: RigidShapeEstimator | None = None
        self._affine: AffineShapeEstimator | None = None
        self.frames = 0

    def add(self, ids: np.ndarray, positions: np.ndarray) -> ShapeState:
        """One frame: track ``ids`` ``(n,)`` at ``positions`` ``(n, 2)`` pixels.

        Raises InputError for mismatched or non-finite input; GeometryError
        at the end of the warm-up when the basis cannot be had (fewer than
        four points seen often enough, given basis ids not among them, or
        tracks that do not span 3-D) — the learner then starts a new warm-up.
        """
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        positions = np.asarray(positions, dtype=np.float64)
        if positions.shape != (len(ids), 2) or not np.isfinite(positions).all():
            raise InputError(f"a frame needs one finite (x, y) per id, got {positions.shape} for {len(ids)} ids")
        self.frames += 1
        if self._rigid is None:
            self._kept.append((ids, positions))
            if len(self._kept) < self.warmup_frames:
                return ShapeState("warmup", len(self._kept), self._ids, None, None, False)
            try:
                self._start()
            except GeometryError:
                self.reset()
                raise
            return self.state()
        self._update(self._view(ids, positions))
        return self.state()

    def state(self) -> ShapeState:
        """The current state (see :class:`ShapeState`)."""
        if self._rigid is None or self._affine is None:
            return ShapeState("warmup", len(self._kept), self._ids, None, None, False)
        if self._rigid.views < self._rigid.min_views:
            return ShapeState("learning", self.frames, self._ids, None, None, False)
        try:
            rigid = self._rigid.shape()
        except GeometryError:
            return ShapeState("learning", self.frames, self._ids, None, None, False)
        affine = self._affine.shape()
        cartesian = cartesian_shape(rigid.B, np.nan_to_num(affine.b))
        shape = np.where(affine.determined[:, None], cartesian.points, np.nan)
        return ShapeState("learning", self.frames, self._ids, rigid, shape, cartesian.nearest)

    def spec(self, label: str, units: str = "px") -> PointSetSpec:
        """The model learned so far, its points those whose ``b`` is determined (track ids as ``track_points``).

        Raises GeometryError while ``B`` is not solvable or not positive definite.
        """
        state = self.state()
        if state.rigid is None or self._affine is None or self._rigid is None:
            raise GeometryError(f"no model yet: {state.frames} frames, {state.phase}")
        if not state.rigid.positive_definite:
            raise GeometryError("B is not positive definite: the views so far do not fit one rigid basis")
        affine = self._affine.shape()
        kept = np.flatnonzero(affine.determined)
        position = {int(p): n for n, p in enumerate(kept)}
        basis = Basis(*(position[p] for p in self._rigid.basis))
        residual = state.rigid.residual_px
        return PointSetSpec(label, units, self.projection, basis, state.rigid.B, affine.b[kept], self._ids[kept],
                            residual if math.isfinite(residual) else math.nan, state.rigid.views)

    def _start(self) -> None:
        counts: dict[int, int] = {}
        for ids, _ in self._kept:
            for i in ids.tolist():
                counts[i] = counts.get(i, 0) + 1
        needed = self.min_seen * len(self._kept)
        self._ids = np.array(sorted(i for i, c in counts.items() if c >= needed), dtype=np.int64)
        if len(self._ids) < 4:
            raise GeometryError(f"{len(self._ids)} features are seen in {self.min_seen:.0%} of the first "
                                f"{len(self._kept)} frames; a basis needs four")
        tracks = np.stack([self._view(ids, positions) for ids, positions in self._kept])
        if self.basis_ids is None:
            basis = choose_basis(tracks, min_seen=self.min_seen)
        else:
            missing = [i for i in self.basis_ids if i not in set(self._ids.tolist())]
            if missing:
                raise GeometryError(f"basis ids {missing} are not among the features seen in the warm-up")
            basis = Basis(*(int(np.searchsorted(self._ids, i)) for i in self.basis_ids))
        self._rigid = RigidShapeEstimator(len(self._ids), basis, projection=self.projection)
        self._affine = AffineShapeEstimator(len(self._ids), basis)
        for view in tracks:
            self._update(view)
        self._kept = []

    def _view(self, ids: np.ndarray, positions: np.ndarray) -> np.ndarray:
        view = np.full((len(self._ids), 2), np.nan)
        where = np.searchsorted(self._ids, ids)
        ok = (where < len(self._ids)) & (self._ids[np.minimum(where, len(self._ids) - 1)] == ids)
        view[where[ok]] = positions[ok]
        return view

    def _update(self, view: np.ndarray) -> None:
        assert self._rigid is not None and self._affine is not None
        self._rigid.add_view(view)
        self._affine.add_view(view)
