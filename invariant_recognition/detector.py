"""Conic detector: image -> edges -> curves -> conics (Forsyth et al. §III-A/B).

:func:`detect_conics` runs the signal flow of §III-A on one grey image:

1. Canny edges with sub-pixel edgels (:mod:`.edges`);
2. edgel chains with drop-outs repaired (:mod:`.curves`);
3. edgels undistorted with the camera's lens model when ``intrinsics`` has
   distortion, so conics are in *undistorted* pixels;
4. per chain, straight and short chains are dropped; a conic is fitted
   (:func:`.fitting.fit_conics`, all chains at once); if the chain is not an exact conic it is
   broken at sharp corners and each long, non-straight piece is tried as
   an exact conic; curves that are not exact conics are represented by the
   affine-invariant fit of §III-B (``kind="invariant_fit"``) when
   ``params.invariant_fits`` (a rectangle's outline breaks into four
   straight sides and gives nothing);
5. exact conics are refitted to their edgels corrected for the smoothing's
   bias (see ``DetectorParams.curvature_correction``): the pull toward the
   centre of curvature, and on thin ellipses the push apart of the two
   opposite edges (a band ``2h`` px wide blurred by variance ``s_n^2``
   across it moves each edge out by ``delta = (2h + delta) exp(-2h(h +
   delta) / s_n^2)``, tenths of a px at b = 2 px);
6. exact conics that are the same curve seen in several chains (an ellipse
   cut by a crossing edge) are merged when their union is still exact;
7. each exact ellipse must show on its own edgels the evidence that makes
   the claim hold on real edges (arc coverage, gradients along its normal,
   both ends of an elongated one; see :class:`DetectorParams`), else it is
   a general curve;
8. with ``params.group_arcs``, the general curves are cut into elliptic
   arcs, and pairs of arcs whose union is an exact ellipse with that
   evidence (and one gradient polarity) add it: an outline cut by an
   occluder or joined to other edges at junctions, none of whose curves
   is exact alone.

Measured (``bench/bench_detection.py --scenes --frames 200``, 640x480,
optics blur 0.7 px not told to the detector): shape error median 0.021 px
(0.040 px with the Gaussian-only correction); ellipses with a true
semi-minor axis of 2-3 px found as exact 97 % (0 % with the old 3 px
limit), 1.5-2 px 36 %.

Cost (``bench/bench_detection.py --speed``): two fitting rounds per frame
(chains and their corner pieces; refits after the curvature correction,
with the unions of likely duplicates), each vectorised over its sets, and
with ``group_arcs`` two more (the arcs of the general curves, and their
pairs); the invariant fits and all covariances come from the stored
per-set moments.

All coordinates are pixels with pixel centres at integer coordinates, x
right, y down.  Conic matrices are 3x3 symmetric at unit Frobenius norm.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .camera import Intrinsics
from .conic import Ellipse
from .curves import CurveChains, CurveParams, corner_pieces, line_rms_many, link_edgels
from .edges import EdgeParams, Edgels, checked_grey, detect_edges
from .errors import CalibrationError, InputError
from .fitting import (
    ConicFits, FitParams, SetMoments, fit_conics, fit_conics_and_invariants, fit_invariants, moment_covariances,
)

__all__ = ["DetectorParams", "FittedConic", "ConicDetections", "detect_conics", "KINDS"]

#: Values of :attr:`FittedConic.kind`.
KINDS = ("exact", "invariant_fit")


@dataclass(frozen=True)
class DetectorParams:
    """Parameters of :func:`detect_conics`.

    ``edges``, ``curves``, ``fit``: parameters of the stages (see
    :class:`~.edges.EdgeParams`, :class:`~.curves.CurveParams`,
    :class:`~.fitting.FitParams`; units there).  ``min_side``: images with a
    side shorter than this many px give an empty result.  ``max_pixels``:
    images with more pixels raise :class:`InputError` (default 4096 x 4096).
    ``invariant_fits``: pass curves that are not exact conics on as
    affine-invariant fits (``kind="invariant_fit"``).  ``merge_duplicates``:
    merge exact conics found in several chains of the same curve.
    ``curvature_correction``: refit exact conics to edgels corrected for the
    smoothing's pull toward the centre of curvature (``s_t^2 kappa / 2`` px,
    which shortens the major axis of a slanted ellipse by tenths of a px),
    with ``s_t^2`` the variance along the edge of all the smoothing an edgel
    has seen: the detector's Gaussian blur, 1/12 (pixel area),
    ``optics_blur_sigma^2`` (the camera's own blur, px, if known; default 0),
    and the detector's own Sobel and sub-pixel interpolation (about 0.55
    px^2, depending on the edge direction; see ``_tangential_variance``).
    Without ``optics_blur_sigma`` the camera's blur (``sigma_o^2 kappa / 2``)
    is left uncorrected.

    Evidence an exact ellipse must also show on its own edgels (checked on
    the final ellipses, after duplicates are merged; one that fails is a
    general curve, an invariant fit when ``invariant_fits``):
    ``min_arc_coverage_deg``: its edgels cover at least this much of the
    ellipse's parametric angle (degrees, counted in 10-degree bins): a
    short arc of any smooth curve fits some ellipse closely, and the
    ellipse it fits says little beyond the arc.  ``max_normal_error_deg``,
    ``min_normal_agreement``: at least that fraction of its edgels have an
    image gradient (as measured, in distorted pixels when the lens
    distorts) within ``max_normal_error_deg`` of the ellipse's normal
    (the edge runs along the ellipse, not merely through points near it),
    widened at each edgel by the angle 0.5 px subtends at the ellipse's
    radius of curvature there; edgels whose opposite edge along the normal
    is nearer than ``2 fit.thin_minor_axis`` px are not counted (blur, the
    camera's or motion's, mixes the two edges' gradients there), and
    ellipses thinner than ``fit.thin_minor_axis``, whose gradients the
    opposite edge bends all round, are held to the thin-ellipse rule of
    :class:`~.fitting.FitParams` instead.  An ellipse at least 5 times as
    long as wide (the limit of grouped ellipses below) must reach both ends
    of its major axis, to ``fit.thin_end_reach`` of the semi-major axis:
    short of one end, its edgels may be a bar's two nearly straight edges
    and its rounded end, which fit such an ellipse closely.

    ``group_arcs``: look for exact ellipses made of two arcs of the general
    curves (an outline cut by an occluder or merged with other edges at
    junctions, so that no single curve is exact; see
    :meth:`_Builder.group_arcs`).  The pair's union must be an exact
    ellipse that bulges away from its centre on both arcs, shows the arc
    evidence above, has one gradient polarity (at least 90 % of its
    edgels bright inside, or dark inside) and is at most 5 times as long
    as wide; each arc is used once, and a union that repeats an exact
    ellipse already found is left out.
    """

    edges: EdgeParams = field(default_factory=EdgeParams)
    curves: CurveParams = field(default_factory=CurveParams)
    fit: FitParams = field(default_factory=FitParams)
    min_side: int = 16
    max_pixels: int = 4096 * 4096
    invariant_fits: bool = True
    merge_duplicates: bool = True
    curvature_correction: bool = True
    optics_blur_sigma: float = 0.0
    min_arc_coverage_deg: float = 120.0
    max_normal_error_deg: float = 10.0
    min_normal_agreement: float = 0.85
    group_arcs: bool = True

    def __post_init__(self) -> None:
        if self.min_side < 3:
            raise InputError(f"min_side must be >= 3 px, got {self.min_side}")
        if self.max_pixels < self.min_side**2:
            raise InputError(f"max_pixels must be >= min_side^2, got {self.max_pixels}")
        if not (self.optics_blur_sigma >= 0 and math.isfinite(self.optics_blur_sigma)):
            raise InputError(f"optics_blur_sigma must be >= 0 px, got {self.optics_blur_sigma}")
        if not (0 <= self.min_arc_coverage_deg <= 360):
            raise InputError(f"min_arc_coverage_deg must be in [0, 360], got {self.min_arc_coverage_deg}")
        if not (0 < self.max_normal_error_deg <= 90):
            raise InputError(f"max_normal_error_deg must be in (0, 90], got {self.max_normal_error_deg}")
        if not (0 <= self.min_normal_agreement <= 1):
            raise InputError(f"min_normal_agreement must be in [0, 1], got {self.min_normal_agreement}")


@dataclass(frozen=True)
class FittedConic:
    """One conic found in an image.

    ``matrix``: (3, 3) symmetric, unit Frobenius norm, undistorted pixels.
    ``ellipse``: its geometric parameters when it is a real ellipse, else
    None.  ``rms``: geometric RMS residual of the fit, px.  ``support``:
    edgels used.  ``curve_id``: the curve (see :class:`ConicDetections`) it
    was fitted to.  ``kind``: ``"exact"`` (passed the exactness test of
    §III-A) or ``"invariant_fit"`` (a general curve represented by its
    affine-invariant conic, §III-B).  ``covariance``: (6, 6) first-order
    covariance of ``conic_to_coefficients(matrix)``.  ``method``: the fitting
    method used; ``eigen_ratio``: the scatter-matrix eigenvalue ratio.
    """

    matrix: np.ndarray
    ellipse: Ellipse | None
    rms: float
    support: int
    curve_id: int
    kind: str
    covariance: np.ndarray
    method: str = ""
    eigen_ratio: float = float("nan")


@dataclass(frozen=True)
class ConicDetections:
    """Result of :func:`detect_conics` for one image.

    ``conics``: the fitted conics.  ``edgels``: (n, 2) float64 sub-pixel
    edge positions in undistorted pixels (all edgels of the image; those of
    exact conics after the curvature correction, see
    :class:`DetectorParams`).
    ``edgel_curve``: (n,) int32, the curve id of each edgel (-1: on no
    fitted curve; an edgel shared by two merged duplicates: the merged one).  ``curve_offsets``, ``curve_edgels``: curve ``k`` is the ordered
    edgel list ``curve_edgels[curve_offsets[k]:curve_offsets[k + 1]]``
    (indices into ``edgels``).  ``timings_ms``: wall time per stage, ms
    (``edges``, ``curves``, ``undistort``, ``fits``, ``total``).
    ``image_shape``: (h, w) of the input.  ``edges``: the
    :class:`~.edges.Edgels` the conics were found in, as
    :func:`~.edges.detect_edges` gave them (distorted pixels, with gradient
    directions and the pixel map: what verification by back-projection
    needs, without detecting the edges again); None for an image too small
    to search.
    """

    conics: list[FittedConic]
    edgels: np.ndarray
    edgel_curve: np.ndarray
    curve_offsets: np.ndarray
    curve_edgels: np.ndarray
    timings_ms: dict[str, float]
    image_shape: tuple[int, int]
    edges: Edgels | None = None

    def curve_points(self, curve_id: int) -> np.ndarray:
        """(m, 2) undistorted edgel positions of curve ``curve_id``, in order."""
        if not 0 <= curve_id < len(self.curve_offsets) - 1:
            raise InputError(f"no curve {curve_id}; there are {len(self.curve_offsets) - 1}")
        idx = self.curve_edgels[self.curve_offsets[curve_id] : self.curve_offsets[curve_id + 1]]
        return self.edgels[idx]

    @property
    def exact(self) -> list[FittedConic]:
        """The conics that passed the exactness test."""
        return [c for c in self.conics if c.kind == "exact"]


def detect_conics(
    image: np.ndarray, intrinsics: Intrinsics | None = None, params: DetectorParams | None = None
) -> ConicDetections:
    """Find conics in a grey ``image`` (uint8, uint16 or float; (h, w) or (h, w, 1)).

    ``intrinsics``: when given and distorting, edgels are undistorted
    before fitting; its size must match the image.  Constant and tiny
    images give an empty result; empty, NaN-laden, colour, oversized or
    wrongly typed images raise :class:`InputError`.
    """
    params = DetectorParams() if params is None else params
    t0 = time.perf_counter()
    shape = _check_shape(image, params)
    if intrinsics is not None and (intrinsics.width, intrinsics.height) != (shape[1], shape[0]):
        raise CalibrationError(
            f"calibration is for {intrinsics.width}x{intrinsics.height} px, image is {shape[1]}x{shape[0]}"
        )
    if min(shape) < params.min_side:
        return _empty(shape, {"total": (time.perf_counter() - t0) * 1e3})
    edgels = detect_edges(image, params.edges)
    t1 = time.perf_counter()
    chains = link_edgels(edgels, params.curves)
    t2 = time.perf_counter()
    positions = edgels.positions
    if intrinsics is not None and intrinsics.has_distortion and len(positions):
        positions = intrinsics.undistort_points(positions)
    t3 = time.perf_counter()
    measured = positions
    positions = np.array(positions, dtype=np.float64)  # corrected in place for exact conics
    blur_var = edgels.sigma**2 + 1.0 / 12.0 + params.optics_blur_sigma**2 if params.curvature_correction else 0.0
    builder = _Builder(positions, blur_var, params.fit)
    _fit_chains(edgels, chains, positions, params, builder)
    if params.merge_duplicates:
        builder.merge_duplicates(params.fit)
    builder.verify_arcs(edgels.normals, measured, params)
    if params.group_arcs:
        builder.group_arcs(edgels.normals, params)
    conics = builder.conics()
    t4 = time.perf_counter()
    timings = {
        "edges": (t1 - t0) * 1e3,
        "curves": (t2 - t1) * 1e3,
        "undistort": (t3 - t2) * 1e3,
        "fits": (t4 - t3) * 1e3,
        "total": (t4 - t0) * 1e3,
    }
    return builder.result(conics, shape, timings, edgels)


def _check_shape(image: np.ndarray, params: DetectorParams) -> tuple[int, int]:
    arr = checked_grey(image, params.max_pixels)
    return int(arr.shape[0]), int(arr.shape[1])


def _fit_chains(
    edgels: Edgels, chains: CurveChains, positions: np.ndarray, params: DetectorParams, builder: "_Builder"
) -> None:
    """Fit every chain: whole if it is an exact conic, else piece by piece.

    A chain that is not an exact conic is broken at its sharp corners; each
    piece that is long enough and not straight is an exact conic or, failing
    that (and with ``params.invariant_fits``), an invariant fit.  Exact
    conics are refitted to their edgels corrected for the blur's curvature
    bias (when ``builder.blur_var`` > 0; the corrected positions replace the
    measured ones in ``positions``, the builder's copy).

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
    idx, off = _segments(chains.edgel_index, chains.offsets, long_k)
    curved = line_rms_many(positions.take(idx, axis=0), off) >= straight
    whole_k = long_k[curved]
    if len(whole_k) == 0:
        return
    idx, off = _segments(idx, off, np.nonzero(curved)[0])  # the candidate chains' edgels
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
        c_idx, c_off = _segments(piece_edgels, found.bounds, cand)
        cand = cand[line_rms_many(positions.take(c_idx, axis=0), c_off) >= straight]
    trimmed = np.nonzero(~several & long_piece)[0]
    p_idx, p_off = _segments(piece_edgels, found.bounds, np.concatenate([cand, trimmed]))
    r1_idx = np.concatenate([idx, p_idx])
    r1_off = np.concatenate([off, off[-1] + p_off[1:]])
    bounds = r1_off.tolist()
    curves = [r1_idx[bounds[j] : bounds[j + 1]] for j in range(len(bounds) - 1)]
    n_pieces = len(cand)
    owners = found.chain[cand]
    first = _fit_sets(positions.take(r1_idx, axis=0), r1_off, params)
    exact = first.exact(params.fit)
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
        g_idx, g_offsets = _segments(r1_idx, r1_off, general_idx)
        g_moments = first.moments.take(general_idx, derived=("m", "t", "eigen_ratio"))  # what the invariant fits use
    second = None
    still = np.zeros(len(chosen), dtype=bool)
    pairs: list[tuple[int, int]] = []
    if builder.blur_var > 0 and len(chosen):
        idx, offsets = _segments(r1_idx, r1_off, chosen)
        counts = np.diff(offsets)
        moved = _undo_curvature_bias(first.matrices[chosen], positions.take(idx, axis=0), counts, builder.blur_var)
        # Likely duplicates (see _Builder.merge_duplicates) have their unions fitted in this round too,
        # on the positions the corrections would leave if every refit stays exact (curves may share edgels).
        if params.merge_duplicates:
            pairs = _similar_pairs(builder.ellipses(first, chosen), slack=_MERGE_SLACK)
        if pairs:
            assumed = positions.copy()
            assumed[idx] = moved
        union_idx = [np.concatenate([curves[chosen[a]], curves[chosen[b]]]) for a, b in pairs]
        unions = [assumed.take(u, axis=0) for u in union_idx]
        union_offsets = offsets[-1] + np.cumsum([len(u) for u in unions], dtype=np.int64)
        r2_points, r2_offsets = np.concatenate([moved] + unions), np.concatenate([offsets, union_offsets])
        if with_invariants:  # one residual pass for the refits and the invariant fits
            # General curves share no edgels with exact ones: the corrections below leave their points as they are.
            second, inv_fits = fit_conics_and_invariants(
                r2_points, r2_offsets, params.fit, positions.take(g_idx, axis=0), g_offsets, g_moments
            )
        else:
            second = _fit_sets(r2_points, r2_offsets, params)
        second_exact = second.exact(params.fit)
        still = second_exact[: len(chosen)]
        kept = np.repeat(still, counts)
        positions[idx[kept]] = moved.compress(kept, axis=0)
    # Whole chains first, then pieces; in each, the kept refits first.
    curve_id = np.full(len(chosen), -1)
    start = 0
    for group in exact_idx:
        rows = np.arange(start, start + len(group))
        start += len(group)
        ok = still[rows]
        if second is not None:
            curve_id[rows[ok]] = builder.add_many([curves[chosen[n]] for n in rows[ok]], second, rows[ok], "exact",
                                                  own=(first, chosen[rows[ok]]))
        builder.add_many([curves[chosen[n]] for n in rows[~ok]], first, chosen[rows[~ok]], "exact",
                         own=(first, chosen[rows[~ok]]))
    for n, (a, b) in enumerate(pairs):
        # Kept where it is the union merge_duplicates would fit: both refits kept, same positions.
        if still[a] and still[b] and np.array_equal(unions[n], positions.take(union_idx[n], axis=0)):
            row = len(chosen) + n
            builder.unions[(int(curve_id[a]), int(curve_id[b]))] = (second, row, bool(second_exact[row]), union_idx[n])
    if with_invariants:
        if inv_fits is None:
            inv_fits = fit_invariants(positions.take(g_idx, axis=0), g_offsets, covariance=False, moments=g_moments)
        valid = np.nonzero(inv_fits.valid)[0]
        builder.add_many([general[n] for n in valid.tolist()], inv_fits, valid, "invariant_fit",
                         own=(first, general_idx[valid]))


def _fit_sets(points: np.ndarray, offsets: np.ndarray, params: DetectorParams) -> ConicFits:
    """Screened :func:`.fitting.fit_conics` of the point sets ``points[offsets[i]:offsets[i+1]]``."""
    return fit_conics(points, offsets, params.fit, covariance=False, screen=True)


def _undo_curvature_bias(mats: np.ndarray, pts: np.ndarray, counts: np.ndarray, blur_var: float) -> np.ndarray:
    """Edgels moved away from their centre of curvature by ``s_t^2 kappa / 2``.

    Smoothing a curved step edge with a kernel of variance ``s_t^2`` along
    the edge (tangentially) moves the gradient maximum toward the centre of
    curvature by ``s_t^2 kappa / 2`` (``kappa``: curvature, 1/px; exact to
    first order in ``s kappa``; the gradient-magnitude profile along the
    normal stays a Gaussian, so the parabolic sub-pixel step is unbiased
    about it).  ``s_t^2`` is :func:`_tangential_variance` at each point's
    normal, with ``blur_var`` the isotropic part.  ``kappa`` is that of the
    fitted conic ``mats[i]`` (for the ``counts[i]`` points of set ``i``, sets
    one after another) at each point:
    ``(F_y^2 F_xx - 2 F_x F_y F_xy + F_x^2 F_yy) / |grad F|^3``.  The shift
    is capped at 0.5 px (where ``s kappa`` is not small the formula fails).
    """
    # Per point (a, b), (b, c), (d, e): the gradient's two components come from one operation on
    # (2, n) arrays, with the same arithmetic as the per-component expressions.
    coef = mats.reshape(len(mats), 9)[:, [0, 1, 1, 4, 2, 5]].T
    per_point = np.repeat(coef, counts, axis=1)
    ab, bc, de = per_point[0:2], per_point[2:4], per_point[4:6]
    a, b, c = ab[0], ab[1], bc[1]
    grad = ab * pts[:, 0]
    grad += bc * pts[:, 1]
    grad += de
    grad *= 2  # (F_x, F_y) = 2 (a x + b y + d, b x + c y + e)
    fx, fy = grad[0], grad[1]
    g = np.hypot(fx, fy)
    g = np.where(g > 0, g, np.inf)
    kappa = (fy * fy * 2 * a - 2 * fx * fy * 2 * b + fx * fx * 2 * c) / g**3
    cos, sin = np.abs(grad / g)
    sin2phi_sq = (2 * sin * cos) ** 2
    var_n = blur_var + 1.0 / 3.0 + sin2phi_sq / 12  # variance across the edge (see _tangential_variance)
    shift = np.clip(_tangential_variance(cos, sin, blur_var, sin2phi_sq, var_n) * kappa / 2, -0.5, 0.5)
    # Across a thin ellipse the opposite edge is near: the width along the normal is
    # the other root of F(p + t n) = 0, t = 2 |grad F| / (n^T grad^2 F n) (grad^2 F = 2 Q).
    curv_n = 2 * (a * fx * fx + 2 * b * fx * fy + c * fy * fy) / (g * g)
    with np.errstate(divide="ignore", invalid="ignore"):
        half_width = np.where(curv_n > 0, g / curv_n, np.inf)
    shift = shift - _band_repulsion(half_width, var_n)
    return pts + (shift / g)[:, None] * grad.T


def _band_repulsion(half_width: np.ndarray, var_n: np.ndarray, iterations: int = 6) -> np.ndarray:
    """Outward shift (px) of the gradient maximum of each edge of a band ``2 half_width`` px wide.

    Smoothing a band between two opposite step edges at ``+-h`` with a
    Gaussian of variance ``var_n`` (across the edges) gives the gradient
    magnitude ``G(y - h) - G(y + h)``, whose maximum lies at ``y = h +
    delta`` with ``delta = (2 h + delta) exp(-2 h (h + delta) / var_n)``
    (solved by fixed-point iteration from 0): the two edges push each other
    apart.  Negligible (< 0.01 px) where ``h > 1.9 sqrt(var_n)``, and taken
    as 0 where ``h > 2.5 sqrt(var_n)`` (< 1e-4 px); capped at 0.5 px (where
    the two maxima merge the model fails).
    """
    out = np.zeros(len(half_width))
    near = np.nonzero(half_width * half_width < 6.25 * var_n)[0]
    if len(near) == 0:  # no thin ellipse: nothing to iterate
        return out
    h, var = half_width[near], var_n[near]
    delta = np.zeros(len(near))
    for _ in range(iterations):
        delta = np.minimum((2 * h + delta) * np.exp(-2 * h * (h + delta) / var), 0.5)
    out[near] = delta
    return out


def _tangential_variance(
    cos: np.ndarray, sin: np.ndarray, blur_var: float, sin2phi_sq: np.ndarray | None = None,
    s_n: np.ndarray | None = None,
) -> np.ndarray:
    """Variance (px^2) along the edge of all the smoothing an edgel of unit normal ``(cos, sin)`` has seen.

    ``cos, sin``: absolute normal components.  The sum of

    - ``blur_var``: isotropic Gaussian variances (the detector's blur, the
      pixel area's 1/12, the optics' blur);
    - the 3x3 Sobel pair: ``dx`` smooths by ``[1, 2, 1] / 4`` across x
      (variance 1/2) and differentiates by the central difference (a box of
      variance 1/3) along x, ``dy`` likewise; the magnitude weights them by
      ``cos^2`` and ``sin^2``, giving ``1/2 - sin^2(2 phi) / 12`` along the
      edge;
    - the bilinear interpolation of the two side samples of the sub-pixel
      step (at the pixel centre plus or minus the normal): weights of
      variance ``f (1 - f)`` per axis for the fractional offsets ``f = cos,
      sin``, ``sin^2 cos (1 - cos) + cos^2 sin (1 - sin)`` along the edge.
      Only the side samples see it; the parabola's vertex moves by
      ``1 / (2 s_n^2 (exp(1 / (2 s_n^2)) - 1))`` of their shift for a
      Gaussian profile of variance ``s_n^2`` across the edge (``blur_var``
      plus the Sobel pair's ``1/3 + sin^2(2 phi) / 12``).

    ``sin2phi_sq`` (``(2 sin cos)^2``) and ``s_n`` (that variance across the
    edge): the same numbers, when the caller has them already.
    """
    if sin2phi_sq is None:
        sin2phi_sq = (2 * sin * cos) ** 2
    sobel_t = 0.5 - sin2phi_sq / 12
    if s_n is None:
        s_n = blur_var + 1.0 / 3.0 + sin2phi_sq / 12
    bilinear_t = sin * sin * cos * (1 - cos) + cos * cos * sin * (1 - sin)
    return blur_var + sobel_t + bilinear_t / (2 * s_n * np.expm1(0.5 / s_n))


def _segments(flat: np.ndarray, bounds: np.ndarray, which: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Segments ``which`` of ``flat`` (segment ``i``: ``flat[bounds[i]:bounds[i + 1]]``), one after another.

    Returns the gathered values and their (len(which) + 1,) offsets.
    """
    which = np.asarray(which, dtype=np.intp)
    counts = bounds[which + 1] - bounds[which]
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return flat[np.arange(offsets[-1]) + np.repeat(bounds[which] - offsets[:-1], counts)], offsets


@dataclass
class _Entry:
    """One recorded fit: row ``row`` of ``fits`` (its moments: ``fits.moments``), kind, curve id and ellipse.

    ``ellipse``: (5,) ``cx, cy, a, b, theta`` (see :func:`_ellipse_rows`; NaN: not an ellipse).
    ``own``, ``own_row``: where known, the screened conic fit (:func:`_fit_sets`) of the curve's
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


class _Builder:
    """Collects curves and conics; assigns curve ids."""

    def __init__(self, positions: np.ndarray, blur_var: float = 0.0, fit_params: FitParams | None = None) -> None:
        self.positions = positions
        self.blur_var = blur_var
        self.fit_params = FitParams() if fit_params is None else fit_params
        self.curves: list[np.ndarray] = []
        self.fits: list[_Entry] = []
        self.edgel_curve = np.full(len(positions), -1, dtype=np.int32)
        # Union fits of curve-id pairs already made (fits, row, exact, edgels), see merge_duplicates.
        self.unions: dict[tuple[int, int], tuple[ConicFits, int, bool, np.ndarray]] = {}
        # Ellipse parameters (_ellipse_rows) of all rows of fits objects, by id (the object is kept alive with them).
        self._ellipses: dict[int, tuple[ConicFits, np.ndarray]] = {}

    def ellipses(self, fits: ConicFits, rows: np.ndarray) -> np.ndarray:
        """(len(rows), 5) :func:`_ellipse_rows` of ``fits.matrices[rows]`` (all rows of ``fits`` computed once)."""
        known = self._ellipses.get(id(fits))
        if known is None:
            known = self._ellipses[id(fits)] = (fits, _ellipse_rows(fits.matrices))
        return known[1][np.asarray(rows, dtype=np.intp)]

    def add_many(self, curves: list[np.ndarray], fits: ConicFits, which: np.ndarray, kind: str,
                 own: tuple[ConicFits, np.ndarray] | None = None) -> list[int]:
        """Record ``fits[which[n]]`` for the edgels ``curves[n]``; return their curve ids.

        ``own``: the screened conic fits of the curves' measured edgels and their rows (see :class:`_Entry`), if known.
        """
        which = np.asarray(which, dtype=np.intp)
        if len(which) == 0:
            return []
        first = len(self.curves)
        ids = list(range(first, first + len(which)))
        self.curves.extend(curves)
        own_fits, own_rows = (None, [-1] * len(which)) if own is None else (own[0], np.asarray(own[1]).tolist())
        self.fits.extend(_Entry(fits, j, kind, cid, ellipse, own_fits, o)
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
            pairs = [(exact[a], exact[b]) for a, b in _similar_pairs(np.stack([self.fits[i].ellipse for i in exact]))]
            todo = [(i, j, (self.fits[i].curve_id, self.fits[j].curve_id)) for i, j in pairs]
            todo = [t for t in todo if t[2] not in tried]
            if not todo:
                return
            self._fit_unions([key for _, _, key in todo if key not in unions], params, unions)
            for i, j, key in todo:
                tried.add(key)
                fits, row, is_exact, idx = unions[key]
                if is_exact:
                    self.fits = [f for n, f in enumerate(self.fits) if n not in (i, j)]
                    self.add_many([idx], fits, np.array([row]), "exact")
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
        ok = _arc_evidence(self.positions[idx], normals[idx], np.stack([self.fits[i].ellipse for i in rows]),
                           counts, params)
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
                   if len(owns) == 1 and own is not None else None)
        inv = fit_invariants(self.positions.take(np.concatenate(g_curves), axis=0), g_offsets, covariance=False,
                             moments=moments)
        ellipses = self.ellipses(inv, np.arange(len(failed)))
        keep = []
        for n, i in enumerate(failed):
            if inv.valid[n]:
                e = self.fits[i]
                self.fits[i] = _Entry(inv, n, "invariant_fit", e.curve_id, ellipses[n], e.own, e.own_row)
            else:
                keep.append(i)
        if keep:
            gone = set(keep)
            self.fits = [e for n, e in enumerate(self.fits) if n not in gone]

    def group_arcs(self, normals: np.ndarray, params: DetectorParams) -> None:
        """Add the exact ellipses that pairs of arcs of the general curves make together.

        The general curves at least ``params.curves.min_length`` edgels long
        are cut into arcs (:meth:`_split_into_arcs`); nearly flat arcs
        (sagitta under ``_ARC_MIN_SAGITTA`` px) are dropped, the side they
        curve to being unknown.
        Two arcs are tried together when they curve toward the side of the
        same gradient polarity (bright or dark on the inside), their
        centroids are no further apart than their summed lengths (two arcs
        covering the 120 degrees an exact ellipse needs are no further
        apart) and their nearest ends no further than a quarter of that.
        All pairs are fitted in one round; the unions that pass the tests of
        :class:`DetectorParams` (``group_arcs``) are taken largest first.
        Grouped ellipses are fitted to the edgels as measured (no curvature
        correction).
        ``normals``: (n, 2) unit image gradients of the edgels.
        """
        min_len = params.curves.min_length
        general = [e for e in self.fits if e.kind != "exact" and len(self.curves[e.curve_id]) >= min_len]
        arcs = self._split_into_arcs([self.curves[e.curve_id] for e in general], params,
                                     [(e.own, e.own_row) for e in general])
        if len(arcs) < 2:
            return
        pos = self.positions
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
        fits = fit_conics(pos.take(flat, axis=0), offsets, params.fit, covariance=False, screen=True)
        ellipses = self.ellipses(fits, np.arange(len(sets)))
        ok = fits.exact(params.fit) & (ellipses[:, 3] > 0)
        with np.errstate(invalid="ignore"):
            ok &= ellipses[:, 2] <= _GROUP_MAX_ASPECT * ellipses[:, 3]
            # Both arcs bulge away from the centre: it lies on the side each curves toward.
            for k in (first, second):
                ok &= np.einsum("ij,ij->i", ellipses[:, :2] - mids[k], inward[k]) > 0
        rows = np.nonzero(ok)[0]
        if len(rows) == 0:
            return
        sub = np.concatenate([flat[offsets[r] : offsets[r + 1]] for r in rows])
        good = _arc_evidence(pos[sub], normals[sub], ellipses[rows], counts[rows], params)
        good &= _polarity_share(pos[sub], normals[sub], ellipses[rows], counts[rows]) >= _GROUP_MIN_POLARITY
        rows = rows[good]
        found = [e.ellipse for e in self.fits if e.kind == "exact" and e.ellipse[3] > 0]
        # Unions that repeat an exact ellipse found before grouping, all at once; then one another, in order.
        repeats = _same_ellipses(ellipses[rows], np.array(found).reshape(-1, 5)).any(axis=1)
        taken: list[np.ndarray] = []
        used: set[int] = set()
        for r in sorted(rows[~repeats].tolist(), key=lambda r: -counts[r]):
            i, j = int(first[r]), int(second[r])
            if i in used or j in used or any(_same_ellipse(ellipses[r], t) for t in taken):
                continue
            used.update((i, j))
            taken.append(ellipses[r])
            self.add_many([sets[r]], fits, np.array([r]), "exact")

    def _split_into_arcs(self, curves: list[np.ndarray], params: DetectorParams,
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
        and its row (:class:`_Entry`; ``(None, -1)``: not known), its level
        0, which is not fitted again: a curve that fits whole is its one
        arc and is not cut.
        """
        straight = params.curves.straight_rms
        # Level 0 where the curve's own fit is known: "arc" (it fits whole), "flat" (straight: no arcs),
        # "cut" (it does not fit: its pieces are tried); None: fitted with the pieces.
        whole: list[str | None] = [None] * len(curves)
        known = [k for k, (fits, _) in enumerate(own) if fits is not None]
        if known:
            w_idx, w_off = _concat([curves[k] for k in known])
            w_bent = line_rms_many(self.positions.take(w_idx, axis=0), w_off) >= straight
            for n, k in enumerate(known):
                fits, row = own[k]
                with np.errstate(invalid="ignore"):
                    fits_whole = fits.rms[row] <= _ARC_RMS and self.ellipses(fits, [row])[0, 3] > 0
                whole[k] = "flat" if not w_bent[n] else "arc" if fits_whole else "cut"
        pieces: list[np.ndarray] = []
        first_piece: list[list[int]] = []  # per curve cut, per level: index of its piece 0 in ``pieces``
        level0: list[int] = []  # pieces whose fit is known not to be an arc: not fitted again
        for c, w in zip(curves, whole):
            n, levels, parts = len(c), [], 1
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
            bent = line_rms_many(self.positions.take(idx, axis=0), offsets) >= straight
            todo = bent.copy()
            todo[level0] = False
            todo = np.nonzero(todo)[0]
            fitted = np.zeros(len(pieces), dtype=bool)
            if len(todo):
                b_idx, b_off = _concat([pieces[k] for k in todo.tolist()])
                fits = fit_conics(self.positions.take(b_idx, axis=0), b_off, params.fit, covariance=False, screen=True)
                with np.errstate(invalid="ignore"):
                    fitted[todo] = (fits.rms <= _ARC_RMS) & (_ellipse_rows(fits.matrices)[:, 3] > 0)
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

    def _fit_unions(
        self, keys: list[tuple[int, int]], params: FitParams,
        out: dict[tuple[int, int], tuple[ConicFits, int, bool, np.ndarray]],
    ) -> None:
        """Fit the union of the edgels of each curve pair in ``keys`` (one round) into ``out``."""
        if not keys:
            return
        idx = [np.concatenate([self.curves[a], self.curves[b]]) for a, b in keys]
        offsets = np.concatenate([[0], np.cumsum([len(i) for i in idx])])
        fits = fit_conics(self.positions.take(np.concatenate(idx), axis=0), offsets, params, covariance=False, screen=True)
        exact = fits.exact(params)
        for n, key in enumerate(keys):
            out[key] = (fits, n, bool(exact[n]), idx[n])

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
        moments = SetMoments(*(np.concatenate([getattr(s.moments, name) for s in stacks])[rows]
                               for name in ("counts", "centre", "scale", "valid", "moments")))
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


def _ellipse_rows(mats: np.ndarray) -> np.ndarray:
    """(k, 5) ellipse parameters ``cx, cy, a, b, theta`` of a stack of conics (NaN rows: not a real ellipse).

    Vectorised form of :func:`.conic.matrix_to_ellipse` (same conventions:
    ``a >= b > 0``, ``theta`` of the major axis in (-pi/2, pi/2]).
    """
    a, b, c = mats[:, 0, 0], mats[:, 0, 1], mats[:, 1, 1]
    d, e, f = mats[:, 0, 2], mats[:, 1, 2], mats[:, 2, 2]
    det = a * c - b * b
    out = np.empty((len(mats), 5))
    with np.errstate(invalid="ignore", divide="ignore"):
        out[:, 0] = cx = (b * e - c * d) / det
        out[:, 1] = cy = (b * d - a * e) / det
        k = f + d * cx + e * cy  # value at the centre: offsets u satisfy u^T Q u = -k
        half_tr, root = (a + c) / 2, np.sqrt(((a - c) / 2) ** 2 + b * b)
        out[:, 2] = major = np.sqrt(-k / (half_tr - root))
        out[:, 3] = minor = np.sqrt(-k / (half_tr + root))
        # Major axis: eigenvector of the smaller eigenvalue of Q.
        theta = 0.5 * np.arctan2(2 * b, a - c) + np.pi / 2
    ok = (det > 0) & np.isfinite(major) & np.isfinite(minor) & (minor > 0)
    out[:, 4] = np.where(theta > np.pi / 2, theta - np.pi, theta)
    out[~ok] = np.nan
    return out


def _in_ellipse_frames(
    pts: np.ndarray, ellipses: np.ndarray, counts: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Edgels in the axis frames of their ellipses (see :func:`_arc_evidence` for the arguments).

    Returns ``set_of`` (n,) each edgel's ellipse, ``per`` (n, 5) its ellipse
    row, ``cos``, ``sin`` (n,) of its ellipse's angle, and ``u``, ``v`` (n,)
    its position along the major and minor axes from the centre (px).
    """
    set_of = np.repeat(np.arange(len(counts)), counts)
    per = ellipses[set_of]
    cos, sin = np.cos(per[:, 4]), np.sin(per[:, 4])
    dx, dy = pts[:, 0] - per[:, 0], pts[:, 1] - per[:, 1]
    return set_of, per, cos, sin, dx * cos + dy * sin, -dx * sin + dy * cos


def _arc_evidence(
    pts: np.ndarray, normals: np.ndarray, ellipses: np.ndarray, counts: np.ndarray, params: DetectorParams
) -> np.ndarray:
    """(k,) whether each ellipse shows the arc evidence of ``params`` on its edgels.

    ``pts``, ``normals``: (n, 2) positions (px) and unit gradients of the
    edgels of the ``k`` ellipses, set after set (``counts[i]`` for ellipse
    ``i``); ``ellipses``: (k, 5) rows ``cx, cy, a, b, theta``.  Coverage:
    the number of 10-degree bins of the parametric angle (the angle ``t`` of
    ``p = c + R(theta) (a cos t, b sin t)``) holding an edgel.  Normal: the
    ellipse's normal at an edgel is the gradient of its implicit function
    ``(u/a)^2 + (v/b)^2`` in the ellipse frame ``(u, v)``.
    """
    k = len(counts)
    set_of, per, cos, sin, u, v = _in_ellipse_frames(pts, ellipses, counts)
    a2, b2 = per[:, 2] ** 2, per[:, 3] ** 2
    ok = np.ones(k, dtype=bool)
    if params.min_arc_coverage_deg > 0:
        t = np.arctan2(v / per[:, 3], u / per[:, 2])
        bins = np.minimum(((t + np.pi) * (_ARC_BINS / (2 * np.pi))).astype(np.int64), _ARC_BINS - 1)
        hit = np.zeros((k, _ARC_BINS), dtype=bool)
        hit[set_of, bins] = True
        ok &= hit.sum(axis=1) * (360.0 / _ARC_BINS) >= params.min_arc_coverage_deg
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
        # where the opposite edge is nearer than twice fit.thin_minor_axis, blur (the camera's, motion)
        # mixes the two edges' gradients, and the edgel neither agrees nor disagrees.
        with np.errstate(invalid="ignore", divide="ignore"):
            half_chord = norm**3 / (nu * nu / a2 + nv * nv / b2)
        counted = ~(half_chord < params.fit.thin_minor_axis)
        n_counted = np.bincount(set_of, weights=counted, minlength=k)
        share = np.bincount(set_of, weights=agree & counted, minlength=k) / np.maximum(n_counted, 1)
        # A thin ellipse's gradients are bent by its opposite edge; it has the thin-ellipse rule instead.
        ok &= (share >= params.min_normal_agreement) | (ellipses[:, 3] < params.fit.thin_minor_axis)
    # An elongated ellipse must reach both ends of its major axis: short of one, its edgels are a bar's
    # two nearly straight edges and its rounded end, which fit such an ellipse closely.
    elongated = np.nonzero(ellipses[:, 2] >= _GROUP_MAX_ASPECT * ellipses[:, 3])[0]
    if len(elongated):
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        reach = u / per[:, 2]
        ends = np.minimum(np.maximum.reduceat(reach, starts), -np.minimum.reduceat(reach, starts))
        ok[elongated] &= ends[elongated] >= params.fit.thin_end_reach
    return ok


# Position error (px) whose angle at the local radius of curvature is added to the normal tolerance:
# on a small or thin ellipse a sub-pixel offset turns the fitted normal by many degrees.
_NORMAL_POSITION_PX = 0.5
# Bins of the parametric angle for the arc coverage (10 degrees each).
_ARC_BINS = 36


def _polarity_share(pts: np.ndarray, normals: np.ndarray, ellipses: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(k,) the larger share of each ellipse's edgels whose gradient points outward, or inward.

    ``pts``, ``normals``, ``ellipses``, ``counts``: as in :func:`_arc_evidence`.
    An outline between two regions has one polarity all round; arcs of
    unrelated edges that happen to lie on one ellipse have either.
    """
    k = len(counts)
    set_of, per, cos, sin, u, v = _in_ellipse_frames(pts, ellipses, counts)
    nu, nv = u / per[:, 2] ** 2, v / per[:, 3] ** 2
    outward = (nu * cos - nv * sin) * normals[:, 0] + (nu * sin + nv * cos) * normals[:, 1] > 0
    share = np.bincount(set_of, weights=outward, minlength=k) / np.maximum(counts, 1)
    return np.maximum(share, 1.0 - share)


def _concat(sets: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The edgel index arrays ``sets`` end to end, and their offsets (k + 1,)."""
    return np.concatenate(sets), np.concatenate([[0], np.cumsum([len(q) for q in sets])]).astype(np.int64)


def _same_ellipse(e: np.ndarray, f: np.ndarray) -> bool:
    """Whether ellipse rows ``e`` and ``f`` (``cx, cy, a, b, theta``) outline the same object.

    Centres within half the smaller minor axis, semi-axes within 30 %.
    """
    if np.hypot(e[0] - f[0], e[1] - f[1]) > 0.5 * min(e[3], f[3]):
        return False
    return bool(abs(e[2] - f[2]) <= 0.3 * max(e[2], f[2]) and abs(e[3] - f[3]) <= 0.3 * max(e[3], f[3]))


def _same_ellipses(e: np.ndarray, f: np.ndarray) -> np.ndarray:
    """(len(e), len(f)) :func:`_same_ellipse` of every row of ``e`` (m, 5) with every row of ``f`` (k, 5)."""
    ea, fa = e[:, None, :], f[None, :, :]
    near = np.hypot(ea[..., 0] - fa[..., 0], ea[..., 1] - fa[..., 1]) <= 0.5 * np.minimum(ea[..., 3], fa[..., 3])
    for axis in (2, 3):
        near &= np.abs(ea[..., axis] - fa[..., axis]) <= 0.3 * np.maximum(ea[..., axis], fa[..., axis])
    return near


# Arcs for grouping (see _Builder.group_arcs): fewest edgels, RMS residual (px) of a piece that is
# an arc of an ellipse (below the exactness residual: a piece that takes in a few edgels of an
# occluder's edge at its end still fits some ellipse to half a px, and spoils every union), least
# sagitta (px) of an arc to tell the side it curves to.
_MIN_ARC = 12
_ARC_RMS = 0.25
_ARC_MIN_SAGITTA = 0.5

# A grouped ellipse: largest ratio a / b (two arcs of a flatter one are nearly parallel strokes,
# which a bar's two edges make as well) and least share of edgels of one gradient polarity.
_GROUP_MAX_ASPECT = 5.0
_GROUP_MIN_POLARITY = 0.9
# Two arcs are tried together when their nearest ends are at most this share of their summed lengths apart.
_GROUP_MAX_GAP = 0.25


def _similar_pairs(ellipses: np.ndarray, slack: float = 0.0) -> list[tuple[int, int]]:
    """Pairs ``(i, j)``, ``i < j`` in row order, of ellipses that are the same to 15 % of the minor axis.

    ``ellipses``: (m, 5) rows of :func:`_ellipse_rows`.  Same: centres, major
    and minor semi-axes each within ``max(0.15 min(b_i, b_j), 1) + slack`` px
    (two arcs of one real outline, fitted apart, differ by more than their
    residuals suggest).
    NaN rows (not ellipses) pair with nothing.
    """
    real = np.nonzero(ellipses[:, 3] > 0)[0]
    if len(real) < 2:
        return []
    cx, cy, a, b = ellipses[real, :4].T
    lim = np.maximum(_MERGE_FRACTION * np.minimum(b[:, None], b[None, :]), 1.0) + slack
    same = (
        (np.hypot(cx[:, None] - cx[None, :], cy[:, None] - cy[None, :]) <= lim)
        & (np.abs(a[:, None] - a[None, :]) <= lim)
        & (np.abs(b[:, None] - b[None, :]) <= lim)
    )
    i, j = np.nonzero(np.triu(same, 1))
    return list(zip(real[i].tolist(), real[j].tolist()))


# Centres and semi-axes of likely duplicates differ by at most this fraction of the minor axis (see _similar_pairs).
_MERGE_FRACTION = 0.15

# Extra tolerance (px) when picking likely duplicates from the first fits, whose
# axes the curvature correction still moves by tenths of a pixel.
_MERGE_SLACK = 0.5


def _empty(shape: tuple[int, int], timings: dict[str, float]) -> ConicDetections:
    return ConicDetections(
        conics=[],
        edgels=np.zeros((0, 2)),
        edgel_curve=np.zeros(0, dtype=np.int32),
        curve_offsets=np.zeros(1, dtype=np.int64),
        curve_edgels=np.zeros(0, dtype=np.int32),
        timings_ms=timings,
        image_shape=shape,
    )
