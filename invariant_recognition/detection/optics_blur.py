"""The camera's own blur, estimated from an image's strong edges.

A step of contrast ``C`` (grey levels) blurred by a Gaussian of sigma
``s`` (px) has a peak gradient of ``C / (s sqrt(2 pi))``, so across a
strong, isolated edge ``s = C / (g sqrt(2 pi))``, with ``g`` the peak
gradient magnitude.  The ``s`` an edgel of :func:`~.edges.detect_edges`
shows is the sum in quadrature of the camera's blur, the detector's own
Gaussian (``Edgels.sigma``) and the discrete smoothing of pixel area,
the 3x3 Sobel and the sample at the edge pixel (:data:`DISCRETE_VARIANCE`),
which are subtracted.  The contrast is read from the image itself, a few
total sigmas either side of the edge along its normal, where both sides
must be flat and unsaturated (an edge with another edge or texture within
that reach, or clipped at 0 or 255 grey levels, says nothing about the
blur).  The median over many edgels of the least blurred
edge direction is the estimate (motion blurs the edges across its path).
How much more the other directions read gives a linear motion blur on top
of it: the path length and direction whose box, projected on each
direction's normal and convolved with the Gaussian
(:func:`step_read_variance`), best explains them.  :func:`camera_blurred`
applies such a blur (:func:`motion_kernel`) to a model image.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import cv2
import numpy as np

from ..errors import InputError
from .edges import Edgels, to_grey_levels

__all__ = ["DISCRETE_VARIANCE", "MAX_OPTICS_BLUR", "BlurEstimate", "estimate_optics_blur", "step_read_variance",
           "motion_kernel", "camera_blurred"]

#: Variance (px^2) the ratio ``C / (g sqrt(2 pi))``, squared, shows beyond the
#: detector's Gaussian on a sharp, area-sampled step: pixel area (1/12), the
#: Sobel's central difference and cross smoothing, and the gradient sampled at
#: the edge pixel rather than at the peak; set so that such steps read near 0.
DISCRETE_VARIANCE = 0.47

#: Largest camera blur (Gaussian sigma, px) the estimate reports.
MAX_OPTICS_BLUR = 3.0

_MIN_EDGELS = 40  # valid edgels below which there is no estimate
_MAX_SAMPLED = 1000  # strongest edgels examined (the rest add time, not accuracy)
_FLATNESS = 0.06  # a side's change over 1 px, as a share of the contrast, at most
_MIN_READ_SHARE = 0.75  # a direction's median variance below this share of the detector's own is misread
_DIRECTIONS = 6  # bins of edge direction (over 180 deg) compared
_MIN_PER_DIRECTION = 20  # edgels a direction's bin needs to count
_CLIP_LOW, _CLIP_HIGH = 0.5, 254.5  # grey levels beyond which a contrast sample is saturated (8-bit: 0 and 255)
_MIN_MOTION_DIRECTIONS = 3  # directions a motion blur's length and direction are fitted to, at least
_MAX_MOTION_PX = 16.0  # longest motion path (px) fitted
_MOTION_STEP_PX = 0.25  # the grid of path lengths (px)
_MOTION_ANGLES = 36  # the grid of path directions over 180 degrees
_COARSE_ANGLES = 12  # the coarse grid's
_MIN_MOTION_PX = 1.5  # a shorter fitted path is reported as none
_MIN_MOTION_SHARE = 0.25  # nor one whose variance is a smaller share of the least blurred direction's


class BlurEstimate(NamedTuple):
    """The camera's blur: ``sigma`` (Gaussian sigma, px, in [0, MAX_OPTICS_BLUR]) from ``n_edgels`` edgels, and a
    linear motion blur on top of it: a path ``motion_px`` long (0: none seen) at ``motion_angle`` (rad, from the
    image x axis toward y, in [0, pi))."""

    sigma: float
    n_edgels: int
    motion_px: float = 0.0
    motion_angle: float = 0.0


def estimate_optics_blur(image: np.ndarray, edgels: Edgels, refine: bool = True,
                         max_edgels: int = _MAX_SAMPLED) -> BlurEstimate | None:
    """The camera's blur in ``image`` (grey, as :func:`~.edges.to_grey_levels` takes), from its ``edgels``.

    ``edgels``: :func:`~.edges.detect_edges` of the same image.  None when
    fewer than a few dozen strong, isolated edgels are found (a blank or
    busy image).  The contrast is read at a reach set for a 1 px camera
    blur, then (``refine``) again at the reach of the blur that gives, on
    the ``max_edgels`` strongest edgels.
    Raises :class:`InputError` when the image and the edgels' sizes differ.
    """
    grey = to_grey_levels(image)
    if grey.shape != edgels.index_map.shape:
        raise InputError(f"image is {grey.shape[1]}x{grey.shape[0]} px, edgels are of "
                         f"{edgels.index_map.shape[1]}x{edgels.index_map.shape[0]} px")
    if len(edgels.magnitude) < _MIN_EDGELS:
        return None
    strong = np.flatnonzero(edgels.magnitude >= 2.0 * edgels.thresholds[1] + 10.0 * edgels.noise)
    if len(strong) > max_edgels:
        strong = strong[np.argsort(edgels.magnitude[strong])[-max_edgels:]]
    if len(strong) < _MIN_EDGELS:
        return None
    fixed = edgels.sigma**2 + DISCRETE_VARIANCE
    first = _pass(grey, edgels, strong, math.sqrt(fixed + 1.0))
    if first is None:
        return None
    if refine:
        first = _pass(grey, edgels, strong, math.sqrt(max(fixed, first[0] + fixed)))
        if first is None:
            return None
    var, count, motion, angle = first
    return BlurEstimate(min(MAX_OPTICS_BLUR, math.sqrt(max(var, 0.0))), count, motion, angle)


def _pass(grey: np.ndarray, edgels: Edgels, idx: np.ndarray, total: float) -> tuple[float, int, float, float] | None:
    """Median camera-blur variance (px^2), edgel count and the motion blur (:func:`_motion`), reading contrast
    ``3 total + 1`` px out."""
    pos = edgels.positions[idx].astype(np.float32)
    nrm = edgels.normals[idx].astype(np.float32)
    reach = 3.0 * total + 1.0
    offsets = np.array([-reach - 1.0, -reach, reach, reach + 1.0], dtype=np.float32)
    xs = pos[:, 0:1] + offsets * nrm[:, 0:1]
    ys = pos[:, 1:2] + offsets * nrm[:, 1:2]
    vals = cv2.remap(grey, xs, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)
    dark = 0.5 * (vals[:, 0] + vals[:, 1])
    bright = 0.5 * (vals[:, 2] + vals[:, 3])
    contrast = bright - dark
    slack = _FLATNESS * contrast + 2.0 * edgels.noise
    # A side at a saturation level holds no contrast: the clip cut the step short of its plateau.
    unclipped = (vals.min(axis=1) > _CLIP_LOW) & (vals.max(axis=1) < _CLIP_HIGH)
    ok = (np.isfinite(contrast) & (contrast > 0) & unclipped
          & (np.abs(vals[:, 1] - vals[:, 0]) <= slack) & (np.abs(vals[:, 3] - vals[:, 2]) <= slack))
    if np.count_nonzero(ok) < _MIN_EDGELS:
        return None
    # The magnitude is the edge pixel's, off the peak by the sub-pixel offset.
    off = np.einsum("ij,ij->i", edgels.positions[idx] - edgels.pixels[idx], edgels.normals[idx])
    peak = edgels.magnitude[idx] * np.exp(off * off / (2.0 * total * total))
    sigma_total = contrast[ok] / (peak[ok] * math.sqrt(2.0 * math.pi))
    # Motion blurs the edges across its path only: the least blurred edge
    # direction shows the camera's own blur.
    angle = np.arctan2(nrm[ok, 1], nrm[ok, 0]) % np.pi
    bins = np.minimum((angle / (np.pi / _DIRECTIONS)).astype(np.intp), _DIRECTIONS - 1)
    fixed = edgels.sigma**2 + DISCRETE_VARIANCE
    # A direction whose median reads well below the detector's own smoothing has its
    # contrast misread (other edges within reach on its sides): it says nothing.
    per_bin, counts = _bin_medians(sigma_total**2, bins, _DIRECTIONS)
    usable = (counts >= _MIN_PER_DIRECTION) & (per_bin >= _MIN_READ_SHARE * fixed)
    if not usable.any():
        return None
    var = float(per_bin[usable].min()) - fixed
    centres = (np.arange(_DIRECTIONS) + 0.5) * np.pi / _DIRECTIONS
    motion, angle = _motion(centres[usable], per_bin[usable], max(var, 0.0) + fixed)
    return var, int(np.count_nonzero(ok)), motion, angle


def step_read_variance(gaussian_var: np.ndarray, length: np.ndarray) -> np.ndarray:
    """The variance ``(C / (g sqrt(2 pi)))^2`` (px^2) a step reads, blurred by a Gaussian of variance
    ``gaussian_var`` and a box ``length`` px long across it (a linear motion's path projected on the edge's
    normal): its peak gradient is ``C erf(l / (2 sqrt(2) s)) / l``; ``gaussian_var`` where ``length`` is 0."""
    var = np.asarray(gaussian_var, dtype=np.float64)
    # (l / s) / (sqrt(2 pi) erf(l / (2 sqrt(2) s))), the read sigma over s, from its table (exact to 1e-6).
    u = np.asarray(length, dtype=np.float64) / np.sqrt(var)
    # Beyond the table erf is 1 to double precision: the box alone, u / sqrt(2 pi).
    ratio = np.where(u < _READ_U[-1], np.interp(u, _READ_U, _READ_SIGMA), u / math.sqrt(2.0 * math.pi))
    return var * ratio**2


def _motion(angles: np.ndarray, read: np.ndarray, base_var: float) -> tuple[float, float]:
    """The linear motion blur (path length px, direction rad in [0, pi)) whose projections on the edge normals
    ``angles`` (rad) best explain the variances ``read`` there (:func:`step_read_variance`, least squares;
    a coarse grid of 1 px and ``pi / _COARSE_ANGLES``, then ``_MOTION_STEP_PX`` and ``pi / _MOTION_ANGLES``
    about its best) above the least blurred direction's ``base_var``; (0, 0) with fewer than
    ``_MIN_MOTION_DIRECTIONS`` directions, or a path shorter than ``_MIN_MOTION_PX`` or whose variance
    ``l^2 / 12`` is below ``_MIN_MOTION_SHARE`` of ``base_var`` (a camera's own blur is not quite round,
    and each direction's median scatters by a share of it)."""
    if len(angles) < _MIN_MOTION_DIRECTIONS:
        return 0.0, 0.0
    least = int(np.argmin(read))

    def best(lengths: np.ndarray, psi: np.ndarray) -> tuple[float, float]:
        # (lengths, directions, normals): the path projected on each normal, and the variance that reads; the
        # least blurred direction read base_var with its own share of the path: the Gaussian is what is left.
        proj = lengths[:, None, None] * np.abs(np.cos(angles[None, None, :] - psi[None, :, None]))
        own = step_read_variance(np.full(proj.shape[:2] + (1,), base_var), proj[..., least:least + 1])
        model = step_read_variance(np.maximum(2.0 * base_var - own, 1e-6), proj)
        cost = np.sum((model - read[None, None, :]) ** 2, axis=2)
        li, pi = np.unravel_index(int(np.argmin(cost)), cost.shape)
        return float(lengths[li]), float(psi[pi])

    coarse_l, coarse_psi = best(np.arange(0.0, _MAX_MOTION_PX + 1e-9, 1.0), np.arange(_COARSE_ANGLES) * np.pi / _COARSE_ANGLES)
    fine = int(round(_MOTION_ANGLES / _COARSE_ANGLES))
    length, direction = best(np.clip(coarse_l + np.arange(-1.0, 1.0 + 1e-9, _MOTION_STEP_PX), 0.0, _MAX_MOTION_PX),
                             coarse_psi + np.arange(-fine, fine + 1) * np.pi / _MOTION_ANGLES)
    if length < _MIN_MOTION_PX or length**2 / 12.0 < _MIN_MOTION_SHARE * base_var:
        return 0.0, 0.0
    return length, direction % np.pi


def _read_sigma_table(step: float, end: float) -> tuple[np.ndarray, np.ndarray]:
    """The read sigma over the Gaussian's, ``u / (sqrt(2 pi) erf(u / (2 sqrt(2))))``, at ``u`` = 0, ``step``, ...
    ``end`` (box length over the Gaussian's sigma; 1 at 0)."""
    u = np.arange(0.0, end + step / 2, step)
    ratio = np.ones(len(u))
    ratio[1:] = [v / (math.sqrt(2.0 * math.pi) * math.erf(v / (2.0 * math.sqrt(2.0)))) for v in u[1:].tolist()]
    return u, ratio


# The ratio is smooth (its curvature at most 0.04): linear interpolation at 0.005 is exact to 1e-6. The longest
# path over the narrowest Gaussian the estimate meets: _MAX_MOTION_PX over sqrt(DISCRETE_VARIANCE) and more.
_READ_U, _READ_SIGMA = _read_sigma_table(0.005, 4.0 * _MAX_MOTION_PX)

#: Samples per px along a motion path in :func:`motion_kernel`.
_PATH_SAMPLES_PER_PX = 8


def motion_kernel(length_px: float, angle: float) -> np.ndarray:
    """(n, n) float32 kernel of a linear motion blur: a segment ``length_px`` long through the centre of the
    kernel's middle pixel at ``angle`` (rad, from x toward y), as the share of the exposure spent over each pixel
    (samples along it spread bilinearly), summing to 1."""
    half = int(math.ceil(length_px / 2.0)) + 1
    n = 2 * half + 1
    samples = max(2, int(math.ceil(length_px * _PATH_SAMPLES_PER_PX)))
    t = (np.arange(samples) + 0.5) / samples - 0.5
    x, y = half + length_px * t * math.cos(angle), half + length_px * t * math.sin(angle)
    x0, y0 = np.floor(x).astype(np.intp), np.floor(y).astype(np.intp)
    fx, fy = x - x0, y - y0
    kernel = np.zeros((n, n), dtype=np.float64)
    for dx, dy, w in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        np.add.at(kernel, (y0 + dy, x0 + dx), w)
    return (kernel / kernel.sum()).astype(np.float32)


def camera_blurred(image: np.ndarray, sigma: float, motion: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """float32 ``image`` blurred as a camera of Gaussian blur ``sigma`` (px) and linear ``motion`` (path length px,
    direction rad; length 0: none) blurs it, the borders replicated."""
    out = np.asarray(image, dtype=np.float32)
    if sigma > 0:
        kernel = cv2.getGaussianKernel(int(round(sigma * 8 + 1)) | 1, sigma, cv2.CV_32F)
        out = cv2.sepFilter2D(out, cv2.CV_32F, kernel, kernel, borderType=cv2.BORDER_REPLICATE)
    if motion[0] > 0:
        out = cv2.filter2D(out, cv2.CV_32F, motion_kernel(*motion), borderType=cv2.BORDER_REPLICATE)
    return out


def _bin_medians(values: np.ndarray, bins: np.ndarray, n_bins: int) -> tuple[np.ndarray, np.ndarray]:
    """Median of ``values`` in each of ``n_bins`` bins (NaN where empty), and the bins' counts: one sort for all."""
    order = np.lexsort((values, bins))
    counts = np.bincount(bins, minlength=n_bins)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    ranked = values[order]
    out = np.full(n_bins, np.nan)
    full = counts > 0
    lo = starts[full] + (counts[full] - 1) // 2
    hi = starts[full] + counts[full] // 2
    out[full] = 0.5 * (ranked[lo] + ranked[hi])
    return out, counts
