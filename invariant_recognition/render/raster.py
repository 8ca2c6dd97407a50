"""Image formation: card textures warped by exact homographies, then the lens.

Coordinates.  *Ideal pixels* ``u`` are undistorted pinhole pixels of ``K``
(pixel centres at integer coordinates, as in OpenCV).  Cards are drawn on a
*canvas*: a supersampled window on the ideal image plane, ``S`` canvas
pixels per ideal pixel, covering the :class:`Viewport` ``[x0, x0 + width) x
[y0, y0 + height)`` of ideal pixels; canvas coordinate
``c = S (u - (x0, y0)) + (S - 1) / 2`` (so that averaging ``S x S`` blocks
puts each block's centre on an ideal pixel centre).  A card's texture holds
``ppm`` texels per millimetre with texel ``(j, i)`` centred at
``X = -w/2 + (j + 0.5) / ppm``, ``Y = -h/2 + (i + 0.5) / ppm``.

Each texel's coverage by a shape comes from the shape's signed distance
(``0.5 - sdf * ppm``, clipped), so edges are anti-aliased in the texture;
warping with bilinear interpolation and averaging the supersampled canvas
anti-alias them in the image.  The card's own outline is anti-aliased the
same way through an alpha channel (premultiplied compositing).

With lens distortion the canvas window is wide enough to hold every ideal
pixel the distorted image sees, and the distorted image is resampled from it
(``cv2.remap``) through the exact inverse of the distortion model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..camera import Intrinsics
from ..errors import InputError
from .cards import Card

__all__ = [
    "Viewport",
    "texture_density",
    "texture_transform",
    "render_texture",
    "canvas_transform",
    "composite_card",
    "viewport_for",
    "apply_lens",
    "finish_image",
    "motion_kernel",
    "jpeg_round_trip",
    "ENCODINGS",
    "grey_level",
]

#: Output encodings and their channel counts (``sensor_msgs`` names).
ENCODINGS: dict[str, int] = {"mono8": 1, "bgr8": 3, "rgb8": 3}

#: Largest texture side, texels (keeps one card under ~70 MB of float32).
_MAX_TEXTURE_SIDE = 4096
#: Largest margin of a distortion canvas around the image, in image sizes
#: (keeps the canvas within 4x the image area; a lens that sees farther out,
#: e.g. a strong fisheye, shows the canvas border replicated there).
_MAX_MARGIN = 0.5


@dataclass(frozen=True)
class Viewport:
    """A window ``[x0, x0 + width) x [y0, y0 + height)`` of ideal pixels."""

    x0: int
    y0: int
    width: int
    height: int


def grey_level(colour: tuple[float, float, float]) -> float:
    """Luma of a BGR colour (ITU-R BT.601 weights), grey levels."""
    b, g, r = colour
    return 0.114 * b + 0.587 * g + 0.299 * r


def texture_transform(card: Card, ppm: float) -> np.ndarray:
    """3x3 map from card millimetres to texel coordinates (see module docstring)."""
    return np.array([
        [ppm, 0.0, card.width_mm / 2 * ppm - 0.5],
        [0.0, ppm, card.height_mm / 2 * ppm - 0.5],
        [0.0, 0.0, 1.0],
    ])


def canvas_transform(viewport: Viewport, supersampling: int) -> np.ndarray:
    """3x3 map from ideal pixels to canvas coordinates."""
    s = float(supersampling)
    off = (s - 1) / 2
    return np.array([[s, 0.0, off - s * viewport.x0], [0.0, s, off - s * viewport.y0], [0.0, 0.0, 1.0]])


def texture_density(card: Card, homography: np.ndarray, supersampling: int) -> float:
    """Texels per mm so that one texel is at most one canvas pixel on the card.

    ``homography`` maps card mm to ideal pixels; the largest singular value
    of its Jacobian over the card's corners and centre is the magnification
    (ideal pixels per mm) of its nearest part.
    """
    pts = np.vstack([card.corners_mm(), [[0.0, 0.0]]])
    scale = 0.0
    for x, y in pts:
        p = homography @ np.array([x, y, 1.0])
        u = p[:2] / p[2]
        jac = (homography[:2, :2] - np.outer(u, homography[2, :2])) / p[2]
        scale = max(scale, float(np.linalg.norm(jac, 2)))
    ppm = scale * supersampling
    return float(min(max(ppm, 1.0), _MAX_TEXTURE_SIDE / max(card.width_mm, card.height_mm)))


def render_texture(card: Card, ppm: float, channels: int) -> np.ndarray:
    """The card's texture with an alpha channel: float32 ``(h, w, channels + 1)``.

    Colour channels in grey levels (BGR order for three channels, luma for
    one), premultiplied by alpha; alpha 1 everywhere on a paper card, and on
    a transparent card the shapes' coverage (0 on the clear film).
    """
    width = max(int(round(card.width_mm * ppm)), 1)
    height = max(int(round(card.height_mm * ppm)), 1)
    tex = np.empty((height, width, channels + 1), np.float32)
    if card.transparent:
        tex[...] = 0.0
    else:
        tex[..., :channels] = _colour(card.colour, channels)
        tex[..., channels] = 1.0
    for shape in card.shapes:
        x0, y0, x1, y1 = shape.bounds()
        j0 = max(int(np.floor((x0 + card.width_mm / 2) * ppm)) - 2, 0)
        j1 = min(int(np.ceil((x1 + card.width_mm / 2) * ppm)) + 2, width)
        i0 = max(int(np.floor((y0 + card.height_mm / 2) * ppm)) - 2, 0)
        i1 = min(int(np.ceil((y1 + card.height_mm / 2) * ppm)) + 2, height)
        if j1 <= j0 or i1 <= i0:
            continue
        xs = -card.width_mm / 2 + (np.arange(j0, j1) + 0.5) / ppm
        ys = -card.height_mm / 2 + (np.arange(i0, i1) + 0.5) / ppm
        gx, gy = np.meshgrid(xs, ys)
        alpha = np.clip(0.5 - shape.sdf(gx, gy) * ppm, 0.0, 1.0).astype(np.float32)[..., None]
        # "Over" compositing of premultiplied colour and alpha.
        # "Over" compositing of premultiplied colour and alpha (a paper card's alpha stays 1).
        sub = tex[i0:i1, j0:j1, :channels + 1] if card.transparent else tex[i0:i1, j0:j1, :channels]
        sub *= 1.0 - alpha
        sub[..., :channels] += alpha * _colour(shape.colour, channels)
        if card.transparent:
            sub[..., channels:] += alpha
    return tex


def composite_card(
    canvas: np.ndarray,
    ids: np.ndarray,
    card_id: int,
    texture: np.ndarray,
    texel_from_mm: np.ndarray,
    homography: np.ndarray,
    to_canvas: np.ndarray,
) -> None:
    """Warp ``texture`` onto ``canvas`` (in place) and mark its pixels in ``ids``.

    ``homography``: card mm to ideal pixels; ``to_canvas``: ideal pixels to
    canvas (:func:`canvas_transform`).  ``canvas`` is float32 ``(H, W, C)``;
    ``ids`` int32 ``(H, W)`` gets ``card_id`` where the card covers more
    than half a canvas pixel (the painter's order decides who is on top).
    """
    channels = canvas.shape[2]
    texel_to_canvas = to_canvas @ homography @ np.linalg.inv(texel_from_mm)
    th, tw = texture.shape[:2]
    corners = np.array([[-0.5, -0.5, 1], [tw - 0.5, -0.5, 1], [tw - 0.5, th - 0.5, 1], [-0.5, th - 0.5, 1]]).T
    proj = texel_to_canvas @ corners
    xy = proj[:2] / proj[2]
    x0 = max(int(np.floor(xy[0].min())) - 1, 0)
    y0 = max(int(np.floor(xy[1].min())) - 1, 0)
    x1 = min(int(np.ceil(xy[0].max())) + 2, canvas.shape[1])
    y1 = min(int(np.ceil(xy[1].max())) + 2, canvas.shape[0])
    if x1 <= x0 or y1 <= y0:
        return
    shift = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
    warped = cv2.warpPerspective(
        texture, shift @ texel_to_canvas, (x1 - x0, y1 - y0),
        flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0,
    )
    alpha = warped[..., channels:channels + 1]
    roi = canvas[y0:y1, x0:x1]
    roi *= 1.0 - alpha
    roi += warped[..., :channels]
    ids[y0:y1, x0:x1][alpha[..., 0] > 0.5] = card_id


def viewport_for(intrinsics: Intrinsics) -> Viewport:
    """The ideal-pixel window that the (distorted) image sees, plus a margin."""
    w, h = intrinsics.width, intrinsics.height
    if not intrinsics.has_distortion:
        return Viewport(0, 0, w, h)
    ideal = _undistorted_grid(intrinsics)
    lo = np.floor(ideal.reshape(-1, 2).min(axis=0)) - 2
    hi = np.ceil(ideal.reshape(-1, 2).max(axis=0)) + 3
    lo = np.maximum(lo, [-_MAX_MARGIN * w, -_MAX_MARGIN * h])
    hi = np.minimum(hi, [(1 + _MAX_MARGIN) * w, (1 + _MAX_MARGIN) * h])
    return Viewport(int(lo[0]), int(lo[1]), int(hi[0] - lo[0]), int(hi[1] - lo[1]))


def apply_lens(canvas: np.ndarray, intrinsics: Intrinsics, viewport: Viewport, supersampling: int) -> np.ndarray:
    """The supersampled *distorted* image resampled from the ideal ``canvas``.

    Without distortion the canvas already is the image.  Otherwise every
    supersampled output pixel looks up its ideal position (the exact inverse
    distortion on the pixel grid, interpolated bilinearly in between).
    """
    if not intrinsics.has_distortion:
        return canvas
    s = supersampling
    w, h = intrinsics.width, intrinsics.height
    ideal = _undistorted_grid(intrinsics)  # (h + 2, w + 2, 2), one pixel of border
    fine = cv2.resize(ideal.astype(np.float32), ((w + 2) * s, (h + 2) * s), interpolation=cv2.INTER_LINEAR)
    fine = fine[s:-s, s:-s]
    to_canvas = canvas_transform(viewport, s)
    map_x = (to_canvas[0, 0] * fine[..., 0] + to_canvas[0, 2]).astype(np.float32)
    map_y = (to_canvas[1, 1] * fine[..., 1] + to_canvas[1, 2]).astype(np.float32)
    out = cv2.remap(canvas, map_x, map_y, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(out.shape[0], out.shape[1], -1)


def finish_image(
    fine: np.ndarray,
    supersampling: int,
    blur_sigma_px: float,
    noise_sigma: float,
    encoding: str,
    rng: np.random.Generator,
    motion_px: float = 0.0,
    motion_angle_deg: float = 0.0,
) -> np.ndarray:
    """Average the supersampled image, blur, add noise and quantise to uint8.

    ``blur_sigma_px``: Gaussian blur in output pixels (0: none);
    ``motion_px``, ``motion_angle_deg``: linear motion blur, the length of
    the path in output pixels and its direction from +x toward +y (image
    axes), degrees (0: none; :func:`motion_kernel`), applied after the
    Gaussian blur; ``noise_sigma``: additive Gaussian noise in grey levels
    (0: none).  Returns ``(H, W)`` for ``mono8`` and ``(H, W, 3)`` for colour.
    """
    if encoding not in ENCODINGS:
        raise InputError(f"unknown encoding {encoding!r}; known: {', '.join(ENCODINGS)}")
    if blur_sigma_px < 0 or noise_sigma < 0:
        raise InputError(f"blur and noise sigmas must be >= 0, got {blur_sigma_px} and {noise_sigma}")
    s = supersampling
    h, w = fine.shape[0] // s, fine.shape[1] // s
    img = cv2.resize(fine, (w, h), interpolation=cv2.INTER_AREA) if s > 1 else fine.copy()
    img = img.reshape(h, w, -1)
    if blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma_px, borderType=cv2.BORDER_REFLECT).reshape(h, w, -1)
    if motion_px > 0:
        img = cv2.filter2D(img, -1, motion_kernel(motion_px, motion_angle_deg),
                           borderType=cv2.BORDER_REFLECT).reshape(h, w, -1)
    if noise_sigma > 0:
        img = img + rng.normal(0.0, noise_sigma, img.shape).astype(np.float32)
    out = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    if encoding == "mono8":
        return out[..., 0]
    return out[..., ::-1].copy() if encoding == "rgb8" else out


def motion_kernel(length_px: float, angle_deg: float) -> np.ndarray:
    """Linear motion-blur kernel: a segment ``length_px`` long, centred on the kernel's middle pixel.

    The segment points along ``angle_deg`` (from +x toward +y, image axes);
    it is sampled densely and each sample spread bilinearly over its four
    pixels, so the kernel is the segment convolved with a one-pixel tent:
    symmetric about the centre (blur moves no edge), variance
    ``length_px^2 / 12 + 1/6`` px^2 along the segment.  Sums to 1 (float32,
    odd square side).
    """
    if not (math.isfinite(length_px) and length_px > 0 and math.isfinite(angle_deg)):
        raise InputError(f"motion blur needs a positive finite length (px) and a finite angle, got {length_px}, {angle_deg}")
    side = 2 * int(math.ceil(length_px / 2)) + 3
    count = max(int(math.ceil(length_px * 64)), 64)
    t = ((np.arange(count) + 0.5) / count - 0.5) * length_px
    centre = (side - 1) / 2
    x = centre + t * math.cos(math.radians(angle_deg))
    y = centre + t * math.sin(math.radians(angle_deg))
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    kernel = np.zeros((side, side), np.float64)
    for dx, dy, w in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        np.add.at(kernel, (y0 + dy, x0 + dx), w)
    return (kernel / kernel.sum()).astype(np.float32)


def jpeg_round_trip(image: np.ndarray, quality: int, encoding: str) -> np.ndarray:
    """``image`` (uint8, in ``encoding``) encoded as JPEG at ``quality`` (1..100) and decoded again."""
    if not (isinstance(quality, int) and 1 <= quality <= 100):
        raise InputError(f"JPEG quality must be an integer 1..100, got {quality!r}")
    bgr = image[..., ::-1] if encoding == "rgb8" else image
    ok, data = cv2.imencode(".jpg", np.ascontiguousarray(bgr), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise InputError(f"OpenCV could not encode a {image.shape} image as JPEG")
    flag = cv2.IMREAD_GRAYSCALE if image.ndim == 2 else cv2.IMREAD_COLOR
    out = cv2.imdecode(data, flag)
    return out[..., ::-1].copy() if encoding == "rgb8" else out


def _colour(colour: tuple[float, float, float], channels: int) -> np.ndarray:
    if channels == 1:
        return np.array([grey_level(colour)], np.float32)
    return np.asarray(colour, np.float32)


def _undistorted_grid(intrinsics: Intrinsics) -> np.ndarray:
    """Ideal positions of the pixel grid and one pixel of border, ``(h + 2, w + 2, 2)``."""
    key = (intrinsics.width, intrinsics.height, intrinsics.distortion_model,
           intrinsics.K.tobytes(), intrinsics.D.tobytes())
    grid = _GRID_CACHE.get(key)
    if grid is None:
        w, h = intrinsics.width, intrinsics.height
        ys, xs = np.mgrid[-1:h + 1, -1:w + 1]
        pts = np.column_stack([xs.ravel(), ys.ravel()]).astype(float)
        grid = intrinsics.undistort_points(pts).reshape(h + 2, w + 2, 2)
        if len(_GRID_CACHE) >= 4:
            _GRID_CACHE.pop(next(iter(_GRID_CACHE)))
        _GRID_CACHE[key] = grid
    return grid


#: Inverse-distortion grids of the last few cameras (they cost ~0.1 s each).
_GRID_CACHE: dict[tuple, np.ndarray] = {}
