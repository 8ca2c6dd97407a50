"""Model acquisition from rendered images (invariant_recognition.modelbase.acquisition).

Ground truth is the renderer's: the catalogue label ``pair_03`` (two
ellipses, 24 x 17 mm at 45 degrees and 24 x 23 mm, centres 54 mm apart) seen
by a 640x480 camera with f = 600 px, blur 1 px and noise 2 grey levels, alone
or on one plane with a calibration target: the catalogue's ``ring_01``
(concentric edge circles of 30 and 12 mm) or the label ``pair_10`` as a
known conic pair.  Tolerances: invariants within three of the acquired
model's own sigmas; metric conics within 1 % in their axes and 0.5 mm in
the distance between centres; the recognised plane's normal within 2 degrees
and its depth within 2 % (as for catalogue models in
test_recognition_recognizer.py).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from invariant_recognition.camera import Intrinsics
from invariant_recognition.conic import Ellipse, matrix_to_ellipse
from invariant_recognition.errors import CalibrationError, InputError
from invariant_recognition.frame import process_frame
from invariant_recognition.invariants.projective import conic_pair_invariants
from invariant_recognition.model_file import ModelSpec
from invariant_recognition.modelbase import ModelBase, model_from_spec
from invariant_recognition.modelbase.acquisition import (
    DEFAULT_MIN_RELATIVE_TOLERANCE,
    AcquisitionParams,
    CalibrationCircle,
    CalibrationConics,
    acquire_model,
    acquire_view,
)
from invariant_recognition.render import (
    Card,
    Placement,
    Pose,
    RenderSettings,
    catalogue_item,
    make_background,
    model_specs,
    pose_from_plane_angles,
    render_frame,
)
from invariant_recognition.render.shapes import FilledEllipse

K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
INTRINSICS = Intrinsics(640, 480, K)
SETTINGS = RenderSettings(blur_sigma_px=1.0, noise_sigma=2.0)
LABEL = "pair_03"
SPEC = model_specs(LABEL)[0]
RING_RADIUS_MM = 30.0  # ring_01: edges at 30 and 12 mm
AXIS_TOL = 0.01
CENTRE_TOL_MM = 0.5
NORMAL_TOL_DEG = 2.0
DEPTH_TOL = 0.02


def _render(placements, seed, background=None):
    return render_frame(INTRINSICS, placements, SETTINGS, background, seed=seed)


def _on_plane(plane: Pose, item, x_m: float) -> Placement:
    """``item`` on the plane of ``plane``, its centre ``x_m`` metres along the plane's X axis."""
    return Placement(catalogue_item(item) if isinstance(item, str) else item,
                     plane.compose(Pose(np.eye(3), np.array([x_m, 0.0, 0.0]))))


def _alone(slant, tilt, spin, depth, seed):
    return _render([Placement(catalogue_item(LABEL), pose_from_plane_angles(slant, tilt, spin, np.array([0.0, 0.0, depth])))],
                   seed).image


@pytest.fixture(scope="module")
def alone():
    return _alone(20, 30, 10, 0.45, 1)


@pytest.fixture(scope="module")
def beside_ring():
    plane = pose_from_plane_angles(30, 40, 15, np.array([0.0, 0.0, 0.5]))
    return _render([_on_plane(plane, LABEL, -0.045), _on_plane(plane, "ring_01", 0.075)], 2).image


@pytest.fixture(scope="module")
def beside_pair():
    plane = pose_from_plane_angles(25, -50, -20, np.array([0.0, 0.0, 0.55]))
    return _render([_on_plane(plane, LABEL, -0.07), _on_plane(plane, "pair_10", 0.07)], 3).image


@pytest.fixture(scope="module")
def test_view():
    """Another view of the label over clutter, for recognition."""
    pose = pose_from_plane_angles(35, -110, 60, np.array([0.03, -0.02, 0.5]))
    frame = render_frame(INTRINSICS, [Placement(catalogue_item(LABEL), pose)], SETTINGS, make_background("clutter", 5), seed=4)
    return frame


