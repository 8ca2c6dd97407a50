"""Exact ellipses made of two arcs (an outline cut by an occluder or joined to other edges).

With ``DetectorParams.group_arcs``, :func:`group_arcs` cuts the general
curves into elliptic arcs (:func:`split_into_arcs`) and adds the exact
ellipses that pairs of these arcs and of the exact ellipses that cover too
little of their outline make together.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..curves import line_rms_many
from ..fitting import ConicFits, fit_conics
from .builder import Builder
from .curvature import undo_curvature_bias
from .ellipses import ellipse_rows, same_ellipse, same_ellipses
from .evidence import GROUP_MAX_ASPECT, arc_coverage_deg, arc_evidence, polarity_share

if TYPE_CHECKING:
    from .builder import Entry
    from .params import DetectorParams

__all__ = ["group_arcs", "split_into_arcs"]

# Arcs for grouping (see group_arcs): fewest edgels, RMS residual (px) of a piece that is
# an arc of an ellipse (below the exactness residual: a piece that takes in a few edgels of an
# occluder's edge at its end still fits some ellipse to half a px, and spoils every union), least
# sagitta (px) of an arc to tell the side it curves to.
_MIN_ARC = 12
_ARC_RMS = 0.25
_ARC_MIN_SAGITTA = 0.5

# A grouped ellipse: least share of edgels of one gradient polarity (its largest ratio a / b is
# evidence.GROUP_MAX_ASPECT).
_GROUP_MIN_POLARITY = 0.9
# Two arcs are tried together when their nearest ends are at most this share of their summed lengths apart.
_GROUP_MAX_GAP = 0.25
# An exact ellipse whose edgels cover less of its parametric angle than this (degrees) is an arc for
# grouping too: the rest of its outline is extrapolated, and a few tenths of a px of bias or noise on a
# half-covered ellipse move the other half by px.
_PARTIAL_COVERAGE_DEG = 240.0


def group_arcs(builder: Builder, normals: np.ndarray, params: DetectorParams,
               measured: np.ndarray | None = None) -> None:
    """Add the exact ellipses that pairs of arcs of the general curves make together.

    The general curves at least ``params.curves.min_length`` edgels long
    are cut into arcs (:func:`split_into_arcs`); the exact ellipses whose
    edgels cover less than ``_PARTIAL_COVERAGE_DEG`` of their parametric
    angle are arcs too, whole (a half-covered outline whose one visible arc
    is exact, with the rest of it in a chain that runs on along the
    occluder's edge).  Nearly flat arcs (sagitta under
    ``_ARC_MIN_SAGITTA`` px) are dropped, the side they curve to being
    unknown.
    Two arcs are tried together when they curve toward the side of the
    same gradient polarity (bright or dark on the inside), their
    centroids are no further apart than their summed lengths (two arcs
    covering the 120 degrees an exact ellipse needs are no further
    apart) and their nearest ends no further than a quarter of that.
    All pairs are fitted in one round; the unions that pass the tests of
    :class:`DetectorParams` (``group_arcs``) are taken largest first, and
    replace the exact ellipses among their arcs.
    Grouped ellipses are fitted to the edgels as measured (``measured``,
    (n, 2) px, when given: the builder's positions hold the exact arcs'
    corrected edgels beside the general curves' measured ones) and, when
    ``builder.blur_var`` > 0, refitted to them corrected for the blur's
    curvature bias by that fit (:func:`.curvature.undo_curvature_bias`).
    ``normals``: (n, 2) unit image gradients of the edgels.
    """
    min_len = params.curves.min_length
    general = [e for e in builder.fits if e.kind != "exact" and len(builder.curves[e.curve_id]) >= min_len]
    arcs = split_into_arcs(builder, [builder.curves[e.curve_id] for e in general], params,
                                 [(e.own, e.own_row) for e in general])
    # Which exact ellipse each arc is (None: a piece of a general curve); a union replaces its exact arcs.
    partial = _partial_exact(builder)
    arc_entry: list[Entry | None] = [None] * len(arcs) + partial
    arcs += [builder.curves[e.curve_id] for e in partial]
    if len(arcs) < 2:
        return
    pos = builder.positions
    lengths = np.array([len(a) for a in arcs], dtype=np.float64)
    firsts = pos[[a[0] for a in arcs]]
    lasts = pos[[a[-1] for a in arcs]]
    mid_idx = np.array([a[len(a) // 2] for a in arcs])
    mids = pos[mid_idx]
    inward = (firsts + lasts) / 2 - mids  # toward the centre of curvature
    starts = np.concatenate([[0], np.cumsum(lengths[:-1])]).astype(np.intp)
    centroids = np.add.reduceat(pos.take(np.concatenate(arcs), axis=0), starts, axis=0) / lengths[:, None]
    side = np.sign(np.einsum("ij,ij->i", normals[mid_idx], inward))
    curved = np.hypot(inward[:, 0], inward[:, 1]) >= _ARC_MIN_SAGITTA
    reach = lengths[:, None] + lengths[None, :]
    near = np.hypot(*(centroids[:, None, :] - centroids[None, :, :]).transpose(2, 0, 1)) <= reach
    cand = near & (side[:, None] == side[None, :]) & curved[:, None] & curved[None, :]
    first, second = np.nonzero(np.triu(cand, 1))
    gap = np.min([np.hypot(*(p[first] - q[second]).T) for p in (firsts, lasts) for q in (firsts, lasts)], axis=0)
    keep = gap <= _GROUP_MAX_GAP * reach[first, second]
    first, second = first[keep], second[keep]
    if len(first) == 0:
        return
    sets = [np.concatenate([arcs[i], arcs[j]]) for i, j in zip(first.tolist(), second.tolist())]
    counts = np.array([len(u) for u in sets])
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    flat = np.concatenate(sets)
    if measured is not None and builder.blur_var > 0:
        # The exact arcs' edgels were corrected, the general curves' were not: the union is fitted to its
        # edgels as measured, then refitted to them corrected by that fit (as the exact conics are).
        raw = measured.take(flat, axis=0)
        plain = fit_conics(raw, offsets, params.fit, covariance=False, screen=False)
        moved = undo_curvature_bias(plain.matrices, raw, counts, builder.blur_var)
        fits = fit_conics(moved, offsets, params.fit, covariance=False, screen=True)
    else:
        fits = fit_conics(pos.take(flat, axis=0), offsets, params.fit, covariance=False, screen=True)
    ellipses = builder.ellipses(fits, np.arange(len(sets)))
    ok = fits.exact(params.fit) & (ellipses[:, 3] > 0)
    with np.errstate(invalid="ignore"):
        ok &= ellipses[:, 2] <= GROUP_MAX_ASPECT * ellipses[:, 3]
        # Both arcs bulge away from the centre: it lies on the side each curves toward.
        for k in (first, second):
            ok &= np.einsum("ij,ij->i", ellipses[:, :2] - mids[k], inward[k]) > 0
    rows = np.nonzero(ok)[0]
    if len(rows) == 0:
        return
    sub = np.concatenate([flat[offsets[r] : offsets[r + 1]] for r in rows])
    good = arc_evidence(pos[sub], normals[sub], ellipses[rows], counts[rows], params, builder.image_shape)
    good &= polarity_share(pos[sub], normals[sub], ellipses[rows], counts[rows]) >= _GROUP_MIN_POLARITY
    rows = rows[good]
    found = [e for e in builder.fits if e.kind == "exact" and e.ellipse[3] > 0]
    # Unions that repeat an exact ellipse found before grouping (other than their own exact arcs), all
    # at once; then one another, in order.
    same = same_ellipses(ellipses[rows], np.array([e.ellipse for e in found]).reshape(-1, 5))
    column = {id(e): n for n, e in enumerate(found)}
    for m, r in enumerate(rows.tolist()):
        for a in (int(first[r]), int(second[r])):
            own_entry = arc_entry[a]
            if own_entry is not None:
                same[m, column[id(own_entry)]] = False
    repeats = same.any(axis=1)
    taken: list[np.ndarray] = []
    used: set[int] = set()
    for r in sorted(rows[~repeats].tolist(), key=lambda r: -counts[r]):
        i, j = int(first[r]), int(second[r])
        if i in used or j in used or any(same_ellipse(ellipses[r], t) for t in taken):
            continue
        used.update((i, j))
        taken.append(ellipses[r])
        replaced = [arc_entry[a] for a in (i, j) if arc_entry[a] is not None]
        if replaced:
            builder.fits = [e for e in builder.fits if not any(e is x for x in replaced)]
        builder.add_many([sets[r]], fits, np.array([r]), "exact")


def _partial_exact(builder: Builder) -> list[Entry]:
    """The exact ellipses whose edgels cover less than ``_PARTIAL_COVERAGE_DEG`` of their parametric angle."""
    exact = [e for e in builder.fits if e.kind == "exact" and e.ellipse[3] > 0]
    if not exact:
        return []
    # The coverage measured by verify_arcs where it is that of the same ellipse, else measured here.
    known = [builder.coverage_deg.get(e.curve_id) for e in exact]
    coverage = [k[1] if k is not None and np.array_equal(k[0], e.ellipse) else np.nan for e, k in zip(exact, known)]
    todo = [n for n, deg in enumerate(coverage) if np.isnan(deg)]
    if todo:
        curves = [builder.curves[exact[n].curve_id] for n in todo]
        found = arc_coverage_deg(builder.positions[np.concatenate(curves)], np.stack([exact[n].ellipse for n in todo]),
                                 np.array([len(c) for c in curves]))
        for n, deg in zip(todo, found.tolist()):
            coverage[n] = deg
    return [e for e, deg in zip(exact, coverage) if deg < _PARTIAL_COVERAGE_DEG]

def split_into_arcs(builder: Builder, curves: list[np.ndarray], params: DetectorParams,
                own: list[tuple[ConicFits | None, int]]) -> list[np.ndarray]:
    """The pieces of ``curves``, halved until each fits a real ellipse to ``_ARC_RMS`` px, that are not straight.

    Piece ``i`` of level ``d`` of a curve of ``n`` edgels is edgels
    ``i n / 2^d`` to ``(i + 1) n / 2^d``; levels go down to pieces of
    ``_MIN_ARC`` edgels.  All pieces of all levels that are not straight
    are fitted in one round, screened (a piece whose conic is not well
    determined or thinner than ``fit.min_minor_axis``, by the cheap
    parts of the exactness test, gets no residual and does not fit); a
    curve's arcs are its largest pieces that fit (a straight piece is
    not halved further).  ``own[k]``: curve ``k``'s own screened fit
    and its row (:class:`Entry`; ``(None, -1)``: not known), its level
    0, which is not fitted again: a curve that fits whole is its one
    arc and is not cut.
    """
    straight = params.curves.straight_rms
    # Level 0 where the curve's own fit is known: "arc" (it fits whole), "flat" (straight: no arcs),
    # "cut" (it does not fit: its pieces are tried); None: fitted with the pieces.
    whole: list[str | None] = [None] * len(curves)
    known = [(k, fits, row) for k, (fits, row) in enumerate(own) if fits is not None]
    if known:
        w_idx, w_off = _concat([curves[k] for k, _, _ in known])
        w_bent = line_rms_many(builder.positions.take(w_idx, axis=0), w_off) >= straight
        # Whether each fits whole, the rows of one ConicFits at a time (curves mostly share a few).
        fits_whole = np.zeros(len(known), dtype=bool)
        by_fits: dict[int, list[int]] = {}
        for n, (_, fits, _) in enumerate(known):
            by_fits.setdefault(id(fits), []).append(n)
        for group in by_fits.values():
            fits = known[group[0]][1]
            rows = np.array([known[n][2] for n in group], dtype=np.intp)
            with np.errstate(invalid="ignore"):
                ok = fits.rms[rows] <= _ARC_RMS
            if ok.any():
                ok[ok] = builder.ellipses(fits, rows[ok])[:, 3] > 0
            fits_whole[group] = ok
        for (k, _, _), bent_whole, fit_whole in zip(known, w_bent.tolist(), fits_whole.tolist()):
            whole[k] = "flat" if not bent_whole else "arc" if fit_whole else "cut"
    pieces: list[np.ndarray] = []
    first_piece: list[list[int]] = []  # per curve cut, per level: index of its piece 0 in ``pieces``
    level0: list[int] = []  # pieces whose fit is known not to be an arc: not fitted again
    for c, w in zip(curves, whole):
        n, parts = len(c), 1
        levels: list[int] = []
        if w in ("arc", "flat"):
            first_piece.append(levels)
            continue
        if w == "cut":
            level0.append(len(pieces))
        while n // parts >= _MIN_ARC:
            levels.append(len(pieces))
            pieces += [c[i * n // parts : (i + 1) * n // parts] for i in range(parts)]
            parts *= 2
        first_piece.append(levels)
    fitted_l: list[bool] = []
    bent_l: list[bool] = []
    if pieces:
        idx, offsets = _concat(pieces)
        # Straight pieces (and their halves, straight too) are not fitted.
        bent = line_rms_many(builder.positions.take(idx, axis=0), offsets) >= straight
        to_fit = bent.copy()
        to_fit[level0] = False
        todo = np.nonzero(to_fit)[0]
        fitted = np.zeros(len(pieces), dtype=bool)
        if len(todo):
            b_idx, b_off = _concat([pieces[k] for k in todo.tolist()])
            fits = fit_conics(builder.positions.take(b_idx, axis=0), b_off, params.fit, covariance=False, screen=True)
            with np.errstate(invalid="ignore"):
                fitted[todo] = (fits.rms <= _ARC_RMS) & (ellipse_rows(fits.matrices)[:, 3] > 0)
        fitted_l, bent_l = fitted.tolist(), bent.tolist()
    arcs: list[np.ndarray] = []
    for c, w, levels in zip(curves, whole, first_piece):
        if w == "arc":
            arcs.append(c)
        todo_levels = [(0, 0)] if levels else []
        while todo_levels:
            d, i = todo_levels.pop()
            row = levels[d] + i
            if fitted_l[row]:
                arcs.append(pieces[row])
            elif bent_l[row] and d + 1 < len(levels):
                todo_levels += [(d + 1, 2 * i + 1), (d + 1, 2 * i)]
    return arcs


def _concat(sets: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The edgel index arrays ``sets`` end to end, and their offsets (k + 1,)."""
    return np.concatenate(sets), np.concatenate([[0], np.cumsum([len(q) for q in sets])]).astype(np.int64)
