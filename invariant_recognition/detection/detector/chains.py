"""The fitting rounds over a frame's edgel chains: whole chains, their corner pieces, and the refits."""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from ..curves import CurveChains, corner_pieces, line_rms_many
from ..edges import Edgels, to_grey_levels
from ..fitting import ConicFits, fit_conics, fit_conics_and_invariants, fit_invariants
from ..fitting.exactness import thin_coverage
from .builder import Builder, UnionFit
from .curvature import (
    FACING_MAX_SHARE, FACING_REACH_SIGMAS, THIN_BAND_SLACK_PX, facing_bands, near_facing_edges, undo_curvature_bias,
)
from .ellipses import MERGE_SLACK, ellipse_rows, similar_pairs
from .needles import MAX_MISFIT, ellipse_darkness, needle_minor_limits, needle_positions, needle_rows

if TYPE_CHECKING:
    from ...camera import Intrinsics
    from .params import DetectorParams

__all__ = ["fit_chains", "fit_sets", "segments"]

#: Largest distance (px, Chebyshev) between an open chain's two ends for it to go round a thin ellipse:
#: one pixel missing between them.
_GAP_PX = 2
#: Closed ellipses up to this many times ``FitParams.thin_minor_axis`` wide are asked whether a motion blur makes
#: them thin for the model (:func:`.needles.needle_minor_limits`).
_NEEDLE_SEARCH = 2.0