def _assert_invariants_match_catalogue(model):
    (pair,) = model.pairs
    want = conic_pair_invariants(*SPEC.conics)
    # The acquired conic order need not be the catalogue's: take the better assignment.
    errors = [max(abs(pair.i1 - a) / pair.sigma1, abs(pair.i2 - b) / pair.sigma2) for a, b in (want, want[::-1])]
    assert min(errors) <= 3.0


def _assert_metric_conics_match_the_card(model):
    got = [matrix_to_ellipse(c) for c in model.conics]
    truth = [matrix_to_ellipse(c) for c in SPEC.conics]
    # Same conics, in some order: match by axes.
    if abs(got[0].b - truth[0].b) > abs(got[0].b - truth[1].b):
        truth = truth[::-1]
    for g, t in zip(got, truth):
        assert g.a == pytest.approx(t.a, rel=AXIS_TOL) and g.b == pytest.approx(t.b, rel=AXIS_TOL)
    distance = math.hypot(got[1].cx - got[0].cx, got[1].cy - got[0].cy)
    assert distance == pytest.approx(math.hypot(truth[1].cx - truth[0].cx, truth[1].cy - truth[0].cy), abs=CENTRE_TOL_MM)
    # The frame: origin at the first conic's centre, the second's centre at X >= 0.
    assert math.hypot(got[0].cx, got[0].cy) < 1e-9 and got[1].cx >= 0


def _angle_between_normals_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.acos(min(1.0, abs(float(a @ b)))))


# --- the object on its own ----------------------------------------------------------


def test_image_frame_model_from_the_object_alone(alone):
    model = acquire_model("acquired", [alone], names=["alone.png"])
    assert (model.frame, model.units, model.is_metric) == ("image", "px", False)
    assert len(model.conics) == 2 and model.provenance.image == "alone.png"
    assert model.provenance.tolerance == f"propagated:floor={DEFAULT_MIN_RELATIVE_TOLERANCE:g}"
    _assert_invariants_match_catalogue(model)
    (pair,) = model.pairs
    assert pair.sigma1 >= 0.01 * abs(pair.i1) and pair.sigma2 >= 0.01 * abs(pair.i2)


def test_image_frame_model_recognises_the_object_in_another_view(alone, test_view, tmp_path):
    model = acquire_model("acquired", [alone])
    with ModelBase.open(tmp_path / "m.sqlite", writable=True) as base:
        base.add_many([model] + [model_from_spec(s) for name in ("pair_01", "pair_05", "pair_10") for s in model_specs(name)])
        result = process_frame(test_view.image, None, base)
    assert [d.label for d in result.detections] == ["acquired"]
    assert result.detections[0].pose is None


def test_spread_over_several_views_sets_the_tolerances():
    views = [_alone(15, 30, 10, 0.45, 11), _alone(35, 120, -40, 0.5, 12), _alone(25, -60, 80, 0.4, 13)]
    model = acquire_model("acquired", views)
    assert model.provenance.tolerance == "views:3" and model.frame == "image"
    _assert_invariants_match_catalogue(model)
    # The stored invariants are the mean over the views, conics matched between views.
    per_view = []
    for image in views:
        v = acquire_view(image)
        per_view.append(sorted(conic_pair_invariants(*v.image_conics)))
    assert sorted((model.pairs[0].i1, model.pairs[0].i2)) == pytest.approx(np.mean(per_view, axis=0), rel=1e-9)


def test_region_selects_the_object_conics(beside_ring):
    # Without a target, all four ellipses of the frame would be taken; the region keeps the label's two.
    view = acquire_view(beside_ring, params=AcquisitionParams(region=(0, 0, 350, 480)))
    assert len(view.objects) == 2 and view.plane_conics is None
    centres = [view.detections.conics[k].ellipse.cx for k in view.objects]
    assert max(centres) < 350


# --- beside a calibration target: metric conics ---------------------------------------


