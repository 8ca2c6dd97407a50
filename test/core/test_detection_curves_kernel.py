"""The compiled curve-linking kernel (``_kernels/curve_links.cpp``) against the Python reference.

The kernel keeps the same first visits, joins the same run ends and walks
the joined runs in the same order as ``curves._first_visit_runs`` and
``curves._join_touching_runs``, so the chains are the same integers,
compared exactly; what linking itself must give (closed loops, repaired
drop-outs, no edgel in two chains) is checked in ``test_detection_curves.py``
on the default path.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from invariant_recognition import _curve_kernel as kernel
from invariant_recognition.camera import Intrinsics
from invariant_recognition.detection import curves
from invariant_recognition.detection.curves import kernel_available, link_edgels, use_compiled_kernel
from invariant_recognition.detection.edges import detect_edges
from invariant_recognition.render import LABEL_NAMES, ClutterBackground, RenderSettings, render_frame, still_scenes

INTR = Intrinsics(640, 480, np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]]))


def _cluttered_frames(count: int) -> list[np.ndarray]:
    scenes = still_scenes(list(LABEL_NAMES), INTR, count, 5, per_frame=(1, 3), slant_max_deg=70.0,
                          distance_m=(0.35, 0.8))
    settings = RenderSettings(supersampling=2, blur_sigma_px=0.7, noise_sigma=2.0)
    return [render_frame(INTR, scene, settings, ClutterBackground(seed=5000 + i), seed=i, index=i).image
            for i, scene in enumerate(scenes)]


def test_the_kernel_is_built() -> None:
    assert kernel_available()


def test_chains_equal_the_reference_on_cluttered_renders() -> None:
    for image in _cluttered_frames(3):
        edgels = detect_edges(image)
        got = link_edgels(edgels)
        with use_compiled_kernel(False):
            want = link_edgels(edgels)
        assert len(want) > 20  # clutter: many runs, joins and loops
        assert want.closed.any() and not want.closed.all()
        np.testing.assert_array_equal(got.edgel_index, want.edgel_index)
        np.testing.assert_array_equal(got.offsets, want.offsets)
        np.testing.assert_array_equal(got.closed, want.closed)


def _reference_runs(edge_map: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    with use_compiled_kernel(False):
        return curves._linked_runs(edge_map)


def test_runs_equal_the_reference_on_random_maps() -> None:
    """Random sparse maps: one-pixel runs, shared end pixels, ends touching several others."""
    rng = np.random.default_rng(4)
    for density in (0.05, 0.2, 0.4):
        edge_map = np.pad((rng.random((60, 80)) < density).astype(np.uint8), 1)
        got = curves._linked_runs(edge_map)
        want = _reference_runs(edge_map)
        assert len(want.lengths) > 10
        for a, b in zip(got, want):
            np.testing.assert_array_equal(a, b)


def test_empty_map_has_no_runs() -> None:
    got = curves._linked_runs(np.zeros((10, 12), dtype=np.uint8))
    assert got.pixels.shape == (0, 2) and len(got.lengths) == 0 and len(got.closed) == 0


def _contours(edge_map: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    contours, _ = cv2.findContours(edge_map, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    return np.concatenate(contours).reshape(-1, 2), np.array([len(c) for c in contours], dtype=np.int64)


def _ring_map() -> np.ndarray:
    edge_map = np.zeros((20, 20), dtype=np.uint8)
    cv2.circle(edge_map, (10, 10), 6, 1, 1)
    return edge_map


def test_points_outside_the_map_are_rejected() -> None:
    pts, lengths = _contours(_ring_map())
    with pytest.raises(ValueError, match="inside the map"):
        kernel.link_runs(pts, lengths, 10, 20)


def test_lengths_that_do_not_add_up_are_rejected() -> None:
    pts, lengths = _contours(_ring_map())
    with pytest.raises(ValueError, match="add up"):
        kernel.link_runs(pts, lengths + 1, 20, 20)


def test_negative_lengths_are_rejected() -> None:
    pts, lengths = _contours(_ring_map())
    with pytest.raises(ValueError, match=">= 0"):
        kernel.link_runs(pts, np.concatenate([lengths, [-1, 1]]), 20, 20)


def test_points_of_the_wrong_shape_are_rejected() -> None:
    pts, lengths = _contours(_ring_map())
    with pytest.raises(ValueError, match=r"\(n, 2\)"):
        kernel.link_runs(pts.ravel(), lengths, 20, 20)


def test_an_empty_map_size_is_rejected() -> None:
    pts, lengths = _contours(_ring_map())
    with pytest.raises(ValueError, match="> 0 px"):
        kernel.link_runs(pts, lengths, 0, 20)


def test_thinning_equals_the_reference_on_random_maps() -> None:
    """Random blobs and staircases: the same pixels are removed as by the numpy passes."""
    rng = np.random.default_rng(6)
    for density in (0.1, 0.3, 0.5, 0.7):
        edge_map = (rng.random((50, 70)) < density).astype(np.uint8)
        got = curves.thin_edges(edge_map)
        with use_compiled_kernel(False):
            want = curves.thin_edges(edge_map)
        assert 0 < want.sum() < edge_map.sum()
        np.testing.assert_array_equal(got, want)


def test_thinning_pixels_on_the_border_are_rejected() -> None:
    pad = np.zeros((6, 6), dtype=np.uint8)
    pad[0, 2] = 1
    with pytest.raises(ValueError, match="off its border"):
        kernel.thin(pad, np.array([2], dtype=np.int64), 2, curves._ring_offsets(6).astype(np.int64), curves._REMOVABLE)


def test_thinning_with_a_short_ring_is_rejected() -> None:
    pad = np.zeros((6, 6), dtype=np.uint8)
    with pytest.raises(ValueError, match="8 offsets"):
        kernel.thin(pad, np.zeros(0, dtype=np.int64), 2, np.zeros(7, dtype=np.int64), curves._REMOVABLE)


def test_thinning_with_a_short_table_is_rejected() -> None:
    pad = np.zeros((6, 6), dtype=np.uint8)
    with pytest.raises(ValueError, match="256 codes"):
        kernel.thin(pad, np.zeros(0, dtype=np.int64), 2, curves._ring_offsets(6).astype(np.int64), np.zeros(255, bool))


def _repaired(pad: np.ndarray, compiled: bool) -> tuple[np.ndarray, np.ndarray]:
    """The padded map after ``_repair_padded`` and the pixel list it returns, on one path."""
    pad = pad.copy()
    with use_compiled_kernel(compiled):
        lin = curves._repair_padded(pad, np.flatnonzero(pad))
    return pad, lin


def test_repair_equals_the_reference_on_random_maps() -> None:
    """Random sparse maps: many ends two pixels apart, pixels between two pairs of ends, ends at the border."""
    rng = np.random.default_rng(8)
    for density in (0.03, 0.1, 0.25):
        pad = np.pad((rng.random((60, 80)) < density).astype(np.uint8), 1)
        got_map, got = _repaired(pad, True)
        want_map, want = _repaired(pad, False)
        assert len(want) > np.count_nonzero(pad)  # some drop-outs filled
        np.testing.assert_array_equal(got, want)  # the same pixels in the same order, repeats included
        np.testing.assert_array_equal(got_map, want_map)


def test_repair_equals_the_reference_on_cluttered_renders() -> None:
    filled = 0
    for image in _cluttered_frames(3):
        edge_map = np.zeros(image.shape, dtype=np.uint8)
        pixels = detect_edges(image).pixels
        edge_map[pixels[:, 1], pixels[:, 0]] = 1
        pad = np.pad(edge_map, 1)
        got_map, got = _repaired(pad, True)
        want_map, want = _repaired(pad, False)
        filled += len(want) - len(pixels)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(got_map, want_map)
    assert filled > 0  # some drop-outs in the clutter


def test_repair_fills_the_gap_between_two_ends() -> None:
    pad = np.zeros((7, 12), dtype=np.uint8)
    pad[3, 1:5] = 1
    pad[3, 6:10] = 1  # a one-pixel drop-out at column 5
    got_map, got = _repaired(pad, True)
    assert got_map[3, 5] == 1 and got_map.sum() == 9
    assert got.tolist()[-1] == 3 * 12 + 5


def test_repair_pixels_on_the_border_are_rejected() -> None:
    pad = np.zeros((6, 6), dtype=np.uint8)
    pad[2, 0] = 1
    with pytest.raises(ValueError, match="off its border"):
        kernel.repair(pad, np.array([12], dtype=np.int64), curves._ring_offsets(6).astype(np.int64))
