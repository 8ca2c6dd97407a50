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
"""

from __future__ import annotations

import math
from typing import NamedTuple

import cv2
import numpy as np

from ..errors import InputError
from .edges import Edgels, to_grey_levels

__all__ = ["DISCRETE_VARIANCE", "MAX_OPTICS_BLUR", "BlurEstimate", "estimate_optics_blur"]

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


class BlurEstimate(NamedTuple):
    """The camera's blur: ``sigma`` (Gaussian sigma, px, in [0, MAX_OPTICS_BLUR]) from ``n_edgels`` edgels."""

    sigma: float
    n_edgels: int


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
    var, count = first
    return BlurEstimate(min(MAX_OPTICS_BLUR, math.sqrt(max(var, 0.0))), count)


def _pass(grey: np.ndarray, edgels: Edgels, idx: np.ndarray, total: float) -> tuple[float, int] | None:
    """Median camera-blur variance (px^2) and edgel count, reading contrast ``3 total + 1`` px out."""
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
    medians = [float(m) for m, n in zip(per_bin, counts) if n >= _MIN_PER_DIRECTION and m >= _MIN_READ_SHARE * fixed]
    if not medians:
        return None
    var = min(medians) - fixed
    return var, int(np.count_nonzero(ok))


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
