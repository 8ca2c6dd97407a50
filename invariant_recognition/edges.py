"""Edge detection with sub-pixel edgels (Forsyth et al. §III-A, "Edge Detection").

The image is smoothed with a Gaussian (``cv2.GaussianBlur``'s kernel,
applied by ``cv2.sepFilter2D`` straight from uint8 into float32),
differentiated with a 3x3 Sobel operator and passed to OpenCV's Canny
(non-maximum suppression plus hysteresis) through its derivative
interface, so Canny sees exactly the gradient used for sub-pixel
localisation.  Sub-pixel work reads only the Canny pixels and their
neighbours.

Units and frames: pixel centres at integer coordinates (OpenCV), ``x`` to the
right, ``y`` down.  Gradients are in grey levels per pixel of an 8-bit image
(a ``uint16`` image is divided by 257, a float image in ``[0, 1]`` is
multiplied by 255, other float images are taken to be in 8-bit grey levels).

Thresholds: each hysteresis threshold is the larger of a floor in grey
levels per pixel and a multiple of the gradient noise, estimated from the
image (Immerkaer's fast noise estimate times the noise gain of the
smoothing-plus-Sobel filter, which is computed, not assumed).  With
``scale_with_size`` the Gaussian's sigma grows with the image diagonal above
that of 640x480, so larger images of the same scene give the same edges.

Sub-pixel position: a parabola through the gradient magnitude at the edge
pixel and one pixel either side along the gradient direction gives the
offset of the maximum.  On anti-aliased 8-bit ellipse edges (sigma 1 px)
the edgels lie 0.07 px RMS from the true curve (0.086 px with Devernay's
axis-aligned variant, measured on the test images of test_edges.py).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from ._scratch import scratch
from .errors import InputError

__all__ = ["EdgeParams", "Edgels", "INDEX_MAP_PAD", "checked_grey", "to_grey_levels", "estimate_noise",
           "effective_sigma", "detect_edges"]

#: Image diagonal (px) at which ``EdgeParams.blur_sigma`` applies unscaled (640x480).
REFERENCE_DIAGONAL = 800.0

#: Border (px) of no edgel around the index map of :meth:`Edgels.of_pixels` (see
#: :meth:`Edgels.padded_index_map`): the verification probes' border at their
#: default search radius (2.5 px).
INDEX_MAP_PAD = 4

# Canny's derivative interface takes int16: gradients are stored in units of
# 1/_GRAD_SCALE grey levels per pixel (max 255 * 64 < 32767).
_GRAD_SCALE = 64.0


@dataclass(frozen=True)
class EdgeParams:
    """Parameters of :func:`detect_edges`.

    ``blur_sigma``: Gaussian sigma in px before differentiation (0: none),
    at the 640x480 reference size.  ``scale_with_size``: scale the sigma by
    ``diagonal / 800`` for images larger than the reference.
    ``low_floor, high_floor``: lowest hysteresis thresholds, grey levels
    per px of gradient magnitude.  ``low_noise_factor, high_noise_factor``:
    thresholds as multiples of the estimated std of the gradient noise (per
    component); the larger of floor and noise term is used.
    """

    blur_sigma: float = 1.0
    scale_with_size: bool = True
    low_floor: float = 2.0
    high_floor: float = 5.0
    low_noise_factor: float = 2.5
    high_noise_factor: float = 5.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.blur_sigma) and self.blur_sigma >= 0):
            raise InputError(f"blur_sigma must be >= 0 px, got {self.blur_sigma}")
        if not (0 < self.low_floor <= self.high_floor):
            raise InputError(
                f"need 0 < low_floor <= high_floor, got {self.low_floor}, {self.high_floor}"
            )
        if not (0 <= self.low_noise_factor <= self.high_noise_factor):
            raise InputError(
                "need 0 <= low_noise_factor <= high_noise_factor, got "
                f"{self.low_noise_factor}, {self.high_noise_factor}"
            )


@dataclass(frozen=True)
class Edgels:
    """Sub-pixel edge points of one image.

    ``positions``: (n, 2) float64 sub-pixel positions ``(x, y)`` in px (image
    frame, distorted if the lens distorts).  ``pixels``: (n, 2) int32 Canny
    pixel ``(x, y)`` of each edgel.  ``normals``: (n, 2) unit gradient
    direction (dark to bright).  ``magnitude``: (n,) gradient magnitude,
    grey levels per px.  ``index_map``: (h, w) int32, edgel index of each
    edge pixel, -1 elsewhere (from :meth:`of_pixels`, as :func:`detect_edges`
    makes them: a read-only view inside a border, not C-contiguous; use
    :meth:`indices_at` for flat lookups).  ``sigma``: the blur sigma used (px);
    ``thresholds``: the (low, high) hysteresis thresholds used, grey/px;
    ``noise``: the estimated image noise std, grey levels.
    """

    positions: np.ndarray
    pixels: np.ndarray
    normals: np.ndarray
    magnitude: np.ndarray
    index_map: np.ndarray
    sigma: float
    thresholds: tuple[float, float]
    noise: float

    @property
    def edge_map(self) -> np.ndarray:
        """(h, w) uint8 map, 1 at edge pixels."""
        return (self.index_map >= 0).astype(np.uint8)

    @classmethod
    def of_pixels(
        cls, positions: np.ndarray, pixels: np.ndarray, normals: np.ndarray, magnitude: np.ndarray,
        shape: tuple[int, int], sigma: float, thresholds: tuple[float, float], noise: float,
    ) -> Edgels:
        """Edgels whose ``index_map`` of an ``(h, w) = shape`` image is built from ``pixels``.

        ``pixels``: (n, 2) int ``(x, y)``, all inside the image (a pixel given twice maps to its last edgel).
        The map is made inside a border of :data:`INDEX_MAP_PAD` px of -1
        and ``index_map`` is its (read-only) interior, so
        :meth:`padded_index_map` of that border costs nothing: a fresh
        image-sized map costs about 0.3 ms a 640x480 frame in page faults
        alone.
        """
        h, w = shape
        pad = INDEX_MAP_PAD
        padded = np.full((h + 2 * pad, w + 2 * pad), -1, dtype=np.int32)
        lin = (pixels[:, 1].astype(np.intp) + pad) * (w + 2 * pad) + pixels[:, 0].astype(np.intp) + pad
        padded.ravel()[lin] = np.arange(len(pixels), dtype=np.int32)
        padded.flags.writeable = False
        out = cls(positions=positions, pixels=pixels, normals=normals, magnitude=magnitude,
                  index_map=padded[pad : pad + h, pad : pad + w], sigma=sigma, thresholds=thresholds, noise=noise)
        out.__dict__["_padded_index_maps"] = {pad: padded}
        return out

    def padded_index_map(self, pad: int) -> np.ndarray:
        """``index_map`` inside a border of ``pad`` px of -1: ``(h + 2 pad, w + 2 pad)`` int32, C-contiguous, read-only.

        Made once per ``pad`` and kept with these edgels (so lookups near
        the image border need no bounds checks; edgels from
        :meth:`of_pixels` come with the one of :data:`INDEX_MAP_PAD`); it
        assumes ``index_map`` is not changed afterwards.
        """
        cache = self.__dict__.setdefault("_padded_index_maps", {})
        padded = cache.get(pad)
        if padded is None:
            padded = np.pad(self.index_map, int(pad), constant_values=-1)
            padded.flags.writeable = False
            cache[pad] = padded
        return padded

    def indices_at(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """``index_map[ys, xs]`` for integer pixel arrays inside the image, by one gather of a padded map."""
        pad = INDEX_MAP_PAD
        padded = self.padded_index_map(pad)
        lin = (np.asarray(ys, dtype=np.intp) + pad) * padded.shape[1] + (np.asarray(xs, dtype=np.intp) + pad)
        return padded.ravel().take(lin)


def checked_grey(image: np.ndarray, max_pixels: int | None = None) -> np.ndarray:
    """``image`` as a 2-D grey array, unconverted, after checking it can be used.

    Accepts 2-D arrays or (h, w, 1) of uint8, uint16 or float.  Raises
    :class:`InputError` for other shapes and dtypes, empty images, images of
    more than ``max_pixels`` pixels (checked before anything reads the
    pixels) and non-finite pixels.
    """
    arr = np.asarray(image)
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    if arr.ndim != 2:
        raise InputError(f"expected a grey image of shape (h, w), got shape {arr.shape}")
    if arr.size == 0:
        raise InputError(f"image is empty (shape {arr.shape})")
    if max_pixels is not None and arr.size > max_pixels:
        raise InputError(f"image of {arr.shape[1]}x{arr.shape[0]} px exceeds max_pixels={max_pixels}")
    if arr.dtype != np.uint8 and arr.dtype != np.uint16 and arr.dtype.kind != "f":
        raise InputError(f"image dtype must be uint8, uint16 or float, got {arr.dtype}")
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise InputError(f"image has {bad} NaN or infinite pixels")
    return arr


def to_grey_levels(image: np.ndarray) -> np.ndarray:
    """``image`` as float32 in 8-bit grey levels (see the module docstring).

    Accepts what :func:`checked_grey` accepts and raises what it raises.
    """
    arr = checked_grey(image)
    if arr.dtype == np.uint8:
        return arr.astype(np.float32)
    if arr.dtype == np.uint16:
        return arr.astype(np.float32) / np.float32(257.0)
    out = arr.astype(np.float32)
    if float(out.max()) <= 1.0 and float(out.min()) >= 0.0:
        out = out * np.float32(255.0)
    return out


def estimate_noise(grey: np.ndarray, max_rows: int = 96) -> float:
    """Std of additive white noise in ``grey`` (uint8 or float32 grey levels; Immerkaer 1996), grey levels.

    Uses the mean absolute response to the difference of two Laplacians,
    which cancels locally linear image content; edges inflate it slightly.
    For speed, at most ``max_rows`` rows are used, in four bands spread over
    the image (the noise of a camera is the same everywhere).
    """
    h, w = grey.shape
    if h < 3 or w < 3:
        return 0.0
    # The kernel [[1, -2, 1], [-2, 4, -2], [1, -2, 1]] is [1, -2, 1] (x) [1, -2, 1]: a separable pass,
    # and cv2.norm sums the absolute response in float64 without an |.| pass.
    second = np.array([1, -2, 1], dtype=np.float32)
    if h > max_rows:
        band = max(max_rows // 4, 3)
        starts = [int(k * ((h - band) / 3)) for k in range(3)] + [h - band]  # np.linspace(0, h - band, 4), truncated
        # One filter pass over the bands stacked; the rows where two bands
        # meet are left out like each band's own border rows.
        part = np.concatenate([grey[s : s + band] for s in starts])
        bands = [(k * band + 1, (k + 1) * band - 1) for k in range(4)]
    else:
        part = grey
        bands = [(1, h - 1)]
    resp = cv2.sepFilter2D(part, cv2.CV_32F, second, second, dst=scratch("edges.noise", part.shape, np.float32),
                           borderType=cv2.BORDER_REPLICATE)
    total = sum(cv2.norm(resp[a:b, 1:-1], cv2.NORM_L1) for a, b in bands)
    count = sum(b - a for a, b in bands) * (w - 2)
    return float(math.sqrt(math.pi / 2.0) * total / count / 6.0)


def detect_edges(image: np.ndarray, params: EdgeParams = EdgeParams()) -> Edgels:
    """Canny edges of ``image`` with sub-pixel positions.

    ``image``: grey image (see :func:`to_grey_levels`).  Returns
    :class:`Edgels`; a constant image gives none.
    """
    grey = _filter_input(image)
    h, w = grey.shape
    sigma = effective_sigma(params, (h, w))
    if sigma > 0:
        # cv2.GaussianBlur's float kernel (size 2 round(4 sigma) + 1), applied by
        # sepFilter2D straight from uint8: the same float32 result without a
        # float copy of the image (three times faster than GaussianBlur here).
        kernel = cv2.getGaussianKernel(int(round(sigma * 8 + 1)) | 1, sigma, cv2.CV_32F)
        # The image-sized temporaries are per-thread scratch arrays (see ._scratch).
        smooth = cv2.sepFilter2D(grey, cv2.CV_32F, kernel, kernel, dst=scratch("edges.smooth", (h, w), np.float32),
                                 borderType=cv2.BORDER_REPLICATE)
    else:
        smooth = grey.astype(np.float32)
    # Sobel 3x3 is 8x the derivative; store 1/_GRAD_SCALE grey levels per px
    # in int16 (rounded, saturated) for Canny and the sub-pixel step alike.
    scale = _GRAD_SCALE / 8.0
    dx = cv2.Sobel(smooth, cv2.CV_16S, 1, 0, dst=scratch("edges.dx", (h, w), np.int16), ksize=3, scale=scale,
                   borderType=cv2.BORDER_REPLICATE)
    dy = cv2.Sobel(smooth, cv2.CV_16S, 0, 1, dst=scratch("edges.dy", (h, w), np.int16), ksize=3, scale=scale,
                   borderType=cv2.BORDER_REPLICATE)
    noise = estimate_noise(grey)
    grad_noise = noise * _gradient_noise_gain(sigma)
    low = max(params.low_floor, params.low_noise_factor * grad_noise)
    high = max(params.high_floor, params.high_noise_factor * grad_noise)
    edges = cv2.Canny(dx, dy, low * _GRAD_SCALE, high * _GRAD_SCALE, edges=scratch("edges.canny", (h, w), np.uint8),
                      L2gradient=True)
    # Keep a one-pixel frame clear so every edgel has both neighbours.
    edges[0, :] = edges[-1, :] = 0
    edges[:, 0] = edges[:, -1] = 0
    found = cv2.findNonZero(edges)
    pixels = np.zeros((0, 2), dtype=np.int32) if found is None else found.reshape(-1, 2)  # (x, y), int32
    xs, ys = pixels[:, 0].astype(np.intp), pixels[:, 1].astype(np.intp)
    positions, normals, magnitude = _subpixel(xs, ys, dx, dy)
    return Edgels.of_pixels(positions, pixels, normals, magnitude, (h, w), sigma, (float(low), float(high)), noise)


def _filter_input(image: np.ndarray) -> np.ndarray:
    """``image`` checked as by :func:`to_grey_levels`: a 2-D uint8 image as it is, others as float32 grey levels."""
    arr = np.asarray(image)
    if arr.dtype == np.uint8 and (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] == 1)) and arr.size:
        return arr.reshape(arr.shape[:2])
    return to_grey_levels(arr)


def effective_sigma(params: EdgeParams, shape: tuple[int, int]) -> float:
    """Blur sigma (px) used for an image of ``shape`` (h, w) under ``params``."""
    if not params.scale_with_size:
        return params.blur_sigma
    diagonal = math.hypot(shape[0], shape[1])
    return params.blur_sigma * max(1.0, diagonal / REFERENCE_DIAGONAL)


@functools.lru_cache(maxsize=16)
def _gradient_noise_gain(sigma: float) -> float:
    """Std of one gradient component per unit std of white pixel noise.

    The L2 norm of the impulse response of Gaussian(sigma) then Sobel/8,
    computed on a delta image large enough to hold the kernel.
    """
    radius = int(math.ceil(4 * sigma)) + 3
    size = 2 * radius + 1
    delta = np.zeros((size, size), dtype=np.float64)
    delta[radius, radius] = 1.0
    if sigma > 0:
        delta = cv2.GaussianBlur(delta, (0, 0), sigma, borderType=cv2.BORDER_CONSTANT)
    resp = cv2.Sobel(delta, cv2.CV_64F, 1, 0, ksize=3, scale=1.0 / 8.0, borderType=cv2.BORDER_CONSTANT)
    return float(np.sqrt(np.sum(resp * resp)))


def _subpixel(
    xs: np.ndarray, ys: np.ndarray, dx: np.ndarray, dy: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sub-pixel positions, unit normals and magnitudes at edge pixels ``(xs, ys)``.

    ``dx, dy``: int16 gradients in 1/_GRAD_SCALE grey levels per px (C-contiguous).  The
    magnitude is sampled (bilinearly) one pixel either side of the edge
    pixel along the gradient direction; the vertex of the parabola through
    the three samples is the sub-pixel position (offset clipped to +-0.5 px).
    Both sides of every edgel are sampled in one pass (:func:`_bilinear_magnitude`).
    """
    n = len(xs)
    w = dx.shape[1]
    lin = ys * w + xs
    gxe = dx.ravel().take(lin).astype(np.float64)
    gye = dy.ravel().take(lin).astype(np.float64)
    m0 = np.hypot(gxe, gye)
    safe = np.maximum(m0, 1e-12)
    nx, ny = gxe / safe, gye / safe
    cx, cy = xs.astype(np.float64), ys.astype(np.float64)
    sides = _bilinear_magnitude(dx, dy, np.concatenate([cx - nx, cx + nx]), np.concatenate([cy - ny, cy + ny]))
    m_minus, m_plus = sides[:n], sides[n:]
    denom = m_minus - 2.0 * m0 + m_plus
    with np.errstate(divide="ignore", invalid="ignore"):
        offset = np.where(denom < 0, 0.5 * (m_minus - m_plus) / denom, 0.0)
    np.clip(offset, -0.5, 0.5, out=offset)
    positions = np.empty((n, 2))
    positions[:, 0] = cx + offset * nx
    positions[:, 1] = cy + offset * ny
    normals = np.empty((n, 2))
    normals[:, 0], normals[:, 1] = nx, ny
    return positions, normals, m0 / _GRAD_SCALE


