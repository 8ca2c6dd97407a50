"""The per-frame pipeline: one grey image in, fitted conics, descriptors and detections out.

The nodes and the offline CLI (``invariant-recognition process``) both call
this module, so a bag processed offline gives what the nodes publish live.
The stages can run together (:func:`process_frame`) or apart, as the
separate nodes do (detector -> descriptor -> recognizer):

1. conic detection, :func:`invariant_recognition.detector.detect_conics`
   (edges, curves, conic fits in undistorted pixels);
2. :func:`describe`: one conic-pair descriptor (``I1, I2, S1, S2`` with
   first-order sigmas) for every pair of exact conics (§III-A; also
   invariant-fit conics with ``use_invariant_fits``, §III-C);
3. :func:`recognize`: model-base lookup, grouping per object instance,
   verification by back-projection, pose when calibrated
   (:mod:`invariant_recognition.recognition`).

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
from .conic import conic_centre
from .descriptor import Descriptor, DescriptorKind
from .detector import DetectorParams, FittedConic, detect_conics
from .edges import Edgels, detect_edges
from .errors import CalibrationError, GeometryError, InputError
from .invariants import conic_pair_invariants
from .recognition import Detection, ModelSource, RecognitionParams, recognize_descriptors
from .uncertainty import pair_invariants_covariance

__all__ = ["FrameParams", "FrameResult", "describe", "recognize", "process_frame"]


@dataclass(frozen=True)
class FrameParams:
    """Parameters of the whole per-frame pipeline.

    ``detector``: edge, curve and fitting parameters.  ``recognition``:
    lookup and verification parameters.  ``use_invariant_fits``: also pair
    conics fitted to curves that are not exact conics (§III-C).
    ``max_conics``: only the ``max_conics`` best-supported conics are paired
    (bounds the ``n (n - 1) / 2`` descriptors of a cluttered frame).
    """

    detector: DetectorParams = field(default_factory=DetectorParams)
    recognition: RecognitionParams = field(default_factory=RecognitionParams)
    use_invariant_fits: bool = False
    max_conics: int = 60

    def __post_init__(self) -> None:
        if self.max_conics < 2:
            raise InputError(f"max_conics must be at least 2 to form a pair, got {self.max_conics}")


@dataclass(frozen=True)
class FrameResult:
    """Everything one frame produced.

    ``conics``: the fitted conics (matrices in undistorted pixels); the
    indices in ``descriptors`` and ``detections`` point into this list.
    ``descriptors``: one conic-pair descriptor per paired conics.
    ``detections``: verified detections, best score first.  ``timings``:
    seconds per stage: the detector's (``detect_edges``, ``detect_curves``,
    ``detect_undistort``, ``detect_fits``, ``detect_total``), then
    ``verify_edges`` (edgels with gradients for verification), ``describe``,
    ``recognize`` and ``total``.  ``edgels``: the frame's edges (distorted
    pixels), None when no conic was found.
    """

    conics: tuple[FittedConic, ...]
    descriptors: tuple[Descriptor, ...]
    detections: tuple[Detection, ...]
    timings: dict[str, float]
    edgels: Edgels | None = None


def describe(
    conics: Sequence[FittedConic | np.ndarray],
    *,
    use_invariant_fits: bool = False,
    max_conics: int = 60,
) -> list[Descriptor]:
    """Conic-pair descriptors of a frame's conics.

    ``conics``: :class:`~invariant_recognition.detector.FittedConic`
    records or bare 3x3 matrices (taken as exact, without covariance).
    Every pair ``(i, j)``, ``i < j``, of eligible conics (exact ones, and
    invariant fits with ``use_invariant_fits``; at most ``max_conics`` of
    them, the best supported) gives one :class:`Descriptor` with
    ``features = (i, j)`` (indices into ``conics``), ``values = (I1, I2,
    S1, S2)``, first-order ``sigmas`` when both conics carry a covariance
    (NaN otherwise) and ``position`` the mean of the two centres (px).
    Degenerate pairs (a singular conic) are skipped.
    """
    eligible = []
    for idx, conic in enumerate(conics):
        matrix, kind, support, covariance = _fields(conic, idx)
        if kind == "exact" or (use_invariant_fits and kind == "invariant_fit"):
            eligible.append((support, idx, matrix, covariance))
    eligible.sort(key=lambda e: -e[0])
    chosen = sorted(eligible[:max_conics], key=lambda e: e[1])
    out = []
    for a in range(len(chosen)):
        for b in range(a + 1, len(chosen)):
            _, i, ci, cov_i = chosen[a]
            _, j, cj, cov_j = chosen[b]
            try:
                out.append(_pair_descriptor(i, ci, cov_i, j, cj, cov_j))
            except GeometryError:
                continue
    return out


def recognize(
    descriptors: Sequence[Descriptor],
    conics: Sequence[FittedConic | np.ndarray],
    model_base: ModelSource,
    intrinsics: Intrinsics | None = None,
    edgels: Edgels | None = None,
    params: RecognitionParams = RecognitionParams(),
) -> list[Detection]:
    """Verified detections from descriptors (the recognizer node's stage).

    ``conics``: the frame's conics that ``descriptors`` index (records or
    3x3 matrices in undistorted pixels).  ``edgels``: the frame's edges for
    verification by back-projection (None: verify against the conics only,
    see :mod:`invariant_recognition.recognition.recognizer`).
    ``intrinsics``: None gives labels without pose.
    """
    mats = [_fields(c, idx)[0] for idx, c in enumerate(conics)]
    return recognize_descriptors(descriptors, mats, model_base, intrinsics, edgels, params)


def process_frame(
    image: np.ndarray,
    intrinsics: Intrinsics | None,
    model_base: ModelSource,
    params: FrameParams = FrameParams(),
) -> FrameResult:
    """Run detection, description and recognition on one grey image.

    ``image``: (h, w) uint8, uint16 or float grey image (as the camera saw
    it: distorted pixels).  ``intrinsics``: the camera, or None
    (uncalibrated: labels only, no pose); its size must be the image's.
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
    t_edges = time.perf_counter()
    # The detector keeps only the undistorted edgel positions; verification
    # needs the gradient directions and the pixel map as well.
    edgels = detect_edges(pixels, params.detector.edges) if conics else None
    t0 = time.perf_counter()
    timings["verify_edges"] = t0 - t_edges
    descriptors = describe(conics, use_invariant_fits=params.use_invariant_fits, max_conics=params.max_conics)
    t1 = time.perf_counter()
    detections = recognize(descriptors, conics, model_base, intrinsics, edgels, params.recognition)
    t2 = time.perf_counter()
    timings["describe"] = t1 - t0
    timings["recognize"] = t2 - t1
    timings["total"] = t2 - start
    return FrameResult(conics, tuple(descriptors), tuple(detections), timings, edgels)


