"""Scene classes: named kinds of scene that look like the world, with exact ground truth.

Every class renders frame ``index`` of a sequence deterministically from
``(seed, index)`` through the same camera (:data:`SCENE_INTRINSICS`, 640 x
480 px, f = 600 px, no distortion).  The base scene is the still scene of
recognition benchmarks: 1-3 labels of the class per frame, clear of each
other, slant up to 65 degrees at 0.35-0.7 m, over textured clutter
(:class:`~.background.ClutterBackground`), Gaussian blur 1 px and sensor
noise sigma 2 grey levels.  Each class changes one condition of it:

=================  ==============================================================
``still``          the base scene with the 15 labels of ``MODEL_BASE_15``
``textured``       a grey texture instead of the clutter, its grain 3, 6, 12 or
                   24 px (cycling with the frame index)
``layouts``        the layout labels (``MODEL_BASE_LAYOUTS``: elliptical rings,
                   nested rings, disks and rings mixed) at 0.4-0.8 m
``lighting``       a brightness ramp of +-20-50 % across the image and 2-4
                   specular highlights (40-110 grey levels, sigma 8-40 px), half
                   of them on the labels
``jpeg``           the image passed through JPEG at quality 50
``motion-blur``    linear motion blur 2-8 px long in a random direction
``occluded``       blank cards nearer the camera cover part of most labels
``frame-cut``      1-2 labels, each pushed over a different edge of the image
``noise-3``        sensor noise sigma 3 grey levels
=================  ==============================================================

Placements come from the random stream ``(seed, index)`` as in
:func:`~.scene.still_scenes`, so classes that keep the base placements show
the same views for the same seed; a class's own draws (texture, lighting,
motion, occluders, frame cuts) come from ``(seed, index, 1)``.  The
clutter's seed is ``seed * 100003 + index`` and the noise's ``index``.

The ground truth (:class:`~.ground_truth.FrameTruth`) says how much of
each label is visible (per conic, and ``least_visible_fraction``) and how
large it is (``size_px``); occluders are cards of kind ``"occluder"``
without conics.  Registry: :data:`SCENE_CLASSES` maps a name to a factory;
:func:`scene_class` fails on an unknown name before anything is drawn.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..camera import Intrinsics
from ..errors import InputError
from .background import Background, ClutterBackground, TextureBackground
from .cards import Card, Item
from .catalogue import MODEL_BASE_15, catalogue_item
from .layouts import MODEL_BASE_LAYOUTS
from .lighting import Highlight, Lighting
from .camera_pose import Pose, pose_from_plane_angles
from .scene import Placement, RenderedFrame, RenderSettings, render_frame, still_placements
from .trajectory import MIN_DEPTH_M, project_outline, random_view

__all__ = ["SCENE_INTRINSICS", "SceneClass", "SCENE_CLASSES", "scene_class", "OCCLUDER_KIND"]

#: The camera of every scene class (pixels; principal point at the image centre).
SCENE_INTRINSICS = Intrinsics(640, 480, np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]]))

#: ``kind`` of the blank cards that cover labels in the ``occluded`` class.
OCCLUDER_KIND = "occluder"

#: Grain of the ``textured`` class's backgrounds, ideal pixels, by frame index.
_TEXTURE_SCALES_PX = (3.0, 6.0, 12.0, 24.0)


@dataclass(frozen=True)
class SceneClass:
    """One kind of scene (see the module docstring for the classes and their conditions).

    ``labels``: catalogue entries drawn from; ``per_frame``: (min, max)
    labels a frame; ``slant_max_deg``, ``distance_m``: the views;
    ``settings``: image formation (blur px, noise grey levels, JPEG
    quality); ``texture``: a grey-texture background instead of the
    clutter; ``lighting``: a ramp and highlights; ``motion_blur_px``:
    (min, max) path length of a linear motion blur (0, 0: none);
    ``occluded``: blank cards over the labels; ``frame_cut``: labels pushed
    over the image edges.
    """

    name: str
    description: str
    labels: tuple[str, ...] = MODEL_BASE_15
    per_frame: tuple[int, int] = (1, 3)
    slant_max_deg: float = 65.0
    distance_m: tuple[float, float] = (0.35, 0.7)
    settings: RenderSettings = RenderSettings(blur_sigma_px=1.0, noise_sigma=2.0)
    texture: bool = False
    lighting: bool = False
    motion_blur_px: tuple[float, float] = (0.0, 0.0)
    occluded: bool = False
    frame_cut: bool = False

    def render(self, seed: int, index: int, intrinsics: Intrinsics = SCENE_INTRINSICS) -> RenderedFrame:
        """Frame ``index`` of the class's sequence ``seed``, with its exact ground truth."""
        items = [catalogue_item(n) for n in self.labels]
        rng = np.random.default_rng([seed, index])
        extra = np.random.default_rng([seed, index, 1])
        if self.frame_cut:
            placements = _cut_placements(items, intrinsics, rng, extra, self.slant_max_deg, self.distance_m)
        else:
            placements = still_placements(items, intrinsics, rng, self.per_frame, self.slant_max_deg, self.distance_m)
        if self.occluded:
            placements = placements + _occluders(placements, intrinsics, extra)
        settings = self.settings
        if self.motion_blur_px[1] > 0:
            settings = replace(settings, motion_blur_px=float(extra.uniform(*self.motion_blur_px)),
                               motion_blur_angle_deg=float(extra.uniform(0.0, 180.0)))
        lighting = _lighting(placements, intrinsics, extra) if self.lighting else None
        return render_frame(intrinsics, placements, settings, self.background(seed, index), seed=index, index=index,
                             lighting=lighting)

    def background(self, seed: int, index: int) -> Background:
        """The background of frame ``index``: clutter, or the texture of its grain."""
        if self.texture:
            return TextureBackground(seed=seed * 100003 + index, scale_px=_TEXTURE_SCALES_PX[index % len(_TEXTURE_SCALES_PX)])
        return ClutterBackground(seed=seed * 100003 + index)


