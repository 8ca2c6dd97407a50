"""Render a frame: cards and 3-D objects at given poses, seen by a calibrated camera.

:func:`render_frame` draws each card (faces of 3-D objects are cards too)
by warping its texture with the plane-to-image homography ``H = K [r1 r2 t]``
(mm to m scale included) onto a supersampled canvas over the background, in
painter's order (farthest card first, by distance of its centre), then
shades it (:mod:`.lighting`, optional), applies lens distortion, averages
the supersamples, blurs (Gaussian, then motion), adds noise, quantises and
optionally passes the image through JPEG (:mod:`.raster`).  It returns the image and its exact
:class:`~.ground_truth.FrameTruth`, whose visibility figures come from the
same drawing (who is on top at each point of each curve).

:func:`still_scenes` and :func:`trajectory_scenes` produce the placements
of whole sequences, deterministic in their seed.

Cards are printed on both sides: seen from behind (camera on the card's +Z
side) a card shows its mirror image, and its ground truth is the same
geometry.  Occlusion is by painter's order, which is exact for cards that do
not interpenetrate (random still views keep cards apart in the image).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ..camera import Intrinsics
from ..conic import matrix_to_ellipse, transform_conic
from ..errors import GeometryError, InputError
from .background import Background, UniformBackground
from .cards import Card, Item, RigidObject
from .catalogue import catalogue_item
from .ground_truth import CardTruth, ConicTruth, FrameTruth, ObjectTruth, pose_truth
from .lighting import Lighting
from .camera_pose import Pose, plane_homography
from .raster import (
    ENCODINGS,
    apply_lens,
    canvas_transform,
    composite_card,
    finish_image,
    jpeg_round_trip,
    render_texture,
    texture_density,
    texture_transform,
    viewport_for,
)
from .trajectory import MIN_DEPTH_M, item_in_camera, project_outline, random_view

__all__ = [
    "Placement",
    "RenderSettings",
    "RenderedFrame",
    "render_frame",
    "still_scenes",
    "still_placements",
    "trajectory_scenes",
    "frame_stamp_ns",
]


@dataclass(frozen=True, eq=False)
class Placement:
    """An item (card or 3-D object) with its frame's pose in the camera frame."""

    item: Item
    pose: Pose


@dataclass(frozen=True)
class RenderSettings:
    """How frames are formed.

    ``supersampling``: canvas pixels per image pixel along each axis (1..8);
    ``blur_sigma_px``: Gaussian blur, image pixels; ``noise_sigma``: additive
    Gaussian noise, grey levels; ``encoding``: a key of
    :data:`~.raster.ENCODINGS` (``mono8``, ``bgr8``, ``rgb8``);
    ``motion_blur_px``, ``motion_blur_angle_deg``: linear motion blur, path
    length in image pixels (0: none) and direction from +x toward +y,
    degrees (:func:`~.raster.motion_kernel`); ``jpeg_quality``: the image is
    JPEG-encoded at this quality (1..100) and decoded again, after noise and
    quantisation (0: not).
    """

    supersampling: int = 4
    blur_sigma_px: float = 0.0
    noise_sigma: float = 0.0
    encoding: str = "mono8"
    motion_blur_px: float = 0.0
    motion_blur_angle_deg: float = 0.0
    jpeg_quality: int = 0

    def __post_init__(self) -> None:
        if not 1 <= self.supersampling <= 8:
            raise InputError(f"supersampling must be 1..8, got {self.supersampling}")
        if self.encoding not in ENCODINGS:
            raise InputError(f"unknown encoding {self.encoding!r}; known: {', '.join(ENCODINGS)}")
        if self.blur_sigma_px < 0 or self.noise_sigma < 0:
            raise InputError(f"blur and noise sigmas must be >= 0, got {self.blur_sigma_px}, {self.noise_sigma}")
        if not self.motion_blur_px >= 0:
            raise InputError(f"motion blur length must be >= 0 px, got {self.motion_blur_px}")
        if not (isinstance(self.jpeg_quality, int) and 0 <= self.jpeg_quality <= 100):
            raise InputError(f"jpeg_quality must be an integer 0..100 (0: no JPEG), got {self.jpeg_quality!r}")


@dataclass(frozen=True, eq=False)
class RenderedFrame:
    """A rendered image (uint8, ``(H, W)`` or ``(H, W, 3)``) and its ground truth."""

    image: np.ndarray
    truth: FrameTruth


@dataclass(frozen=True, eq=False)
class _Instance:
    card: Card
    pose: Pose
    object: str | None
    face: int | None


def frame_stamp_ns(index: int, rate_hz: float = 30.0, start_ns: int = 0) -> int:
    """Stamp of frame ``index`` at ``rate_hz``: ``start + round(index * 1e9 / rate)`` ns."""
    return int(start_ns + round(index * 1e9 / rate_hz))