def _bilinear_magnitude(dx: np.ndarray, dy: np.ndarray, px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """Bilinear samples of ``hypot(dx, dy)`` at the points ``(px, py)``, in float64.

    Done in numpy on the four neighbouring pixels rather than with
    ``cv2.remap``: OpenCV's float32 result depends (in the last bit) on how
    its thread pool splits the work, so the same image would give edgels
    differing by 1e-7 px from one thread to another.
    """
    h, w = dx.shape
    x = np.clip(px, 0.0, w - 1.000001)
    y = np.clip(py, 0.0, h - 1.000001)
    x0 = x.astype(np.intp)
    y0 = y.astype(np.intp)
    fx, fy = x - x0, y - y0
    gx_fx, gy_fy = 1 - fx, 1 - fy
    base = y0 * w + x0
    flat_x, flat_y = dx.ravel(), dy.ravel()
    out = None
    for off, weight in ((0, gx_fx * gy_fy), (1, fx * gy_fy), (w, gx_fx * fy), (w + 1, fx * fy)):
        idx = base + off if off else base
        gx = flat_x.take(idx).astype(np.float64)
        gy = flat_y.take(idx).astype(np.float64)
        gx *= gx
        gy *= gy
        gx += gy
        np.sqrt(gx, out=gx)
        gx *= weight
        if out is None:
            out = gx
        else:
            out += gx
    return out
