"""Edgel chains: linking, thinning, drop-out repair, corners, straightness."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from invariant_recognition.conic import Ellipse
from invariant_recognition.detection.curves import (
    CurveParams,
    is_straight,
    line_rms,
    link_edgels,
    repair_dropouts,
    split_at_corners,
    split_many_at_corners,
    thin_edges,
    turning_angles,
)
from invariant_recognition.detection.edges import Edgels, detect_edges
from invariant_recognition.errors import InputError

from _drawn_ellipses import conic_distances, draw_filled_ellipses


def _drop_edgels(edgels: Edgels, keep: np.ndarray) -> Edgels:
    """``edgels`` with only the edgels where ``keep`` is True (index map rebuilt)."""
    index_map = np.full(edgels.index_map.shape, -1, np.int32)
    pixels = edgels.pixels[keep]
    index_map[pixels[:, 1], pixels[:, 0]] = np.arange(len(pixels), dtype=np.int32)
    return dataclasses.replace(
        edgels,
        positions=edgels.positions[keep],
        pixels=pixels,
        normals=edgels.normals[keep],
        magnitude=edgels.magnitude[keep],
        index_map=index_map,
    )


def _components(mask: np.ndarray) -> int:
    count, _ = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    return count - 1


def test_closed_ellipse_is_one_closed_ordered_chain() -> None:
    ellipse = Ellipse(320.3, 240.7, 60.2, 30.1, 0.4)
    edgels = detect_edges(draw_filled_ellipses((480, 640), [ellipse]))
    chains = link_edgels(edgels)
    assert len(chains) == 1
    assert bool(chains.closed[0])
    chain = chains.chain(0)
    # Thinning drops only the redundant staircase pixels (measured: 262 of 341).
    assert len(chain) >= 0.75 * len(edgels.positions)
    assert len(np.unique(chain)) == len(chain)
    pts = edgels.positions[chain]
    steps = np.linalg.norm(np.diff(np.vstack([pts, pts[:1]]), axis=0), axis=1)
    assert steps.max() <= 2.0
    # Ordered along the curve: the polar angle about the centre moves one way.
    ang = np.unwrap(np.arctan2(pts[:, 1] - ellipse.cy, pts[:, 0] - ellipse.cx))
    assert abs(ang[-1] - ang[0]) == pytest.approx(2 * math.pi, abs=0.1)
    assert np.all(np.sign(np.diff(ang)) == np.sign(ang[-1] - ang[0]))


def test_unreliable_edgels_link_but_are_left_out_of_the_chain() -> None:
    ellipse = Ellipse(320.3, 240.7, 60.2, 30.1, 0.4)
    edgels = detect_edges(draw_filled_ellipses((480, 640), [ellipse]))
    whole = link_edgels(edgels).chain(0)
    # Every third edgel of one quarter of the outline unreliable: the outline is still one closed chain.
    reliable = np.ones(len(edgels.positions), dtype=bool)
    quarter = whole[: len(whole) // 4]
    reliable[quarter[::3]] = False
    chains = link_edgels(dataclasses.replace(edgels, reliable=reliable))
    assert len(chains) == 1
    assert bool(chains.closed[0])
    np.testing.assert_array_equal(chains.chain(0), whole[reliable[whole]])


def test_two_ellipses_give_two_chains_that_carry_sub_pixel_edgels() -> None:
    e1, e2 = Ellipse(160.0, 120.0, 50.0, 30.0, 0.2), Ellipse(460.0, 300.0, 40.0, 25.0, -0.7)
    edgels = detect_edges(draw_filled_ellipses((480, 640), [e1, e2]))
    chains = link_edgels(edgels)
    assert len(chains) == 2 and chains.closed.all()
    for k in range(2):
        pts = edgels.positions[chains.chain(k)]
        truth = e1 if pts[:, 0].mean() < 320 else e2
        d = conic_distances(truth, pts)
        assert np.sqrt(np.mean(d * d)) <= 0.12


def test_curve_leaving_the_image_is_one_open_chain() -> None:
    # Only the left part of this ellipse is inside the image.
    ellipse = Ellipse(300.0, 120.0, 120.0, 80.0, 0.0)
    edgels = detect_edges(draw_filled_ellipses((240, 320), [ellipse]))
    chains = link_edgels(edgels)
    assert len(chains) == 1
    assert not chains.closed[0]
    pts = edgels.positions[chains.chain(0)]
    # Its two ends are where the ellipse meets the image border, x = 318.
    assert pts[0, 0] >= 315 and pts[-1, 0] >= 315
    assert np.linalg.norm(np.diff(pts, axis=0), axis=1).max() <= 2.0


def test_single_pixel_dropout_is_repaired() -> None:
    ellipse = Ellipse(320.0, 240.0, 60.0, 40.0, 0.3)
    edgels = detect_edges(draw_filled_ellipses((480, 640), [ellipse]))
    chain = link_edgels(edgels).chain(0)
    keep = np.ones(len(edgels.positions), bool)
    keep[chain[len(chain) // 3]] = False  # one pixel out of the middle of the curve
    gapped = _drop_edgels(edgels, keep)
    without = link_edgels(gapped, CurveParams(repair_gaps=False))
    repaired = link_edgels(gapped)
    assert len(without) == 1 and not without.closed[0]
    assert len(repaired) == 1 and repaired.closed[0]
    assert len(repaired.chain(0)) == len(chain) - 1


def test_repair_fills_only_gaps_between_curve_ends() -> None:
    edge = np.zeros((20, 30), np.uint8)
    edge[5, 2:10] = 1
    edge[5, 11:20] = 1  # one-pixel gap at x = 10
    edge[12, 2:10] = 1
    edge[12, 13:20] = 1  # three-pixel gap: left alone
    out = repair_dropouts(edge)
    assert out[5, 10] == 1
    assert out[12, 10:13].sum() == 0
    assert (out - edge).sum() == 1


def test_thinning_keeps_curves_connected_and_one_pixel_wide() -> None:
    edge = np.zeros((40, 40), np.uint8)
    for k in range(30):  # a two-pixel-wide 4-connected diagonal staircase
        edge[5 + k, 5 + k] = 1
        edge[5 + k, 6 + k] = 1
    thin = thin_edges(edge)
    assert _components(thin) == _components(edge) == 1
    ys, xs = np.nonzero(thin)
    neighbours = cv2.filter2D(thin, cv2.CV_8U, np.ones((3, 3), np.float32), borderType=cv2.BORDER_CONSTANT) - thin
    # Interior pixels have exactly two 8-neighbours, the two ends one each.
    counts = neighbours[ys, xs]
    assert np.sum(counts == 1) == 2 and np.all((counts == 1) | (counts == 2))
    assert thin[5, 5] or thin[5, 6]
    assert thin[34, 34] or thin[34, 35]


def test_turning_angle_of_a_circle_is_span_over_radius() -> None:
    r, span = 40.0, 4
    t = np.linspace(0, 2 * math.pi, 800, endpoint=False)
    pts = np.column_stack([r * np.cos(t), r * np.sin(t)])
    step = 2 * r * math.sin(math.pi / 800)  # chord between consecutive points
    angles = turning_angles(pts, True, span)
    assert np.allclose(angles, span * step / r, rtol=1e-3)
    open_angles = turning_angles(pts, False, span)
    assert open_angles[0] == 0.0 and open_angles[-1] == 0.0


def _square(side: int, start: tuple[int, int] = (10, 10)) -> np.ndarray:
    x0, y0 = start
    top = [(x0 + i, y0) for i in range(side)]
    right = [(x0 + side, y0 + i) for i in range(side)]
    bottom = [(x0 + side - i, y0 + side) for i in range(side)]
    left = [(x0, y0 + side - i) for i in range(side)]
    return np.array(top + right + bottom + left, dtype=float)


def test_square_breaks_into_its_four_sides() -> None:
    pts = np.roll(_square(40), 7, axis=0)  # start part-way along a side
    pieces = split_at_corners(pts, True)
    assert len(pieces) == 4
    for piece in pieces:
        seg = pts[piece]
        assert line_rms(seg) < 1e-9
        assert len(piece) >= 40 - 2 * 4
    open_pieces = split_at_corners(_square(40)[:100], False)
    assert len(open_pieces) == 3


def test_smooth_ellipse_is_not_broken() -> None:
    ellipse = Ellipse(320.0, 240.0, 60.0, 30.0, 0.4)
    edgels = detect_edges(draw_filled_ellipses((480, 640), [ellipse]))
    chains = link_edgels(edgels)
    pieces = split_at_corners(edgels.pixels[chains.chain(0)], True)
    assert len(pieces) == 1 and len(pieces[0]) == len(chains.chain(0))


def test_straight_edge_is_straight_and_an_arc_is_not() -> None:
    img = np.full((120, 160), 50, np.uint8)
    img[:, 80:] = 200
    edgels = detect_edges(img)
    chains = link_edgels(edgels)
    pts = edgels.positions[chains.chain(int(np.argmax(chains.lengths())))]
    assert line_rms(pts) < 0.05
    assert is_straight(pts)
    t = np.linspace(0, math.radians(40), 50)
    arc = np.column_stack([100 * np.cos(t), 100 * np.sin(t)])  # sagitta 6 px
    assert line_rms(arc) > 1.0
    assert not is_straight(arc)


def test_short_min_length_is_rejected() -> None:
    with pytest.raises(InputError, match="min_length"):
        CurveParams(min_length=4)


def test_corner_angle_out_of_range_is_rejected() -> None:
    with pytest.raises(InputError, match="corner_angle_deg"):
        CurveParams(corner_angle_deg=180.0)


def test_zero_corner_span_is_rejected() -> None:
    with pytest.raises(InputError, match="corner_span"):
        CurveParams(corner_span=0)


def test_negative_straight_rms_is_rejected() -> None:
    with pytest.raises(InputError, match="straight_rms"):
        CurveParams(straight_rms=-0.1)


def test_many_chains_split_as_one_at_a_time() -> None:
    square = np.roll(_square(40), 7, axis=0)
    t = np.linspace(0, 2 * math.pi, 300, endpoint=False)
    ellipse = np.column_stack([200 + 60 * np.cos(t), 200 + 30 * np.sin(t)]).round()
    open_square = _square(30)[:80]
    chains = [square, ellipse, open_square]
    closed = np.array([True, True, False])
    offsets = np.concatenate([[0], np.cumsum([len(c) for c in chains])])
    many = split_many_at_corners(np.vstack(chains), offsets, closed)
    for pts, is_closed, pieces in zip(chains, closed, many):
        single = split_at_corners(pts, bool(is_closed))
        assert [p.tolist() for p in pieces] == [p.tolist() for p in single]


def test_no_edgel_is_in_two_chains_on_a_cluttered_render() -> None:
    """Frame 27 of bench_detection's scenes: a run that closes on itself and
    also touches another run's end was walked into twice when joining, so
    395 of its edgels sat in two chains (found while speeding up the
    detector); every edgel is in at most one chain."""
    from invariant_recognition.camera import Intrinsics
    from invariant_recognition.render import LABEL_NAMES, ClutterBackground, RenderSettings, render_frame, still_scenes

    intr = Intrinsics(640, 480, np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]]))
    scenes = still_scenes(list(LABEL_NAMES), intr, 28, 11, per_frame=(1, 3), slant_max_deg=70.0, distance_m=(0.35, 0.8))
    settings = RenderSettings(supersampling=4, blur_sigma_px=0.7, noise_sigma=2.0)
    frame = render_frame(intr, scenes[27], settings, ClutterBackground(seed=11 * 1000 + 27), seed=27, index=27)
    edgels = detect_edges(frame.image)
    chains = link_edgels(edgels)
    assert len(chains) > 20
    assert len(np.unique(chains.edgel_index)) == len(chains.edgel_index)
    # Nothing is lost either: the chains hold most edgels, the rest being
    # thinned-away staircase pixels (measured: 6203 of 7825).
    assert len(chains.edgel_index) >= 0.75 * len(edgels.positions)