def _lighting(placements: list[Placement], intrinsics: Intrinsics, rng: np.random.Generator) -> Lighting:
    """A ramp of +-20-50 % and 2-4 highlights, every other one on a label's image centre (+- 20 px)."""
    centres = [intrinsics.K @ p.pose.t for p in placements if getattr(p.item, "kind", "") != OCCLUDER_KIND]
    centres = [c[:2] / c[2] for c in centres]
    highlights = []
    for k in range(int(rng.integers(2, 5))):
        if k % 2 == 0 and centres:
            x, y = centres[(k // 2) % len(centres)] + rng.uniform(-20, 20, 2)
        else:
            x, y = rng.uniform([0, 0], [intrinsics.width, intrinsics.height])
        highlights.append(Highlight(float(x), float(y), float(rng.uniform(8, 40)), float(rng.uniform(40, 110))))
    return Lighting(float(rng.uniform(0.2, 0.5)), float(rng.uniform(0, 360)), tuple(highlights))


def _occluders(placements: list[Placement], intrinsics: Intrinsics, rng: np.random.Generator) -> list[Placement]:
    """A blank card in front of each label with probability 0.8, covering part of it.

    The card (60-120 x 40-80 mm, grey 90-240) sits at 55-75 % of the
    label's depth, slant up to 20 degrees, its image centre 0.3-0.9 of the
    label's image radius plus 0.8-1.2 of its own short half side away from
    the label's centre, in a random direction, so that it covers a side of
    the label.
    """
    kinv = np.linalg.inv(intrinsics.K)
    out = []
    for k, p in enumerate(placements):
        if rng.random() >= 0.8:
            continue
        outline = project_outline(intrinsics, p.item, p.pose)
        centre = intrinsics.K @ p.pose.t
        centre = centre[:2] / centre[2]
        label_radius = float(np.max(np.linalg.norm(outline - centre, axis=1)))
        depth = float(p.pose.t[2]) * rng.uniform(0.55, 0.75)
        w_mm, h_mm = rng.uniform(60, 120), rng.uniform(40, 80)
        grey = float(rng.uniform(90, 240))
        card = Card(f"occluder_{k}", w_mm, h_mm, (), OCCLUDER_KIND, (grey, grey, grey))
        half_px = intrinsics.K[0, 0] * 0.5e-3 * min(w_mm, h_mm) / depth
        angle = rng.uniform(0, 2 * math.pi)
        reach = label_radius * rng.uniform(0.3, 0.9) + half_px * rng.uniform(0.8, 1.2)
        pixel = centre + reach * np.array([math.cos(angle), math.sin(angle)])
        ray = kinv @ np.array([pixel[0], pixel[1], 1.0])
        t = depth * ray / ray[2]
        pose = pose_from_plane_angles(rng.uniform(0, 20), rng.uniform(-180, 180), rng.uniform(0, 360), t)
        corners = pose.apply(np.column_stack([card.corners_mm() * 1e-3, np.zeros(4)]))
        if np.all(corners[:, 2] >= MIN_DEPTH_M):
            out.append(Placement(card, pose))
    return out


def _cut_placements(items: Sequence[Item], intrinsics: Intrinsics, rng: np.random.Generator, extra: np.random.Generator,
                    slant_max_deg: float, distance_m: tuple[float, float]) -> list[Placement]:
    """1-2 labels, each seen as by :func:`random_view` then slid sideways over a different image edge.

    The label keeps its depth and orientation; its origin's image position
    moves to ``s`` times its image half-width past the chosen edge
    (``s`` uniform in [-0.9, 0.2], negative: the origin still inside).
    """
    count = int(rng.integers(1, min(2, len(items)) + 1))
    chosen = rng.choice(len(items), size=count, replace=False)
    edges = extra.permutation(4)[:count]
    kinv = np.linalg.inv(intrinsics.K)
    w, h = intrinsics.width, intrinsics.height
    out = []
    for j, edge in zip(chosen, edges):
        pose = random_view(rng, intrinsics, items[j], slant_max_deg, distance_m)
        outline = project_outline(intrinsics, items[j], pose)
        assert outline is not None  # random_view places the whole card in front of the camera
        centre = intrinsics.K @ pose.t
        centre = centre[:2] / centre[2]
        s = extra.uniform(-0.9, 0.2)
        target = centre.copy()
        if edge in (0, 1):  # left, right
            half = float(np.ptp(outline[:, 0])) / 2
            target[0] = -0.5 - s * half if edge == 0 else w - 0.5 + s * half
        else:  # top, bottom
            half = float(np.ptp(outline[:, 1])) / 2
            target[1] = -0.5 - s * half if edge == 2 else h - 0.5 + s * half
        depth = float(pose.t[2])
        shift = depth * (kinv @ np.array([*target, 1.0]) - kinv @ np.array([*centre, 1.0]))
        out.append(Placement(items[j], Pose(pose.R, pose.t + shift)))
    return out


#: Scene classes by name: ``() -> SceneClass``.
SCENE_CLASSES: dict[str, Callable[[], SceneClass]] = {
    "still": lambda: SceneClass("still", "the base scene: 15 labels over clutter, blur 1 px, noise 2"),
    "textured": lambda: SceneClass("textured", "grey texture of 3-24 px grain instead of the clutter", texture=True),
    "layouts": lambda: SceneClass("layouts", "layout labels: elliptical rings, nested rings, disks and rings mixed",
                                  labels=MODEL_BASE_LAYOUTS, distance_m=(0.4, 0.8)),
    "lighting": lambda: SceneClass("lighting", "brightness ramp and specular highlights", lighting=True),
    "jpeg": lambda: SceneClass("jpeg", "JPEG at quality 50",
                               settings=RenderSettings(blur_sigma_px=1.0, noise_sigma=2.0, jpeg_quality=50)),
    "motion-blur": lambda: SceneClass("motion-blur", "linear motion blur 2-8 px", motion_blur_px=(2.0, 8.0)),
    "occluded": lambda: SceneClass("occluded", "blank cards covering part of the labels", occluded=True),
    "frame-cut": lambda: SceneClass("frame-cut", "labels cut by the image edge", frame_cut=True),
    "noise-3": lambda: SceneClass("noise-3", "sensor noise sigma 3 grey levels",
                                  settings=RenderSettings(blur_sigma_px=1.0, noise_sigma=3.0)),
}


def scene_class(name: str) -> SceneClass:
    """The scene class called ``name``; :class:`InputError` naming the known ones if there is none."""
    try:
        factory = SCENE_CLASSES[name]
    except KeyError:
        raise InputError(f"unknown scene class {name!r}; known: {', '.join(SCENE_CLASSES)}") from None
    return factory()
