"""The detector's record of a frame's curves and conics while they are found, merged and checked."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, NamedTuple, Sequence

import numpy as np

from ...conic import Ellipse
from ..edges import Edgels
from ..fitting import ConicFits, FitParams, SetMoments, fit_conics, fit_invariants, moment_covariances
from .ellipses import ellipse_rows, similar_pairs
from .evidence import arc_evidence_and_coverage
from .records import ConicDetections, FittedConic

if TYPE_CHECKING:
    from .params import DetectorParams

__all__ = ["Entry", "UnionFit", "Builder"]


@dataclass
class Entry:
    """One recorded fit: row ``row`` of ``fits`` (its moments: ``fits.moments``), kind, curve id and ellipse.

    ``ellipse``: (5,) ``cx, cy, a, b, theta`` (see :func:`ellipse_rows`; NaN: not an ellipse).
    ``own``, ``own_row``: where known, the screened conic fit (:func:`~.chains.fit_sets`) of the curve's
    edgels as measured (before any curvature correction), row ``own_row`` of ``own``: what the
    curve is as a general curve again (its moments) and as the first piece of its arcs.
    """

    fits: ConicFits
    row: int
    kind: str
    curve_id: int
    ellipse: np.ndarray
    own: ConicFits | None = None
    own_row: int = -1


class UnionFit(NamedTuple):
    """The fit of the union of two curves' edgels: row ``row`` of ``fits``, whether it is ``exact``, its ``edgels``."""

    fits: ConicFits
    row: int
    exact: bool
    edgels: np.ndarray


