"""The renderer draws what its ground truth says, to sub-pixel accuracy.

Edges are measured on clean renders (no noise, no blur) by the gradient
maximum along the ground-truth conic's normals (see ``_render_edges``); the
measurement's own bias (Gaussian smoothing of a curved edge) stays below
0.05 px for the curvature radii used here (>= 20 px).
"""

from __future__ import annotations

import numpy as np
import pytest

from invariant_recognition.camera import Intrinsics
from invariant_recognition.conic import algebraic_residuals, sample_ellipse
from invariant_recognition.render import (
    Placement,
    RenderSettings,
    UniformBackground,
    catalogue_item,
    plane_homography,
    pose_from_plane_angles,
    render_frame,
)

from _render_edges import conic_normals, edge_offsets

K = np.array([[520.0, 0.0, 319.5], [0.0, 520.0, 239.5], [0.0, 0.0, 1.0]])
#: Edge positions must lie within this distance of the ground truth, px.
EDGE_TOL_PX = 0.3

DISTORTIONS = {
    "none": Intrinsics(640, 480, K),
    "plumb_bob": Intrinsics(640, 480, K, np.array([-0.28, 0.09, 0.001, -0.0008, 0.0])),
    "rational_polynomial": Intrinsics(
        640, 480, K, np.array([-0.2, 0.05, 0.0005, 0.0005, 0.0, 0.02, 0.0, 0.0]), "rational_polynomial"),
    "equidistant": Intrinsics(640, 480, K, np.array([0.08, -0.02, 0.01, 0.0]), "equidistant"),
}


def _render(intr: Intrinsics, name: str, slant: float, tilt: float, spin: float, t: list[float]):
    pose = pose_from_plane_angles(slant, tilt, spin, t)
    return render_frame(intr, [Placement(catalogue_item(name), pose)], RenderSettings(), UniformBackground((60, 60, 60)))


def _conic_edge_offsets(frame, intr: Intrinsics, count: int = 120) -> np.ndarray:
    out = []
    for conic in frame.truth.cards[0].conics:
        pts = sample_ellipse(conic.ellipse, count)
        normals = conic_normals(conic.image_conic, pts)
        # Through the lens: distorted points, normals carried by the distortion.
        ahead, behind = intr.distort_points(pts + 0.25 * normals), intr.distort_points(pts - 0.25 * normals)
        seen_normals = (ahead - behind) / np.linalg.norm(ahead - behind, axis=1, keepdims=True)
        out.append(edge_offsets(frame.image, intr.distort_points(pts), seen_normals))
    return np.concatenate(out)


@pytest.mark.parametrize(("name", "slant", "tilt", "spin", "t"), [
    ("ring_01", 0.0, 0.0, 0.0, [0.0, 0.0, 0.4]),
    ("ring_01", 45.0, 30.0, 10.0, [0.02, -0.01, 0.35]),
    ("pair_03", 35.0, -120.0, 70.0, [-0.03, 0.02, 0.4]),
])
def test_rendered_edges_lie_on_ground_truth_conics(name, slant, tilt, spin, t) -> None:
    intr = DISTORTIONS["none"]
    offsets = _conic_edge_offsets(_render(intr, name, slant, tilt, spin, t), intr)
    assert np.max(np.abs(offsets)) < EDGE_TOL_PX
    assert abs(np.mean(offsets)) < 0.1


@pytest.mark.parametrize("model", ["plumb_bob", "rational_polynomial", "equidistant"])
def test_distorted_edges_lie_on_distorted_ground_truth_conics(model: str) -> None:
    intr = DISTORTIONS[model]
    # Off-centre, where the lens bends the curves by several pixels.
    frame = _render(intr, "ring_01", 30.0, 150.0, 0.0, [0.085, 0.05, 0.38])
    conic = frame.truth.cards[0].conics[0]
    pts = sample_ellipse(conic.ellipse, 60)
    assert np.max(np.linalg.norm(intr.distort_points(pts) - pts, axis=1)) > 3.0  # the lens matters here
    offsets = _conic_edge_offsets(frame, intr)
    assert np.max(np.abs(offsets)) < EDGE_TOL_PX


def test_homography_maps_card_corners_to_where_they_are_drawn() -> None:
    intr = DISTORTIONS["none"]
    card = catalogue_item("ring_01")
    pose = pose_from_plane_angles(35.0, 60.0, 20.0, [0.01, 0.015, 0.35])
    frame = render_frame(intr, [Placement(card, pose)], RenderSettings(), UniformBackground((40, 40, 40)))
    hom = frame.truth.cards[0].homography
    np.testing.assert_allclose(hom, plane_homography(K, pose), rtol=1e-12)
    corners_mm = card.corners_mm()
    lines = []
    for p, q in zip(corners_mm, np.roll(corners_mm, -1, axis=0)):
        s = np.linspace(0.15, 0.85, 15)[:, None]
        side = p + s * (q - p)
        img = np.column_stack([side, np.ones(len(side))]) @ hom.T
        img = img[:, :2] / img[:, 2:3]
        direction = img[-1] - img[0]
        normal = np.array([direction[1], -direction[0]]) / np.linalg.norm(direction)
        offsets = edge_offsets(frame.image, img, np.broadcast_to(normal, img.shape))
        assert np.max(np.abs(offsets)) < EDGE_TOL_PX
        found = img + offsets[:, None] * normal
        centre = found.mean(axis=0)
        _, _, vt = np.linalg.svd(found - centre)
        lines.append(np.cross([*centre, 1.0], [*(centre + vt[0]), 1.0]))
    for k in range(4):
        corner = np.cross(lines[k - 1], lines[k])
        measured = corner[:2] / corner[2]
        np.testing.assert_allclose(measured, frame.truth.cards[0].corners_px[k], atol=0.2)


def test_ground_truth_image_conics_are_the_projected_plane_conics() -> None:
    intr = DISTORTIONS["none"]
    frame = _render(intr, "pair_07", 50.0, 80.0, 200.0, [0.0, 0.01, 0.45])
    card_truth = frame.truth.cards[0]
    card = catalogue_item("pair_07")
    for edge, conic in zip(card.edges(), card_truth.conics):
        img = np.column_stack([edge.points, np.ones(len(edge.points))]) @ card_truth.homography.T
        img = img[:, :2] / img[:, 2:3]
        assert np.linalg.norm(conic.image_conic) == pytest.approx(1.0)
        # Geometric distance ~ algebraic residual / |gradient|.
        grad = np.linalg.norm(2 * (np.column_stack([img, np.ones(len(img))]) @ conic.image_conic)[:, :2], axis=1)
        assert np.max(np.abs(algebraic_residuals(conic.image_conic, img)) / grad) < 1e-6
        on_ellipse = sample_ellipse(conic.ellipse, 50)
        assert np.max(np.abs(algebraic_residuals(conic.image_conic, on_ellipse))) < 1e-9
        centre = np.array([conic.ellipse.cx, conic.ellipse.cy, 1.0])
        assert centre @ conic.image_conic @ centre < 0  # negative inside