def test_metric_conics_from_a_calibration_circle(beside_ring):
    view = acquire_view(beside_ring, INTRINSICS, CalibrationCircle(RING_RADIUS_MM))
    assert len(view.target) == 2 and len(view.objects) == 2
    model = acquire_model("acquired", [beside_ring], intrinsics=INTRINSICS, target=CalibrationCircle(RING_RADIUS_MM))
    assert (model.frame, model.units) == ("plane", "mm")
    _assert_metric_conics_match_the_card(model)
    _assert_invariants_match_catalogue(model)


def test_metric_conics_from_a_calibration_conic_pair(beside_pair):
    target = CalibrationConics(model_specs("pair_10")[0])
    view = acquire_view(beside_pair, INTRINSICS, target)
    assert len(view.target) == 2 and len(view.objects) == 2
    model = acquire_model("acquired", [beside_pair], intrinsics=INTRINSICS, target=target)
    assert (model.frame, model.units) == ("plane", "mm")
    _assert_metric_conics_match_the_card(model)
    _assert_invariants_match_catalogue(model)


def test_metric_model_recognises_and_gives_the_pose(beside_ring, test_view, tmp_path):
    model = acquire_model("acquired", [beside_ring], intrinsics=INTRINSICS, target=CalibrationCircle(RING_RADIUS_MM))
    with ModelBase.open(tmp_path / "m.sqlite", writable=True) as base:
        base.add_many([model] + [model_from_spec(s) for name in ("pair_01", "pair_05", "pair_10") for s in model_specs(name)])
        result = process_frame(test_view.image, INTRINSICS, base)
    [det] = result.detections
    truth = test_view.truth.card(LABEL).pose
    assert det.label == "acquired" and det.pose is not None
    assert _angle_between_normals_deg(det.pose.R[:, 2], truth.R[:, 2]) < NORMAL_TOL_DEG
    assert det.pose.distance == pytest.approx(truth.distance, rel=DEPTH_TOL)


# --- rejections ---------------------------------------------------------------------


def test_rejects_a_blank_image():
    with pytest.raises(InputError, match=r"blank\.png: the image shows no edges \(blank or unusable\)"):
        acquire_model("x", [np.full((480, 640), 128, np.uint8)], names=["blank.png"])


def test_rejects_a_colour_image(alone):
    with pytest.raises(InputError, match=r"image 0: expected a grey image of shape \(h, w\)"):
        acquire_model("x", [np.dstack([alone] * 3)])


def test_rejects_fewer_than_two_conics():
    single = Card("single", 80.0, 80.0, (FilledEllipse(Ellipse(0.0, 0.0, 25.0, 15.0, 0.3)),))
    image = _render([Placement(single, pose_from_plane_angles(20, 0, 0, np.array([0.0, 0.0, 0.4])))], 5).image
    with pytest.raises(InputError, match=r"image 0: 1 object conic\(s\) found, need at least two"):
        acquire_model("x", [image])


def test_rejects_more_conics_than_allowed(beside_ring):
    with pytest.raises(InputError, match=r"4 object conics found, at most 3 accepted; give a region"):
        acquire_model("x", [beside_ring], params=AcquisitionParams(max_conics=3))


def test_rejects_a_missing_calibration_circle(alone):
    with pytest.raises(CalibrationError, match=r"calibration circle not found: no two image ellipses map to concentric"):
        acquire_model("x", [alone], intrinsics=INTRINSICS, target=CalibrationCircle(RING_RADIUS_MM))


def test_rejects_a_missing_calibration_conic_pair(alone):
    with pytest.raises(CalibrationError, match=r"calibration target 'pair_10' not found: no pair of image ellipses"):
        acquire_model("x", [alone], intrinsics=INTRINSICS, target=CalibrationConics(model_specs("pair_10")[0]))


def test_rejects_a_target_without_intrinsics(beside_ring):
    with pytest.raises(CalibrationError, match=r"a calibration target needs the camera intrinsics"):
        acquire_model("x", [beside_ring], target=CalibrationCircle(RING_RADIUS_MM))


