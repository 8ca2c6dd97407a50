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
it, and each cell's entries are stored contiguously, each with its point's
``b``.

A lookup reads one cell: the one its index falls in, in the table where
image noise moves that index least (noise ``e`` perpendicular to basis
point ``m`` turns table ``m``'s index by about ``|p_m| |e| / |w_m|``).  Both
tables' constraints are components of one quantity, the fifth point's
residual ``e = p_l - (b.x, b.y)``: table A's is ``c(1, e)``, table B's
``c(2, e)``.  So every entry of the cell is checked at once (vectorised
over the cell, on contiguous memory) by that residual, within what image
noise of ``noise_px`` explains (:func:`~.functions.affine_statistic`,
chi-square, 99.9 %), and the survivors by the basis' rigid invariant
against the model's ``B`` (:func:`~.functions.rigid_statistic`), with
``f_B`` (Eq. 9) and ``f_b`` (Eq. 10) at most ``max_f_B`` and ``max_f_b``.

The cells a lookup reads do not depend on the number of models, nor does
the number of array operations; the entries a cell holds are a fixed share
of the stored points (those whose circle passes within ``tolerance`` plus
the cell's radius of it), each crossed off with a few element-wise
operations, and the hits that survive grow with
the models only as accidental matches do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError, shown
from .functions import CHI2_2DOF_999, affine_variance, rigid_check_forms, rigid_forms
from .model_file import PointSetSpec

__all__ = ["DEFAULT_CELLS", "DEFAULT_MAX_F_B", "DEFAULT_MAX_F_b", "DEFAULT_NOISE_PX", "DEFAULT_TOLERANCE", "PointHits",
           "PointSetIndex", "table_directions"]

#: Cells per cube face edge of each table.
DEFAULT_CELLS = 32
#: Angle (radians) between an image index and a model point's circle that still matches.
DEFAULT_TOLERANCE = 0.03
#: Largest ``f_B`` of a hit (the paper's fixed threshold).
DEFAULT_MAX_F_B = 0.3
#: Largest affine invariant ``f_b`` of a hit (the paper's fixed threshold of ``f_B``, applied to ``f_b``).
DEFAULT_MAX_F_b = 0.3
#: Image noise (px, standard deviation per coordinate) the residual and rigid checks allow for.
DEFAULT_NOISE_PX = 1.0


@dataclass(frozen=True)
class PointHits:
    """The model points matching image five-tuples, one row each: ``query`` (row of the lookup), ``model_id``,
    ``point`` (index into the model's points), the rigid invariant ``f_B`` of the basis and the affine invariant
    ``f_b`` of the fifth point (all ``(hits,)`` arrays)."""

    query: np.ndarray
    model_id: np.ndarray
    point: np.ndarray
    f_B: np.ndarray
    f_b: np.ndarray

    def __len__(self) -> int:
        return len(self.query)


def table_directions(x: np.ndarray, y: np.ndarray, fifth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two table indices ``w_A``, ``w_B`` ``(n, 3)`` (unit vectors) of five-tuples.

    ``x``, ``y``: ``(n, 3)`` basis coordinates relative to the origin;
    ``fifth``: ``(n, 2)`` the fifth point relative to the origin.
    """
    w_a, w_b = _crossings(x, y, fifth)
    return _unit(w_a), _unit(w_b)


def _crossings(x: np.ndarray, y: np.ndarray, fifth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(c(1,2), c(1,3), c(1,l))`` and ``(c(2,1), c(2,3), c(2,l))``, ``(n, 3)`` each (px^2)."""
    def cross(m: int, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        return x[:, m] * py - y[:, m] * px

    w_a = np.stack([cross(0, x[:, 1], y[:, 1]), cross(0, x[:, 2], y[:, 2]), cross(0, fifth[:, 0], fifth[:, 1])], axis=1)
    w_b = np.stack([cross(1, x[:, 0], y[:, 0]), cross(1, x[:, 2], y[:, 2]), cross(1, fifth[:, 0], fifth[:, 1])], axis=1)
    return w_a, w_b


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
        self._models[model_id] = (spec.label, spec.B / np.linalg.norm(spec.B, 2))
        self._shapes[model_id] = spec.b
        self._owners.append((model_id, points))
        self._layout = None

    def discard(self, model_id: int) -> None:
        """Remove a model's entries (nothing when it is not indexed)."""
        if model_id not in self._models:
            return
        del self._models[model_id]
        del self._shapes[model_id]
        self._owners = [(owner, points) for owner, points in self._owners if owner != model_id]
        self._layout = None

    def shape_of(self, model_id: int) -> np.ndarray:
        """The affine shape ``b`` ``(points, 3)`` of an indexed model."""
        return self._shapes[model_id]

    def unit_B_of(self, model_id: int) -> np.ndarray:
        """The rigid shape ``B`` of an indexed model divided by its spectral norm."""
        return self._models[model_id][1]

    def label_of(self, model_id: int) -> str:
        """The label of an indexed model."""
        return self._models[model_id][0]

    def lookup(self, x: np.ndarray, y: np.ndarray, fifth: np.ndarray, noise_px: float = DEFAULT_NOISE_PX,
               max_f_B: float = DEFAULT_MAX_F_B, max_f_b: float = DEFAULT_MAX_F_b) -> PointHits:
        """Hits of ``n`` image five-tuples (``x``, ``y``: ``(n, 3)``, ``fifth``: ``(n, 2)``, pixels relative to the
        origin) for image noise ``noise_px`` (px per coordinate), ordered by query.

        Raises InputError on mismatched shapes, non-finite coordinates or a noise that is not > 0.
        """
        xs, ys, ps = (np.asarray(a, dtype=np.float64) for a in (x, y, fifth))
        if xs.ndim != 2 or xs.shape[1] != 3 or ys.shape != xs.shape or ps.shape != (len(xs), 2):
            raise InputError(f"x, y must be (n, 3) and fifth (n, 2), got {xs.shape}, {ys.shape}, {ps.shape}")
        if not (np.isfinite(xs).all() and np.isfinite(ys).all() and np.isfinite(ps).all()):
            raise InputError("five-tuple coordinates must be finite")
        if not (math.isfinite(noise_px) and noise_px > 0):
            raise InputError(f"noise_px must be finite and > 0, got {shown(noise_px)}")
        if not self._models or not len(xs):
            return _NO_HITS
        layout = self._laid_out()
        limit_px2 = CHI2_2DOF_999 * noise_px**2
        query, entry = layout.candidates(*_crossings(xs, ys, ps), xs, ys, ps, limit_px2)
        qx, qy, qp, b = xs[query], ys[query], ps[query], layout.b[entry]
        ex, ey = qp[:, 0] - _dot(qx, b), qp[:, 1] - _dot(qy, b)
        with np.errstate(divide="ignore", invalid="ignore"):
            affine = (np.abs(ex) / _norm(qx) + np.abs(ey) / _norm(qy)) / layout.b_norm[entry]
        keep = ((ex * ex + ey * ey) <= limit_px2 * layout.variance[entry]) & (affine <= max_f_b)
        query, entry, affine = query[keep], entry[keep], affine[keep]
        forms = layout.forms[layout.slot[entry]]
        value, statistic = rigid_check_forms(forms, xs if len(xs) == 1 else xs[query],
                                             ys if len(xs) == 1 else ys[query], noise_px)
        keep = (value <= max_f_B) & (statistic <= CHI2_2DOF_999)
        entry = entry[keep]
        return PointHits(query[keep], layout.owner[entry], layout.point[entry], value[keep], affine[keep])

    def cell_entries(self, x: np.ndarray, y: np.ndarray, fifth: np.ndarray) -> int:
        """The table rows a :meth:`lookup` of these five-tuples reads (one cell each), for a bench."""
        if not self._models:
            return 0
        xs, ys, ps = (np.asarray(a, dtype=np.float64) for a in (x, y, fifth))
        _, (lo, counts) = self._laid_out().cells_read(*_crossings(xs, ys, ps), xs, ys)
        return int(counts.sum())

    def _laid_out(self) -> _Layout:
        if self._layout is None:
            self._layout = _Layout(self._owners, self._shapes, self.cells, self._centres, self._radius, self.tolerance,
                                   {m: B for m, (_, B) in self._models.items()})
        return self._layout


_NO_HITS = PointHits(np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64), np.empty(0),
                     np.empty(0))


def _table(normals: np.ndarray, centres: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """One table in compressed rows, ``(entry, start)``: the stored circles passing within ``reach`` (a sine) of
    cell ``c`` are ``entry[start[c]:start[c + 1]]``."""
    cells, entries = [], []
    for first in range(0, len(normals), 4096):  # chunks keep the (circles x cells) product small
        e, c = np.nonzero(np.abs(normals[first:first + 4096] @ centres.T) <= reach)
        cells.append(c.astype(np.int32))
        entries.append((e + first).astype(np.int32))
    cell = np.concatenate(cells) if cells else np.empty(0, dtype=np.int32)
    entry = np.concatenate(entries) if entries else np.empty(0, dtype=np.int32)
    order = np.argsort(cell, kind="stable")
    return entry[order], np.searchsorted(cell[order], np.arange(len(centres) + 1)).astype(np.int64)


class _Layout:
    """Every stored point's two circles, its ``b`` and the checks' constants, and the two tables."""

    def __init__(self, owners: list[tuple[int, np.ndarray]], shapes: dict[int, np.ndarray], cells: int,
                 centres: np.ndarray, radius: float, tolerance: float, rigid: dict[int, np.ndarray]) -> None:
        empty = np.empty(0, np.int64)
        self.owner = np.concatenate([np.full(len(p), m, dtype=np.int64) for m, p in owners]) if owners else empty
        self.point = np.concatenate([p for _, p in owners]) if owners else empty
        self.slot = np.concatenate([np.full(len(p), k, dtype=np.int64) for k, (_, p) in enumerate(owners)]) \
            if owners else empty
        self.forms = rigid_forms(np.stack([rigid[m] for m, _ in owners])) if owners else np.empty((0, 18))
        self.b = np.concatenate([shapes[m][p] for m, p in owners]) if owners else np.empty((0, 3))
        self.cells = cells
        self.b_norm = np.linalg.norm(self.b, axis=1)
        self.variance = affine_variance(self.b)
        ones = np.ones(len(self.b))
        normal_a = _unit(np.stack([self.b[:, 1], self.b[:, 2], -ones], axis=1))
        normal_b = _unit(np.stack([self.b[:, 0], self.b[:, 2], -ones], axis=1))
        reach = math.sin(min(tolerance + radius, math.pi / 2))
        entry_a, self.start_a = _table(normal_a, centres, reach)
        entry_b, start_b = _table(normal_b, centres, reach)
        self.start_b = start_b + len(entry_a)
        self.entries = np.concatenate([entry_a, entry_b])  # table A's rows, then table B's
        # each row also holds its point's b, so that a cell is screened in one pass over contiguous memory
        self.row_b = np.ascontiguousarray(self.b[self.entries].T, dtype=np.float32)  # (3, rows)
        self.row_deviation = np.sqrt(self.variance[self.entries]).astype(np.float32)  # per px of noise

    def cells_read(self, w_a: np.ndarray, w_b: np.ndarray, xs: np.ndarray,
                   ys: np.ndarray) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
        """Per query (unnormalised indices ``w_a``, ``w_b``; basis ``xs``, ``ys``): whether table A is read, and
        the first row and the row count of the cell read (none for a zero index).

        The table read is the one whose index noise moves least: image noise ``e`` perpendicular to basis
        point ``m`` turns table ``m``'s index by about ``|p_m| |e| / |w_m|``.
        """
        norm_a, norm_b = _norm(w_a), _norm(w_b)
        use_a = np.hypot(xs[:, 0], ys[:, 0]) * norm_b <= np.hypot(xs[:, 1], ys[:, 1]) * norm_a
        key = np.where(use_a, _cell_keys(w_a, self.cells), _cell_keys(w_b, self.cells))
        start = np.where(use_a, self.start_a[key], self.start_b[key])
        end = np.where(use_a, self.start_a[key + 1], self.start_b[key + 1])
        counts = np.where((norm_a > 0) & (norm_b > 0), end - start, 0)
        return use_a, (start, counts)

    def candidates(self, w_a: np.ndarray, w_b: np.ndarray, xs: np.ndarray, ys: np.ndarray, ps: np.ndarray,
                   limit_px2: float) -> tuple[np.ndarray, np.ndarray]:
        """``(query, entry)`` of the entries of each query's cell (:meth:`cells_read`) whose fifth-point residual
        ``|e|^2`` is about ``limit_px2`` times their :func:`~.functions.affine_variance` or less."""
        _, (lo, counts) = self.cells_read(w_a, w_b, xs, ys)
        reach = np.float32(math.sqrt(limit_px2) * (1 + _FLOAT32_SLACK))
        if len(xs) == 1:  # one query: a slice
            cut = slice(int(lo[0]), int(lo[0] + counts[0]))
            rows = int(lo[0]) + _screen(self.row_b[:, cut], self.row_deviation[cut], xs[0], ys[0], ps[0], reach)
            return np.zeros(len(rows), dtype=np.int64), self.entries[rows].astype(np.int64)
        total = int(counts.sum())
        query = np.repeat(np.arange(len(counts)), counts)
        row = np.repeat(lo - (np.cumsum(counts) - counts), counts) + np.arange(total)
        qx, qy, qp = (np.ascontiguousarray(a.T)[:, query] for a in (xs, ys, ps))  # one gather per coordinate
        near = _screen(self.row_b[:, row], self.row_deviation[row], qx, qy, qp, reach)
        return query[near], self.entries[row[near]].astype(np.int64)


#: Relative margin of the float32 screen of a cell over the exact float64 check that follows it.
_FLOAT32_SLACK = 1e-3


def _screen(b: np.ndarray, deviation: np.ndarray, x: np.ndarray, y: np.ndarray, p: np.ndarray,
            reach: np.floating) -> np.ndarray:
    """Indices of the rows whose residual ``|e|`` is at most ``reach`` times their ``deviation`` (``b``:
    ``(3, rows)``; ``x``, ``y``, ``p``: one five-tuple's coordinates, or one column per row).

    ``e_x`` alone first, over every row; ``|e|`` over the few that pass.
    """
    x = x.astype(np.float32)
    ex = b[0] * x[0]
    ex += b[1] * x[1]
    ex += b[2] * x[2]
    ex -= p[0].astype(np.float32)
    limit = deviation * reach
    near = np.flatnonzero(np.abs(ex, out=ex) <= limit)
    if x.ndim == 2:
        x, y, p = x[:, near], y[:, near], p[:, near]
    ey = p[1] - (y[0] * b[0, near] + y[1] * b[1, near] + y[2] * b[2, near])
    return near[ex[near] ** 2 + ey * ey <= limit[near] ** 2]


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a * b).sum(axis=1)


def _norm(a: np.ndarray) -> np.ndarray:
    return np.sqrt((a * a).sum(axis=1))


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