def render_frame(
    intrinsics: Intrinsics,
    placements: Sequence[Placement],
    settings: RenderSettings = RenderSettings(),
    background: Background | None = None,
    seed: int = 0,
    index: int = 0,
    stamp_ns: int = 0,
    lighting: Lighting | None = None,
) -> RenderedFrame:
    """Image and ground truth of ``placements`` seen through ``intrinsics``.

    ``seed`` drives the noise; ``index`` and ``stamp_ns`` are recorded in
    the ground truth; ``lighting`` (:class:`~.lighting.Lighting`) shades
    cards and background alike before the lens.  :class:`GeometryError`
    when a card reaches behind the camera (closer than 2 cm in z).
    """
    instances = _expand(placements)
    channels = ENCODINGS[settings.encoding]
    s = settings.supersampling
    homographies = [plane_homography(intrinsics.K, inst.pose) for inst in instances]
    # Painter's order: farthest card centre first.
    order = sorted(range(len(instances)), key=lambda i: -float(np.linalg.norm(instances[i].pose.t)))
    viewport = viewport_for(intrinsics)
    bg = background if background is not None else UniformBackground()
    canvas = bg.render((intrinsics.width, intrinsics.height), viewport, s, channels)
    ids = np.full(canvas.shape[:2], -1, np.int32)
    to_canvas = canvas_transform(viewport, s)
    for i in order:
        card = instances[i].card
        ppm = texture_density(card, homographies[i], s)
        texture = render_texture(card, ppm, channels)
        composite_card(canvas, ids, i, texture, texture_transform(card, ppm), homographies[i], to_canvas)
    if lighting is not None:
        lighting.apply(canvas, viewport, s, (intrinsics.width, intrinsics.height))
    fine = apply_lens(canvas, intrinsics, viewport, s)
    image = finish_image(fine, s, settings.blur_sigma_px, settings.noise_sigma, settings.encoding,
                         np.random.default_rng(seed), settings.motion_blur_px, settings.motion_blur_angle_deg)
    if settings.jpeg_quality:
        image = jpeg_round_trip(image, settings.jpeg_quality, settings.encoding)
    draw_rank = {i: rank for rank, i in enumerate(order)}
    cards = tuple(
        _card_truth(i, inst, homographies[i], ids, to_canvas, intrinsics, draw_rank[i], order) for i, inst in enumerate(instances)
    )
    objects = tuple(
        ObjectTruth(p.item.name, pose_truth(p.pose), p.item.euclidean_invariants())
        for p in placements if isinstance(p.item, RigidObject)
    )
    truth = FrameTruth(index, stamp_ns, intrinsics, cards, objects, settings.encoding)
    return RenderedFrame(image, truth)


def _expand(placements: Sequence[Placement]) -> list[_Instance]:
    out = []
    for placement in placements:
        item = placement.item
        if isinstance(item, RigidObject):
            out += [_Instance(f.card, placement.pose.compose(f.pose), item.name, k) for k, f in enumerate(item.faces)]
        else:
            out.append(_Instance(item, placement.pose, None, None))
    labels = [inst.card.name for inst in out]
    if len(set(labels)) != len(labels):
        raise InputError(f"each card may appear once per frame, got {labels}")
    for inst in out:
        corners = inst.pose.apply(np.column_stack([inst.card.corners_mm() * 1e-3, np.zeros(4)]))
        if np.any(corners[:, 2] < MIN_DEPTH_M):
            raise GeometryError(
                f"card {inst.card.name!r} reaches behind the camera: corner depths {np.round(corners[:, 2], 4).tolist()} m "
                f"(minimum {MIN_DEPTH_M} m)"
            )
    return out


def _project(homography: np.ndarray, points: np.ndarray) -> np.ndarray:
    hom = np.column_stack([points, np.ones(len(points))]) @ homography.T
    return hom[:, :2] / hom[:, 2:3]


def _image_conic(plane_conic: np.ndarray, homography: np.ndarray) -> np.ndarray:
    conic = transform_conic(plane_conic, homography)
    # Negative inside: a real ellipse's quadratic part is then positive definite.
    return -conic if np.trace(conic[:2, :2]) < 0 else conic


def _card_truth(
    card_id: int, inst: _Instance, homography: np.ndarray, ids: np.ndarray, to_canvas: np.ndarray,
    intrinsics: Intrinsics, draw_order: int, order: list[int],
) -> CardTruth:
    conics = []
    for k, edge in enumerate(inst.card.edges()):
        image_conic = _image_conic(edge.conic, homography)
        try:
            ellipse = matrix_to_ellipse(image_conic)
        except GeometryError:
            ellipse = None
        visible = _visible_fraction(_project(homography, edge.points), order[draw_order + 1:], ids, to_canvas, intrinsics)
        conics.append(ConicTruth(k, edge.exact, edge.conic, image_conic, ellipse, visible))
    return CardTruth(
        inst.card.name, inst.card.kind, inst.object, inst.face, pose_truth(inst.pose), homography,
        _project(homography, inst.card.corners_mm()), tuple(conics), draw_order,
    )


