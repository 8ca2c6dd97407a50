"""Canny edges with sub-pixel edgels, against analytically drawn ellipses.

Test images are exact: each pixel is the area fraction of an analytic
ellipse inside it (8 x 8 point samples per pixel), so the true edge is the
ellipse itself.  Tolerances: edgels lie within 0.12 px RMS of the true curve
on clean 8-bit images (measured 0.07 px) and 0.2 px with noise of 2 grey
levels; the mean signed offset (the smoothing bias toward the centre of
curvature, ~sigma^2 / 2R) stays within 0.05 px for R >= 30 px.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from invariant_recognition.conic import Ellipse, ellipse_to_matrix
from invariant_recognition.detection import edges
from invariant_recognition.detection.detector import DetectorParams, detect_conics
from invariant_recognition.detection.edges import (
    INDEX_MAP_PAD,
    EdgeParams,
    detect_edges,
    effective_sigma,
    estimate_noise,
    to_grey_levels,
)
from invariant_recognition.errors import InputError
from invariant_recognition.recognition.verification import conic_distance_px
from invariant_recognition.render.scene_classes import SCENE_INTRINSICS, scene_class

from _drawn_ellipses import conic_distances, draw_filled_ellipses


ELLIPSES = [
    Ellipse(320.3, 240.7, 60.2, 30.1, 0.4),
    Ellipse(300.5, 200.2, 45.0, 44.0, 0.0),
    Ellipse(310.0, 250.0, 80.0, 35.0, -1.1),
]


@pytest.mark.parametrize("ellipse", ELLIPSES, ids=["tilted", "near-circle", "steep"])
def test_clean_edgels_lie_on_the_true_ellipse(ellipse: Ellipse) -> None:
    edgels = detect_edges(draw_filled_ellipses((480, 640), [ellipse]))
    d = conic_distances(ellipse, edgels.positions)
    perimeter = math.pi * (3 * (ellipse.a + ellipse.b) - math.sqrt((3 * ellipse.a + ellipse.b) * (ellipse.a + 3 * ellipse.b)))
    assert len(d) >= 0.9 * perimeter
    assert np.sqrt(np.mean(d * d)) <= 0.12
    assert abs(np.mean(d)) <= 0.05
    assert np.max(np.abs(d)) <= 0.35


def test_noisy_edgels_stay_within_a_fifth_of_a_pixel() -> None:
    ellipse = ELLIPSES[0]
    edgels = detect_edges(draw_filled_ellipses((480, 640), [ellipse], noise=2.0, seed=3))
    d = conic_distances(ellipse, edgels.positions)
    near = np.abs(d) < 3  # edgels of the ellipse (noise may add a stray one)
    assert near.sum() >= 0.98 * len(d)
    assert np.sqrt(np.mean(d[near] ** 2)) <= 0.2


def test_normals_point_from_dark_to_bright() -> None:
    ellipse = ELLIPSES[0]  # bright inside
    edgels = detect_edges(draw_filled_ellipses((480, 640), [ellipse]))
    outward = edgels.positions - np.array([ellipse.cx, ellipse.cy])
    assert np.all(np.einsum("ij,ij->i", outward, edgels.normals) < 0)
    assert np.allclose(np.linalg.norm(edgels.normals, axis=1), 1.0)
    # Step of 150 grey levels blurred by sigma 1 (plus the pixel box): peak slope ~ 150 / (sqrt(2 pi) 1.04).
    assert 40 < np.median(edgels.magnitude) < 60


def test_index_map_points_to_each_edgel() -> None:
    edgels = detect_edges(draw_filled_ellipses((120, 160), [Ellipse(80, 60, 30, 20, 0.3)]))
    ys, xs = np.nonzero(edgels.index_map >= 0)
    assert len(xs) == len(edgels.positions)
    idx = edgels.index_map[ys, xs]
    assert np.array_equal(edgels.pixels[idx], np.column_stack([xs, ys]))
    assert np.all(np.abs(edgels.positions - edgels.pixels) <= 0.5 + 1e-12)


def test_padded_index_map_is_the_index_map_inside_a_border_of_no_edgel() -> None:
    edgels = detect_edges(draw_filled_ellipses((120, 160), [Ellipse(80, 60, 30, 20, 0.3)]))
    padded = edgels.padded_index_map(4)
    assert padded.shape == (128, 168) and padded.dtype == np.int32
    np.testing.assert_array_equal(padded[4:-4, 4:-4], edgels.index_map)
    border = np.ones(padded.shape, dtype=bool)
    border[4:-4, 4:-4] = False
    assert np.all(padded[border] == -1)
    assert not padded.flags.writeable
    assert edgels.padded_index_map(4) is padded and edgels.padded_index_map(2).shape == (124, 164)


def test_detected_edgels_come_with_their_padded_index_map() -> None:
    # The detector builds the map inside the border, so verification's padded map is the same memory.
    edgels = detect_edges(draw_filled_ellipses((120, 160), [Ellipse(80, 60, 30, 20, 0.3)]))
    pad = INDEX_MAP_PAD
    padded = edgels.padded_index_map(pad)
    assert padded.shape == (120 + 2 * pad, 160 + 2 * pad) and padded.flags.c_contiguous
    assert np.shares_memory(padded, edgels.index_map)
    np.testing.assert_array_equal(padded[pad:-pad, pad:-pad], edgels.index_map)
    assert np.all(padded[:pad] == -1) and np.all(padded[:, -pad:] == -1)
    assert not edgels.index_map.flags.writeable


def test_indices_at_reads_the_index_map_up_to_the_border() -> None:
    edgels = detect_edges(draw_filled_ellipses((120, 160), [Ellipse(80, 60, 30, 20, 0.3)]))
    rng = np.random.default_rng(3)
    xs, ys = rng.integers(0, 160, 500), rng.integers(0, 120, 500)
    xs = np.concatenate([xs, [0, 159, 0, 159], edgels.pixels[:, 0]])
    ys = np.concatenate([ys, [0, 0, 119, 119], edgels.pixels[:, 1]])
    np.testing.assert_array_equal(edgels.indices_at(xs, ys), edgels.index_map[ys, xs])
    np.testing.assert_array_equal(edgels.indices_at(edgels.pixels[:, 0], edgels.pixels[:, 1]),
                                  np.arange(len(edgels.pixels)))


def test_constant_image_has_no_edgels() -> None:
    edgels = detect_edges(np.full((480, 640), 77, np.uint8))
    assert len(edgels.positions) == 0
    assert edgels.edge_map.sum() == 0


def test_uint16_and_float_images_give_the_uint8_edgels() -> None:
    img8 = draw_filled_ellipses((240, 320), [Ellipse(160, 120, 50, 30, 0.2)])
    ref = detect_edges(img8).positions
    for img in (img8.astype(np.uint16) * 257, img8.astype(np.float32) / 255.0, img8.astype(np.float64)):
        got = detect_edges(img).positions
        assert got.shape == ref.shape
        assert np.max(np.abs(got - ref)) <= 1e-3


def test_noise_estimate_recovers_the_noise_std() -> None:
    rng = np.random.default_rng(5)
    for sigma in (1.0, 3.0, 8.0):
        img = 120.0 + rng.normal(0.0, sigma, (480, 640))
        assert estimate_noise(img.astype(np.float32)) == pytest.approx(sigma, rel=0.05)


def test_thresholds_follow_the_noise() -> None:
    rng = np.random.default_rng(6)
    clean = draw_filled_ellipses((480, 640), [ELLIPSES[0]])
    noisy = np.clip(clean + rng.normal(0, 12.0, clean.shape), 0, 255).astype(np.uint8)
    params = EdgeParams()
    low_c, high_c = detect_edges(clean, params).thresholds
    low_n, high_n = detect_edges(noisy, params).thresholds
    assert (low_c, high_c) == (params.low_floor, params.high_floor)
    assert high_n > params.high_floor and low_n > params.low_floor
    edgels = detect_edges(noisy, params)
    assert edgels.noise == pytest.approx(12.0, rel=0.05)
    assert high_n / low_n == pytest.approx(params.high_noise_factor / params.low_noise_factor)
    # Far from the ellipse, noise alone passes the thresholds at almost no
    # pixel: at most 1e-4 of the image (measured: 16 of 307200).
    far = conic_distances(ELLIPSES[0], edgels.positions) > 5
    assert far.sum() <= 1e-4 * noisy.size


def test_sigma_scales_with_image_size() -> None:
    params = EdgeParams(blur_sigma=1.0)
    assert effective_sigma(params, (480, 640)) == 1.0
    assert effective_sigma(params, (960, 1280)) == pytest.approx(2.0)
    assert effective_sigma(params, (240, 320)) == 1.0
    assert effective_sigma(EdgeParams(scale_with_size=False), (960, 1280)) == 1.0


def test_scaled_image_gives_scaled_edgels() -> None:
    small = Ellipse(320.0, 240.0, 60.0, 30.0, 0.4)
    big = Ellipse(2 * 320.0 + 0.5, 2 * 240.0 + 0.5, 120.0, 60.0, 0.4)
    e_small = detect_edges(draw_filled_ellipses((480, 640), [small]))
    e_big = detect_edges(draw_filled_ellipses((960, 1280), [big]))
    assert e_big.sigma == pytest.approx(2 * e_small.sigma)
    d = conic_distances(big, e_big.positions)
    assert np.sqrt(np.mean(d * d)) <= 0.15


def test_colour_image_is_rejected() -> None:
    with pytest.raises(InputError, match="grey image"):
        detect_edges(np.zeros((10, 10, 3), np.uint8))


def test_empty_image_is_rejected() -> None:
    with pytest.raises(InputError, match="empty"):
        to_grey_levels(np.zeros((0, 10), np.uint8))


def test_nan_pixels_are_rejected() -> None:
    img = np.zeros((20, 20), np.float32)
    img[3, 4] = np.nan
    with pytest.raises(InputError, match="1 NaN"):
        detect_edges(img)


def test_integer_dtype_other_than_uint8_uint16_is_rejected() -> None:
    with pytest.raises(InputError, match="int32"):
        detect_edges(np.zeros((20, 20), np.int32))


def test_negative_sigma_is_rejected() -> None:
    with pytest.raises(InputError, match="blur_sigma"):
        EdgeParams(blur_sigma=-1.0)


def test_floors_out_of_order_are_rejected() -> None:
    with pytest.raises(InputError, match="low_floor <= high_floor"):
        EdgeParams(low_floor=6.0, high_floor=5.0)


def test_noise_factors_out_of_order_are_rejected() -> None:
    with pytest.raises(InputError, match="low_noise_factor <= high_noise_factor"):
        EdgeParams(low_noise_factor=6.0, high_noise_factor=5.0)


def test_edgels_are_bitwise_the_same_from_any_thread() -> None:
    """Nodes detect in a worker thread; their output must equal the core's."""
    import threading

    img = draw_filled_ellipses((480, 640), ELLIPSES[:2], noise=2.0, seed=4)
    here = detect_edges(img).positions
    there: list[np.ndarray] = []
    worker = threading.Thread(target=lambda: there.append(detect_edges(img).positions))
    worker.start()
    worker.join()
    assert np.array_equal(here, there[0])


