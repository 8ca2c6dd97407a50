"""Back-projection score and least-squares refinement of a plane pose (pose.backprojection)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _pose_scenes import MM, K, random_pose

from invariant_recognition.conic import Ellipse, ellipse_to_matrix, matrix_to_ellipse, sample_ellipse, transform_conic
from invariant_recognition.errors import GeometryError
from invariant_recognition.pose import backprojection, homography_from_pose, rotation_angle
from invariant_recognition.pose.backprojection import (
    EDGE_TRUNCATION_PX,
    BackProjection,
    ellipse_distances,
    refine_and_score_pose,
    refine_pose,
    refine_pose_converged,
    sampson_distances,
    score_pose,
    score_poses,
    score_poses_with_starts,
)

MODEL_MM = (ellipse_to_matrix(Ellipse(0, 0, 40, 25, 0.2)), ellipse_to_matrix(Ellipse(70, 10, 20, 15, 1.0)))
MODEL_M = tuple(transform_conic(c, np.diag([MM, MM, 1.0])) for c in MODEL_MM)


def _scene(seed: int) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    rot, trans = random_pose(np.random.default_rng(seed), max_slant_deg=60.0, distance=(0.3, 0.8))
    hom = homography_from_pose(K, rot, trans, scale=MM)
    return rot, trans, [transform_conic(c, hom) for c in MODEL_MM]


def test_sampson_distance_of_a_point_off_a_circle() -> None:
    circle = np.diag([1.0, 1.0, -100.0])  # radius 10 about the origin
    # (12, 0): value 144 - 100 = 44, gradient 2 * 12 = 24: 11 / 6; (0, 8): -36 / 16.
    got = sampson_distances(circle, np.array([[12.0, 0.0], [0.0, -10.0], [0.0, 8.0]]))
    np.testing.assert_allclose(got, [11 / 6, 0.0, -36 / 16], rtol=1e-14)


@pytest.mark.parametrize("ratio", [1.0, 0.3, 0.02], ids=["circle", "ellipse", "thin"])
def test_orthogonal_distance_matches_a_dense_search(ratio: float) -> None:
    ellipse = Ellipse(3.0, -2.0, 20.0, 20.0 * ratio, 0.7)
    rng = np.random.default_rng(34)
    points = np.array([3.0, -2.0]) + rng.normal(0.0, 15.0, (120, 2))
    dense = sample_ellipse(ellipse, 60_000)
    nearest = np.min(np.linalg.norm(points[:, None, :] - dense[None, :, :], axis=2), axis=1)
    got = ellipse_distances(ellipse, points)
    # No sample is nearer than the foot point; the nearest sample overshoots the
    # true distance d by at most about spacing^2 (1 / d + max curvature) / 4.
    spacing = 2 * math.pi * ellipse.a / len(dense)
    bound = spacing**2 * (1 / np.abs(got) + ellipse.a / ellipse.b**2) / 4
    assert np.all(np.abs(got) <= nearest + 1e-9)
    assert np.all(nearest - np.abs(got) <= bound)
    inside = np.einsum("ij,jk,ik->i", np.column_stack([points, np.ones(120)]), ellipse_to_matrix(ellipse),
                       np.column_stack([points, np.ones(120)])) < 0
    assert np.all((got < 0) == inside)


@pytest.mark.parametrize("ratio", [1.0, 0.3, 0.02, 1 / 300])
def test_foot_point_iteration_stops_at_the_converged_root(ratio: float, monkeypatch) -> None:
    # The Newton loop stops after a step of 1e-7 relative: the root is then as good as when
    # iterated to its fixed point (cold, and warm from 1e-3 away), to 2e-14 relative.
    rng = np.random.default_rng(35)
    u, v = np.abs(rng.normal(0.0, 25.0, (2, 4000)))
    u[:40], v[40:80] = 0.0, 0.0
    got, *_, root = backprojection._foot_points(u, v, 20.0, 20.0 * ratio)
    warm, *_, warm_root = backprojection._foot_points(u, v, 20.0, 20.0 * ratio,
                                                       root * (1 + rng.normal(0.0, 1e-3, len(root))))
    monkeypatch.setattr(backprojection, "_FOOT_STEP_TOL", 0.0)
    monkeypatch.setattr(backprojection, "_FOOT_ITERATIONS", 200)
    ref, *_, ref_root = backprojection._foot_points(u, v, 20.0, 20.0 * ratio)
    for found, found_root in ((got, root), (warm, warm_root)):
        np.testing.assert_allclose(found_root, ref_root, rtol=2e-14)
        np.testing.assert_allclose(found, ref, rtol=0, atol=1e-13)


def test_orthogonal_distance_at_the_centre_and_on_the_axes() -> None:
    ellipse = Ellipse(0.0, 0.0, 5.0, 2.0, 0.0)
    got = ellipse_distances(ellipse, np.array([[0.0, 0.0], [7.0, 0.0], [0.0, -3.0], [1.0, 0.0]]))
    # Inside on the major axis, near the centre, the nearest point is on the minor axis' end.
    np.testing.assert_allclose(got[:3], [-2.0, 2.0, 1.0], atol=1e-12)
    # (1, 0): the foot point is at x = a^2 u / (a^2 - b^2) = 25 / 21 with y = b sqrt(1 - (x/a)^2).
    foot_x = 25.0 / 21.0
    foot_y = 2.0 * math.sqrt(1 - (foot_x / 5.0) ** 2)
    assert got[3] == pytest.approx(-math.hypot(foot_x - 1.0, foot_y), rel=1e-9)


def test_truth_scores_zero_and_a_wrong_pose_does_not() -> None:
    rot, trans, image = _scene(30)
    data = BackProjection.build(MODEL_M, image)
    assert score_pose(data, K, rot, trans) < 1e-9
    assert score_pose(data, K, rot, trans + np.array([0.005, 0.0, 0.0])) > 1.0


def test_far_edge_points_are_truncated() -> None:
    rot, trans, image = _scene(31)
    far = np.array([[-500.0, -500.0], [-600.0, -450.0]])  # nowhere near either conic
    data = BackProjection.build(MODEL_M, image, far)
    # Conic term 0, edge term exactly the truncation: the mean of the two.
    assert score_pose(data, K, rot, trans) == pytest.approx(EDGE_TRUNCATION_PX / 2, rel=1e-9)


def test_scores_of_many_poses_at_once_equal_one_by_one() -> None:
    rot, trans, image = _scene(32)
    rng = np.random.default_rng(5)
    near = [(rot, trans + rng.normal(0.0, 0.002, 3)) for _ in range(4)]
    behind = (rot, -trans)  # every sample behind the camera: the penalty
    poses = [(rot, trans), *near, behind]
    edges = np.vstack([sample_ellipse(matrix_to_ellipse(c), 50) for c in image]) + rng.normal(0.0, 0.3, (100, 2))
    for data in (BackProjection.build(MODEL_M, image), BackProjection.build(MODEL_M, image, edges)):
        batched = score_poses(data, K, poses)
        one_by_one = [score_pose(data, K, r, t) for r, t in poses]
        np.testing.assert_allclose(batched, one_by_one, rtol=1e-12, atol=1e-12)
        assert batched[0] < 0.3 < min(batched[1:])  # the truth best (0 with no edge points)
    assert score_poses(BackProjection.build(MODEL_M, image), K, []) == []


def test_refinement_converges_to_the_truth_from_a_nearby_pose() -> None:
    rot, trans, image = _scene(32)
    data = BackProjection.build(MODEL_M, image)
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(0.03), -math.sin(0.03)], [0.0, math.sin(0.03), math.cos(0.03)]])
    start_r, start_t = tilt @ rot, trans + np.array([0.01, -0.005, 0.02])
    got_r, got_t = refine_pose(data, K, start_r, start_t)
    assert math.degrees(rotation_angle(got_r, rot)) < 1e-6
    assert np.linalg.norm(got_t - trans) / np.linalg.norm(trans) < 1e-8


def test_refine_and_score_gives_the_refined_pose_and_its_score() -> None:
    rot, trans, image = _scene(32)
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(0.03), -math.sin(0.03)], [0.0, math.sin(0.03), math.cos(0.03)]])
    start_r, start_t = tilt @ rot, trans + np.array([0.01, -0.005, 0.02])
    edges = np.array([[100.0, 100.0], [320.0, 240.0], [400.0, 260.0]])
    for data in (BackProjection.build(MODEL_M, image), BackProjection.build(MODEL_M, image, edges)):
        got_r, got_t, score = refine_and_score_pose(data, K, start_r, start_t, iterations=3)
        want_r, want_t = refine_pose(data, K, start_r, start_t, iterations=3)
        np.testing.assert_array_equal(got_r, want_r)
        np.testing.assert_array_equal(got_t, want_t)
        assert score == pytest.approx(score_pose(data, K, got_r, got_t), rel=1e-12, abs=1e-12)
        assert score > 0  # three steps from a pose 2 degrees off: not at the truth yet, the score is real


def test_refinement_says_whether_it_converged() -> None:
    rot, trans, image = _scene(32)
    data = BackProjection.build(MODEL_M, image)
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(0.03), -math.sin(0.03)], [0.0, math.sin(0.03), math.cos(0.03)]])
    start_r, start_t = tilt @ rot, trans + np.array([0.01, -0.005, 0.02])
    got_r, got_t, converged = refine_pose_converged(data, K, start_r, start_t, iterations=20)
    want_r, want_t = refine_pose(data, K, start_r, start_t, iterations=20)
    np.testing.assert_array_equal(got_r, want_r)
    np.testing.assert_array_equal(got_t, want_t)
    assert converged
    assert not refine_pose_converged(data, K, start_r, start_t, iterations=2)[2]  # 2 degrees off: not in two steps
    # From a converged pose another refinement moves it by less than its tolerances.
    again_r, again_t, again = refine_pose_converged(data, K, got_r, got_t, iterations=20)
    assert again and math.degrees(rotation_angle(again_r, got_r)) < 1e-6
    assert np.linalg.norm(again_t - got_t) / np.linalg.norm(got_t) < 1e-8


def test_a_refinement_can_start_from_the_residuals_of_a_stacked_score() -> None:
    rot, trans, image = _scene(32)
    data = BackProjection.build(MODEL_M, image)
    tilts = [np.array([[1.0, 0.0, 0.0], [0.0, math.cos(a), -math.sin(a)], [0.0, math.sin(a), math.cos(a)]])
             for a in (0.03, -0.05, 0.1)]
    poses = [(tilt @ rot, trans + np.array([0.01, -0.005, 0.02]) * k) for k, tilt in enumerate(tilts)]
    scores, starts = score_poses_with_starts(data, K, poses)
    assert scores == pytest.approx(score_poses(data, K, poses), rel=1e-12)
    for k, (r, t) in enumerate(poses):
        got_r, got_t, got = refine_and_score_pose(data, K, r, t, iterations=20, start=starts[k])
        want_r, want_t, want = refine_and_score_pose(data, K, r, t, iterations=20)
        assert got == pytest.approx(want, rel=1e-9, abs=1e-12)
        assert math.degrees(rotation_angle(got_r, want_r)) < 1e-9
        np.testing.assert_allclose(got_t, want_t, rtol=1e-9, atol=1e-15)
    assert score_poses_with_starts(data, K, [])[0] == []
    with pytest.raises(IndexError):
        score_poses_with_starts(data, K, [])[1][0]


def test_analytic_jacobian_matches_central_differences() -> None:
    from invariant_recognition.pose.backprojection import _jacobian, _sample_residuals

    rot, trans, image = _scene(35)
    data = BackProjection.build(MODEL_M, image)
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(0.02), -math.sin(0.02)], [0.0, math.sin(0.02), math.cos(0.02)]])
    start_r, start_t = tilt @ rot, trans + np.array([0.003, 0.0, 0.01])  # off the curves: non-zero residuals
    at = _sample_residuals(data, K, start_r, start_t)
    res, jac = at.res, _jacobian(at, K, focal=True)
    step = 1e-7
    numeric = np.empty_like(jac)
    # Seventh column, d / d log f: fx = fy scaled by exp(+-step).
    focal_cols = []
    for sign in (1.0, -1.0):
        scaled = np.array(K, dtype=float)
        scaled[0, 0] = scaled[1, 1] = K[0, 0] * math.exp(sign * step)
        focal_cols.append(_sample_residuals(data, scaled, start_r, start_t).res)
    numeric[:, 6] = (focal_cols[0] - focal_cols[1]) / (2 * step)
    for j in range(6):
        delta = np.zeros(6)
        delta[j] = step
        # R <- exp([w]x) R for the first three, t <- t + dt for the last three.
        cols = []
        for sign in (1.0, -1.0):
            w = sign * delta[:3]
            angle = np.linalg.norm(w)
            if angle > 0:
                k = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]) / angle
                turn = np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k
            else:
                turn = np.eye(3)
            cols.append(_sample_residuals(data, K, turn @ start_r, start_t + sign * delta[3:]).res)
        numeric[:, j] = (cols[0] - cols[1]) / (2 * step)
    assert np.abs(res).max() > 0.1
    np.testing.assert_allclose(jac, numeric, atol=1e-6 * np.abs(numeric).max())


def test_refinement_never_makes_the_score_worse() -> None:
    rot, trans, image = _scene(33)
    data = BackProjection.build(MODEL_M, image)
    far_r = rot @ np.diag([1.0, -1.0, -1.0])  # a half turn away: a poor start
    got_r, got_t = refine_pose(data, K, far_r, trans, iterations=3)
    assert score_pose(data, K, got_r, got_t) <= score_pose(data, K, far_r, trans)


@pytest.mark.parametrize("factor", [0.95, 1.1])
def test_refinement_with_a_free_focal_length_recovers_the_camera(factor: float) -> None:
    from invariant_recognition.pose.backprojection import refine_pose_and_focal

    rot, trans, image = _scene(36)
    data = BackProjection.build(MODEL_M, image)
    guess = np.array(K, dtype=float)
    guess[0, 0] = guess[1, 1] = factor * K[0, 0]  # a focal length 5 % short or 10 % long
    start_r, start_t = refine_pose(data, guess, rot, trans)
    assert score_pose(data, guess, start_r, start_t) > 0.01  # no pose at the wrong focal length explains the image
    got_r, got_t, got_k = refine_pose_and_focal(data, guess, start_r, start_t, iterations=50)
    assert got_k[0, 0] == got_k[1, 1] and got_k[0, 2] == K[0, 2] and got_k[1, 2] == K[1, 2]
    assert got_k[0, 0] == pytest.approx(K[0, 0], rel=1e-6)
    assert math.degrees(rotation_angle(got_r, rot)) < 1e-4
    assert score_pose(data, got_k, got_r, got_t) < 1e-6


def test_free_focal_refinement_refuses_a_camera_with_skew() -> None:
    from invariant_recognition.pose.backprojection import refine_pose_and_focal

    rot, trans, image = _scene(36)
    skewed = np.array(K, dtype=float)
    skewed[0, 1] = 1.0
    with pytest.raises(GeometryError, match="no skew"):
        refine_pose_and_focal(BackProjection.build(MODEL_M, image), skewed, rot, trans)


def test_a_model_conic_that_is_no_ellipse_is_refused_every_time() -> None:
    # Errors are not cached with the samples: a second build raises again.
    hyperbola = np.diag([1.0, -1.0, -1.0])
    _, _, image = _scene(30)
    for _ in range(2):
        with pytest.raises(GeometryError):
            BackProjection.build((MODEL_M[0], hyperbola), image)


def test_back_projection_needs_a_conic() -> None:
    with pytest.raises(GeometryError, match="at least one model conic"):
        BackProjection.build([], [])


def test_back_projection_of_an_image_conic_that_is_not_an_ellipse_says_so() -> None:
    hyperbola = np.diag([1.0, -1.0, -100.0])
    with pytest.raises(GeometryError, match="not an ellipse"):
        BackProjection.build(MODEL_M, [MODEL_MM[0], hyperbola])


def test_back_projection_targets_are_the_image_ellipses_of_each_sample() -> None:
    rot, trans, image = _scene(37)
    data = BackProjection.build(MODEL_M, image)
    for k, conic in enumerate(image):
        e = matrix_to_ellipse(conic / np.linalg.norm(conic))
        rows = data.targets[k * len(data.samples[0]):(k + 1) * len(data.samples[0])]
        np.testing.assert_array_equal(rows, np.tile([e.cx, e.cy, math.cos(e.theta), math.sin(e.theta), e.a, e.b],
                                                    (len(rows), 1)))
