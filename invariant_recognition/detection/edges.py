"""Edge detection with sub-pixel edgels (Forsyth et al. §III-A, "Edge Detection").

The image is smoothed with a Gaussian (``cv2.GaussianBlur``'s kernel,
applied by ``cv2.sepFilter2D`` straight from uint8 into float32),
differentiated with a 3x3 Sobel operator and passed to OpenCV's Canny
(non-maximum suppression plus hysteresis) through its derivative
interface, so Canny sees exactly the gradient used for sub-pixel
localisation.  Sub-pixel work reads only the Canny pixels and their
neighbours; the sub-pixel step (of the image, and of a model image's float
gradients in :func:`model_subpixel`) runs in a compiled kernel
(``_kernels/subpixel_edgels.cpp``) when it is built, with this module's
numpy code as its reference.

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
offset of the maximum, which on anti-aliased ellipse edges lies closer to
the true curve than Devernay's axis-aligned variant (``test_detection_edges.py``
checks the accuracy).

Clipped edges: where one side of an edge is saturated (0 or 255 grey
levels: a highlight, a bright sky), the gradient of what the image kept
peaks on the unclipped side, short of the edge.  With
``EdgeParams.clip_aware`` such edgels are placed by a blurred-step model,
clipped as the image is, fitted to the pixels of their intensity profile
at the blur the image's unclipped edges show (see ``_relocate_clipped``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import cv2
import numpy as np

from ._scratch import scratch
from .._kernel_switch import KernelSwitch
from ..errors import InputError

_switch = KernelSwitch("_subpixel_kernel", __name__, "placing edgels on the numpy path")
kernel_available = _switch.available
use_compiled_kernel = _switch.use

__all__ = ["EdgeParams", "Edgels", "INDEX_MAP_PAD", "checked_grey", "to_grey_levels", "estimate_noise",
           "effective_sigma", "detect_edges", "model_gradients", "model_subpixel", "kernel_available", "use_compiled_kernel"]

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
    ``clip_aware``: relocate the edgels whose intensity profile is clipped
    at 0 or 255 grey levels (see :func:`detect_edges`).
    """

    blur_sigma: float = 1.0
    scale_with_size: bool = True
    low_floor: float = 2.0
    high_floor: float = 5.0
    low_noise_factor: float = 2.5
    high_noise_factor: float = 5.0
    clip_aware: bool = True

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
    ``noise``: the estimated image noise std, grey levels.  ``reliable``:
    (n,) bool, False for edgels of a clipped edge whose position could not
    be fixed to ``_RELIABLE_PX`` (see :func:`detect_edges`); None: all are.
    Curves leave the unreliable ones out of their fits (they only link).
    ``_padded``: the padded index maps made so far, by border width (see
    :meth:`padded_index_map`).
    """

    positions: np.ndarray
    pixels: np.ndarray
    normals: np.ndarray
    magnitude: np.ndarray
    index_map: np.ndarray
    sigma: float
    thresholds: tuple[float, float]
    noise: float
    reliable: np.ndarray | None = None
    _padded: dict[int, np.ndarray] = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def edge_map(self) -> np.ndarray:
        """(h, w) uint8 map, 1 at edge pixels."""
        return (self.index_map >= 0).astype(np.uint8)

    @classmethod
    def of_pixels(
        cls, positions: np.ndarray, pixels: np.ndarray, normals: np.ndarray, magnitude: np.ndarray,
        shape: tuple[int, int], sigma: float, thresholds: tuple[float, float], noise: float,
        reliable: np.ndarray | None = None,
    ) -> Edgels:
        """Edgels whose ``index_map`` of an ``(h, w) = shape`` image is built from ``pixels``.

        ``pixels``: (n, 2) int ``(x, y)``, all inside the image (a pixel given twice maps to its last edgel).
        The map is made inside a border of :data:`INDEX_MAP_PAD` px of -1
        and ``index_map`` is its (read-only) interior, so
        :meth:`padded_index_map` of that border costs nothing (a fresh
        image-sized map would cost its page faults every frame).
        """
        h, w = shape
        pad = INDEX_MAP_PAD
        padded = np.full((h + 2 * pad, w + 2 * pad), -1, dtype=np.int32)
        lin = (pixels[:, 1].astype(np.intp) + pad) * (w + 2 * pad) + pixels[:, 0].astype(np.intp) + pad
        padded.ravel()[lin] = np.arange(len(pixels), dtype=np.int32)
        padded.flags.writeable = False
        out = cls(positions=positions, pixels=pixels, normals=normals, magnitude=magnitude,
                  index_map=padded[pad : pad + h, pad : pad + w], sigma=sigma, thresholds=thresholds, noise=noise,
                  reliable=reliable)
        out._padded[pad] = padded
        return out

    def padded_index_map(self, pad: int) -> np.ndarray:
        """``index_map`` inside a border of ``pad`` px of -1: ``(h + 2 pad, w + 2 pad)`` int32, C-contiguous, read-only.

        Made once per ``pad`` and kept with these edgels (so lookups near
        the image border need no bounds checks; edgels from
        :meth:`of_pixels` come with the one of :data:`INDEX_MAP_PAD`); it
        assumes ``index_map`` is not changed afterwards.
        """
        padded = self._padded.get(pad)
        if padded is None:
            padded = np.pad(self.index_map, int(pad), constant_values=-1)
            padded.flags.writeable = False
            self._padded[pad] = padded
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
    kernel = _switch.active
    if kernel is not None:
        positions, normals, magnitude = kernel.subpixel(pixels, dx, dy, _GRAD_SCALE)
    else:
        positions, normals, magnitude = _subpixel(pixels[:, 0].astype(np.intp), pixels[:, 1].astype(np.intp), dx, dy)
    reliable = None
    if params.clip_aware and len(pixels):
        reliable = _relocate_clipped(grey, pixels, positions, normals, magnitude, noise)
    return Edgels.of_pixels(positions, pixels, normals, magnitude, (h, w), sigma, (float(low), float(high)), noise,
                            reliable)


def model_gradients(image: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """The gradients ``(dx, dy)`` (float32, grey levels per px) :func:`detect_edges` takes of a float32 model ``image``.

    The same smoothing (``sigma`` px, the same kernel) and Sobel operator,
    without the int16 rounding (a model image has no noise to hide it).
    """
    img = np.ascontiguousarray(image, dtype=np.float32)
    if sigma > 0:
        kernel = cv2.getGaussianKernel(int(round(sigma * 8 + 1)) | 1, sigma, cv2.CV_32F)
        img = cv2.sepFilter2D(img, cv2.CV_32F, kernel, kernel, borderType=cv2.BORDER_REPLICATE)
    dx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3, scale=1.0 / 8.0, borderType=cv2.BORDER_REPLICATE)
    dy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3, scale=1.0 / 8.0, borderType=cv2.BORDER_REPLICATE)
    return dx, dy


def model_subpixel(dx: np.ndarray, dy: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """The sub-pixel step of :func:`detect_edges` at ``pixels`` ((n, 2) int ``(x, y)``, inside a one-pixel
    border) of the :func:`model_gradients` ``dx, dy``: (n, 2) positions, px (in the compiled kernel when it
    is in use)."""
    kernel = _switch.active
    if kernel is not None:
        positions, _, _ = kernel.subpixel_float(np.asarray(pixels, dtype=np.int32), dx, dy, 1.0)
        return positions
    positions, _, _ = _subpixel(pixels[:, 0].astype(np.intp), pixels[:, 1].astype(np.intp), dx, dy)
    return positions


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
    assert out is not None  # four neighbours, always
    return out


# Clipped edges (see _relocate_clipped).  The intensity profile across an edgel is sampled at the
# _PROFILE_PIXELS pixels nearest the line through it along its normal, within _PROFILE_REACH_PX of it
# along the normal (one set of pixel offsets per _PROFILE_DIRECTIONS directions of the normal, in
# order along it); an edgel is clipped when a sample within _CLIP_NEAR_PX of it is saturated.
_PROFILE_REACH_PX = 4.0
_PROFILE_PIXELS = 17
_PROFILE_DIRECTIONS = 64
_CLIP_NEAR_PX = 3.0
# Grey levels below / above which a sample is taken to be clipped (8-bit: 0 and 255), and the levels
# the image saturates at, which the step model is clipped to.
_CLIP_LOW, _CLIP_HIGH = 0.5, 254.5
_SATURATION = (0.0, 255.0)
# Edgels (of the unclipped ones, strongest half) whose profiles give the image's blur scale, at most: a
# first sample, and a larger one where too few of the first are clean steps (a busy frame, whose
# profiles mostly reach a second edge or texture).
_SCALE_SAMPLES = (128, 512)
# A profile's plateau ends where it strays this many noise stds (plus 2 grey levels) from its extreme.
_PLATEAU_NOISE = 3.0
# Largest RMS residual of a profile, as a share of its step, that counts as a clean step for the blur scale.
_STEP_RMS = 0.05
# Fewest unclipped edgels for a blur scale, and fewest samples of a profile to fit.
_MIN_SCALE_EDGELS = 32
_MIN_PROFILE_SAMPLES = 6
# Gauss-Newton steps of a step fit.
_STEP_ITERATIONS = 6
# Largest move (px) of a relocated edgel from its parabolic position.
_MAX_RELOCATION_PX = 1.5
# Largest std (px) of a relocated edgel's position for it to be reliable, and the least noise (grey
# levels: 8-bit quantisation and more) assumed for that std.
_RELIABLE_PX = 0.25
_MIN_NOISE = 0.5
# Least share of a relocated edgel's fitted step between the saturation levels for it to be reliable.
_MIN_VISIBLE = 0.25


def _profile_offsets() -> np.ndarray:
    """(_PROFILE_DIRECTIONS, _PROFILE_PIXELS, 2) int pixel offsets ``(dx, dy)`` of the profile samples, per
    direction ``2 pi k / _PROFILE_DIRECTIONS`` of the normal, in order along it.

    The edgel's own pixel and the pairs of pixels ``+-(dx, dy)`` nearest the
    normal's line (ties: nearest the edgel) within ``_PROFILE_REACH_PX``
    along it: symmetric about the edgel, so that on a curved edge the
    samples either side of it stray alike from its normal.
    """
    r = int(math.ceil(_PROFILE_REACH_PX)) + 1
    dx, dy = (g.ravel() for g in np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1)))
    out = np.empty((_PROFILE_DIRECTIONS, _PROFILE_PIXELS, 2), dtype=np.intp)
    for k in range(_PROFILE_DIRECTIONS):
        c, s = math.cos(2 * math.pi * k / _PROFILE_DIRECTIONS), math.sin(2 * math.pi * k / _PROFILE_DIRECTIONS)
        t, u = dx * c + dy * s, dy * c - dx * s
        # One of each pair: the half-plane t > 0 (and its boundary's half, u > 0, where t = 0).
        half = np.nonzero((np.abs(t) <= _PROFILE_REACH_PX + 1e-9) & ((t > 1e-9) | ((np.abs(t) <= 1e-9) & (u > 0))))[0]
        pairs = half[np.lexsort((np.abs(t[half]), np.abs(u[half])))[: (_PROFILE_PIXELS - 1) // 2]]
        chosen = np.concatenate([[[0, 0]], np.column_stack([dx[pairs], dy[pairs]]),
                                 -np.column_stack([dx[pairs], dy[pairs]])])
        out[k] = chosen[np.argsort(chosen[:, 0] * c + chosen[:, 1] * s, kind="stable")]
    out.flags.writeable = False
    return out


_PROFILE_OFFSETS = _profile_offsets()


def _relocate_clipped(grey: np.ndarray, pixels: np.ndarray, positions: np.ndarray, normals: np.ndarray,
                      magnitude: np.ndarray, noise: float) -> np.ndarray | None:
    """Move the edgels of edges clipped at 0 or 255 grey levels to the step's own position (in place).

    Where one side of an edge is saturated (a highlight, a bright sky),
    the image holds the blurred step across the edge only up to the clip
    level; the gradient of what is left peaks on the unclipped side, up
    to about a pixel from the step's centre ``t0``.  For such an edgel (a
    saturated profile sample within ``_CLIP_NEAR_PX`` px), ``t0`` is
    fitted to its profile (:func:`_profiles`) as the step ``D + A
    Phi((t - t0) / s)`` clipped at the saturation levels (:func:`_fit_steps`:
    ``D``, ``A`` and ``t0`` free), with the blur scale ``s`` that unclipped
    edges of the same image show (:func:`_blur_scale`).  The clipped
    samples count as what they are, at or beyond the clip level (they
    bound the step's far side), not left out.  The step is flat: a slope
    fitted beside it (a highlight's flank) also takes up the texture of a
    real edge's unclipped side, and moves its edgels along a straight edge
    by tenths of a px.  Nothing moves
    in an image without saturated pixels, or without enough unclipped
    edges to measure the blur, and an edgel whose fit is not determined
    (too few unclipped samples on its slope) or moves it by more than
    ``_MAX_RELOCATION_PX`` keeps its parabolic position.  Returns which
    edgels are reliable (None: all): not those of clipped edges that kept
    their parabolic position, nor those whose fitted ``t0`` has a std
    (from the sample noise, at least ``_MIN_NOISE`` grey levels) over
    ``_RELIABLE_PX``: where the clip leaves little of the step's slope, its
    centre is not determined.

    Only the samples of the step itself are fitted (:func:`_step_samples`:
    not those past a neighbouring edge).

    ``grey``: (h, w) uint8 image, or float32 in 8-bit grey levels (see
    :func:`to_grey_levels`); ``pixels``, ``positions``, ``normals``,
    ``magnitude``: the edgels as :func:`_subpixel` gives them (``positions``
    is updated); ``noise``: the image's noise std, grey levels.
    """
    low, high, _, _ = cv2.minMaxLoc(grey)
    if low > _CLIP_LOW and high < _CLIP_HIGH:
        return None
    inside = (1, 254) if grey.dtype == np.uint8 else (_CLIP_LOW + 1e-3, _CLIP_HIGH - 1e-3)
    saturated = cv2.bitwise_not(cv2.inRange(grey, *inside))
    # Edgels with a saturated pixel within a profile's reach (px) are the candidates.
    reach = int(np.abs(_PROFILE_OFFSETS).max())
    near = cv2.dilate(saturated, np.ones((2 * reach + 1, 2 * reach + 1), np.uint8))
    near_px = near[pixels[:, 1], pixels[:, 0]] > 0
    cand = np.nonzero(near_px)[0]
    if len(cand) == 0:
        return None
    profiles = _profiles(grey, pixels[cand], normals[cand])
    clipped = (profiles.clipped & (np.abs(profiles.t) <= _CLIP_NEAR_PX)).any(axis=1)
    if not clipped.any():
        return None
    scale = _blur_scale(grey, pixels, normals, magnitude, np.nonzero(~near_px)[0])
    if scale is None:
        return None
    which = cand[clipped]
    start = np.einsum("ij,ij->i", positions[which] - pixels[which], normals[which])
    profiles = profiles.take(clipped)
    valid = _step_samples(profiles, start, noise)
    fit = _fit_steps(profiles, valid, start, scale, free_scale=False)
    moved = fit.ok & (np.abs(fit.offset - start) <= _MAX_RELOCATION_PX)
    reliable = np.ones(len(pixels), dtype=bool)
    reliable[which] = moved & (fit.offset_sd * max(noise, _MIN_NOISE) <= _RELIABLE_PX) & (fit.visible >= _MIN_VISIBLE)
    which, offset = which[moved], fit.offset[moved]
    positions[which] = pixels[which] + offset[:, None] * normals[which]
    return reliable


@dataclass(frozen=True)
class _StepFits:
    """Blurred steps fitted to intensity profiles.

    ``offset``: ``t0``, px along the normal from the edge pixel; ``scale``:
    ``s``, px; ``amplitude``: ``A``, grey levels; ``rms``: RMS residual of
    the valid samples, grey levels; ``offset_sd``: first-order std of
    ``t0`` per grey level of independent sample noise, px; ``base``: ``D``,
    grey levels; ``visible``: the share of the step, at ``t0``, between the
    saturation levels; ``ok``: the fit is determined.
    """

    offset: np.ndarray
    scale: np.ndarray
    amplitude: np.ndarray
    rms: np.ndarray
    offset_sd: np.ndarray
    base: np.ndarray
    visible: np.ndarray
    ok: np.ndarray


class _Profiles(NamedTuple):
    """Intensity profiles across edgels: per edgel and sample (n, _PROFILE_PIXELS), the pixel's grey level
    ``values``, its offset ``t`` (px) along the edgel's normal, whether it is ``clipped`` (at or beyond a
    clip level) and ``inside`` the image."""

    values: np.ndarray
    t: np.ndarray
    clipped: np.ndarray
    inside: np.ndarray

    def take(self, rows: np.ndarray) -> _Profiles:
        """The profiles of ``rows`` (a boolean mask or indices)."""
        return _Profiles(*(a[rows] for a in self))


def _profiles(grey: np.ndarray, pixels: np.ndarray, normals: np.ndarray) -> _Profiles:
    """The profiles across the edgels at ``pixels`` ((n, 2) int) with unit ``normals``: the pixels of
    :data:`_PROFILE_OFFSETS` for the nearest direction, their grey levels and offsets along the normal.

    Pixels themselves, not interpolated samples: each is one measurement of
    the image, with its own noise and its own clip, at its own offset.
    """
    h, w = grey.shape
    k = np.rint(np.arctan2(normals[:, 1], normals[:, 0]) * (_PROFILE_DIRECTIONS / (2 * math.pi))).astype(np.intp)
    off = _PROFILE_OFFSETS[k % _PROFILE_DIRECTIONS]
    qx, qy = pixels[:, 0, None] + off[:, :, 0], pixels[:, 1, None] + off[:, :, 1]
    inside = (qx >= 0) & (qx < w) & (qy >= 0) & (qy < h)
    values = grey.ravel().take(np.clip(qy, 0, h - 1) * w + np.clip(qx, 0, w - 1)).astype(np.float64)
    t = off[:, :, 0] * normals[:, 0, None] + off[:, :, 1] * normals[:, 1, None]
    return _Profiles(values, t, (values < _CLIP_LOW) | (values > _CLIP_HIGH), inside)


def _step_samples(profiles: _Profiles, start: np.ndarray, noise: float) -> np.ndarray:
    """The samples of each profile inside the image and within the step's own plateaus.

    On the dark side of the edge (offsets below ``start``), the samples
    further out than the profile's lowest point that rise more than
    ``_PLATEAU_NOISE`` noise stds (and 2 grey levels) above it belong to
    something else (the far edge of a thin band, a neighbouring edge) and
    are dropped; likewise on the bright side past its highest point.
    """
    values, t, valid = profiles.values, profiles.t, profiles.inside
    tol = _PLATEAU_NOISE * noise + 2.0
    cols = np.arange(values.shape[1])[None, :]
    dark = (t < start[:, None]) & valid
    low = np.where(dark, values, np.inf)
    at_low = low.argmin(axis=1)
    rising = dark & (cols < at_low[:, None]) & (values > low.min(axis=1)[:, None] + tol)
    cut_low = np.where(rising, cols, -1).max(axis=1)
    bright = (t > start[:, None]) & valid
    high = np.where(bright, values, -np.inf)
    at_high = high.argmax(axis=1)
    falling = bright & (cols > at_high[:, None]) & (values < high.max(axis=1)[:, None] - tol)
    cut_high = np.where(falling, cols, values.shape[1]).min(axis=1)
    return valid & (cols > cut_low[:, None]) & (cols < cut_high[:, None])


def _blur_scale(grey: np.ndarray, pixels: np.ndarray, normals: np.ndarray, magnitude: np.ndarray,
                unclipped: np.ndarray) -> float | None:
    """The image's edge blur scale (px): median fitted ``s`` over clean unclipped steps, None if too few.

    ``unclipped``: indices of edgels with no saturated pixel near; the
    stronger half of them (by gradient ``magnitude``) is thinned evenly to
    at most the first of ``_SCALE_SAMPLES``, fitted with ``s`` free, and
    those whose fit leaves an RMS residual under ``_STEP_RMS`` of the step
    are counted; when fewer than ``_MIN_SCALE_EDGELS`` are, the next, larger
    sample is fitted instead.
    """
    if len(unclipped) < 2 * _MIN_SCALE_EDGELS:
        return None
    strong = unclipped[magnitude[unclipped] >= np.median(magnitude[unclipped])]
    for most in _SCALE_SAMPLES:
        picked = strong[:: max(1, len(strong) // most)]
        profiles = _profiles(grey, pixels[picked], normals[picked])
        fit = _fit_steps(profiles, profiles.inside, np.zeros(len(picked)), 1.0, free_scale=True)
        # Only profiles that are a clean step (a line, a corner or a second edge within reach is not).
        scales = fit.scale[fit.ok & (fit.rms <= _STEP_RMS * fit.amplitude)]
        if len(scales) >= _MIN_SCALE_EDGELS:
            return float(np.median(scales))
        if len(picked) == len(strong):
            break
    return None


def _fit_steps(profiles: _Profiles, valid: np.ndarray, offset: np.ndarray, scale: float, free_scale: bool,
               iterations: int = _STEP_ITERATIONS) -> _StepFits:
    """Least-squares fits of ``clip(D + A Phi((t - t0) / s))`` to the ``valid`` samples of each profile.

    ``clip`` is to the levels the image saturates at (:data:`_SATURATION`):
    a clipped sample is fitted exactly by a model at or beyond its level.
    ``offset``: (n,) starting ``t0``; ``scale``: ``s`` (px), fixed, or the
    start when ``free_scale``.  Gauss-Newton
    on all parameters at once, from ``D`` and ``A`` solved linearly on
    the unclipped samples (``t0`` and ``s`` steps of at most 0.5 px): with
    only the lower part of a clipped step to go by, ``A`` and ``t0`` are
    strongly coupled, and alternating between them crawls.  ``ok``: ``A >
    0`` (dark to bright along the normal, as the gradient points), at least
    ``_MIN_PROFILE_SAMPLES`` valid samples of which three unclipped on the
    slope (``|t - t0| <= 2 s``), and ``s`` in [0.3, 4] px.
    """
    n = len(offset)
    t, y = profiles.t, profiles.values
    lo, hi = _SATURATION
    wgt = valid.astype(np.float64)
    count = wgt.sum(axis=1)
    t0 = np.array(offset, dtype=np.float64)
    s = np.full(n, float(scale))
    names = ["D", "A", "t0"] + (["s"] if free_scale else [])
    k = len(names)
    i_a, i_t = names.index("A"), names.index("t0")
    # Start: D and A exact on the unclipped samples for the starting t0 and s.
    phi, _ = _normal_cdf_and_density((t - t0[:, None]) / s[:, None])
    clean = wgt * ~profiles.clipped
    design = np.stack([np.ones_like(t), phi], axis=1)
    lin_normal = np.einsum("nim,njm,nm->nij", design, design, clean) + 1e-9 * np.eye(k - 1 - free_scale)
    linear = np.nan_to_num(np.linalg.solve(lin_normal, np.einsum("nim,nm->ni", design, y * clean)[:, :, None])[:, :, 0])
    base, amp = linear[:, 0], linear[:, i_a]
    ridge = 1e-9 * np.eye(k)
    for step_no in range(iterations + 1):
        z = (t - t0[:, None]) / s[:, None]
        phi, density = _normal_cdf_and_density(z)
        model = base[:, None] + amp[:, None] * phi
        live = wgt * ((model > lo) & (model < hi))  # a clipped model does not move with its parameters
        resid = (y - np.clip(model, lo, hi)) * wgt
        jac = np.empty((n, k, t.shape[1]))  # (n, parameters, samples), transposed
        jac[:, 0] = live
        np.multiply(phi, live, out=jac[:, i_a])
        np.multiply(-(amp / s)[:, None] * density, live, out=jac[:, i_t])
        if free_scale:
            np.multiply(jac[:, i_t], z, out=jac[:, k - 1])
        # The normal equations entry by entry: numpy's stacked matmul is slow on tiny matrices.
        normal = np.empty((n, k, k))
        for i in range(k):
            for j in range(i, k):
                normal[:, i, j] = normal[:, j, i] = np.einsum("nm,nm->n", jac[:, i], jac[:, j])
        if step_no == iterations:
            break
        rhs = np.einsum("nkm,nm->nk", jac, resid)
        step = np.nan_to_num(np.linalg.solve(normal + ridge, rhs[:, :, None])[:, :, 0])
        base += step[:, 0]
        amp += step[:, i_a]
        t0 += np.clip(step[:, i_t], -0.5, 0.5)
        if free_scale:
            s = np.clip(s + np.clip(step[:, k - 1], -0.5, 0.5), 0.2, 5.0)
    on_slope = (valid & ~profiles.clipped & (np.abs(t - t0[:, None]) <= 2.0 * s[:, None])).sum(axis=1)
    ok = (amp > 0) & (count >= _MIN_PROFILE_SAMPLES) & (on_slope >= 3) & (s >= 0.3) & (s <= 4.0)
    rms = np.sqrt((resid * resid).sum(axis=1) / np.maximum(count, 1))
    # Std of t0 per grey level of sample noise: the t0 entry of the inverse normal matrix (last step's).
    unit = np.zeros((n, k, 1))
    unit[:, i_t] = 1.0
    offset_sd = np.sqrt(np.abs(np.nan_to_num(np.linalg.solve(normal + ridge, unit)[:, i_t, 0], nan=np.inf)))
    with np.errstate(divide="ignore", invalid="ignore"):
        visible = np.nan_to_num((np.minimum(base + amp, hi) - np.maximum(base, lo)) / amp)
    return _StepFits(t0, s, amp, rms, offset_sd, base, visible, ok)


def _normal_cdf_and_density(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The standard normal distribution function (Abramowitz and Stegun 7.1.26 for erf, error < 1.5e-7)
    and density at ``z``, sharing one exponential."""
    x = np.abs(z) / math.sqrt(2.0)
    k = 1.0 / (1.0 + 0.3275911 * x)
    poly = k * (0.254829592 + k * (-0.284496736 + k * (1.421413741 + k * (-1.453152027 + k * 1.061405429))))
    gauss = np.exp(-x * x)
    half_erfc = 0.5 * poly * gauss
    return np.where(z >= 0, 1.0 - half_erfc, half_erfc), gauss * (1.0 / math.sqrt(2.0 * math.pi))
