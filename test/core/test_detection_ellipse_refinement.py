"""refine_ellipses on rendered cards against the renderer's exact image conics.

Scenes: one 100 x 100 mm card 0.5 m away (640x480, f = 600 px, 4x
supersampling) carrying a disc, a thin ellipse (seen at 65 degrees slant) or
a ring (two edges 8 px apart, fitted together), Gaussian blur 0.6-1.5 px,
noise 0 or 2 grey levels.  Each fit starts from the exact ellipse moved by
0.2-0.3 px in centre and axes (further than the edge fit's bias).
Tolerances: centre within 0.02 px, semi-axes within 0.03 px, axis angle
within 0.02 px over the axes' difference in px (the boundary within
0.02 px); the blur within 0.1 px of the render's blur with the pixel area's
variance (1/12 px^2) added, and the model itself within a numerical
convolution of the filled ellipse to 0.01 of the step (the worst at the ends of a
thin ellipse, where a chord meets the ellipse tangentially).
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from invariant_recognition.camera import Intrinsics
from invariant_recognition.conic import Ellipse, ellipse_to_matrix
from invariant_recognition.detection.ellipse_refinement import (RefineParams, blurred_ellipse, checked_image,
                                                                refine_ellipses)
from invariant_recognition.errors import InputError
from invariant_recognition.render import Placement, RenderSettings, UniformBackground, render_frame
from invariant_recognition.render.camera_pose import pose_from_plane_angles
from invariant_recognition.render.cards import Card
from invariant_recognition.render.shapes import FilledEllipse, ring

CAMERA = Intrinsics(640, 480, np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]]))
INK = (30.0, 30.0, 30.0)
SHAPES = {
    "disc": (FilledEllipse(Ellipse(0, 0, 20, 20, 0), INK), 30.0),
    "thin": (FilledEllipse(Ellipse(0, 0, 24, 9, 0.3), INK), 65.0),
    "ring": (ring(0, 0, 20, 8, INK), 40.0),
}
CENTRE_PX = 0.02
AXIS_PX = 0.03
BLUR_PX = 0.1
MODEL_SHARE = 0.01


def _scene(shape: str, blur: float, noise: float, seed: int = 0):
    drawn, slant = SHAPES[shape]
    card = Card("t", 100, 100, (drawn,), "label")
    pose = pose_from_plane_angles(slant, 20.0, 10.0, np.array([0.01, -0.01, 0.5]))
    frame = render_frame(CAMERA, [Placement(card, pose)], RenderSettings(blur_sigma_px=blur, noise_sigma=noise),
                         UniformBackground((90, 90, 90)), seed=seed)
    return frame.image, [c.ellipse for c in frame.truth.cards[0].conics]


def _moved(e: Ellipse) -> Ellipse:
    return Ellipse(e.cx + 0.3, e.cy - 0.2, e.a - 0.25, e.b + 0.2, e.theta + 0.01)


def _assert_close(found: Ellipse, truth: Ellipse) -> None:
    assert math.hypot(found.cx - truth.cx, found.cy - truth.cy) <= CENTRE_PX
    assert abs(found.a - truth.a) <= AXIS_PX and abs(found.b - truth.b) <= AXIS_PX
    turn = (found.theta - truth.theta + math.pi / 2) % math.pi - math.pi / 2
    assert abs(turn) * (truth.a - truth.b) <= CENTRE_PX


@pytest.mark.parametrize("noise", [0.0, 2.0])
@pytest.mark.parametrize("blur", [0.6, 1.0, 1.5])
@pytest.mark.parametrize("shape", sorted(SHAPES))
def test_a_refined_ellipse_is_the_exact_one(shape: str, blur: float, noise: float) -> None:
    image, truths = _scene(shape, blur, noise)
    results = refine_ellipses(image, [_moved(t) for t in truths], intrinsics=CAMERA)
    for truth, found in zip(truths, results):
        assert found is not None
        _assert_close(found.ellipse, truth)
        assert found.blur_px == pytest.approx(math.sqrt(blur**2 + 1 / 12), abs=BLUR_PX)
        assert abs(found.contrast) > 150  # ink 30 on a white card
        assert found.rms <= noise + 2.0


def test_the_model_is_the_filled_ellipse_convolved_with_a_gaussian() -> None:
    # 9x supersampled filled ellipse, blurred numerically, read at the pixel centres (sample s // 2 of each).
    e, sigma, s = Ellipse(40.3, 30.7, 22.0, 6.0, 0.4), 1.2, 9
    h, w = 64, 84
    ys, xs = np.mgrid[0:h * s, 0:w * s]
    u, v = (xs + 0.5) / s - 0.5, (ys + 0.5) / s - 0.5
    c = ellipse_to_matrix(e)
    q = c[0, 0] * u * u + 2 * c[0, 1] * u * v + c[1, 1] * v * v + 2 * c[0, 2] * u + 2 * c[1, 2] * v + c[2, 2]
    fine = cv2.GaussianBlur((q < 0).astype(np.float64), (0, 0), sigma * s)
    # A pixel-centre sample of the fine image (its own 1/s box adds a negligible variance).
    sampled = fine[s // 2::s, s // 2::s]
    py, px = np.mgrid[0:h, 0:w]
    model = blurred_ellipse(np.column_stack([px.ravel(), py.ravel()]).astype(float), e, sigma).reshape(h, w)
    assert np.abs(model - sampled).max() <= MODEL_SHARE


def test_each_ellipse_is_refined_as_when_alone() -> None:
    image, truths = _scene("ring", 1.0, 2.0)
    together = refine_ellipses(image, truths, intrinsics=CAMERA)
    alone = refine_ellipses(image, [truths[0]], intrinsics=CAMERA, neighbours=[truths[1]])
    assert together[0] == alone[0]


def test_what_cannot_be_refined_is_none() -> None:
    image, truths = _scene("disc", 1.0, 2.0)
    (truth,) = truths
    blank = np.full_like(image, 128)
    tiny = Ellipse(truth.cx, truth.cy, 3.0, 1.0, 0.0)
    outside = Ellipse(-400.0, -400.0, 20.0, 10.0, 0.0)
    far = Ellipse(truth.cx + 3.0, truth.cy, truth.a, truth.b, truth.theta)  # the edge lies 3 px away
    strict = RefineParams(max_shift_px=1.0)
    assert refine_ellipses(blank, [truth]) == [None]  # no contrast
    assert refine_ellipses(image, [None, tiny, outside]) == [None, None, None]
    assert refine_ellipses(image, [far], strict) == [None]  # would move too far
    textured = np.clip(image + np.random.default_rng(5).normal(0.0, 25.0, image.shape), 0, 255)
    assert refine_ellipses(textured, [truth]) == [None]  # the residual is no pixel noise of a two-level edge


def test_a_neighbouring_edge_is_fitted_with_it() -> None:
    # A second disc 4 px beside the first: given as a neighbour, it is fitted with it (the first stays exact).
    a = Ellipse(200.0, 200.0, 18.0, 12.0, 0.2)
    b = Ellipse(200.0 + 18.0 + 4.0 + 10.0, 200.0, 10.0, 10.0, 0.0)
    sigma = 1.0
    py, px = np.mgrid[0:400, 0:400]
    pts = np.column_stack([px.ravel(), py.ravel()]).astype(float)
    image = (220.0 - 180.0 * (blurred_ellipse(pts, a, sigma) + blurred_ellipse(pts, b, sigma))).reshape(400, 400)
    (found,) = refine_ellipses(image, [_moved(a)], neighbours=[b])
    assert found is not None
    _assert_close(found.ellipse, a)
    assert found.blur_px == pytest.approx(sigma, abs=0.01)


def test_bad_images_are_refused() -> None:
    e = Ellipse(20.0, 20.0, 8.0, 5.0, 0.0)
    with pytest.raises(InputError, match="grey image of shape"):
        refine_ellipses(np.zeros((40, 40, 3)), [e])
    with pytest.raises(InputError, match="grey image of shape"):
        refine_ellipses(np.zeros((0, 40)), [e])
    with pytest.raises(InputError, match="finite image"):
        bad = np.zeros((40, 40))
        bad[3, 3] = np.nan
        refine_ellipses(bad, [e])
    with pytest.raises(InputError, match="real-valued"):
        refine_ellipses(np.zeros((40, 40), dtype=complex), [e])
    with pytest.raises(InputError, match="camera is for 640x480"):
        refine_ellipses(np.zeros((40, 40)), [e], intrinsics=CAMERA)
    assert checked_image(np.zeros((4, 5, 1))).shape == (4, 5)


def test_bad_settings_are_refused() -> None:
    with pytest.raises(InputError, match="band_px must be a positive number"):
        RefineParams(band_px=0.0)
    with pytest.raises(InputError, match="outlier_scales must be a positive number"):
        RefineParams(outlier_scales=math.nan)
    with pytest.raises(InputError, match="iterations must be an integer >= 1"):
        RefineParams(iterations=0)
    with pytest.raises(InputError, match="exceeds max_pixels"):
        dataclasses.replace(RefineParams(), min_pixels=500, max_pixels=100)
    with pytest.raises(InputError, match="blur_px must be a positive number"):
        blurred_ellipse(np.zeros((1, 2)), Ellipse(0, 0, 2, 1, 0), 0.0)


def test_with_lens_distortion_the_ellipse_is_refined_in_undistorted_pixels() -> None:
    # Barrel distortion; the card off-centre, where it bends the ellipse's image. The truth is in undistorted px.
    lens = Intrinsics(640, 480, CAMERA.K, D=np.array([-0.25, 0.08, 0.0, 0.0, 0.0]))
    drawn, slant = SHAPES["thin"]
    pose = pose_from_plane_angles(slant, 20.0, 10.0, np.array([0.12, 0.08, 0.5]))
    frame = render_frame(lens, [Placement(Card("t", 100, 100, (drawn,), "label"), pose)],
                         RenderSettings(blur_sigma_px=1.0, noise_sigma=2.0), UniformBackground((90, 90, 90)))
    (truth,) = [c.ellipse for c in frame.truth.cards[0].conics]
    (found,) = refine_ellipses(frame.image, [_moved(truth)], intrinsics=lens)
    assert found is not None
    _assert_close(found.ellipse, truth)
    assert refine_ellipses(frame.image, [_moved(truth)]) == [None]  # read in distorted pixels it is elsewhere
