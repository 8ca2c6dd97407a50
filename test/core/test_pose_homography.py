"""Plane-to-image homographies and their decomposition into a plane pose (pose.homography)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _pose_scenes import MM, K, random_pose

from invariant_recognition.errors import CalibrationError, GeometryError, InputError
from invariant_recognition.pose import (
    PlanePose,
    homography_from_pose,
    plane_pose_from_homography,
    pose_from_homography,
    rotation_angle,
    rotation_to_quaternion,
)


def test_homography_projects_plane_points_like_the_camera() -> None:
    rng = np.random.default_rng(1)
    rot, trans = random_pose(rng)
    hom = homography_from_pose(K, rot, trans, scale=MM)
    model = rng.uniform(-50, 50, (10, 2))  # millimetres
    camera = np.column_stack([model * MM, np.zeros(10)]) @ rot.T + trans
    expected = camera @ K.T
    expected = expected[:, :2] / expected[:, 2:]
    got = np.column_stack([model, np.ones(10)]) @ hom.T
    np.testing.assert_allclose(got[:, :2] / got[:, 2:], expected, rtol=0, atol=1e-9)


def test_decomposition_recovers_random_poses_exactly() -> None:
    rng = np.random.default_rng(2)
    for _ in range(50):
        rot, trans = random_pose(rng)
        hom = homography_from_pose(K, rot, trans, scale=MM) * rng.choice([-1.0, 1.0]) * rng.uniform(0.1, 10.0)
        got_r, got_t = pose_from_homography(K, hom, scale=MM)
        assert math.degrees(rotation_angle(got_r, rot)) < 1e-6
        assert np.linalg.norm(got_t - trans) / np.linalg.norm(trans) < 1e-8


def test_non_rigid_homography_is_made_rigid_and_says_so() -> None:
    rng = np.random.default_rng(3)
    rot, trans = random_pose(rng, max_slant_deg=40.0, distance=(0.5, 1.0))
    hom = homography_from_pose(K, rot, trans)
    shear = np.array([[1.0, 0.02, 0.0], [0.0, 0.97, 0.0], [0.0, 0.0, 1.0]])  # on the model side
    pose = plane_pose_from_homography(K, hom @ shear)
    np.testing.assert_allclose(pose.R.T @ pose.R, np.eye(3), atol=1e-12)
    assert np.linalg.det(pose.R) == pytest.approx(1.0, abs=1e-12)
    singular = np.linalg.svd((rot[:, :2] @ shear[:2, :2]), compute_uv=False)
    assert pose.residual == pytest.approx((singular[0] - singular[1]) / (singular[0] + singular[1]), rel=1e-9)
    assert math.degrees(rotation_angle(pose.R, rot)) < 3.0
    assert plane_pose_from_homography(K, hom).residual < 1e-12


def test_plane_origin_is_put_in_front_of_the_camera() -> None:
    rot, trans = random_pose(np.random.default_rng(4))
    _, got_t = pose_from_homography(K, -homography_from_pose(K, rot, trans))
    assert got_t[2] > 0
    np.testing.assert_allclose(got_t, trans, rtol=1e-10)


def test_quaternion_rotates_like_the_matrix() -> None:
    rng = np.random.default_rng(5)
    for _ in range(20):
        rot, trans = random_pose(rng)
        x, y, z, w = PlanePose.from_rt(rot, trans).quaternion
        assert w >= 0
        # Rotation matrix of the unit quaternion, written out.
        back = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        np.testing.assert_allclose(back, rot, atol=1e-12)
    # A half turn about x: the w = 0 branch.
    np.testing.assert_allclose(rotation_to_quaternion(np.diag([1.0, -1.0, -1.0])), [1.0, 0.0, 0.0, 0.0], atol=1e-15)


def test_rotation_angle_is_accurate_for_tiny_angles() -> None:
    angle = 1e-10
    rot = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(angle), -math.sin(angle)], [0.0, math.sin(angle), math.cos(angle)]])
    assert rotation_angle(np.eye(3), rot) == pytest.approx(angle, rel=1e-6)


@pytest.mark.parametrize(
    ("bad_k", "match"),
    [
        (np.eye(2), "must be 3x3"),
        (np.array([[np.nan, 0, 320], [0, 800, 240], [0, 0, 1]]), "NaN or infinite"),
        (np.array([[0.0, 0, 320], [0, 800, 240], [0, 0, 1]]), "positive focal lengths"),
        (np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 2]]), "upper-triangular"),
    ],
    ids=["shape", "nan", "zero-focal", "not-normalised"],
)
def test_bad_camera_matrix_is_rejected(bad_k: np.ndarray, match: str) -> None:
    with pytest.raises(CalibrationError, match=match):
        pose_from_homography(bad_k, np.eye(3))


def test_singular_homography_is_rejected() -> None:
    with pytest.raises(GeometryError, match="homography is singular"):
        pose_from_homography(K, np.array([[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 1.0]]))


def test_non_finite_homography_is_rejected() -> None:
    with pytest.raises(GeometryError, match="finite 3x3"):
        pose_from_homography(K, np.full((3, 3), np.inf))


def test_homography_with_origin_on_the_camera_plane_is_rejected() -> None:
    with pytest.raises(GeometryError, match="camera plane"):
        pose_from_homography(K, np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]]))


def test_non_rotation_is_rejected() -> None:
    with pytest.raises(GeometryError, match="not a rotation"):
        homography_from_pose(K, np.diag([1.0, 1.0, -1.0]), np.array([0.0, 0.0, 1.0]))


def test_bad_translation_is_rejected() -> None:
    with pytest.raises(GeometryError, match="finite 3-vector"):
        homography_from_pose(K, np.eye(3), np.array([0.0, 1.0]))


def test_non_positive_scale_is_rejected() -> None:
    with pytest.raises(InputError, match="scale must be finite and positive"):
        homography_from_pose(K, np.eye(3), np.array([0.0, 0.0, 1.0]), scale=0.0)
