"""refine_on_profiles against the renderer's truth: a glass's liquid surface, partly under its rim, over clutter.

Scenes: the catalogue's glass_upper and glass_lower (a rim line of radius
32 mm, the liquid surface of radius 30 mm 38 or 84 mm below it, both on
clear film over clutter) from random views at 0.2-0.45 m, 640x480,
f = 600 px, blur 1 px, noise 2 grey levels.  The exact liquid ellipse is
moved by up to 0.6 px (centre and semi-axes: an edge fit of the liquid
beside the rim is off by that much) and refined with the rim's two exact
edges as the others.  Tolerance: the refined boundary within
:data:`LIQUID_PX` of the exact one where the liquid is in view; a liquid
half under the rim is held to its visible part (the hidden half of an
ellipse fitted to half of it is extrapolated).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from invariant_recognition.conic import Ellipse, sample_ellipse
from invariant_recognition.detection.ellipse_refinement import _distance
from invariant_recognition.detection.profile_refinement import ProfileParams, refine_on_profiles
from invariant_recognition.errors import InputError
from invariant_recognition.render.background import UniformBackground

from _glass_views import INTRINSICS, boundary_gap, glass_view

#: The render's blur (1 px) with the pixel's own area: the edges' Gaussian sigma, px.
BLUR_PX = math.sqrt(1.0 + 1.0 / 12.0)
LIQUID_PX = 0.08


def _moved(e: Ellipse, rng: np.random.Generator, reach: float) -> Ellipse:
    dx, dy, da, db = rng.uniform(-reach, reach, 4)
    return Ellipse(e.cx + dx, e.cy + dy, e.a + da, e.b + db, e.theta)


@pytest.mark.parametrize(("name", "seed"), [("glass_lower", 3), ("glass_upper", 5), ("glass_lower", 6)])
def test_a_liquid_in_view_is_refined_to_the_exact_one(name: str, seed: int) -> None:
    image, outer, rim, liquid = glass_view(name, seed)
    start = _moved(liquid, np.random.default_rng(seed), 0.6)
    assert boundary_gap(start, liquid) > 0.3  # the start is well off
    found = refine_on_profiles(image, start, BLUR_PX, ProfileParams(), INTRINSICS, [rim, outer])
    assert found is not None
    assert boundary_gap(found.ellipse, liquid) <= LIQUID_PX
    assert 0.6 <= found.share <= 1.0 and found.points >= ProfileParams().min_points
    assert found.rms_px < 0.2  # the edge points' spread: noise, not another edge


def test_the_part_under_the_rim_is_not_measured() -> None:
    """A liquid half hidden under the rim's line is refined from the part in view inside the rim, which it then
    follows (the part just outside the line runs within the blur's reach of its outer edge: not measured)."""
    image, outer, rim, liquid = glass_view("glass_upper", 1)
    # Less than half of it is measured: at the shipped settings too little to fix the ellipse.
    assert refine_on_profiles(image, liquid, BLUR_PX, ProfileParams(), INTRINSICS, [rim, outer]) is None
    found = refine_on_profiles(image, liquid, BLUR_PX, ProfileParams(min_share=0.3), INTRINSICS, [rim, outer])
    assert found is not None
    assert 0.3 <= found.share < ProfileParams().min_share  # the liquid's edge under the line or beside its edges
    truth = sample_ellipse(liquid, 720)
    seen = np.ones(len(truth), dtype=bool)
    for edge in (rim, outer):
        seen &= np.abs(_distance(truth, edge)) > 3.0
    seen &= _distance(truth, rim) < 0  # inside the rim, apart from its edge
    assert 0.3 <= seen.mean() <= 0.7
    gaps = np.abs(_distance(truth[seen], found.ellipse))
    assert float(np.median(gaps)) <= 0.06 and float(gaps.max()) <= 0.2


def test_what_cannot_be_refined_is_none() -> None:
    flat = np.full((480, 640), 120, dtype=np.uint8)
    disc = Ellipse(320.0, 240.0, 60.0, 40.0, 0.2)
    assert refine_on_profiles(flat, disc, BLUR_PX) is None  # no edge at all
    assert refine_on_profiles(flat, Ellipse(320.0, 240.0, 3.0, 0.5, 0.0), BLUR_PX) is None  # too thin
    image, outer, rim, liquid = glass_view("glass_upper", 1, UniformBackground((128.0, 128.0, 128.0)))
    # Every sample near another edge: nothing is measured.
    assert refine_on_profiles(image, liquid, BLUR_PX, ProfileParams(), INTRINSICS, [liquid]) is None


def test_bad_input_is_refused() -> None:
    flat = np.full((480, 640), 120, dtype=np.uint8)
    disc = Ellipse(320.0, 240.0, 60.0, 40.0, 0.2)
    with pytest.raises(InputError, match="blur_px"):
        refine_on_profiles(flat, disc, 0.0)
    with pytest.raises(InputError, match="grey image"):
        refine_on_profiles(np.zeros((4, 4, 3)), disc, 1.0)
    with pytest.raises(InputError, match="half_width_px"):
        ProfileParams(half_width_px=-1.0)
    with pytest.raises(InputError, match="rounds"):
        ProfileParams(rounds=0)
    with pytest.raises(InputError, match="min_side_px"):
        ProfileParams(min_side_px=5.0)
    with pytest.raises(InputError, match="search_px"):
        ProfileParams(search_px=4.0)