def test_rejects_an_ambiguous_calibration_circle():
    plane = pose_from_plane_angles(20, 10, 0, np.array([0.0, 0.0, 0.6]))
    image = _render([_on_plane(plane, LABEL, -0.1), _on_plane(plane, "ring_01", 0.02),
                     _on_plane(plane, "ring_02", 0.12)], 6).image
    with pytest.raises(CalibrationError, match=r"2 sets of concentric circles found, the calibration circle is ambiguous"):
        acquire_model("x", [image], intrinsics=INTRINSICS, target=CalibrationCircle(RING_RADIUS_MM))


def test_rejects_views_of_different_objects(alone):
    other = _render([Placement(catalogue_item("pair_10"), pose_from_plane_angles(20, 0, 0, np.array([0.0, 0.0, 0.45])))], 7).image
    with pytest.raises(InputError, match=r"image 1: its conics do not match the first image's"):
        acquire_model("x", [alone, other])


def test_rejects_views_with_different_conic_counts(alone, beside_ring):
    with pytest.raises(InputError, match=r"image 1: 4 object conics, the first image has 2"):
        acquire_model("x", [alone, beside_ring])


def test_rejects_no_images():
    with pytest.raises(InputError, match=r"acquisition needs at least one image"):
        acquire_model("x", [])


def test_rejects_names_not_matching_the_images(alone):
    with pytest.raises(InputError, match=r"need one name per image: 1 images, 2 names"):
        acquire_model("x", [alone], names=["a", "b"])


@pytest.mark.parametrize("radius", [0.0, -5.0, float("nan"), "30"])
def test_rejects_a_bad_circle_radius(radius):
    with pytest.raises(InputError, match=r"calibration circle radius must be a positive length"):
        CalibrationCircle(radius)


def test_rejects_bad_circle_units():
    with pytest.raises(InputError, match=r"calibration circle units must be one of mm, cm, m, in, got 'px'"):
        CalibrationCircle(30.0, "px")


def test_rejects_an_image_frame_calibration_target():
    spec = ModelSpec("t", "px", list(SPEC.conics), frame="image")
    with pytest.raises(InputError, match=r"calibration target 't' must be in metric plane units"):
        CalibrationConics(spec)


@pytest.mark.parametrize("region", [(10, 10, 5, 20), (0, 0, 10), (0, 0, float("inf"), 10)])
def test_rejects_a_bad_region(region):
    with pytest.raises(InputError, match=r"region must be \(x0, y0, x1, y1\) pixels"):
        AcquisitionParams(region=region)


@pytest.mark.parametrize("field, value, message", [
    ("max_conics", 1, r"max_conics must be an integer >= 2"),
    ("min_relative_tolerance", 0.0, r"min_relative_tolerance must be a positive fraction"),
    ("target_tolerance", -0.1, r"target_tolerance must be a positive fraction"),
    ("view_tolerance", float("nan"), r"view_tolerance must be a positive fraction"),
])
def test_rejects_bad_parameters(field, value, message):
    with pytest.raises(InputError, match=message):
        AcquisitionParams(**{field: value})


def test_metric_model_from_several_views_beside_the_ring():
    images = []
    for k, (slant, tilt, spin) in enumerate(((30, 40, 15), (20, -70, 50), (35, 160, -30))):
        plane = pose_from_plane_angles(slant, tilt, spin, np.array([0.0, 0.0, 0.5]))
        images.append(_render([_on_plane(plane, LABEL, -0.045), _on_plane(plane, "ring_01", 0.075)], 20 + k).image)
    model = acquire_model("acquired", images, intrinsics=INTRINSICS, target=CalibrationCircle(RING_RADIUS_MM))
    assert (model.frame, model.units, model.provenance.tolerance) == ("plane", "mm", "views:3")
    _assert_metric_conics_match_the_card(model)
    _assert_invariants_match_catalogue(model)
