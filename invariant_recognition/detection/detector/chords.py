"""Outlines crossed by a shallow chord: the edge of a nearer card that the chain follows on.

Where the straight edge of a nearer card cuts an outline near its rim, what
is left of the outline is an arc and a shallow chord, which meet at angles
too blunt for a corner and turn the same way as the arc: the chain runs on
along the chord.  Its edgels lie inside the ellipse, by up to the chord's
depth (a px or a few), and pull the fit toward it: an RMS of tenths of a
px, exact or just not, and an ellipse tenths of a px off.

:func:`drop_chords` refits such curves (an RMS between ``_MIN_RMS_PX``
and ``_MAX_RMS_PX``, an ellipse at least ``FitParams.thin_minor_axis``
wide, an exact ellipse near it for their size as
:func:`.straight_ends.within_reach` judges, and a straight run of
``_MIN_CHORD`` edgels inside the fit by more than its RMS on average)
without the edgels that lie off the conic of the rest, found by
:func:`chord_edgels`: trimming, each round keeping the edgels within
``_TRIM_SIGMAS`` robust sigmas (1.4826 times the median absolute residual
of those within ``_TRIM_FLOOR_PX``, at least ``_TRIM_FLOOR_PX``) of the
previous round's conic, from the curve's best fit without a run of its
pieces.  The refit replaces the curve as an exact conic of the kept
edgels when it is exact and leaves at most ``_RMS_GAIN`` of the curve's
RMS (an exact conic's: the detector's fit of it), and the edgels left out are a chord's: one run along the curve of
``_MIN_CHORD`` edgels to ``_MAX_DROPPED`` of the curve, straight (within
``_CHORD_STRAIGHT_PX`` RMS of a line), and inside the refitted ellipse on
the whole (a card in front covers part of the ellipse; its edge across
the outline lies within it).  The arc evidence of
:class:`~.params.DetectorParams` is checked afterwards with every exact
ellipse's.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..curves import line_rms_many
from ..fitting import FitParams, fit_conics, geometric_distances
from .builder import Builder
from .straight_ends import within_reach

if TYPE_CHECKING:
    from .params import DetectorParams

__all__ = ["drop_chords", "chord_edgels", "chord_edgels_many"]

# Curves whose fit leaves less RMS (px) than this are taken as they are (noise and blur, not a chord), and
# those leaving more are no ellipse that a chord pulled (a chord a few px deep leaves about half a px).
_MIN_RMS_PX = 0.3
_MAX_RMS_PX = 0.6
# Robust sigmas from the conic of the rest beyond which an edgel is left out, and the least distance (px).
_TRIM_SIGMAS = 4.0
_TRIM_FLOOR_PX = 0.3
# Trimming rounds.
_ROUNDS = 3
# Pieces a curve is cut into for the fits without a run of them, and the longest run left out.
_PIECES = 6
_MAX_RUN_PIECES = 2
# Largest share of a curve's edgels a chord may take, fewest edgels it has, and the largest RMS distance
# (px) of its edgels from their line (a card's edge is straight; blur bends its ends into the arc's).
_MAX_DROPPED = 0.4
_MIN_CHORD = 8
_CHORD_STRAIGHT_PX = 0.25
# The refit must leave at most this share of the curve's own RMS.
_RMS_GAIN = 0.5


def chord_edgels(points: np.ndarray, conic: np.ndarray, params: FitParams | None = None) -> np.ndarray:
    """(n,) bool: the points (in order along a curve) trimming leaves out of the conic of the rest.

    ``conic``: the curve's own fit (3x3); ``params``: how the rest is fitted.  A chord's edgels pull
    the curve's own fit so far that their residuals hide among the others', so the trimming starts
    from the best of the curve's fits without one run of its pieces (the curve cut into
    ``_PIECES`` pieces, runs of up to ``_MAX_RUN_PIECES`` of them, cyclically: the most edgels within
    ``_TRIM_FLOOR_PX`` by first-order distance, then the least median one), or from the curve's own fit
    where that is better.
    """
    return chord_edgels_many([points], np.asarray(conic, dtype=np.float64)[None], params)[0]


def chord_edgels_many(curves: list[np.ndarray], conics: np.ndarray, params: FitParams | None = None) -> list[np.ndarray]:
    """:func:`chord_edgels` of many curves (``curves[i]``: (n_i, 2) points, ``conics[i]`` its own fit), the
    fits of each step of all curves made together."""
    k = len(curves)
    if k == 0:
        return []
    starts = np.tile(np.arange(_PIECES), _MAX_RUN_PIECES)
    lengths = np.repeat(np.arange(1, _MAX_RUN_PIECES + 1), _PIECES)
    mats = []
    for i, points in enumerate(curves):
        n = len(points)
        piece = np.repeat(np.arange(_PIECES), np.diff(np.linspace(0, n, _PIECES + 1).round().astype(np.intp)))
        dropped = (np.arange(_PIECES)[None, :] - starts[:, None]) % _PIECES < lengths[:, None]  # (subsets, pieces)
        cands = np.concatenate([np.asarray(conics[i], dtype=np.float64)[None], _direct_fits(points, piece, ~dropped)])
        cands = cands[np.all(np.isfinite(cands), axis=(1, 2))]
        r = _sampson(cands, points)
        mats.append(cands[np.lexsort((np.median(r, axis=1), -np.count_nonzero(r <= _TRIM_FLOOR_PX, axis=1)))[0]])
    keep = [np.ones(len(points), dtype=bool) for points in curves]
    live = list(range(k))
    for _ in range(_ROUNDS):
        todo = []
        for i in live:
            r = np.abs(geometric_distances(mats[i], curves[i]))
            inside = r <= _TRIM_FLOOR_PX
            sigma = 1.4826 * float(np.median(r[inside])) if inside.any() else float(np.median(r))
            previous, keep[i] = keep[i], r <= max(_TRIM_SIGMAS * sigma, _TRIM_FLOOR_PX)
            if keep[i].sum() >= 6 and not keep[i].all() and not np.array_equal(keep[i], previous):
                todo.append(i)
        if not todo:
            break
        offsets = np.concatenate([[0], np.cumsum([int(keep[i].sum()) for i in todo])]).astype(np.int64)
        refit = fit_conics(np.concatenate([curves[i][keep[i]] for i in todo]), offsets, params, covariance=False,
                           screen=False)
        live = [i for i, mat in zip(todo, refit.matrices) if np.all(np.isfinite(mat))]
        for i, mat in zip(todo, refit.matrices):
            mats[i] = mat
    return [~m for m in keep]


def _direct_fits(points: np.ndarray, piece: np.ndarray, kept: np.ndarray) -> np.ndarray:
    """(m, 3, 3) direct least-squares ellipses (Halir and Flusser's form of Fitzgibbon's fit) of the
    subsets of ``points`` made of the pieces ``kept[j]`` (``piece``: each point's piece, in runs along
    the curve, none empty), from the pieces' scatter matrices added up (NaN where a subset has no
    ellipse): starts for the trimming, at a fraction of the cost of fitting each subset."""
    centre = points.mean(axis=0)
    scale = float(np.sqrt(np.mean(np.sum((points - centre) ** 2, axis=1)))) or 1.0
    x, y = ((points - centre) / scale).T
    d = np.column_stack([x * x, x * y, y * y, x, y, np.ones(len(x))])
    outer = (d[:, :, None] * d[:, None, :]).reshape(len(d), 36)
    per_piece = np.add.reduceat(outer, np.searchsorted(piece, np.arange(kept.shape[1])), axis=0)
    scatter = (kept.astype(np.float64) @ per_piece).reshape(len(kept), 6, 6)
    s1, s2, s3 = scatter[:, :3, :3], scatter[:, :3, 3:], scatter[:, 3:, 3:]
    with np.errstate(all="ignore"):
        try:
            t = -np.linalg.solve(s3, np.swapaxes(s2, 1, 2))
        except np.linalg.LinAlgError:
            return np.full((len(kept), 3, 3), np.nan)
        reduced = s1 + s2 @ t
        reduced = np.stack([reduced[:, 2] / 2, -reduced[:, 1], reduced[:, 0] / 2], axis=1)  # C1^-1 M
        _, vecs = np.linalg.eig(reduced)
        vecs = vecs.real
        cond = 4 * vecs[:, 0] * vecs[:, 2] - vecs[:, 1] ** 2
        pick = np.argmax(np.where(cond > 0, cond, -np.inf), axis=1)
        a1 = vecs[np.arange(len(kept)), :, pick]
        a2 = np.einsum("mij,mj->mi", t, a1)
    a, b, c, dx, ey, f = np.concatenate([a1, a2], axis=1).T
    unit = np.stack([np.stack([a, b / 2, dx / 2], -1), np.stack([b / 2, c, ey / 2], -1),
                     np.stack([dx / 2, ey / 2, f], -1)], axis=1)
    to_unit = np.array([[1 / scale, 0.0, -centre[0] / scale], [0.0, 1 / scale, -centre[1] / scale], [0.0, 0.0, 1.0]])
    out = to_unit.T @ unit @ to_unit
    out[~(np.max(np.where(cond > 0, cond, -np.inf), axis=1) > 0)] = np.nan
    return out


def _sampson(conics: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(k, n) first-order (Sampson) distances (px) of ``points`` (n, 2) to each of ``conics`` (k, 3, 3)."""
    x = np.column_stack([points, np.ones(len(points))]).T
    cx = np.swapaxes(conics @ x, 1, 2)  # (k, n, 3)
    value = np.sum(cx * x.T[None], axis=2)
    grad = 2.0 * np.hypot(cx[..., 0], cx[..., 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.nan_to_num(np.abs(value) / grad, nan=np.inf)


def _inside_run(points: np.ndarray, residuals: np.ndarray, rms: float) -> bool:
    """Whether a curve's ``points`` (in order along it) and their residuals from its own fit hold a chord's
    mark: a run of at least ``_MIN_CHORD`` edgels inside the conic (cyclically), on average deeper than
    the fit's RMS, within ``_CHORD_STRAIGHT_PX`` RMS of its line."""
    inside = residuals < 0
    if inside.all() or not inside.any():
        return False
    start = int(np.argmin(inside))  # a point outside: no run wraps past it
    r = np.roll(residuals, -start)
    bounds = np.concatenate([[0], np.nonzero(np.diff((r < 0).astype(np.int8)))[0] + 1, [len(r)]])
    runs = [(a, b) for a, b in zip(bounds[:-1].tolist(), bounds[1:].tolist())
            if b - a >= _MIN_CHORD and r[a] < 0 and float(np.mean(r[a:b])) < -rms]
    if not runs:
        return False
    pts = np.roll(points, -start, axis=0)
    offsets = np.concatenate([[0], np.cumsum([b - a for a, b in runs])]).astype(np.int64)
    return bool(np.any(line_rms_many(np.concatenate([pts[a:b] for a, b in runs]), offsets) <= _CHORD_STRAIGHT_PX))


def _is_chord(points: np.ndarray, dropped: np.ndarray) -> bool:
    """Whether the ``dropped`` points of a curve (in order along it) are a chord's: one run along the curve
    (or one at each end, where the chain began on it), ``_MIN_CHORD`` to ``_MAX_DROPPED`` of the curve,
    within ``_CHORD_STRAIGHT_PX`` RMS of their line."""
    count = int(dropped.sum())
    if count < _MIN_CHORD or count > _MAX_DROPPED * len(points):
        return False
    starts = int(np.count_nonzero(np.diff(dropped.astype(np.int8)) == 1)) + int(dropped[0])
    if starts > 2 or (starts == 2 and not (dropped[0] and dropped[-1])):
        return False
    run = np.roll(points, -int(np.argmin(dropped)), axis=0)[np.roll(dropped, -int(np.argmin(dropped)))] \
        if starts == 2 else points[dropped]
    return bool(line_rms_many(run, np.array([0, count]))[0] <= _CHORD_STRAIGHT_PX)


def drop_chords(builder: Builder, params: DetectorParams) -> None:
    """Replace curves whose fit a chord pulls off (module docstring) by the exact conic of the rest."""
    min_len = params.curves.min_length
    pos = builder.positions
    cands, seen = [], set()
    for e in builder.fits:
        curve = builder.curves[e.curve_id]
        if len(curve) < 2 * min_len or e.curve_id in seen:
            continue
        seen.add(e.curve_id)
        # An exact conic's RMS is that of the fit the detector made (without the edgels a narrow band
        # pushes, say): one outside the range needs no fit of its own.
        if e.kind == "exact" and not _MIN_RMS_PX < e.fits.rms[e.row] <= _MAX_RMS_PX:
            continue
        cands.append((e, curve))
    if not cands:
        return
    offsets = np.concatenate([[0], np.cumsum([len(c) for _, c in cands])]).astype(np.int64)
    flat = np.concatenate([c for _, c in cands])
    own = fit_conics(pos.take(flat, axis=0), offsets, params.fit, covariance=False, screen=False)
    ellipses = builder.ellipses(own, np.arange(len(cands)))
    rms = np.array([e.fits.rms[e.row] if e.kind == "exact" else own.rms[n] for n, (e, _) in enumerate(cands)])
    todo = np.nonzero((rms > _MIN_RMS_PX) & (rms <= _MAX_RMS_PX)
                      & (ellipses[:, 3] >= params.fit.thin_minor_axis))[0]  # thin ellipses: see .needles
    if len(todo):
        # A nearer card cuts one conic of a label, whose other conics lie near it for their size.
        others = np.array([e.ellipse for e in builder.fits if e.kind == "exact"]).reshape(-1, 5)
        itself = np.all(others[None] == np.array([cands[n][0].ellipse for n in todo.tolist()])[:, None], axis=2)
        todo = todo[within_reach(ellipses[todo], others, exclude=itself)]
    points = [pos.take(cands[n][1], axis=0) for n in todo.tolist()]
    inside = [_inside_run(pts, geometric_distances(own.matrices[n], pts), float(rms[n]))
              for n, pts in zip(todo.tolist(), points)]
    todo, points = todo[np.array(inside, dtype=bool)], [pts for pts, ok in zip(points, inside) if ok]
    kept_sets, which = [], []
    for n, pts, dropped in zip(todo.tolist(), points, chord_edgels_many(points, own.matrices[todo], params.fit)):
        curve = cands[n][1]
        if not _is_chord(pts, dropped) or len(curve) - int(dropped.sum()) < min_len:
            continue
        kept_sets.append(curve[~dropped])
        which.append((n, dropped))
    if not kept_sets:
        return
    k_off = np.concatenate([[0], np.cumsum([len(s) for s in kept_sets])]).astype(np.int64)
    refit = fit_conics(pos.take(np.concatenate(kept_sets), axis=0), k_off, params.fit, covariance=False, screen=True)
    exact = refit.exact(params.fit)
    good = []
    for r, (n, dropped) in enumerate(which):
        if not exact[r] or refit.rms[r] > _RMS_GAIN * rms[n]:
            continue
        off_pts = pos.take(cands[n][1][dropped], axis=0)
        if float(np.mean(geometric_distances(refit.matrices[r], off_pts))) >= 0:
            continue  # not inside the ellipse: no card in front made these
        good.append(r)
    if not good:
        return
    replaced = [cands[which[r][0]][0] for r in good]
    builder.fits = [e for e in builder.fits if not any(e is x for x in replaced)]
    for e in replaced:
        builder.edgel_curve[builder.curves[e.curve_id]] = -1  # the chord's edgels belong to no curve
    rows = np.array(good, dtype=np.intp)
    builder.add_many([kept_sets[r] for r in good], refit, rows, "exact")
