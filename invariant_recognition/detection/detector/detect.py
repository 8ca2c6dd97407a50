"""The detector's driver, :func:`detect_conics`: image -> edges -> curves -> conics (see the package docstring)."""

from __future__ import annotations

import time

import numpy as np

from ...camera import Intrinsics
from ..curves import link_edgels
from ..edges import Edgels, checked_grey, detect_edges
from ..optics_blur import estimate_optics_blur
from ...errors import CalibrationError
from .arcs import group_arcs
from .builder import Builder
from .chains import fit_chains
from .params import DetectorParams
from .records import ConicDetections, empty_detections
from .chords import drop_chords
from .straight_ends import trim_straight_ends

__all__ = ["detect_conics"]

#: Strongest edgels the blur of a narrow band's push is estimated from.
_BAND_BLUR_EDGELS = 400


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
        return empty_detections(shape, {"total": (time.perf_counter() - t0) * 1e3})
    edgels = detect_edges(image, params.edges)
    t1 = time.perf_counter()
    chains = link_edgels(edgels, params.curves)
    t2 = time.perf_counter()
    positions = edgels.positions
    distorted = intrinsics is not None and intrinsics.has_distortion
    if intrinsics is not None and distorted and len(positions):
        positions = intrinsics.undistort_points(positions)
    t3 = time.perf_counter()
    measured = positions
    positions = np.array(positions, dtype=np.float64)  # corrected in place for exact conics
    own_var = edgels.sigma**2 + 1.0 / 12.0
    blur_var = own_var + _optics_blur(image, edgels, params)**2 if params.curvature_correction else 0.0

    def band_blur() -> tuple[float, tuple[float, float]]:
        if params.optics_blur_sigma != 0.0:
            return blur_var, (0.0, 0.0)
        # One pass over a few hundred edgels: the push needs no finer blur.
        estimate = estimate_optics_blur(image, edgels, refine=False, max_edgels=_BAND_BLUR_EDGELS)
        if estimate is None:
            return blur_var, (0.0, 0.0)
        return own_var + estimate.sigma**2, (estimate.motion_px, estimate.motion_angle)

    builder = Builder(positions, blur_var, params.fit, shape, band_blur)
    fit_chains(edgels, chains, positions, params, builder, lens=intrinsics if distorted else None, image=image)
    if params.trim_straight_ends:
        trim_straight_ends(builder, params)
    if params.drop_chords:
        drop_chords(builder, params)
    if params.merge_duplicates:
        builder.merge_duplicates(params.fit)
    builder.verify_arcs(edgels.normals, measured, params)
    if params.group_arcs:
        group_arcs(builder, edgels.normals, params, measured)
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


def _optics_blur(image: np.ndarray, edgels: Edgels, params: DetectorParams) -> float:
    """The camera's blur sigma (px): ``params.optics_blur_sigma``, else estimated from the edges (0 if it cannot be)."""
    if params.optics_blur_sigma is not None:
        return params.optics_blur_sigma
    estimate = estimate_optics_blur(image, edgels)
    return 0.0 if estimate is None else estimate.sigma


def _check_shape(image: np.ndarray, params: DetectorParams) -> tuple[int, int]:
    arr = checked_grey(image, params.max_pixels)
    return int(arr.shape[0]), int(arr.shape[1])
