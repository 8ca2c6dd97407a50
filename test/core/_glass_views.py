"""Rendered views of the catalogue's glasses, and how far a found ellipse's boundary is from the truth.

The scene of the refinement tests: a glass (a rim line and a liquid
surface on clear film) from a random view at 0.2-0.45 m, 640x480,
f = 600 px, blur 1 px, noise 2 grey levels, over clutter unless another
background is given.
"""

from __future__ import annotations

import math

import numpy as np

from invariant_recognition.camera import Intrinsics
from invariant_recognition.conic import Ellipse, sample_ellipse
from invariant_recognition.render import Placement, RenderSettings, catalogue_item, render_frame
from invariant_recognition.render.background import ClutterBackground
from invariant_recognition.render.object_views import random_object_view

INTRINSICS = Intrinsics(640, 480, np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]]))
SETTINGS = RenderSettings(blur_sigma_px=1.0, noise_sigma=2.0)


def glass_view(name: str, seed: int, background=None) -> tuple[np.ndarray, Ellipse, Ellipse, Ellipse]:
    """The image of glass ``name`` from view ``seed`` and its true outer, rim and liquid ellipses."""
    item = catalogue_item(name)
    pose = random_object_view(np.random.default_rng(seed), INTRINSICS, item, distance_m=(0.2, 0.45))
    frame = render_frame(INTRINSICS, [Placement(item, pose)], SETTINGS,
                         ClutterBackground(seed=seed) if background is None else background, seed=seed)
    outer, rim, liquid = (c.ellipse for card in frame.truth.cards for c in card.conics)
    return frame.image, outer, rim, liquid


def boundary_gap(found: Ellipse, truth: Ellipse) -> float:
    """Largest distance (px) of ``found``'s boundary from ``truth``'s (a near circle's axes turn freely)."""
    points = sample_ellipse(found, 360)
    c, s = math.cos(truth.theta), math.sin(truth.theta)
    u = (c * (points[:, 0] - truth.cx) + s * (points[:, 1] - truth.cy)) / truth.a
    v = (-s * (points[:, 0] - truth.cx) + c * (points[:, 1] - truth.cy)) / truth.b
    radius = np.hypot(u, v)
    return float(np.max(np.abs(radius - 1.0) * np.hypot(truth.a * u, truth.b * v) / radius))
