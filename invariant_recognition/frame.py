"""The per-frame pipeline: one grey image in, fitted conics, descriptors and detections out.

The nodes and the offline CLI (``invariant-recognition process``) both call
this module, so a bag processed offline gives what the nodes publish live.
The stages can run together (:func:`process_frame`) or apart, as the
separate nodes do (detector -> descriptor -> recognizer):

1. conic detection, :func:`invariant_recognition.detection.detector.detect_conics`
   (edges, curves, conic fits in undistorted pixels);
2. :func:`describe`: one conic-pair descriptor (``I1, I2, S1, S2``, and
   their first-order sigmas) for every pair of exact conics that lie
   close together for their size (§III-A; also invariant-fit conics with
   ``use_invariant_fits``, §III-C);
3. :func:`recognize`: model-base lookup, grouping per object instance,
   verification by back-projection onto the image edges (rigid, through the
   pose, when the model is metric; with a self-calibrated focal length when
   there is no calibration), pose when calibrated
   (:mod:`invariant_recognition.recognition`);
4. :func:`~invariant_recognition.objects.recognition.recognize_objects`:
   3-D objects from pairs of plane detections on the faces of one object
   model and from pairs of the ellipses left over (circles on two faces),
   by their Euclidean invariants; calibrated frames only.

Verification uses the edgels the detector found the conics in
(``ConicDetections.edges``: positions, gradient directions and the pixel
map), as the detector node publishes them on ``~/edges``.

Timings are wall-clock seconds per stage, measured with
``time.perf_counter``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .camera import Intrinsics
from .conic import conic_matrices, ellipse_rows
from .invariants.descriptor import Descriptor, DescriptorKind
from .detection.detector import DetectorParams, FittedConic, detect_conics
from .detection.edges import Edgels
from .errors import CalibrationError, InputError
from .recognition import Detection, ModelSource, RecognitionCounts, RecognitionParams, recognize_descriptors
from .invariants.uncertainty import pair_list_variances
from .objects.recognition import ObjectDetection, ObjectParams, confirmed_detections, recognize_objects

__all__ = ["DEFAULT_PAIR_REACH", "DEFAULT_PAIR_NEIGHBOURS", "FrameParams", "FrameResult", "describe", "recognize",
           "process_frame"]

# |det| of a conditioned unit-norm conic below this (relative to its norm
# cubed): numerically singular, no invariants.
_SINGULAR = 1e-12

#: Default :attr:`FrameParams.pair_reach`: the two-conic labels of the
#: renderer's catalogue, seen at slants up to 65 degrees, have their centres
#: at most about 3 times the sum of their semi-major axes apart.
DEFAULT_PAIR_REACH = 3.5

#: Default :attr:`FrameParams.pair_neighbours`: a layout label of the renderer's catalogue (up to 8 conics,
#: rings among them) meets the partners its recognition needs among each conic's 6 nearest.
DEFAULT_PAIR_NEIGHBOURS = 6


def _check_reach(pair_reach: float) -> None:
    if not (isinstance(pair_reach, (int, float)) and not isinstance(pair_reach, bool) and pair_reach > 0):
        raise InputError(f"pair_reach must be a positive number (or inf), got {pair_reach!r}")


def _check_neighbours(pair_neighbours: int) -> None:
    if isinstance(pair_neighbours, bool) or not isinstance(pair_neighbours, int) or pair_neighbours < 1:
        raise InputError(f"pair_neighbours must be a positive integer (conics), got {pair_neighbours!r}")


@dataclass(frozen=True)
class FrameParams:
    """Parameters of the whole per-frame pipeline.

    ``detector``: edge, curve and fitting parameters.  ``recognition``:
    lookup and verification parameters.  ``use_invariant_fits``: also pair
    conics fitted to curves that are not exact conics (§III-C).
    ``max_conics``: only the ``max_conics`` best-supported conics are paired.
    ``pair_reach``: two conics are paired only when their centres lie at
    most ``pair_reach`` times the sum of their semi-major axes apart
    (dimensionless): the conics of one label lie close together for their
    size, so a conic of a cluttered frame meets a bounded number of
    partners and the descriptors grow with the number of conics, not with
    its square (``inf``: every pair).
    ``pair_neighbours``: of those, a pair is kept only when one of its conics
    is among the ``pair_neighbours`` nearest of the other (centre distance
    over the sum of the semi-major axes): however densely a frame is
    cluttered, a conic then meets about ``2 pair_neighbours`` partners at
    most, while the conics of a label lie close together for their size.
    ``descriptor_sigmas``: propagate the conics' covariances into the
    descriptors' sigmas (all pairs at once);
    recognition uses them for per-query tolerances
    (``RecognitionParams.query_sigma_scale``).  ``objects``: how 3-D
    objects are recognised from the detections and the ellipses left over.
    """

    detector: DetectorParams = field(default_factory=DetectorParams)
    recognition: RecognitionParams = field(default_factory=RecognitionParams)
    objects: ObjectParams = field(default_factory=ObjectParams)
    use_invariant_fits: bool = False
    max_conics: int = 90
    descriptor_sigmas: bool = True
    pair_reach: float = DEFAULT_PAIR_REACH
    pair_neighbours: int = DEFAULT_PAIR_NEIGHBOURS

    def __post_init__(self) -> None:
        if self.max_conics < 2:
            raise InputError(f"max_conics must be at least 2 to form a pair, got {self.max_conics}")
        _check_reach(self.pair_reach)
        _check_neighbours(self.pair_neighbours)


@dataclass(frozen=True)
class FrameResult:
    """Everything one frame produced.

    ``conics``: the fitted conics (matrices in undistorted pixels); the
    indices in ``descriptors`` and ``detections`` point into this list.
    ``descriptors``: one conic-pair descriptor per paired conics.
    ``detections``: verified detections, best score first.  ``objects``:
    the 3-D objects recognised (their ``faces`` index ``detections``, their
    ``conics`` index ``conics``), best score first; empty without
    calibration.  ``timings``:
    seconds per stage: the detector's (``detect_edges``, ``detect_curves``,
    ``detect_undistort``, ``detect_fits``, ``detect_total``), then
    ``describe``, ``recognize``, ``objects`` and ``total``.  ``edgels``: the frame's edges (distorted
    pixels), None when no conic was found.  ``counts``: the work recognition
    did (descriptors looked up, matches, hypotheses, verifications, pose
    solves) and the seconds of its stages (``counts.seconds``).
    """

    conics: tuple[FittedConic, ...]
    descriptors: tuple[Descriptor, ...]
    detections: tuple[Detection, ...]
    timings: dict[str, float]
    edgels: Edgels | None = None
    counts: RecognitionCounts = field(default_factory=RecognitionCounts)
    objects: tuple[ObjectDetection, ...] = ()


def describe(
    conics: Sequence[FittedConic | np.ndarray],
    *,
    use_invariant_fits: bool = False,
    max_conics: int = 90,
    sigmas: bool = True,
    pair_reach: float = DEFAULT_PAIR_REACH,
    pair_neighbours: int = DEFAULT_PAIR_NEIGHBOURS,
) -> list[Descriptor]:
    """Conic-pair descriptors of a frame's conics.

    ``conics``: :class:`~invariant_recognition.detection.detector.FittedConic`
    records or bare 3x3 matrices (taken as exact, without covariance).
    Every pair ``(i, j)``, ``i < j``, of eligible conics (exact ones, and
    invariant fits with ``use_invariant_fits``; at most ``max_conics`` of
    them, the best supported) within ``pair_reach`` of each other gives one
    :class:`Descriptor` with
    ``features = (i, j)`` (indices into ``conics``), ``values = (I1, I2,
    S1, S2)`` and ``position`` the mean of the two centres (px).  With
    ``sigmas`` and a covariance on both conics, ``sigmas`` are the
    first-order standard deviations (the law of
    :func:`invariant_recognition.invariants.uncertainty.pair_invariants_covariance`,
    evaluated for the pairs kept at once by
    :func:`~invariant_recognition.invariants.uncertainty.pair_list_variances`);
    otherwise NaN.  Degenerate conics are skipped.
    ``pair_reach``: only conics whose centres lie at most this many times
    the sum of their semi-major axes apart are paired, and of those only
    pairs with one conic among the ``pair_neighbours`` nearest of the other
    (:class:`FrameParams`).

    The invariants of all pairs are computed at once: every conic is mapped
    by one similarity (median centre to the origin, median radius to 1), scaled
    to ``det = 1``, and ``I1(i, j) = Tr(N_i^-1 N_j)`` is the table
    ``vec(N_i^-T) . vec(N_j)``.  A similarity leaves the invariants
    unchanged; the conditioning keeps them accurate for pixel conics.
    """
    eligible = []
    for idx, (conic, matrix) in enumerate(zip(conics, conic_matrices(conics))):
        kind, support, covariance = _record_fields(conic)
        if kind == "exact" or (use_invariant_fits and kind == "invariant_fit"):
            eligible.append((support, idx, matrix, covariance))
    _check_reach(pair_reach)
    _check_neighbours(pair_neighbours)
    eligible.sort(key=lambda e: -e[0])
    chosen = sorted(eligible[:max_conics], key=lambda e: e[1])
    mats = np.array([e[2] for e in chosen], dtype=float).reshape(-1, 3, 3)
    units = _unit_norms(mats)  # for both tables
    table, centres, usable, sim, majors = _invariant_table(mats, units)
    first, second = np.triu_indices(len(chosen), 1)  # pairs (a, b), a < b, a then b ascending
    i1, i2 = table[first, second], table[second, first]
    ok = usable[first] & usable[second] & np.isfinite(i1) & np.isfinite(i2)
    if math.isfinite(pair_reach):
        with np.errstate(invalid="ignore"):
            apart = np.linalg.norm(centres[first] - centres[second], axis=1)
            ok &= apart <= pair_reach * (majors[first] + majors[second])
    if pair_neighbours < len(chosen) - 1:
        ok &= _near_neighbours(centres, majors, pair_neighbours)[first, second]
    keep = np.flatnonzero(ok)
    first, second, i1, i2 = first[keep], second[keep], i1[keep], i2[keep]
    if sigmas and len(keep):
        spread = _pair_spread(units, _checked_covariances([e[3] for e in chosen]), sim, first, second)
        sig = list(zip(*_pair_sigmas(spread, i1, i2).T.tolist()))
    else:
        sig = [(math.nan,) * 4] * len(keep)
    index = np.array([e[1] for e in chosen], dtype=np.intp)
    values = list(zip(i1.tolist(), i2.tolist(), (i1 + i2).tolist(), (i1 * i2).tolist()))
    middle = (centres[first] + centres[second]) / 2
    positions = list(zip(middle[:, 0].tolist(), middle[:, 1].tolist()))
    features = list(zip(index[first].tolist(), index[second].tolist()))
    return Descriptor.from_checked(DescriptorKind.CONIC_PAIR, features, values, sig, positions)


def recognize(
    descriptors: Sequence[Descriptor],
    conics: Sequence[FittedConic | np.ndarray],
    model_base: ModelSource,
    intrinsics: Intrinsics | None = None,
    edgels: Edgels | None = None,
    params: RecognitionParams = RecognitionParams(),
    counts: RecognitionCounts | None = None,
) -> list[Detection]:
    """Verified detections from descriptors (the recognizer node's stage).

    ``conics``: the frame's conics that ``descriptors`` index (records or
    3x3 matrices in undistorted pixels).  ``edgels``: the frame's edges for
    verification by back-projection (None: verify against the conics only,
    see :mod:`invariant_recognition.recognition.recognizer`).
    ``intrinsics``: None gives labels without pose.  ``counts``: when given,
    the work done is added to it.
    """
    return recognize_descriptors(descriptors, conic_matrices(conics), model_base, intrinsics, edgels, params, counts)


def process_frame(
    image: np.ndarray,
    intrinsics: Intrinsics | None,
    model_base: ModelSource,
    params: FrameParams = FrameParams(),
) -> FrameResult:
    """Run detection, description and recognition on one grey image.

    ``image``: (h, w) uint8, uint16 or float grey image (as the camera saw
    it: distorted pixels).  ``intrinsics``: the camera, or None
    (uncalibrated: labels only, no pose, no 3-D objects); its size must be the image's.
    Raises :class:`InputError` for a bad image (wrong shape, NaN pixels)
    and :class:`CalibrationError` when ``intrinsics`` is for another size.
    """
    start = time.perf_counter()
    pixels = np.asarray(image)
    if pixels.ndim == 3 and pixels.shape[2] == 1:
        pixels = pixels[:, :, 0]
    if pixels.ndim != 2:
        raise InputError(f"process_frame needs a grey image of shape (h, w), got shape {pixels.shape}")
    if intrinsics is not None and (intrinsics.width, intrinsics.height) != (pixels.shape[1], pixels.shape[0]):
        raise CalibrationError(
            f"camera info is for {intrinsics.width}x{intrinsics.height} images, "
            f"the image is {pixels.shape[1]}x{pixels.shape[0]}"
        )
    found = detect_conics(pixels, intrinsics, params.detector)
    timings = {f"detect_{name}": value / 1e3 for name, value in found.timings_ms.items()}
    conics = tuple(found.conics)
    edgels = found.edges if conics else None
    t0 = time.perf_counter()
    descriptors = describe(conics, use_invariant_fits=params.use_invariant_fits, max_conics=params.max_conics,
                           sigmas=params.descriptor_sigmas, pair_reach=params.pair_reach,
                           pair_neighbours=params.pair_neighbours)
    t1 = time.perf_counter()
    counts = RecognitionCounts()
    detections = recognize(descriptors, conics, model_base, intrinsics, edgels, params.recognition, counts)
    t2 = time.perf_counter()
    objects = recognize_objects(detections, conics, None, model_base, intrinsics, params.objects, pixels)
    detections, objects = confirmed_detections(detections, objects, model_base, params.objects)
    t3 = time.perf_counter()
    timings["describe"] = t1 - t0
    timings["recognize"] = t2 - t1
    timings["objects"] = t3 - t2
    timings["total"] = t3 - start
    return FrameResult(conics, tuple(descriptors), tuple(detections), timings, edgels, counts, tuple(objects))


def _near_neighbours(centres: np.ndarray, majors: np.ndarray, count: int) -> np.ndarray:
    """(n, n) bool: conic ``b`` is among the ``count`` nearest of ``a``, or ``a`` among those of ``b``.

    Nearness is the centres' distance over the sum of the two semi-major axes (dimensionless); a conic
    without a centre (not a real ellipse) is nobody's neighbour.  ``count`` must be below ``n - 1``.
    """
    n = len(centres)
    with np.errstate(invalid="ignore", divide="ignore"):
        relative = np.linalg.norm(centres[:, None] - centres[None], axis=2) / (majors[:, None] + majors[None])
    relative[~np.isfinite(relative)] = np.inf
    np.fill_diagonal(relative, np.inf)
    nearest = np.argpartition(relative, count - 1, axis=1)[:, :count]
    near = np.zeros((n, n), dtype=bool)
    near[np.arange(n)[:, None], nearest] = True
    near &= np.isfinite(relative)
    return near | near.T


def _record_fields(conic: FittedConic | np.ndarray) -> tuple[str, float, object]:
    """``(kind, support, covariance)`` of a record; a bare matrix is exact, of infinite support, without one.

    The covariance is as the record holds it (see :func:`_checked_covariances`).
    """
    if isinstance(conic, np.ndarray) or not hasattr(conic, "matrix"):
        return "exact", math.inf, None
    return str(conic.kind), float(conic.support), getattr(conic, "covariance", None)


def _checked_covariances(covariances: Sequence[object]) -> np.ndarray:
    """The covariances stacked (n, 6, 6), NaN where one is missing, of another shape or not finite."""
    out = np.full((len(covariances), 6, 6), np.nan)
    if all(isinstance(c, np.ndarray) and c.shape == (6, 6) for c in covariances):
        out[:] = covariances  # every record holds one (a detector's conics): one copy
    else:
        for k, c in enumerate(covariances):
            if c is not None and (c := np.asarray(c, dtype=float)).shape == (6, 6):
                out[k] = c
    out[~np.isfinite(out).all(axis=(1, 2))] = np.nan
    return out


def _unit_norms(mats: np.ndarray) -> np.ndarray:
    """Each of an (n, 3, 3) stack over its Frobenius norm: ``np.linalg.norm``'s ``sqrt(v . v)`` of the raveled
    matrix, to the last bit (a stacked matmul sums as the dot product does)."""
    flat = mats.reshape(-1, 9)
    norms = np.sqrt(np.matmul(flat[:, None, :], flat[:, :, None])[:, 0, 0])
    return mats / norms[:, None, None]


def _invariant_table(
    mats: np.ndarray, units: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(I, centres, usable, sim, majors)``: ``I[a, b] = Tr(N_a^-1 N_b)`` for all conics (see :func:`describe`).

    ``mats``: (n, 3, 3) conic matrices; ``units``: the same at unit Frobenius norm (:func:`_unit_norms`).
    ``centres``: (n, 2) ellipse centres in px (NaN for a conic that is not a real ellipse);
    ``usable``: False for conics that are not real ellipses, or degenerate;
    ``sim``: the conditioning similarity (pixels ``x = sim x'``); ``majors``: (n,) semi-major axes in px (NaN
    as the centres).
    """
    n = len(mats)
    centres = np.full((n, 2), np.nan)
    usable = np.zeros(n, dtype=bool)
    radii = np.full(n, np.nan)
    majors = np.full(n, np.nan)
    index, rows = ellipse_rows(mats)
    centres[index] = rows[:, :2]
    radii[index] = np.sqrt(rows[:, 2] * rows[:, 3])
    majors[index] = rows[:, 2]
    usable[index] = True
    if not np.any(usable):
        return np.full((n, n), np.nan), centres, usable, np.eye(3), majors
    # Medians, not means: one far-fetched "ellipse" (a straight edge pair
    # fitted as a = 77 000 px, b = 7 px, centre 70 000 px away) would move
    # the mean far off the image and make every other conic there
    # numerically singular.
    centre = np.median(centres[usable], axis=0)
    scale = float(np.median(radii[usable]))
    sim = np.array([[scale, 0.0, centre[0]], [0.0, scale, centre[1]], [0.0, 0.0, 1.0]])
    stack = sim.T @ units @ sim
    dets = np.linalg.det(stack)
    norms = np.linalg.norm(stack.reshape(n, 9), axis=1)
    usable &= np.abs(dets) > _SINGULAR * norms**3
    safe = np.where(usable, dets, 1.0)
    normed = stack / np.cbrt(safe)[:, None, None]
    normed[~usable] = np.eye(3)
    inverse_t = np.linalg.inv(normed).transpose(0, 2, 1)
    table = inverse_t.reshape(n, 9) @ normed.reshape(n, 9).T
    return table, centres, usable, sim, majors


