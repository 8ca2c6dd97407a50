"""refine_over_clutter against the renderer's truth: a glass's rim and liquid seen over clutter.

Scenes: the catalogue's glass_upper (a rim line of radius 32 mm, the
liquid surface of radius 30 mm 38 mm below it, both on clear film over
clutter) from random views at 0.2-0.45 m, 640x480, f = 600 px, blur 1 px,
noise 2 grey levels.  Each exact image ellipse is moved by up to 0.2 px
(centre and semi-axes) and refined with the others, moved alike, as its
neighbours.  Tolerance: the refined rim's boundary within
:data:`RIM_PX` of the exact ellipse's (the line's two edges, a few px apart
in the foreshortened direction, pull an edge-point fit by tenths of a px;
the start is up to half a px off).
"""

from __future__ import annotations


import numpy as np
import pytest

from invariant_recognition.conic import Ellipse
from invariant_recognition.detection.clutter_refinement import crosses, refine_over_clutter
from invariant_recognition.detection.ellipse_refinement import RefineParams
from invariant_recognition.render import Placement, catalogue_item, render_frame
from invariant_recognition.render.background import UniformBackground
from invariant_recognition.render.object_views import random_object_view

from _glass_views import INTRINSICS, SETTINGS, boundary_gap, glass_view

RIM_PX = 0.15


def _moved(e: Ellipse, rng: np.random.Generator) -> Ellipse:
    dx, dy, da, db = rng.uniform(-0.2, 0.2, 4)
    return Ellipse(e.cx + dx, e.cy + dy, e.a + da, e.b + db, e.theta)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_glass_rim_over_clutter_is_refined_to_the_exact_one(seed: int) -> None:
    image, outer, rim, liquid = glass_view("glass_upper", seed)
    rng = np.random.default_rng(seed)
    start = [_moved(e, rng) for e in (rim, outer, liquid)]
    (found,) = refine_over_clutter(image, start[:1], RefineParams(), INTRINSICS, start[1:])
    assert found is not None
    assert boundary_gap(found.ellipse, rim) <= RIM_PX
    assert 0.5 <= found.blur_px <= 1.5  # the render's blur, 1 px, with the detector-free start


def test_crossing_and_nested_ellipses_are_told_apart() -> None:
    a = Ellipse(100.0, 100.0, 40.0, 30.0, 0.0)
    assert crosses(a, Ellipse(130.0, 100.0, 30.0, 30.0, 0.0))
    assert not crosses(a, Ellipse(102.0, 100.0, 30.0, 20.0, 0.3))  # nested
    assert not crosses(a, Ellipse(300.0, 100.0, 30.0, 20.0, 0.0))  # apart


def test_what_cannot_be_refined_is_none() -> None:
    flat = np.full((480, 640), 120, dtype=np.uint8)
    disc = Ellipse(320.0, 240.0, 60.0, 40.0, 0.2)
    assert refine_over_clutter(flat, [disc, None, Ellipse(320.0, 240.0, 3.0, 1.0, 0.0)]) == [None, None, None]
    item = catalogue_item("glass_upper")
    pose = random_object_view(np.random.default_rng(1), INTRINSICS, item, distance_m=(0.2, 0.45))
    frame = render_frame(INTRINSICS, [Placement(item, pose)], SETTINGS, UniformBackground(), seed=1)
    rim = [c.ellipse for card in frame.truth.cards for c in card.conics][1]
    far = Ellipse(rim.cx + 3.0, rim.cy, rim.a, rim.b, rim.theta)  # further than max_shift_px from the edge
    assert refine_over_clutter(frame.image, [far], RefineParams(max_shift_px=0.5), INTRINSICS) == [None]
