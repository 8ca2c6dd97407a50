"""Indexing point-set models by the affine invariant (Weinshall §5.2), with the rigid check at each entry.

For an ordered five-tuple of image points (origin, the three basis points
and a fifth point ``l``, coordinates relative to the origin), Eq. 3 gives
two linear constraints on the fifth point's affine coordinates ``b``.
Crossing them with basis point 1 and with basis point 2 eliminates ``b1``
and ``b2`` in turn (``c(m, n) = x_m y_n - y_m x_n``)::

    table A:  b2 c(1,2) + b3 c(1,3) = c(1,l),   i.e.  (b2, b3, -1) . (c(1,2), c(1,3), c(1,l)) = 0
    table B:  b1 c(2,1) + b3 c(2,3) = c(2,l),   i.e.  (b1, b3, -1) . (c(2,1), c(2,3), c(2,l)) = 0

(Eq. 14 divides by ``c(1,2)``; kept homogeneous, the image's index is a
direction ``w`` in 3-D, a point of the projective plane, and every index
is finite.)  A model point is therefore a *great circle* of directions in
each table, the set of ``w`` its ``b`` allows, and an image five-tuple is
one direction.  Each table is a cube map of the sphere of directions,
``cells`` x ``cells`` per face (``w`` and ``-w`` are one index); a model
point's circle is written into every cell within ``tolerance`` radians of
it.  A lookup reads one cell per table; an entry is a hit when ``w`` lies
within ``tolerance`` of its circle in both tables (same model, same point),
and the model's rigid invariant ``f_B`` (Eq. 9) of the four basis points is
at most ``max_f_B``.

The cells a lookup reads do not depend on the number of models; what it
then checks is the entries of those cells, about ``2 tolerance / pi`` of the
stored points in each table before the two are intersected.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..errors import InputError, shown
from .functions import rigid_values
from .model_file import PointSetSpec

__all__ = ["DEFAULT_CELLS", "DEFAULT_MAX_F_B", "DEFAULT_TOLERANCE", "PointHit", "PointSetIndex", "table_directions"]

#: Cells per cube face edge of each table.
DEFAULT_CELLS = 32
#: Angle (radians) between an image index and a model point's circle that still matches.
DEFAULT_TOLERANCE = 0.03
#: Largest ``f_B`` of a hit (the paper's fixed threshold).
DEFAULT_MAX_F_B = 0.3


class PointHit(NamedTuple):
    """One model point matching one image five-tuple: ``query`` (row of the lookup), ``model_id``,
    ``label``, ``point`` (index into the model's points) and the rigid invariant ``f_B``."""

    query: int
    model_id: int
    label: str
    point: int
    f_B: float


def table_directions(x: np.ndarray, y: np.ndarray, fifth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two table indices ``w_A``, ``w_B`` ``(n, 3)`` (unit vectors) of five-tuples.

    ``x``, ``y``: ``(n, 3)`` basis coordinates relative to the origin;
    ``fifth``: ``(n, 2)`` the fifth point relative to the origin.
    """
    def cross(m: int, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        return x[:, m] * py - y[:, m] * px

    w_a = np.stack([cross(0, x[:, 1], y[:, 1]), cross(0, x[:, 2], y[:, 2]), cross(0, fifth[:, 0], fifth[:, 1])], axis=1)
    w_b = np.stack([cross(1, x[:, 0], y[:, 0]), cross(1, x[:, 2], y[:, 2]), cross(1, fifth[:, 0], fifth[:, 1])], axis=1)
    return _unit(w_a), _unit(w_b)


class PointSetIndex:
    """The two tables of every stored point-set model's non-basis points.

    ``cells``: cells per cube-face edge; ``tolerance``: radians.  Models are
    added with :meth:`add`; the tables are laid out at the first lookup after
    a change.
    """

    def __init__(self, cells: int = DEFAULT_CELLS, tolerance: float = DEFAULT_TOLERANCE) -> None:
        if isinstance(cells, bool) or not isinstance(cells, int) or not 2 <= cells <= 1024:
            raise InputError(f"cells must be an integer in [2, 1024], got {shown(cells)}")
        if not (math.isfinite(tolerance) and 0 < tolerance < 0.5):
            raise InputError(f"tolerance must be in (0, 0.5) radians, got {shown(tolerance)}")
        self.cells = cells
        self.tolerance = tolerance
        self._models: dict[int, tuple[str, np.ndarray]] = {}
        self._shapes: dict[int, np.ndarray] = {}
        self._normals: list[np.ndarray] = []  # per model: (points, 2, 3) unit normals of its circles
        self._owners: list[tuple[int, np.ndarray]] = []
        self._layout: _Layout | None = None
        self._centres, self._radius = _cell_centres(cells)

    def __len__(self) -> int:
        return len(self._models)

    def add(self, model_id: int, spec: PointSetSpec) -> None:
        """Index the non-basis points of ``spec`` under ``model_id`` (replacing an entry of that id)."""
        if model_id in self._models:
            self.discard(model_id)
        points = np.array([p for p in range(len(spec.b)) if p not in set(spec.basis)], dtype=np.int64)
        b = spec.b[points]
        normals = np.stack([_unit(np.stack([b[:, 1], b[:, 2], -np.ones(len(b))], axis=1)),
                            _unit(np.stack([b[:, 0], b[:, 2], -np.ones(len(b))], axis=1))], axis=1)
        self._models[model_id] = (spec.label, spec.B / np.linalg.norm(spec.B, 2))
        self._shapes[model_id] = spec.b
        self._normals.append(normals)
        self._owners.append((model_id, points))
        self._layout = None

    def discard(self, model_id: int) -> None:
        """Remove a model's entries (nothing when it is not indexed)."""
        if model_id not in self._models:
            return
        del self._models[model_id]
        del self._shapes[model_id]
        keep = [k for k, (owner, _) in enumerate(self._owners) if owner != model_id]
        self._normals = [self._normals[k] for k in keep]
        self._owners = [self._owners[k] for k in keep]
        self._layout = None

    def shape_of(self, model_id: int) -> np.ndarray:
        """The affine shape ``b`` ``(points, 3)`` of an indexed model."""
        return self._shapes[model_id]

    def lookup(self, x: np.ndarray, y: np.ndarray, fifth: np.ndarray, max_f_B: float = DEFAULT_MAX_F_B) -> list[PointHit]:
        """Hits of ``n`` image five-tuples (``x``, ``y``: ``(n, 3)``, ``fifth``: ``(n, 2)``, relative to the origin).

        Raises InputError on mismatched shapes or non-finite coordinates.
        """
        xs, ys, ps = (np.asarray(a, dtype=np.float64) for a in (x, y, fifth))
        if xs.ndim != 2 or xs.shape[1] != 3 or ys.shape != xs.shape or ps.shape != (len(xs), 2):
            raise InputError(f"x, y must be (n, 3) and fifth (n, 2), got {xs.shape}, {ys.shape}, {ps.shape}")
        if not (np.isfinite(xs).all() and np.isfinite(ys).all() and np.isfinite(ps).all()):
            raise InputError("five-tuple coordinates must be finite")
        if not self._models or not len(xs):
            return []
        layout = self._laid_out()
        w_a, w_b = table_directions(xs, ys, ps)
        limit = math.sin(self.tolerance)
        pairs_a = layout.tables[0].candidates(w_a, self.cells, limit)
        pairs_b = layout.tables[1].candidates(w_b, self.cells, limit)
        both = np.intersect1d(pairs_a, pairs_b, assume_unique=True)
        if not len(both):
            return []
        query, entry = np.divmod(both, layout.entries)
        value = rigid_values(layout.rigid[layout.slot[entry]], xs[query], ys[query])  # each hit against its model's B
        keep = np.flatnonzero(value <= max_f_B)
        owners = layout.owner[entry[keep]].tolist()
        return [PointHit(q, m, self._models[m][0], p, f) for q, m, p, f in
                zip(query[keep].tolist(), owners, layout.point[entry[keep]].tolist(), value[keep].tolist())]

    def _laid_out(self) -> _Layout:
        if self._layout is None:
            self._layout = _Layout(self._normals, self._owners, self._centres, self._radius, self.tolerance,
                                   {m: B for m, (_, B) in self._models.items()})
        return self._layout


class _Table:
    """One table: for each stored circle, the cells it passes within the tolerance of, as sorted runs."""

    def __init__(self, normals: np.ndarray, centres: np.ndarray, reach: float) -> None:
        self.normals = normals
        cells, entries = [], []
        for start in range(0, len(normals), 4096):  # chunks keep the (circles x cells) product small
            chunk = normals[start:start + 4096]
            near = np.abs(chunk @ centres.T) <= reach
            e, c = np.nonzero(near)
            cells.append(c)
            entries.append(e + start)
        cell = np.concatenate(cells) if cells else np.empty(0, dtype=np.int64)
        entry = np.concatenate(entries) if entries else np.empty(0, dtype=np.int64)
        order = np.argsort(cell, kind="stable")
        self.cell, self.entry = cell[order], entry[order]

    def candidates(self, w: np.ndarray, cells: int, limit: float) -> np.ndarray:
        """``query * entries + entry`` of every stored circle within ``limit`` (a sine) of each query direction."""
        keys = _cell_keys(w, cells)
        lo = np.searchsorted(self.cell, keys, side="left")
        hi = np.searchsorted(self.cell, keys, side="right")
        counts = np.where(np.abs(w).sum(axis=1) > 0, hi - lo, 0)  # a zero index (collinear points) matches nothing
        if not counts.sum():
            return np.empty(0, dtype=np.int64)
        query = np.repeat(np.arange(len(w)), counts)
        offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        entry = self.entry[np.repeat(lo, counts) + offsets]
        close = np.abs(np.einsum("ij,ij->i", self.normals[entry], w[query])) <= limit
        return np.unique(query[close] * len(self.normals) + entry[close])


class _Layout:
    def __init__(self, normals: list[np.ndarray], owners: list[tuple[int, np.ndarray]], centres: np.ndarray,
                 radius: float, tolerance: float, rigid: dict[int, np.ndarray]) -> None:
        stacked = np.concatenate(normals) if normals else np.empty((0, 2, 3))
        self.entries = len(stacked)
        self.owner = np.concatenate([np.full(len(p), m, dtype=np.int64) for m, p in owners]) if owners else np.empty(0, np.int64)
        self.point = np.concatenate([p for _, p in owners]) if owners else np.empty(0, np.int64)
        self.rigid = np.stack([rigid[m] for m, _ in owners]) if owners else np.empty((0, 3, 3))
        self.slot = np.concatenate([np.full(len(p), k, dtype=np.int64) for k, (_, p) in enumerate(owners)]) if owners \
            else np.empty(0, np.int64)
        reach = math.sin(min(tolerance + radius, math.pi / 2))
        self.tables = (_Table(stacked[:, 0], centres, reach), _Table(stacked[:, 1], centres, reach))


def _unit(v: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, norm, out=np.zeros_like(v), where=norm > 0)


def _cell_keys(w: np.ndarray, cells: int) -> np.ndarray:
    """The cube-map cell of each direction (``w`` and ``-w`` share one)."""
    face = np.argmax(np.abs(w), axis=1)
    rows = np.arange(len(w))
    top = w[rows, face]
    top = np.where(top == 0, 1.0, top)
    u = w[rows, (face + 1) % 3] / top
    v = w[rows, (face + 2) % 3] / top
    iu = np.clip(((u + 1) / 2 * cells).astype(np.int64), 0, cells - 1)
    iv = np.clip(((v + 1) / 2 * cells).astype(np.int64), 0, cells - 1)
    return face * cells * cells + iu * cells + iv


def _cell_centres(cells: int) -> tuple[np.ndarray, float]:
    """Unit directions of the cells' centres, in key order, and the largest angle from a centre to its cell's corners."""
    edges = (np.arange(cells) + 0.5) / cells * 2 - 1
    u, v = np.meshgrid(edges, edges, indexing="ij")
    centres, radius = [], 0.0
    half = 1.0 / cells
    for face in range(3):
        w = np.zeros((cells * cells, 3))
        w[:, face] = 1.0
        w[:, (face + 1) % 3] = u.ravel()
        w[:, (face + 2) % 3] = v.ravel()
        unit = _unit(w)
        centres.append(unit)
        for du, dv in ((half, half), (half, -half), (-half, half), (-half, -half)):
            corner = w.copy()
            corner[:, (face + 1) % 3] += du
            corner[:, (face + 2) % 3] += dv
            cosine = np.clip(np.einsum("ij,ij->i", unit, _unit(corner)), -1.0, 1.0)
            radius = max(radius, float(np.arccos(cosine).max()))
    return np.concatenate(centres), radius