def _fields(conic: FittedConic | np.ndarray, idx: int) -> tuple[np.ndarray, str, float, np.ndarray | None]:
    """``(matrix, kind, support, covariance)`` of a record or a bare matrix."""
    if isinstance(conic, np.ndarray) or not hasattr(conic, "matrix"):
        mat = np.asarray(conic, dtype=float)
        kind, support, covariance = "exact", math.inf, None
    else:
        mat = np.asarray(conic.matrix, dtype=float)
        kind = str(conic.kind)
        support = float(conic.support)
        covariance = getattr(conic, "covariance", None)
    if mat.shape != (3, 3) or not np.all(np.isfinite(mat)):
        raise InputError(f"conic {idx} must be a finite 3x3 matrix, got shape {mat.shape}")
    if covariance is not None:
        covariance = np.asarray(covariance, dtype=float)
        if covariance.shape != (6, 6) or not np.all(np.isfinite(covariance)):
            covariance = None
    return mat, kind, support, covariance


def _pair_descriptor(
    i: int, ci: np.ndarray, cov_i: np.ndarray | None, j: int, cj: np.ndarray, cov_j: np.ndarray | None
) -> Descriptor:
    if cov_i is not None and cov_j is not None:
        values, cov = pair_invariants_covariance(ci, cov_i, cj, cov_j)
        i1, i2 = float(values[0]), float(values[1])
        # S1 = I1 + I2, S2 = I1 I2: first-order variances through their gradients.
        g_s1, g_s2 = np.array([1.0, 1.0]), np.array([i2, i1])
        variances = [cov[0, 0], cov[1, 1], g_s1 @ cov @ g_s1, g_s2 @ cov @ g_s2]
        sigmas = tuple(math.sqrt(max(float(v), 0.0)) for v in variances)
    else:
        i1, i2 = conic_pair_invariants(ci, cj)
        sigmas = (math.nan,) * 4
    if not (math.isfinite(i1) and math.isfinite(i2)):
        raise GeometryError(f"pair ({i}, {j}) has non-finite invariants ({i1}, {i2})")
    try:
        position = tuple(float(v) for v in (conic_centre(ci) + conic_centre(cj)) / 2)
    except GeometryError:
        position = (math.nan, math.nan)
    return Descriptor(DescriptorKind.CONIC_PAIR, (i, j), (i1, i2, i1 + i2, i1 * i2), sigmas, position)