class Builder:
    """Collects curves and conics; assigns curve ids.

    ``image_shape``: ``(h, w)`` px of the image the edgels come from, if known (the arc evidence
    excuses what the frame cuts off).  ``blur_var``: the isotropic smoothing variance (px^2) the
    curvature correction assumes; ``band_blur``: returns the one it assumes for the push between
    the two edges of a narrow band and for the model of thin ellipses, with the linear motion blur seen
    beside it (path length px, direction rad; see :mod:`..optics_blur`) (called once, only when there is
    such a band or ellipse; default ``blur_var`` and no motion).
    """

    def __init__(self, positions: np.ndarray, blur_var: float = 0.0, fit_params: FitParams | None = None,
                 image_shape: tuple[int, int] | None = None,
                 band_blur: Callable[[], tuple[float, tuple[float, float]]] | None = None) -> None:
        self.positions = positions
        self.image_shape = image_shape
        self.blur_var = blur_var
        self._band_blur = band_blur
        self._band_blur_var: float | None = None
        self._band_motion = (0.0, 0.0)
        self.fit_params = FitParams() if fit_params is None else fit_params
        self.curves: list[np.ndarray] = []
        self.fits: list[Entry] = []
        self.edgel_curve = np.full(len(positions), -1, dtype=np.int32)
        # Union fits of curve-id pairs already made, see merge_duplicates.
        self.unions: dict[tuple[int, int], UnionFit] = {}
        # Ellipse parameters (ellipse_rows) of all rows of fits objects, by id (the object is kept alive with them).
        self._ellipses: dict[int, tuple[ConicFits, np.ndarray]] = {}
        # The arc coverage (degrees) of the exact ellipses that passed verify_arcs, by curve id, with the ellipse
        # row it was measured on (their edgels are not moved after it).
        self.coverage_deg: dict[int, tuple[np.ndarray, float]] = {}

    def band_blur_var(self) -> float:
        """The isotropic smoothing variance (px^2) of the push between a narrow band's two edges."""
        if self._band_blur_var is None:
            if self._band_blur is None:
                self._band_blur_var = self.blur_var
            else:
                self._band_blur_var, self._band_motion = self._band_blur()
        return self._band_blur_var

    def band_motion(self) -> tuple[float, float]:
        """The linear motion blur seen with :meth:`band_blur_var`'s: path length (px) and direction (rad)."""
        self.band_blur_var()
        return self._band_motion

    def ellipses(self, fits: ConicFits, rows: np.ndarray | Sequence[int]) -> np.ndarray:
        """(len(rows), 5) :func:`ellipse_rows` of ``fits.matrices[rows]`` (all rows of ``fits`` computed once)."""
        known = self._ellipses.get(id(fits))
        if known is None:
            known = self._ellipses[id(fits)] = (fits, ellipse_rows(fits.matrices))
        return known[1][np.asarray(rows, dtype=np.intp)]

    def add_many(self, curves: list[np.ndarray], fits: ConicFits, which: np.ndarray, kind: str,
                 own: tuple[ConicFits, np.ndarray] | None = None) -> list[int]:
        """Record ``fits[which[n]]`` for the edgels ``curves[n]``; return their curve ids.

        ``own``: the screened conic fits of the curves' measured edgels and their rows (see :class:`Entry`), if known.
        """
        which = np.asarray(which, dtype=np.intp)
        if len(which) == 0:
            return []
        first = len(self.curves)
        ids = list(range(first, first + len(which)))
        self.curves.extend(curves)
        own_fits, own_rows = (None, [-1] * len(which)) if own is None else (own[0], np.asarray(own[1]).tolist())
        self.fits.extend(Entry(fits, j, kind, cid, ellipse, own_fits, o)
                         for j, cid, ellipse, o in zip(which.tolist(), ids, self.ellipses(fits, which), own_rows))
        # The curves of one call share no edgels (a later call's curves overwrite earlier ones').
        if len(curves) == 1:
            self.edgel_curve[curves[0]] = first
        else:
            self.edgel_curve[np.concatenate(curves)] = np.repeat(ids, [len(c) for c in curves])
        return ids

    def merge_duplicates(self, params: FitParams) -> None:
        """Merge exact ellipses of the same curve found in different chains.

        Two exact ellipses within 15 % of their minor axis in centre and axes
        are refitted together; the union replaces them when it is exact too.
        Pairs whose union is not exact (a thick ring's two edges) are tried
        once only.  Pairs are taken in order, one merge at a time; the
        unions still to be tried are fitted together in one round (unless
        already in ``self.unions``: the detector fits likely duplicates with
        the refits).
        """
        tried: set[tuple[int, int]] = set()
        unions = self.unions
        while True:
            exact = [i for i, e in enumerate(self.fits) if e.kind == "exact" and e.ellipse[3] > 0]
            if len(exact) < 2:
                return
            pairs = [(exact[a], exact[b]) for a, b in similar_pairs(np.stack([self.fits[i].ellipse for i in exact]))]
            todo = [(i, j, (self.fits[i].curve_id, self.fits[j].curve_id)) for i, j in pairs]
            todo = [t for t in todo if t[2] not in tried]
            if not todo:
                return
            self._fit_unions([key for _, _, key in todo if key not in unions], params, unions)
            for i, j, key in todo:
                tried.add(key)
                union = unions[key]
                if union.exact:
                    self.fits = [f for n, f in enumerate(self.fits) if n not in (i, j)]
                    self.add_many([union.edgels], union.fits, np.array([union.row]), "exact")
                    break
            else:
                return

    def verify_arcs(self, normals: np.ndarray, measured: np.ndarray, params: DetectorParams) -> None:
        """Demote exact ellipses whose edgels lack the arc evidence of :class:`DetectorParams`.

        ``normals``: (n, 2) unit image gradients of the edgels; ``measured``:
        their positions before the curvature correction (restored for the
        demoted curves, which are general curves again: invariant fits when
        ``params.invariant_fits``, else dropped).
        """
        if params.min_arc_coverage_deg <= 0 and params.min_normal_agreement <= 0:
            return
        rows = [i for i, e in enumerate(self.fits) if e.kind == "exact" and e.ellipse[3] > 0]
        if not rows:
            return
        curves = [self.curves[self.fits[i].curve_id] for i in rows]
        counts = np.array([len(c) for c in curves])
        idx = np.concatenate(curves)
        checked = arc_evidence_and_coverage(self.positions[idx], normals[idx],
                                            np.stack([self.fits[i].ellipse for i in rows]), counts, params,
                                            self.image_shape)
        ok = checked.ok
        self.coverage_deg = {self.fits[i].curve_id: (self.fits[i].ellipse, deg)
                             for i, good, deg in zip(rows, ok.tolist(), checked.coverage_deg.tolist()) if good}
        failed = [i for i, good in zip(rows, ok) if not good]
        if not failed:
            return
        for i in failed:
            self.positions[self.curves[self.fits[i].curve_id]] = measured[self.curves[self.fits[i].curve_id]]
        if not params.invariant_fits:
            gone = set(failed)
            self.fits = [e for n, e in enumerate(self.fits) if n not in gone]
            return
        g_curves = [self.curves[self.fits[i].curve_id] for i in failed]
        g_offsets = np.concatenate([[0], np.cumsum([len(c) for c in g_curves])]).astype(np.int64)
        # The measured edgels' moments, where all come from one known fit (those of the chains' first fits).
        owns = {id(self.fits[i].own) for i in failed}
        own = self.fits[failed[0]].own
        moments = (own.moments.take([self.fits[i].own_row for i in failed], derived=("m", "t", "eigen_ratio"))
                   if len(owns) == 1 and own is not None and own.moments is not None else None)
        inv = fit_invariants(self.positions.take(np.concatenate(g_curves), axis=0), g_offsets, covariance=False,
                             moments=moments)
        ellipses = self.ellipses(inv, np.arange(len(failed)))
        keep = []
        for n, i in enumerate(failed):
            if inv.valid[n]:
                e = self.fits[i]
                self.fits[i] = Entry(inv, n, "invariant_fit", e.curve_id, ellipses[n], e.own, e.own_row)
            else:
                keep.append(i)
        if keep:
            gone = set(keep)
            self.fits = [e for n, e in enumerate(self.fits) if n not in gone]

    def _fit_unions(
        self, keys: list[tuple[int, int]], params: FitParams,
        out: dict[tuple[int, int], UnionFit],
    ) -> None:
        """Fit the union of the edgels of each curve pair in ``keys`` (one round) into ``out``."""
        if not keys:
            return
        idx = [np.concatenate([self.curves[a], self.curves[b]]) for a, b in keys]
        offsets = np.concatenate([[0], np.cumsum([len(i) for i in idx])])
        fits = fit_conics(self.positions.take(np.concatenate(idx), axis=0), offsets, params, covariance=False, screen=True)
        exact = fits.exact(params)
        for n, key in enumerate(keys):
            out[key] = UnionFit(fits, n, bool(exact[n]), idx[n])

    def conics(self) -> list[FittedConic]:
        """The recorded fits as :class:`FittedConic`, with their covariances (one batched call)."""
        if not self.fits:
            return []
        parts: dict[int, int] = {}
        stacks: list[ConicFits] = []
        for e in self.fits:
            if id(e.fits) not in parts:
                parts[id(e.fits)] = sum(len(s) for s in stacks)
                stacks.append(e.fits)
        rows = np.array([parts[id(e.fits)] + e.row for e in self.fits])
        mats = np.concatenate([s.matrices for s in stacks])[rows]
        rms = np.concatenate([s.rms for s in stacks])[rows]
        # The rows' moments only: their derived arrays are computed afresh for these rows (the same
        # numbers as carrying them over, at a fraction of the gathers).
        sets: list[SetMoments] = []
        for s in stacks:
            assert s.moments is not None  # every recorded fit carries the moments of its sets
            sets.append(s.moments)

        def gathered(name: str) -> np.ndarray:
            return np.concatenate([getattr(m, name) for m in sets])[rows]

        moments = SetMoments(gathered("counts"), gathered("centre"), gathered("scale"), gathered("valid"),
                             gathered("moments"))
        covs = moment_covariances(mats, moments, rms)
        support = np.concatenate([s.support for s in stacks])[rows].tolist()
        methods = np.concatenate([s.methods for s in stacks])[rows].tolist()
        ratios = np.concatenate([s.eigen_ratio for s in stacks])[rows].tolist()
        return [
            FittedConic(
                matrix=mat,
                ellipse=Ellipse(*e.ellipse.tolist()) if e.ellipse[3] > 0 else None,
                rms=r,
                support=n,
                curve_id=e.curve_id,
                kind=e.kind,
                covariance=cov,
                method=str(method),
                eigen_ratio=ratio,
            )
            for e, mat, r, n, method, ratio, cov in zip(self.fits, mats, rms.tolist(), support, methods, ratios, covs)
        ]

    def result(self, conics: list[FittedConic], shape: tuple[int, int], timings: dict[str, float],
               edges: Edgels) -> ConicDetections:
        """The frame's :class:`ConicDetections`: ``conics`` with the recorded curves and edgels."""
        lengths = np.array([len(c) for c in self.curves], dtype=np.int64)
        offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
        flat = np.concatenate(self.curves).astype(np.int32) if self.curves else np.zeros(0, dtype=np.int32)
        return ConicDetections(
            conics=conics,
            edgels=np.asarray(self.positions, dtype=np.float64),
            edgel_curve=self.edgel_curve,
            curve_offsets=offsets,
            curve_edgels=flat,
            timings_ms=timings,
            image_shape=shape,
            edges=edges,
        )