def _blurred_clipped(shape: tuple[int, int], ellipses: list[tuple[Ellipse, float]], bg: float, blur: float,
                     noise: float, seed: int = 0) -> np.ndarray:
    """uint8 image of filled ellipses (each with its grey level, painted in order over ``bg``), blurred, then clipped.

    Grey levels may lie outside [0, 255]: the blur sees them as they are,
    and the quantisation clips them, as a camera saturates.
    """
    import cv2

    img = np.full(shape, bg, dtype=np.float64)
    offsets = (np.arange(8) + 0.5) / 8 - 0.5
    for e, level in ellipses:
        c = ellipse_to_matrix(e)
        gx, gy = np.meshgrid((np.arange(shape[1])[:, None] + offsets).ravel(), (np.arange(shape[0])[:, None] + offsets).ravel())
        q = c[0, 0] * gx * gx + 2 * c[0, 1] * gx * gy + c[1, 1] * gy * gy + 2 * c[0, 2] * gx + 2 * c[1, 2] * gy + c[2, 2]
        cover = (q < 0).reshape(shape[0], 8, shape[1], 8).mean(axis=(1, 3))
        img = img * (1 - cover) + level * cover
    img = cv2.GaussianBlur(img, (0, 0), blur)
    img += np.random.default_rng(seed).normal(0.0, noise, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


# A label whose outline is clipped on its bright side (on a saturated patch), and an unclipped one beside it
# (what the blur is measured on), over a mid-grey background.
_CLIPPED = Ellipse(200.3, 240.6, 70.2, 45.1, 0.3)
_PATCH = Ellipse(200.0, 240.0, 150.0, 110.0, 0.0)
_UNCLIPPED = Ellipse(500.4, 230.2, 80.3, 60.4, -0.5)


def _mean_offset(ellipse: Ellipse, edgels) -> float:
    """Mean first-order signed distance (px, positive outside) of the edgels within 1.5 px of ``ellipse``."""
    d = conic_distances(ellipse, edgels.positions)
    return float(np.mean(d[np.abs(d) < 1.5]))


@pytest.mark.slow
@pytest.mark.parametrize(("inside", "patch"), [(120.0, 330.0), (150.0, -90.0)], ids=["clipped-at-255", "clipped-at-0"])
def test_clipped_edges_are_placed_on_the_step(inside: float, patch: float) -> None:
    # Dark inside a saturated bright patch, and bright inside a patch crushed to black: without the
    # clipped-edge model the edge moves toward its unclipped side, the inside, by half a px.
    image = _blurred_clipped((480, 640), [(_PATCH, patch), (_CLIPPED, inside), (_UNCLIPPED, 200.0)], 100.0,
                             blur=1.0, noise=1.0)
    shifted = _mean_offset(_CLIPPED, detect_edges(image, EdgeParams(clip_aware=False)))
    placed = _mean_offset(_CLIPPED, detect_edges(image))
    assert shifted <= -0.4
    # Left: the smoothing's own pull toward the centre of curvature (up to 0.06 px at these radii, which
    # the detector corrects later), the blur scale's error and the fit's noise.
    assert abs(placed) <= 0.15


def test_edges_without_clipped_pixels_do_not_move() -> None:
    image = draw_filled_ellipses((480, 640), ELLIPSES[:1], noise=2.0)
    assert image.max() < 255 and image.min() > 0
    np.testing.assert_array_equal(detect_edges(image).positions, detect_edges(image, EdgeParams(clip_aware=False)).positions)


def test_clipped_edges_stay_where_no_unclipped_edge_shows_the_blur() -> None:
    # Only the clipped outline on a saturated surround: the blur cannot be measured, so its edgels keep
    # their parabolic positions.
    image = _blurred_clipped((480, 640), [(_CLIPPED, 120.0)], 330.0, blur=1.0, noise=1.0)
    np.testing.assert_array_equal(detect_edges(image).positions, detect_edges(image, EdgeParams(clip_aware=False)).positions)


def _clipped_step_edgels(patch: float) -> tuple[np.ndarray, np.ndarray]:
    """Signed distances (px) from ``_CLIPPED`` of the edgels within 1.5 px of it, and which are reliable, with
    the step from 120 grey levels to ``patch`` clipped at 255."""
    image = _blurred_clipped((480, 640), [(_PATCH, patch), (_CLIPPED, 120.0), (_UNCLIPPED, 200.0)], 100.0,
                             blur=1.0, noise=1.0)
    edgels = detect_edges(image)
    d = conic_distances(_CLIPPED, edgels.positions)
    on = np.abs(d) < 1.5
    return d[on], edgels.reliable[on]


@pytest.mark.slow
@pytest.mark.parametrize("patch", [330.0, 600.0], ids=["clipped-past-its-middle", "clipped-a-quarter-up"])
def test_a_step_with_its_lower_quarter_unclipped_is_placed_by_its_clipped_model(patch: float) -> None:
    # From 120 grey levels to 330 the clip at 255 leaves 64 % of the step, to 600 28 %: the clipped
    # samples bound the step's far side, the unclipped ones fix its centre.  Parabolic positions are
    # 0.56 and 1.25 px inside.
    d, reliable = _clipped_step_edgels(patch)
    assert np.mean(reliable) >= 0.65
    assert abs(np.mean(d[reliable])) <= 0.15
    assert np.sqrt(np.mean(d[reliable] ** 2)) <= 0.25


@pytest.mark.slow
def test_a_step_clipped_near_its_foot_is_mostly_unreliable() -> None:
    # To 1000 grey levels, 15 % of the step below the clip: little more than its foot, which a step of
    # another height and centre fits about as well.
    _, reliable = _clipped_step_edgels(1000.0)
    assert np.mean(reliable) <= 0.55


def test_edgels_without_clipped_pixels_are_all_reliable() -> None:
    assert detect_edges(draw_filled_ellipses((480, 640), ELLIPSES[:1], noise=2.0)).reliable is None


@pytest.mark.slow
def test_the_blur_of_a_busy_frame_is_measured_on_a_larger_sample_and_its_clipped_label_placed(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Frame 1 of the lighting class, seed 9: pair_13 (b = 15.6 px) lies inside a highlight that clips its
    card at 255 grey levels all round, over clutter whose strong edges mostly reach a second edge within
    a profile, so that the first sample of unclipped edgels holds fewer clean steps than the blur scale
    needs.  The larger sample measures it and the clipped outlines are placed by the step fit: both fitted
    ellipses within 0.25 px (RMS distance of the true ellipse's points) of the renderer's; with the first
    sample alone the clipped edgels keep their parabolic positions and the fits are 0.35 px off or more."""
    frame = scene_class("lighting").render(9, 1)
    truths = frame.truth.card("pair_13").conics

    def errors() -> list[float]:
        conics = detect_conics(frame.image, SCENE_INTRINSICS).exact
        return [min(conic_distance_px(t.image_conic, c.matrix, t.ellipse) for c in conics) for t in truths]

    assert max(errors()) <= 0.25
    monkeypatch.setattr(edges, "_SCALE_SAMPLES", edges._SCALE_SAMPLES[:1])
    assert min(errors()) >= 0.35


@pytest.mark.slow
@pytest.mark.parametrize(("seed", "index", "label"), [(5, 31, "pair_02"), (9, 27, "pair_07")])
def test_clipped_outlines_under_a_highlight_are_placed_by_the_clipped_step(seed: int, index: int, label: str) -> None:
    """Lighting-class frames whose label sits in a specular highlight: its card is clipped at 255 grey
    levels round most of both outlines, and the highlight's flank makes the dark inside rise toward each
    edge by several grey levels per px.  Placed by the clipped step, both fitted ellipses lie within
    0.25 px (RMS distance of the true ellipse's points) of the renderer's (measured 0.12-0.20 px; the
    flank the flat step leaves out is the rest); at their parabolic positions (no ``clip_aware``) both
    are 0.35 px off or more (measured 0.37-0.53 px)."""
    frame = scene_class("lighting").render(seed, index)
    truths = frame.truth.card(label).conics

    def errors(clip_aware: bool) -> list[float]:
        params = DetectorParams()
        params = replace(params, edges=replace(params.edges, clip_aware=clip_aware))
        conics = detect_conics(frame.image, SCENE_INTRINSICS, params).exact
        return [min(conic_distance_px(t.image_conic, c.matrix, t.ellipse) for c in conics) for t in truths]

    assert max(errors(True)) <= 0.25
    assert min(errors(False)) >= 0.35

