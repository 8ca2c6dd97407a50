"""ObjectConics and the objects measured from refined conics, against the renderer's truth.

Scenes: the catalogue's wedge_15 and circles_eq_90 from its two fixed views
(640x480, f = 800 px, blur 1 px, noise 2 grey levels) through
:func:`invariant_recognition.frame.process_frame`, which hands the image to
the objects stage.  Tolerances: a refined conic's centre and semi-axes
within 0.03 px of the exact image ellipse; the angle between the planes within 0.25 degree
and the centre distance within 0.3 % (the targets are 1.5 degrees and 1 %).
A glass over clutter from random views (f = 600 px, 0.2-0.45 m, as the
objects bench): the liquid's conic, whose edge fit beside the rim is over
half a px off, refined near the rim within :data:`LIQUID_PX`.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from invariant_recognition.camera import Intrinsics
from invariant_recognition.conic import matrix_to_ellipse
from invariant_recognition.detection.detector import detect_conics
from invariant_recognition.detection.ellipse_refinement import RefineParams
from invariant_recognition.detection.profile_refinement import ProfileParams
from invariant_recognition.errors import InputError
from invariant_recognition.frame import process_frame
from invariant_recognition.objects.refined_conics import ObjectConics
from invariant_recognition.render.background import ClutterBackground
from invariant_recognition.render.catalogue import catalogue_item
from invariant_recognition.render.object_views import random_object_view, table_views
from invariant_recognition.render.scene import Placement, RenderSettings, render_frame

INTRINSICS = Intrinsics(640, 480, np.array([[800.0, 0.0, 320.0], [0.0, 800.0, 240.0], [0.0, 0.0, 1.0]]))
SETTINGS = RenderSettings(blur_sigma_px=1.0, noise_sigma=2.0)
REFINED_PX = 0.03
ANGLE_DEG = 0.25
LENGTH = 0.003
LIQUID_PX = 0.06


def _view(name: str, view: int):
    item = catalogue_item(name)
    return render_frame(INTRINSICS, [Placement(item, table_views(INTRINSICS, item)[view])], SETTINGS, seed=view)


def _nearest(ellipse, truths):
    return min(truths, key=lambda t: abs(ellipse.cx - t.cx) + abs(ellipse.cy - t.cy) + abs(ellipse.a - t.a))


def test_the_conics_an_object_uses_are_refined_to_the_exact_ones() -> None:
    frame = _view("wedge_15", 0)
    truths = [c.ellipse for card in frame.truth.cards for c in card.conics]
    found = detect_conics(frame.image, INTRINSICS)
    mats = [c.matrix for c in found.conics]
    index = [k for k, c in enumerate(found.conics)
             if c.ellipse is not None and math.hypot(*np.subtract(*[(e.cx, e.cy) for e in
                                                                    (c.ellipse, _nearest(c.ellipse, truths))])) < 1]
    assert len(index) == 4  # the two labels' ellipses
    plain = ObjectConics(mats, None, INTRINSICS, RefineParams())
    assert all(m is mats[k] for m, k in zip(plain.matrices(index), index)) and not plain.all_refined(index)
    assert not plain.refines
    conics = ObjectConics(mats, frame.image, INTRINSICS, RefineParams())
    assert conics.refines
    refined = conics.matrices(index)
    assert conics.all_refined(index) and conics.refined_count == 4
    for k, mat in zip(index, refined):
        assert float(np.sum(mat * mats[k])) > 0 and np.linalg.norm(mat) == pytest.approx(1.0)
        e = matrix_to_ellipse(mat)
        t = _nearest(e, truths)
        assert math.hypot(e.cx - t.cx, e.cy - t.cy) <= REFINED_PX
        assert abs(e.a - t.a) <= REFINED_PX and abs(e.b - t.b) <= REFINED_PX
    assert conics.matrices(index[:1])[0] is refined[0]  # once per frame


def test_a_bad_image_is_refused() -> None:
    mats = [np.diag([1.0, 1.0, -100.0])]
    with pytest.raises(InputError, match="camera is for 640x480"):
        ObjectConics(mats, np.zeros((48, 64), dtype=np.uint8), INTRINSICS, RefineParams())
    with pytest.raises(InputError, match="finite image"):
        ObjectConics(mats, np.full((480, 640), np.nan), INTRINSICS, RefineParams())


@pytest.mark.parametrize("view", [0, 1])
@pytest.mark.parametrize("name", ["wedge_15", "circles_eq_90"])
def test_objects_from_refined_conics_are_measured_within_their_targets(object_models, name: str, view: int) -> None:
    frame = _view(name, view)
    (obj,) = [o for o in process_frame(frame.image, INTRINSICS, object_models).objects if o.label == name]
    truth = frame.truth.objects[0].invariants
    assert obj.invariants["angle_deg"].value == pytest.approx(truth["angle_deg"], abs=ANGLE_DEG)
    if name.startswith("wedge"):  # d_c joins the label origins: the cards' centres
        centres = [card.pose.t for card in frame.truth.cards]
        true_d_c_mm = 1e3 * float(np.linalg.norm(centres[1] - centres[0]))
    else:
        true_d_c_mm = truth["d_c_mm"]
    assert obj.invariants["d_c"].value == pytest.approx(true_d_c_mm, rel=LENGTH)


@pytest.mark.parametrize(("name", "seed"), [("glass_upper", 21), ("glass_lower", 17)])
def test_a_glass_liquid_beside_its_rim_is_refined_on_its_visible_edge(name: str, seed: int) -> None:
    camera = Intrinsics(640, 480, np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]]))
    item = catalogue_item(name)
    pose = random_object_view(np.random.default_rng(seed), camera, item, distance_m=(0.2, 0.45))
    frame = render_frame(camera, [Placement(item, pose)], SETTINGS, ClutterBackground(seed=seed), seed=seed)
    _, rim, liquid = (c.ellipse for card in frame.truth.cards for c in card.conics)
    found = detect_conics(frame.image, camera)
    mats = [c.matrix for c in found.conics]
    edges = [c.kind == "exact" for c in found.conics]

    def gap(e, truth) -> float:
        """Largest difference of centre coordinate or semi-axis, px."""
        return max(abs(e.cx - truth.cx), abs(e.cy - truth.cy), abs(e.a - truth.a), abs(e.b - truth.b))

    pair = tuple(min((k for k, c in enumerate(found.conics) if c.ellipse is not None),
                     key=lambda k, t=t: gap(found.conics[k].ellipse, t)) for t in (rim, liquid))
    assert gap(found.conics[pair[1]].ellipse, liquid) > 0.5  # the liquid's edge fit, beside the rim, is well off

    def errors(profiles: ProfileParams | None) -> tuple[list[float], bool]:
        conics = ObjectConics(mats, frame.image, camera, RefineParams(), edges, profiles)
        measured, refined = conics.near_matrices(pair)
        return [gap(matrix_to_ellipse(m), t) for m, t in zip(measured, (rim, liquid))], refined

    (rim_error, liquid_error), refined = errors(ProfileParams())
    assert refined
    assert liquid_error <= LIQUID_PX and rim_error <= LIQUID_PX
    (_, band_only), _ = errors(None)  # the band fit alone leaves the liquid as fitted
    assert band_only > 0.5