def _pair_spread(units: np.ndarray, covariances: np.ndarray, sim: np.ndarray, first: np.ndarray,
                 second: np.ndarray) -> np.ndarray:
    """``(variance1, variance2, cross)`` of the chosen conics' pairs ``(first, second)``, stacked (3, k).

    :func:`invariant_recognition.invariants.uncertainty.pair_list_variances` of those pairs; NaN where a
    conic has no covariance (:func:`_checked_covariances`).
    """
    known = ~np.isnan(covariances[:, 0, 0])
    covs = np.where(known[:, None, None], covariances, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        found = pair_list_variances(units, covs, sim, first, second)
    out = np.stack([found.variance1, found.variance2, found.cross])
    out[:, ~(known[first] & known[second])] = np.nan
    return out


def _pair_sigmas(spread: np.ndarray, i1: np.ndarray, i2: np.ndarray) -> np.ndarray:
    """(k, 4) first-order sigmas of ``(I1, I2, S1, S2)`` of pairs from their ``(variance1, variance2, cross)``
    (:func:`_pair_spread`; NaN rows where a conic has no covariance)."""
    var1, var2, cross = spread
    # S1 = I1 + I2, S2 = I1 I2: variances through their gradients.
    var_s1 = var1 + var2 + 2 * cross
    var_s2 = i2 * i2 * var1 + i1 * i1 * var2 + 2 * i1 * i2 * cross
    out = np.sqrt(np.maximum(np.stack([var1, var2, var_s1, var_s2], axis=1), 0.0))
    out[~(np.isfinite(var1) & np.isfinite(var2) & np.isfinite(cross))] = np.nan
    return out
