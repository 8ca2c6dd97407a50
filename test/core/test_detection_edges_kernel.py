"""The compiled sub-pixel edgel kernel (``_kernels/subpixel_edgels.cpp``) against the numpy reference.

The kernel does the reference's arithmetic edgel by edgel in the same order
(built without fused multiply-adds), so positions, normals and magnitudes
are the same numbers, compared exactly; the accuracy of the sub-pixel step
against ground truth is checked in ``test_detection_edges.py`` on the
default path.
"""

from __future__ import annotations

import numpy as np
import pytest

from invariant_recognition import _subpixel_kernel as kernel
from invariant_recognition.camera import Intrinsics
from invariant_recognition.detection import edges
from invariant_recognition.detection.edges import EdgeParams, detect_edges, kernel_available, use_compiled_kernel
from invariant_recognition.render import LABEL_NAMES, ClutterBackground, RenderSettings, render_frame, still_scenes

INTR = Intrinsics(640, 480, np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]]))


def test_the_kernel_is_built() -> None:
    assert kernel_available()


def test_edgels_equal_the_reference_on_cluttered_renders() -> None:
    scenes = still_scenes(list(LABEL_NAMES), INTR, 2, 9, per_frame=(1, 3), slant_max_deg=70.0, distance_m=(0.35, 0.8))
    settings = RenderSettings(supersampling=2, blur_sigma_px=0.7, noise_sigma=2.0)
    for i, scene in enumerate(scenes):
        image = render_frame(INTR, scene, settings, ClutterBackground(seed=900 + i), seed=i, index=i).image
        for params in (EdgeParams(), EdgeParams(blur_sigma=0.0), EdgeParams(clip_aware=False)):
            got = detect_edges(image, params)
            with use_compiled_kernel(False):
                want = detect_edges(image, params)
            assert len(want.positions) > 1000
            for name in ("positions", "normals", "magnitude", "pixels"):
                np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
            if want.reliable is None:
                assert got.reliable is None
            else:
                np.testing.assert_array_equal(got.reliable, want.reliable)


def _gradients() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(2)
    return (rng.integers(-500, 500, (8, 9)).astype(np.int16), rng.integers(-500, 500, (8, 9)).astype(np.int16))


def test_pixels_on_the_border_sample_inside_the_image() -> None:
    dx, dy = _gradients()
    pixels = np.array([[0, 0], [8, 7], [0, 7], [8, 0], [4, 3]], dtype=np.int32)
    positions, normals, magnitude = kernel.subpixel(pixels, dx, dy, 64.0)
    assert np.all(np.isfinite(positions)) and np.all(np.abs(positions - pixels) <= 0.5 + 1e-12)
    np.testing.assert_allclose(np.hypot(normals[:, 0], normals[:, 1]), 1.0, atol=1e-12)
    gx, gy = dx[pixels[:, 1], pixels[:, 0]].astype(np.float64), dy[pixels[:, 1], pixels[:, 0]].astype(np.float64)
    np.testing.assert_allclose(magnitude, np.hypot(gx, gy) / 64, rtol=1e-15)
    want = edges._subpixel(pixels[:, 0].astype(np.intp), pixels[:, 1].astype(np.intp), dx, dy)
    for a, b in zip((positions, normals, magnitude), want):
        np.testing.assert_array_equal(a, b)


def test_pixels_outside_the_image_are_rejected() -> None:
    dx, dy = _gradients()
    with pytest.raises(ValueError, match="inside the gradient images"):
        kernel.subpixel(np.array([[9, 0]], dtype=np.int32), dx, dy, 64.0)


def test_gradients_of_different_sizes_are_rejected() -> None:
    dx, dy = _gradients()
    with pytest.raises(ValueError, match="one size"):
        kernel.subpixel(np.array([[1, 1]], dtype=np.int32), dx, dy[:, :-1].copy(), 64.0)


def test_pixels_of_the_wrong_shape_are_rejected() -> None:
    dx, dy = _gradients()
    with pytest.raises(ValueError, match=r"\(n, 2\)"):
        kernel.subpixel(np.array([1, 1], dtype=np.int32), dx, dy, 64.0)


def test_a_non_positive_scale_is_rejected() -> None:
    dx, dy = _gradients()
    with pytest.raises(ValueError, match="scale must be > 0"):
        kernel.subpixel(np.array([[1, 1]], dtype=np.int32), dx, dy, 0.0)


def test_model_edgels_equal_the_reference_on_a_model_image() -> None:
    """Float32 gradients of a model image (two blurred filled ellipses): the kernel's sub-pixel step is the
    reference's, number for number, at every pixel of the image but its border."""
    from invariant_recognition.detection.detector.needles import blurred_coverage

    image = -blurred_coverage(np.array([[30.3, 22.6, 18.0, 2.2, 0.4], [38.0, 30.5, 9.0, 7.5, -1.0]]), (0, 0, 64, 48),
                              1.0).sum(axis=0)
    dx, dy = edges.model_gradients(image, 1.0)
    ys, xs = np.mgrid[1:47, 1:63]
    pixels = np.column_stack([xs.ravel(), ys.ravel()])
    got = edges.model_subpixel(dx, dy, pixels)
    with use_compiled_kernel(False):
        want = edges.model_subpixel(dx, dy, pixels)
    np.testing.assert_array_equal(got, want)
    assert np.abs(got - pixels).max() > 0.1  # the step moves them
    positions, _, magnitude = kernel.subpixel_float(pixels.astype(np.int32), dx, dy, 1.0)
    np.testing.assert_array_equal(positions, want)
    np.testing.assert_array_equal(magnitude, np.hypot(dx[ys.ravel(), xs.ravel()].astype(np.float64),
                                                      dy[ys.ravel(), xs.ravel()].astype(np.float64)))


def test_float_gradients_of_another_type_are_rejected() -> None:
    dx, dy = _gradients()
    with pytest.raises(TypeError):
        kernel.subpixel_float(np.array([[1, 1]], dtype=np.int32), dx.astype(np.float64), dy.astype(np.float64), 1.0)