def _visible_fraction(
    ideal: np.ndarray, drawn_later: list[int], ids: np.ndarray, to_canvas: np.ndarray, intrinsics: Intrinsics
) -> float:
    """Share of the closed curve's image length inside the image and on top.

    A point is on top unless a card drawn later (``drawn_later``: their
    ids) covers it: on a paper card that is where its own id is left, and on
    a transparent card's shape edge, where the card itself covers half a
    pixel, it is also where an earlier card or the background shows.
    """
    seg = np.hypot(*np.diff(np.vstack([ideal, ideal[:1]]), axis=0).T)
    weight = (seg + np.roll(seg, 1)) / 2
    canvas_xy = np.rint(ideal @ to_canvas[:2, :2].T + to_canvas[:2, 2]).astype(np.int64)
    h, w = ids.shape
    in_canvas = (canvas_xy[:, 0] >= 0) & (canvas_xy[:, 0] < w) & (canvas_xy[:, 1] >= 0) & (canvas_xy[:, 1] < h)
    on_top = np.zeros(len(ideal), bool)
    on_top[in_canvas] = ~np.isin(ids[canvas_xy[in_canvas, 1], canvas_xy[in_canvas, 0]], drawn_later)
    seen = intrinsics.distort_points(ideal)
    in_image = (
        (seen[:, 0] >= -0.5) & (seen[:, 0] < intrinsics.width - 0.5)
        & (seen[:, 1] >= -0.5) & (seen[:, 1] < intrinsics.height - 0.5)
    )
    total = float(weight.sum())
    return float(weight[on_top & in_image].sum() / total) if total > 0 else 0.0


def still_scenes(
    names: Sequence[str],
    intrinsics: Intrinsics,
    n_frames: int,
    seed: int,
    per_frame: tuple[int, int] = (1, 3),
    slant_max_deg: float = 50.0,
    distance_m: tuple[float, float] = (0.35, 0.7),
    allow_overlap: bool = False,
) -> list[list[Placement]]:
    """Random still views: each frame shows ``per_frame`` (min, max) of ``names``.

    Frame ``k`` is :func:`still_placements` with the random stream
    ``(seed, k)``, so frames do not depend on each other.
    """
    if not names:
        raise InputError("still_scenes needs at least one catalogue name")
    if not 1 <= per_frame[0] <= per_frame[1]:
        raise InputError(f"per_frame must be 1 <= min <= max, got {per_frame}")
    items = [catalogue_item(n) for n in names]
    return [still_placements(items, intrinsics, np.random.default_rng([seed, k]), per_frame, slant_max_deg, distance_m,
                             allow_overlap) for k in range(n_frames)]


def still_placements(
    items: Sequence[Item],
    intrinsics: Intrinsics,
    rng: np.random.Generator,
    per_frame: tuple[int, int] = (1, 3),
    slant_max_deg: float = 50.0,
    distance_m: tuple[float, float] = (0.35, 0.7),
    allow_overlap: bool = False,
) -> list[Placement]:
    """One random still view of ``per_frame`` (min, max) of ``items``, drawn from ``rng``.

    Items are drawn without repetition; each is placed by
    :func:`~.trajectory.random_view` fully inside the image and, unless
    ``allow_overlap``, clear of the others in the image.
    """
    lo, hi = per_frame
    if not items:
        raise InputError("still_placements needs at least one item")
    if not 1 <= lo <= hi:
        raise InputError(f"per_frame must be 1 <= min <= max, got {per_frame}")
    count = int(rng.integers(min(lo, len(items)), min(hi, len(items)) + 1))
    chosen = rng.choice(len(items), size=count, replace=False)
    placements: list[Placement] = []
    hulls: list[np.ndarray] = []
    for j in chosen:
        pose = random_view(rng, intrinsics, items[j], slant_max_deg, distance_m, avoid=() if allow_overlap else hulls)
        placements.append(Placement(items[j], pose))
        outline = project_outline(intrinsics, items[j], pose)
        assert outline is not None  # random_view places the whole card in front of the camera
        hulls.append(cv2.convexHull(outline.astype(np.float32)))
    return placements


def trajectory_scenes(name: str, camera_in_world: Sequence[Pose], item_in_world: Pose | None = None) -> list[list[Placement]]:
    """One placement per camera pose: entry ``name`` fixed in the world, the camera moving."""
    item = catalogue_item(name)
    return [[Placement(item, item_in_camera(cam, item_in_world))] for cam in camera_in_world]