def fit_chains(
    edgels: Edgels, chains: CurveChains, positions: np.ndarray, params: DetectorParams, builder: Builder,
    lens: Intrinsics | None = None, image: np.ndarray | None = None,
) -> None:
    """Fit every chain: whole if it is an exact conic, else piece by piece.

    A chain that is not an exact conic is broken at its sharp corners; each
    piece that is long enough and not straight is an exact conic or, failing
    that (and with ``params.invariant_fits``), an invariant fit.  Exact
    conics are refitted to their edgels corrected for the blur's curvature
    bias (when ``builder.blur_var`` > 0; the corrected positions replace the
    measured ones in ``positions``, the builder's copy).  With
    ``params.needle_model``, closed chains (and those whose ends are one
    pixel apart) whose first fit is a thin ellipse
    (:func:`.needles.needle_rows`) have their edgels corrected by the model
    of the blurred image instead (:func:`.needles.needle_positions`) and
    stand only on their refits.  ``lens``: the distorting camera when
    ``positions`` are the edgels undistorted (None: they are the edgels'
    own); the model is of the image, so thin ellipses are then corrected
    in its pixels, where the lens leaves a conic that small an ellipse to
    within hundredths of a px, and their corrected edgels undistorted.

    Two fitting rounds, each vectorised over all its sets
    (:func:`.fitting.fit_conics`, screened: residuals only where the cheap
    parts of the exactness test pass): the first fits every chain and,
    speculatively, the corner pieces of every chain (used only where the
    whole chain is not exact); the second refits all exact conics to their
    corrected edgels (the invariant fits, which reuse the first round's
    moments, have their residuals computed in the same pass).
    """
    min_len = params.curves.min_length
    straight = params.curves.straight_rms
    long_k = np.nonzero(chains.lengths() >= min_len)[0]
    if len(long_k) == 0:
        return
    idx, off = segments(chains.edgel_index, chains.offsets, long_k)
    curved = line_rms_many(positions.take(idx, axis=0), off) >= straight
    whole_k = long_k[curved]
    if len(whole_k) == 0:
        return
    idx, off = segments(idx, off, np.nonzero(curved)[0])  # the candidate chains' edgels
    n_whole = len(whole_k)
    found = corner_pieces(edgels.pixels.take(idx, axis=0), off, chains.closed[whole_k], params.curves)
    piece_len = np.diff(found.bounds)
    piece_edgels = idx[np.repeat(off[found.chain], piece_len) + found.index]
    count = np.bincount(found.chain, minlength=n_whole)
    several = count[found.chain] > 1
    long_piece = piece_len >= min_len
    # Pieces of chains with several: fitted if long and not straight.  A chain broken
    # into one piece (it lost a corner point) is a general curve as that piece.
    cand = np.nonzero(several & long_piece)[0]
    if len(cand):
        c_idx, c_off = segments(piece_edgels, found.bounds, cand)
        cand = cand[line_rms_many(positions.take(c_idx, axis=0), c_off) >= straight]
    trimmed = np.nonzero(~several & long_piece)[0]
    p_idx, p_off = segments(piece_edgels, found.bounds, np.concatenate([cand, trimmed]))
    r1_idx = np.concatenate([idx, p_idx])
    r1_off = np.concatenate([off, off[-1] + p_off[1:]])
    bounds = r1_off.tolist()
    curves = [r1_idx[bounds[j] : bounds[j + 1]] for j in range(len(bounds) - 1)]
    n_pieces = len(cand)
    owners = found.chain[cand]
    # A thin ring's inner edge is pushed toward its centre by the band's other edge, its minor
    # axis measured short: with the band correction, the first round lets such conics through
    # down to THIN_BAND_SLACK_PX below the limit, on probation (kept only if they face another
    # conic across a band all round and their refit, of corrected edgels, meets the limit).
    probing = bool(params.narrow_band_correction and builder.blur_var > 0)
    first_fit = replace(params.fit, min_minor_axis=max(0.0, params.fit.min_minor_axis - THIN_BAND_SLACK_PX)) \
        if probing else params.fit
    first = fit_conics(positions.take(r1_idx, axis=0), r1_off, first_fit, covariance=False, screen=True)
    exact = first.exact(first_fit)
    on_probation = exact & ~first.exact(params.fit) if probing else np.zeros(len(exact), dtype=bool)
    needle = np.zeros(len(exact), dtype=bool)
    if params.needle_model and builder.blur_var > 0:

        def wider(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            # A motion blur across a closed ellipse's long sides makes it thin for the model at a larger width.
            near = rows[first.minor_axes[rows] < _NEEDLE_SEARCH * params.fit.thin_minor_axis]
            limits = np.full(len(rows), params.fit.thin_minor_axis)
            reach = np.full(len(rows), np.nan)
            if len(near) == 0:
                return limits, reach
            motion = builder.band_motion()
            if motion[0] <= 0:
                return limits, reach
            at = np.searchsorted(rows, near)
            smoothing = builder.band_blur_var() + 0.25  # as the model's reach of a push: the Sobel's share
            limits[at] = needle_minor_limits(builder.ellipses(first, near)[:, 4] + np.pi / 2, smoothing, motion,
                                             params.fit)
            pts = positions.take(r1_idx, axis=0)
            reach[at] = thin_coverage(first.matrices, pts, np.diff(r1_off), near, 1.0).end_reach[near]
            return limits, reach

        # A chain whose ends are one missing pixel apart (a thin ellipse's faint tip) goes round it too.
        ends = np.abs(edgels.pixels[idx[off[:-1]]] - edgels.pixels[idx[off[1:] - 1]]).max(axis=1)
        round_it = chains.closed[whole_k] | (ends <= _GAP_PX)
        needle[needle_rows(first, np.arange(n_whole), round_it, params.fit, wider)] = True
    on_trial = needle & ~exact  # thin ellipses exact only once corrected
    exact = exact | needle
    whole_exact = exact[:n_whole]
    piece_exact = exact[n_whole : n_whole + n_pieces]
    piece_used = ~whole_exact[owners]
    trimmed_row = {int(found.chain[r]): n_whole + n_pieces + n for n, r in enumerate(trimmed)}
    # General curves: one-piece chains that are not exact (as split), then the pieces that are not.
    one_part = ~found.broken | (count == 1)
    singles = [j if not found.broken[j] else trimmed_row.get(j, -1) for j in np.nonzero(~whole_exact & one_part)[0]]
    exact_idx = [np.nonzero(whole_exact)[0], n_whole + np.nonzero(piece_used & piece_exact)[0]]
    general_idx = np.concatenate(
        [np.array([j for j in singles if j >= 0], dtype=np.intp), n_whole + np.nonzero(piece_used & ~piece_exact)[0]]
    )
    chosen = np.concatenate(exact_idx)
    inv_fits = None
    with_invariants = bool(params.invariant_fits and len(general_idx))
    if with_invariants:
        general = [curves[j] for j in general_idx]
        g_idx, g_offsets = segments(r1_idx, r1_off, general_idx)
        assert first.moments is not None  # fit_conics returns the sets' moments
        g_moments = first.moments.take(general_idx, derived=("m", "t", "eigen_ratio"))  # what the invariant fits use
    second = None
    still = np.zeros(len(chosen), dtype=bool)
    pairs: list[tuple[int, int]] = []
    dropped = np.zeros(len(chosen), dtype=bool)
    unexplained = np.zeros(len(chosen), dtype=bool)
    if builder.blur_var > 0 and len(chosen):
        idx, offsets = segments(r1_idx, r1_off, chosen)
        counts = np.diff(offsets)
        raw = positions.take(idx, axis=0)
        bands, band_var = None, None
        if params.narrow_band_correction:
            # Thin ellipses on trial are left out: their first fits are too far off to measure a band by.
            bands = np.full(len(idx), np.nan)
            b_sets = np.nonzero(~on_trial[chosen])[0]
            b_idx, b_off = segments(np.arange(len(idx)), offsets, b_sets)
            bands[b_idx] = facing_bands(first.matrices[chosen[b_sets]], raw[b_idx], edgels.normals[idx[b_idx]],
                                        np.diff(b_off), FACING_REACH_SIGMAS * np.sqrt(builder.blur_var + 1.0 / 3.0))
            # Conics facing another on a small share of their points leave those out of the refit (below);
            # the others (a thin ring's two edges, facing each other all round) have them corrected.
            share = np.add.reduceat(np.isfinite(bands).astype(np.float64), offsets[:-1]) / counts
            few = np.repeat(share <= FACING_MAX_SHARE, counts)
            facing = np.isfinite(bands) & few
            bands[few] = np.nan
            dropped = on_probation[chosen] & (share <= FACING_MAX_SHARE)
            if np.isfinite(bands).any():
                band_var = builder.band_blur_var()
        moved = undo_curvature_bias(first.matrices[chosen], raw, counts, builder.blur_var, bands, band_var,
                                    builder.band_motion() if params.optics_blur_sigma == 0.0 else (0.0, 0.0))
        # Thin ellipses that face another conic all round (a thin ring's edges) have the band correction.
        ringed = (share > FACING_MAX_SHARE) if bands is not None else np.zeros(len(chosen), dtype=bool)
        thin = np.nonzero(needle[chosen] & ~ringed)[0]
        unexplained[needle[chosen] & ringed] = True
        t_idx = np.zeros(0, dtype=np.intp)
        if len(thin):
            t_idx, t_off = segments(np.arange(len(idx)), offsets, thin)
            optics_var = builder.band_blur_var() - (edgels.sigma**2 + 1.0 / 12.0)
            if lens is None:
                seen, chosen_ellipses, thin_mats = raw, builder.ellipses(first, chosen), first.matrices[chosen[thin]]
            else:
                seen = edgels.positions.take(idx, axis=0)
                in_image = fit_conics(seen, offsets, params.fit, covariance=False)
                chosen_ellipses, thin_mats = ellipse_rows(in_image.matrices), in_image.matrices[thin]

            def darkness(which: np.ndarray) -> np.ndarray:
                return np.array([ellipse_darkness(chosen_ellipses[n], seen[offsets[n]:offsets[n + 1]],
                                                  edgels.normals[idx[offsets[n]:offsets[n + 1]]])
                                 for n in which.tolist()])

            owner = np.full(len(edgels.positions), -1, dtype=np.int64)
            owner[idx] = np.repeat(np.arange(len(chosen)), counts)
            needles = needle_positions(edgels, idx[t_idx], t_off, thin_mats, optics_var,
                                       params.fit, chosen_ellipses, darkness, thin, owner,
                                       to_grey_levels(image) if image is not None else None, builder.band_motion())
            # A thin ellipse the model does not explain keeps the edge corrections; on trial, it is dropped.
            kept_thin = needles.misfit <= MAX_MISFIT
            use = np.repeat(kept_thin, np.diff(t_off))
            corrected = needles.positions[use]
            moved[t_idx[use]] = corrected if lens is None else lens.undistort_points(corrected)
            unexplained[thin[~kept_thin]] = True
            t_idx = t_idx[use]
        # Likely duplicates (see Builder.merge_duplicates) have their unions fitted in this round too,
        # on the positions the corrections would leave if every refit stays exact (curves may share edgels).
        if params.merge_duplicates:
            pairs = similar_pairs(builder.ellipses(first, chosen), slack=MERGE_SLACK)
        if pairs:
            assumed = positions.copy()
            assumed[idx] = moved
        union_idx = [np.concatenate([curves[chosen[a]], curves[chosen[b]]]) for a, b in pairs]
        unions = [assumed.take(u, axis=0) for u in union_idx]
        # Edgels facing another conic across a narrow band are pushed by it: the refits leave them out
        # (with the band correction, those of conics that face another on a small share of their points).
        if bands is None:
            facing = near_facing_edges(first.matrices[chosen], moved, edgels.normals.take(idx, axis=0), counts,
                                       builder.blur_var)
        facing[t_idx] = False  # the model's correction is the whole of theirs
        fitted = moved[~facing]
        fitted_offsets = np.concatenate([[0], np.cumsum(np.add.reduceat((~facing).astype(np.int64), offsets[:-1]))])
        union_offsets = fitted_offsets[-1] + np.cumsum([len(u) for u in unions], dtype=np.int64)
        r2_points = np.concatenate([fitted] + unions)
        r2_offsets = np.concatenate([fitted_offsets.astype(np.int64), union_offsets])
        if with_invariants:  # one residual pass for the refits and the invariant fits
            # General curves share no edgels with exact ones: the corrections below leave their points as they are.
            second, inv_fits = fit_conics_and_invariants(
                r2_points, r2_offsets, params.fit, positions.take(g_idx, axis=0), g_offsets, g_moments
            )
        else:
            second = fit_sets(r2_points, r2_offsets, params)
        second_exact = second.exact(params.fit)
        still = second_exact[: len(chosen)] & ~dropped & ~(unexplained & on_trial[chosen])
        kept = np.repeat(still, counts)
        positions[idx[kept]] = moved.compress(kept, axis=0)
    # Conics on probation or trial stand only on their refits.
    dropped = (on_probation | on_trial)[chosen] & ~still
    # Whole chains first, then pieces; in each, the kept refits first.
    curve_id = np.full(len(chosen), -1)
    start = 0
    for group in exact_idx:
        rows = np.arange(start, start + len(group))
        start += len(group)
        ok = still[rows]
        rows_first = rows[~ok & ~dropped[rows]]
        if second is not None:
            curve_id[rows[ok]] = builder.add_many([curves[chosen[n]] for n in rows[ok]], second, rows[ok], "exact",
                                                  own=(first, chosen[rows[ok]]))
        builder.add_many([curves[chosen[n]] for n in rows_first], first, chosen[rows_first], "exact",
                         own=(first, chosen[rows_first]))
    for n, (a, b) in enumerate(pairs):
        # Kept where it is the union merge_duplicates would fit: both refits kept, same positions.
        if still[a] and still[b] and np.array_equal(unions[n], positions.take(union_idx[n], axis=0)):
            row = len(chosen) + n
            assert second is not None  # the refits are made whenever there are pairs
            builder.unions[(int(curve_id[a]), int(curve_id[b]))] = UnionFit(second, row, bool(second_exact[row]),
                                                                            union_idx[n])
    if with_invariants:
        if inv_fits is None:
            inv_fits = fit_invariants(positions.take(g_idx, axis=0), g_offsets, covariance=False, moments=g_moments)
        valid = np.nonzero(inv_fits.valid)[0]
        builder.add_many([general[n] for n in valid.tolist()], inv_fits, valid, "invariant_fit",
                         own=(first, general_idx[valid]))


def fit_sets(points: np.ndarray, offsets: np.ndarray, params: DetectorParams) -> ConicFits:
    """Screened :func:`.fitting.fit_conics` of the point sets ``points[offsets[i]:offsets[i+1]]``."""
    return fit_conics(points, offsets, params.fit, covariance=False, screen=True)


def segments(flat: np.ndarray, bounds: np.ndarray, which: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Segments ``which`` of ``flat`` (segment ``i``: ``flat[bounds[i]:bounds[i + 1]]``), one after another.

    Returns the gathered values and their (len(which) + 1,) offsets.
    """
    which = np.asarray(which, dtype=np.intp)
    counts = bounds[which + 1] - bounds[which]
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return flat[np.arange(offsets[-1]) + np.repeat(bounds[which] - offsets[:-1], counts)], offsets
