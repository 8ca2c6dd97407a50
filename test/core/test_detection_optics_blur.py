"""estimate_optics_blur on rendered cards (the renderer's blur is the ground truth).

Tolerance: on 640x480 renders (4x supersampling, noise 2 grey levels) of
label cards the estimate is within 0.07 px of the renderer's Gaussian blur
for 0.5, 1 and 2 px (measured within 0.04 px).  With linear motion blur of
3-5 px on top of 1 px, the least blurred edge direction still shows the
Gaussian to 0.2 px (measured 0.03-0.15 px high; the mean over all
directions would read 1.3-1.7 px), and the motion itself is measured from
how much more the other directions read: its direction within 12 degrees
and its path length within 25 % (measured 0-10 degrees, 0-8 % for 3-5 px;
a path of 8 px reads 6-7 px); without motion none is reported.  The
variance a step reads under a Gaussian and a box is checked against a
numerical convolution (to 1e-3 px^2), the motion kernel's moments against
the segment's (``l^2 / 12`` along it; its bilinear spread adds at most
0.2 px^2).  Under a highlight that clips part of a card at 255 grey
levels, the unclipped edges show 1 px to 0.07 px.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from invariant_recognition.camera import Intrinsics
from invariant_recognition.detection.edges import detect_edges
from invariant_recognition.detection.optics_blur import estimate_optics_blur, motion_kernel, step_read_variance
from invariant_recognition.errors import InputError
from invariant_recognition.render import (
    Highlight,
    Lighting,
    Placement,
    RenderSettings,
    UniformBackground,
    catalogue_item,
    pose_from_plane_angles,
    render_frame,
    scene_class,
)

K = np.array([[600.0, 0.0, 319.5], [0.0, 600.0, 239.5], [0.0, 0.0, 1.0]])
PINHOLE = Intrinsics(640, 480, K)


def _render(name: str, blur: float, slant: float = 35.0, motion: float = 0.0, motion_deg: float = 0.0,
            lighting: Lighting | None = None) -> np.ndarray:
    pose = pose_from_plane_angles(slant, 20.0, 15.0, np.array((0.0, 0.0, 0.45)))
    settings = RenderSettings(supersampling=4, blur_sigma_px=blur, noise_sigma=2.0, motion_blur_px=motion,
                              motion_blur_angle_deg=motion_deg)
    return render_frame(PINHOLE, [Placement(catalogue_item(name), pose)], settings, UniformBackground((90, 90, 90)),
                        seed=1, lighting=lighting).image


@pytest.mark.parametrize("blur", [0.5, 1.0, 2.0])
@pytest.mark.parametrize(("name", "slant"), [("pair_01", 35.0), ("concentric_01", 20.0)])
def test_estimate_matches_the_rendered_blur(name: str, slant: float, blur: float) -> None:
    image = _render(name, blur, slant)
    estimate = estimate_optics_blur(image, detect_edges(image))
    assert estimate is not None
    assert abs(estimate.sigma - blur) <= 0.07
    assert estimate.n_edgels >= 100


@pytest.mark.parametrize(("motion", "motion_deg"), [(3.0, 0.0), (5.0, 30.0), (5.0, 100.0)])
def test_motion_blur_leaves_the_estimate_near_the_gaussian(motion: float, motion_deg: float) -> None:
    image = _render("pair_01", 1.0, motion=motion, motion_deg=motion_deg)
    estimate = estimate_optics_blur(image, detect_edges(image))
    assert estimate is not None
    assert abs(estimate.sigma - 1.0) <= 0.2


@pytest.mark.parametrize(("amplitude", "sigma"), [(150.0, 40.0), (120.0, 30.0), (200.0, 50.0)])
def test_edges_clipped_by_a_highlight_leave_the_estimate_at_the_rendered_blur(amplitude: float, sigma: float) -> None:
    # A highlight beside the card's centre saturates the card (and its labels' bright sides) at 255
    # over 4 600-11 700 px: read there, the contrast is the clip's, short of the step's, and the
    # estimate 0.16-0.36 px low.
    lighting = Lighting(highlights=(Highlight(270.0, 220.0, sigma, amplitude),))
    image = _render("pair_01", 1.0, lighting=lighting)
    assert np.count_nonzero(image >= 255) > 4000
    estimate = estimate_optics_blur(image, detect_edges(image))
    assert estimate is not None
    assert abs(estimate.sigma - 1.0) <= 0.07


@pytest.mark.parametrize(("motion", "motion_deg"), [(3.0, 0.0), (5.0, 30.0), (5.0, 100.0), (4.0, 150.0)])
def test_motion_blur_is_measured_along_its_path(motion: float, motion_deg: float) -> None:
    image = _render("pair_01", 1.0, motion=motion, motion_deg=motion_deg)
    for refine, edgels in ((True, 1000), (False, 400)):  # the detector's full estimate and its quick one
        estimate = estimate_optics_blur(image, detect_edges(image), refine=refine, max_edgels=edgels)
        assert estimate is not None
        off = abs(math.degrees(estimate.motion_angle) - motion_deg) % 180.0
        assert min(off, 180.0 - off) <= 12.0
        assert abs(estimate.motion_px - motion) <= 0.25 * motion


@pytest.mark.parametrize("blur", [0.5, 1.0, 2.0])
def test_no_motion_is_reported_without_motion_blur(blur: float) -> None:
    image = _render("pair_01", blur)
    estimate = estimate_optics_blur(image, detect_edges(image))
    assert estimate is not None and estimate.motion_px == 0.0


@pytest.mark.parametrize(("var", "length"), [(2.0, 0.0), (2.0, 3.0), (1.5, 6.0), (3.0, 9.0)])
def test_step_read_variance_is_that_of_a_step_convolved_with_gaussian_and_box(var: float, length: float) -> None:
    x = np.arange(-60.0, 60.0, 0.01)
    gauss = np.exp(-x * x / (2 * var))
    profile = np.convolve((x > 0).astype(np.float64), gauss / gauss.sum(), "same")
    if length > 0:
        box = (np.abs(x) <= length / 2).astype(np.float64)
        profile = np.convolve(profile, box / box.sum(), "same")
    read = (1.0 / (np.gradient(profile, 0.01).max() * math.sqrt(2 * math.pi))) ** 2
    assert abs(float(step_read_variance(np.array(var), np.array(length))) - read) <= 1e-3


@pytest.mark.parametrize(("length", "angle"), [(3.0, 0.0), (5.0, 0.5), (8.0, 1.9), (2.5, 2.8)])
def test_motion_kernel_has_the_moments_of_its_segment(length: float, angle: float) -> None:
    kernel = motion_kernel(length, angle).astype(np.float64)
    half = kernel.shape[0] // 2
    ys, xs = np.mgrid[-half:half + 1, -half:half + 1]
    along = xs * math.cos(angle) + ys * math.sin(angle)
    across = ys * math.cos(angle) - xs * math.sin(angle)
    assert abs(kernel.sum() - 1.0) <= 1e-6
    assert abs((kernel * xs).sum()) <= 1e-6 and abs((kernel * ys).sum()) <= 1e-6
    assert 0.0 <= (kernel * along**2).sum() - length**2 / 12.0 <= 0.2
    assert (kernel * across**2).sum() <= 0.2


def test_blank_image_gives_no_estimate() -> None:
    image = np.full((480, 640), 90, dtype=np.uint8)
    assert estimate_optics_blur(image, detect_edges(image)) is None


def test_edgels_of_another_size_are_rejected() -> None:
    image = _render("pair_01", 1.0)
    with pytest.raises(InputError, match="edgels are of"):
        estimate_optics_blur(image[:240], detect_edges(image))


def test_a_direction_read_below_the_detectors_own_smoothing_is_left_out() -> None:
    # A layouts frame whose strong edges in one direction (a few dozen, beside thin rings
    # and clutter) read a total blur below the detector's own: that direction misreads its
    # contrast and must not set the estimate (the renderer's blur is 1 px).
    frame = scene_class("layouts").render(3, 8)
    estimate = estimate_optics_blur(frame.image, detect_edges(frame.image))
    assert estimate is not None
    assert abs(estimate.sigma - 1.0) <= 0.1
