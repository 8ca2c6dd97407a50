"""Needle-thin ellipses (semi-minor axis 1.5-2 px): the model of the blurred image (detector/needles.py).

Ground truth from the renderer (scene classes, 1 px camera blur, noise 2
grey levels) and from analytically drawn ellipses.  Tolerances: a needle's
centre within 0.15 px, its semi-minor axis within 0.12 px and semi-major
within 0.35 px of the truth (what a pair's invariants need; without the
model the needle is missed or outside them), under a linear motion blur as
well (the model blurs by the motion the frame shows); the model's edgels within
0.02 px of the detector's on a noise-free image of the same model (int16
gradients are the difference).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from invariant_recognition.camera import Intrinsics
from invariant_recognition.conic import Ellipse
from invariant_recognition.detection.detector import DetectorParams, detect_conics, needles
from invariant_recognition.detection.detector.needles import (
    MAX_MISFIT, blurred_coverage, image_misfit, model_edgels, nearest_points, needle_minor_limits, push_reach,
)
from invariant_recognition.detection.fitting import FitParams
from invariant_recognition.detection.edges import detect_edges
from invariant_recognition.render import scene_class

from _drawn_ellipses import draw_filled_ellipses
from test_detection_detector import BARREL, _render


def _near(found: list[Ellipse], truth: Ellipse) -> list[Ellipse]:
    return [e for e in found if math.hypot(e.cx - truth.cx, e.cy - truth.cy) < 3.0 and abs(e.a - truth.a) < 3.0]


def _check(e: Ellipse, truth: Ellipse, centre: float = 0.15, minor: float = 0.12, major: float = 0.35) -> None:
    assert math.hypot(e.cx - truth.cx, e.cy - truth.cy) <= centre, (e, truth)
    assert abs(e.b - truth.b) <= minor, (e, truth)
    assert abs(e.a - truth.a) <= major, (e, truth)


def _found_only_with_the_model(image: np.ndarray, truth: Ellipse, camera: Intrinsics | None = None) -> None:
    """The needle ``truth`` is one exact conic at its true shape; without the model it is not found, or not at
    its shape."""
    found = _near([c.ellipse for c in detect_conics(image, camera).exact], truth)
    assert len(found) == 1
    _check(found[0], truth)
    old = _near([c.ellipse for c in detect_conics(image, camera, DetectorParams(needle_model=False)).exact], truth)
    assert not old or abs(old[0].b - truth.b) > 0.12 or abs(old[0].a - truth.a) > 0.35


@pytest.mark.parametrize(("seed", "index", "label"), [(5, 2, "pair_07"), (5, 8, "pair_02")])
def test_rendered_needles_are_exact_conics_at_their_true_shape(seed: int, index: int, label: str) -> None:
    frame = scene_class("still").render(seed, index)
    card = next(c for c in frame.truth.cards if c.label == label)
    truth = min((c.ellipse for c in card.conics), key=lambda e: e.b)
    assert truth.b < 2.0  # a needle: b 1.5-2 px
    _found_only_with_the_model(frame.image, truth)


@pytest.mark.parametrize("t", [(0.0, 0.0, 0.5), (0.1, -0.07, 0.5)])
def test_needles_through_a_distorting_lens_are_corrected_in_the_image_and_found_undistorted(
        t: tuple[float, float, float]) -> None:
    # A barrel lens (k1 -0.3): the model is of the image, where the lens leaves the needle an ellipse
    # to hundredths of a px; its conic comes out in undistorted pixels.
    frame = _render("pair_01", BARREL, slant=74.0, t=t)
    truth = next(c.ellipse for c in frame.truth.cards[0].conics if 1.5 <= c.ellipse.b < 2.1)  # a needle
    _found_only_with_the_model(frame.image, truth, BARREL)


@pytest.mark.parametrize(("seed", "index", "label"), [(1, 25, "pair_07"), (4, 38, "pair_07")])
def test_needles_under_motion_blur_are_modelled_with_the_motion(seed: int, index: int, label: str) -> None:
    # Motion-blur frames (paths of 6-7 px across the needle's long sides): the model blurs by the motion the
    # frame's edges show; without the model the needle reads too wide (or is missed).
    frame = scene_class("motion-blur").render(seed, index)
    card = next(c for c in frame.truth.cards if c.label == label)
    truth = min((c.ellipse for c in card.conics), key=lambda e: e.b)
    assert truth.b < 3.0
    _found_only_with_the_model(frame.image, truth)


def test_needle_minor_limit_grows_with_a_motion_across_the_long_sides() -> None:
    # Without motion the limit is thin_minor_axis; a path across the long sides (along the minor axis) widens
    # it to half the push reach of the smoothing with its variance l^2 / 12; a path along them adds nothing.
    params = FitParams()
    var = 2.3
    assert needle_minor_limits(np.array([0.4]), var, (0.0, 0.0), params)[0] == params.thin_minor_axis
    across, along = needle_minor_limits(np.array([0.4, 0.4 + math.pi / 2]), var, (8.0, 0.4), params)
    assert across == pytest.approx(0.5 * push_reach(var + 64.0 / 12.0)) and across > params.thin_minor_axis
    assert along == params.thin_minor_axis


def _blurred(img: np.ndarray, sigma: float, noise: float = 2.0, seed: int = 1) -> np.ndarray:
    out = cv2.GaussianBlur(img.astype(np.float64), (0, 0), sigma) + np.random.default_rng(seed).normal(0, noise, img.shape)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


@pytest.mark.parametrize(("a", "b", "theta"), [(28.0, 1.8, 0.3), (28.0, 1.6, 1.1), (12.0, 1.8, 0.3), (12.0, 1.6, 1.1)])
def test_drawn_needles_beside_a_disc_keep_their_axes(a: float, b: float, theta: float) -> None:
    # The disc's edges give the frame's blur estimate, which the model needs.
    truth = Ellipse(100.3, 80.6, a, b, theta)
    img = _blurred(draw_filled_ellipses((160, 200), [truth, Ellipse(30.2, 130.4, 20.0, 18.0, 0.2)], fg=50, bg=200), 1.0)
    found = _near([c.ellipse for c in detect_conics(img).exact], truth)
    assert len(found) == 1
    _check(found[0], truth)


def test_model_edgels_are_the_detectors_on_the_model_image() -> None:
    ell = np.array([[80.3, 60.6, 20.0, 1.7, 0.4, 1.0], [92.0, 75.0, 6.0, 2.5, 1.0, 1.0]])
    sigma_o = 1.0
    cover = blurred_coverage(ell[:, :5], (0, 0, 160, 120), sigma_o)
    image = (200.0 - 150.0 * cover.sum(axis=0)).astype(np.float32)
    edgels = detect_edges(image)
    near = np.hypot(*(edgels.positions - nearest_points(ell[0, :5], edgels.positions)).T) < 1.5
    pixels = edgels.pixels[near]
    assert len(pixels) > 40
    model = model_edgels(ell, pixels, sigma_o, edgels.sigma, 0)
    assert model is not None
    assert np.max(np.hypot(*(model - edgels.positions[near]).T)) <= 0.02


def test_image_misfit_tells_a_filled_needle_from_a_textured_one() -> None:
    truth = Ellipse(80.3, 60.6, 20.0, 1.8, 0.4)
    clean = _blurred(draw_filled_ellipses((120, 160), [truth], fg=50, bg=200), 1.0).astype(np.float32)
    rows = np.array([[truth.cx, truth.cy, truth.a, truth.b, truth.theta]])
    assert image_misfit(clean, rows, 1.0) <= 0.05
    # The same outline over a texture of stripes 3 px apart: no filled ellipse.
    ys, xs = np.mgrid[0:120, 0:160]
    striped = clean + 40.0 * np.sin(2 * np.pi * (xs + ys) / 3.0).astype(np.float32)
    assert image_misfit(striped, rows, 1.0) > MAX_MISFIT


def test_the_coverage_kernel_is_built() -> None:
    assert needles.kernel_available()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_coverage_kernel_equals_its_numpy_reference(seed: int) -> None:
    assert needles.kernel_available()
    rng = np.random.default_rng(seed)
    rows = np.column_stack([rng.uniform(-5, 45, 20), rng.uniform(-5, 35, 20), rng.uniform(2, 30, 20),
                            rng.uniform(0.8, 2, 20), rng.uniform(-math.pi / 2, math.pi / 2, 20)])
    rows[:, 3] = rows[:, 2] / rows[:, 3] if seed == 2 else np.minimum(rows[:, 3] * 3, rows[:, 2])
    box = (-3, 2, 47, 31)
    with needles.use_compiled_kernel(True):
        compiled = blurred_coverage(rows, box, 0.0)
    with needles.use_compiled_kernel(False):
        reference = blurred_coverage(rows, box, 0.0)
    np.testing.assert_array_equal(compiled, reference)  # the same arithmetic: bit for bit


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize(("a", "b", "theta"), [(20.0, 2.0, 0.4), (9.5, 6.25, -1.2), (30.0, 1.2, 1.5)])
def test_coverage_sums_to_the_ellipse_area(compiled: bool, a: float, b: float, theta: float) -> None:
    assert needles.kernel_available() or not compiled
    with needles.use_compiled_kernel(compiled):
        layer = blurred_coverage(np.array([[40.3, 30.7, a, b, theta]]), (0, 0, 81, 62), 0.0)[0]
    assert layer.min() >= 0.0 and layer.max() <= 1.0
    # 4 x 4 samples a pixel: the boundary pixels' shares err by a 16th at most, unbiased, and their errors
    # cancel along the boundary (Ramanujan's perimeter, px).
    perimeter = math.pi * (3 * (a + b) - math.sqrt((3 * a + b) * (a + 3 * b)))
    assert abs(float(layer.sum()) - math.pi * a * b) <= 0.01 * perimeter


def test_a_needle_whose_chain_misses_one_tip_pixel_is_modelled(monkeypatch: pytest.MonkeyPatch) -> None:
    """Frame 36 of the lighting class, seed 11: pair_05's needle (b = 2.44 px), lit by the class's ramp
    and highlights, its faint tip one edge pixel short, so that its chain is open with its ends two pixels apart.  It
    goes round the needle all the same, is modelled and found at its true shape; taken as open, its
    first fit (2.5 px too long) stands."""
    from invariant_recognition.detection.detector import chains

    frame = scene_class("lighting").render(11, 36)
    truth = frame.truth.card("pair_05").conics[1].ellipse
    assert truth.b < 2.5
    found = _near([c.ellipse for c in detect_conics(frame.image).exact], truth)
    assert len(found) == 1
    _check(found[0], truth)
    monkeypatch.setattr(chains, "_GAP_PX", 0)
    (old,) = _near([c.ellipse for c in detect_conics(frame.image).exact], truth)
    assert old.a - truth.a > 2.0
