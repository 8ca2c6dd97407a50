"""Plane pose from one circle of known radius (pose.circle, Forsyth et al. Appendix A)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _pose_scenes import MM, K, angle_deg, noisy_conic, random_pose

from invariant_recognition.conic import Ellipse, ellipse_to_matrix, transform_conic
from invariant_recognition.errors import CalibrationError, GeometryError, InputError
from invariant_recognition.pose import PlanePose, circle_pose, circle_poses, homography_from_pose
from invariant_recognition.pose.circle import circle_frame

RADIUS_MM = 30.0
CIRCLE = ellipse_to_matrix(Ellipse(0.0, 0.0, RADIUS_MM, RADIUS_MM, 0.0))
# Coplanar companions, in the same plane frame (millimetres).
SECOND_CIRCLE = ellipse_to_matrix(Ellipse(70.0, 20.0, 15.0, 15.0, 0.0))
SECOND_ELLIPSE = ellipse_to_matrix(Ellipse(-60.0, 35.0, 25.0, 12.0, 0.8))


def _image(conic: np.ndarray, rot: np.ndarray, trans: np.ndarray) -> np.ndarray:
    return transform_conic(conic, homography_from_pose(K, rot, trans, scale=MM))


def _is_truth(pose: PlanePose, rot: np.ndarray, trans: np.ndarray) -> bool:
    return angle_deg(pose.normal, rot[:, 2]) < 1e-6 and np.linalg.norm(pose.t - trans) < 1e-8 * np.linalg.norm(trans)


def test_one_of_the_two_solutions_is_the_truth() -> None:
    rng = np.random.default_rng(20)
    for _ in range(40):
        rot, trans = random_pose(rng)  # slant 0-75 deg, 0.2-3 m; the circle centre is the plane origin
        first, second = circle_poses(K, _image(CIRCLE, rot, trans), RADIUS_MM, scale=MM)
        matches = [p for p in (first, second) if _is_truth(p, rot, trans)]
        assert matches, "neither solution is the true plane"
        truth = PlanePose.from_rt(rot, trans)
        assert matches[0].distance == pytest.approx(truth.distance, rel=1e-8)
        assert matches[0].slant_deg == pytest.approx(truth.slant_deg, abs=1e-6)
        np.testing.assert_allclose(matches[0].R, circle_frame(rot[:, 2]), atol=1e-8)


def test_the_false_solution_also_projects_onto_the_ellipse() -> None:
    rng = np.random.default_rng(21)
    rot, trans = random_pose(rng, max_slant_deg=60.0, distance=(0.4, 0.8))
    image = _image(CIRCLE, rot, trans)
    poses = circle_poses(K, image, RADIUS_MM, scale=MM)
    assert angle_deg(poses[0].normal, poses[1].normal) > 1.0
    for pose in poses:
        # The circle placed on either plane images to the same ellipse.
        again = transform_conic(CIRCLE, homography_from_pose(K, pose.R, pose.t, scale=MM))
        assert min(np.linalg.norm(again - image), np.linalg.norm(again + image)) < 1e-8


def test_circle_seen_head_on_has_one_solution_and_the_identity_frame() -> None:
    trans = np.array([0.0, 0.0, 0.5])  # on the optical axis: the image is a centred circle
    first, second = circle_poses(K, _image(CIRCLE, np.eye(3), trans), RADIUS_MM, scale=MM)
    for pose in (first, second):
        # Head-on, the aspect ratio is 1 - slant^2 / 2: rounding of 1e-16 in
        # the eigenvalues becomes ~1e-8 rad of slant, whatever the method.
        np.testing.assert_allclose(pose.R, np.eye(3), atol=1e-7)
        np.testing.assert_allclose(pose.t, trans, rtol=1e-9, atol=1e-9)
        assert pose.slant_deg == pytest.approx(0.0, abs=1e-6)


def test_parallel_off_axis_circle_has_the_identity_frame_among_its_solutions() -> None:
    trans = np.array([0.05, -0.04, 0.5])
    poses = circle_poses(K, _image(CIRCLE, np.eye(3), trans), RADIUS_MM, scale=MM)
    assert any(_is_truth(p, np.eye(3), trans) for p in poses)


@pytest.mark.parametrize(
    ("other", "model"), [(SECOND_CIRCLE, None), (SECOND_ELLIPSE, SECOND_ELLIPSE)], ids=["circle", "known-conic"]
)
def test_second_coplanar_conic_picks_the_true_solution(other: np.ndarray, model: np.ndarray | None) -> None:
    rng = np.random.default_rng(22)
    for _ in range(40):
        rot, trans = random_pose(rng)
        result = circle_pose(
            K,
            _image(CIRCLE, rot, trans),
            RADIUS_MM,
            scale=MM,
            other_image_conic=_image(other, rot, trans),
            other_model_conic=model,
        )
        assert result.resolved
        assert _is_truth(result.pose, rot, trans)
        assert result.consistency[0] < 1e-6 <= result.consistency[1] or result.consistency[1] < 1e-6
        assert len(result.alternatives) == 1


def test_without_a_second_conic_the_ambiguity_is_reported() -> None:
    rot, trans = random_pose(np.random.default_rng(23), max_slant_deg=60.0)
    result = circle_pose(K, _image(CIRCLE, rot, trans), RADIUS_MM, scale=MM)
    assert not result.resolved
    assert result.consistency == ()
    assert any(_is_truth(p, rot, trans) for p in (result.pose, *result.alternatives))


def test_noisy_circle_gives_the_plane_within_tolerance() -> None:
    # 0.2 px noise on 200 points, slant <= 60 deg, 0.25-0.8 m.  Measured here:
    # normal error median 0.11 deg, 90th percentile 0.49 deg, maximum 2.1 deg
    # (a far, nearly frontal view); centre error median 0.04 %.
    rng = np.random.default_rng(24)
    normal_err, centre_err = [], []
    for _ in range(20):
        rot, trans = random_pose(rng, max_slant_deg=60.0, distance=(0.25, 0.8))
        result = circle_pose(
            K,
            noisy_conic(_image(CIRCLE, rot, trans), 0.2, rng),
            RADIUS_MM,
            scale=MM,
            other_image_conic=noisy_conic(_image(SECOND_CIRCLE, rot, trans), 0.2, rng),
        )
        normal_err.append(angle_deg(result.pose.normal, rot[:, 2]))
        centre_err.append(np.linalg.norm(result.pose.t - trans) / np.linalg.norm(trans))
    assert np.median(normal_err) < 0.5
    assert np.percentile(normal_err, 90) < 3.0
    assert np.median(centre_err) < 0.002


def test_conic_that_is_not_an_ellipse_is_rejected() -> None:
    with pytest.raises(GeometryError, match="not a real ellipse"):
        circle_poses(K, np.diag([1.0, -1.0, -100.0]), RADIUS_MM, scale=MM)


def test_singular_conic_is_rejected() -> None:
    with pytest.raises(GeometryError, match="singular"):
        circle_poses(K, np.diag([1.0, 1.0, 0.0]), RADIUS_MM, scale=MM)


def test_invalid_camera_matrix_is_rejected() -> None:
    with pytest.raises(CalibrationError, match="must be 3x3"):
        circle_poses(np.eye(4), CIRCLE, RADIUS_MM, scale=MM)


def test_non_positive_radius_is_rejected() -> None:
    with pytest.raises(InputError, match="radius must be finite and positive"):
        circle_poses(K, _image(CIRCLE, np.eye(3), np.array([0.0, 0.0, 0.5])), 0.0, scale=MM)


def test_model_of_a_missing_second_conic_is_rejected() -> None:
    image = _image(CIRCLE, np.eye(3), np.array([0.0, 0.0, 0.5]))
    with pytest.raises(GeometryError, match="without other_image_conic"):
        circle_pose(K, image, RADIUS_MM, scale=MM, other_model_conic=SECOND_ELLIPSE)


def test_second_conic_that_is_not_on_the_plane_is_rejected() -> None:
    # Plane slanted 60 deg about the camera x axis, circle on the optical axis:
    # the two solutions' vanishing lines are the rows y = -225 px and y = 702 px.
    angle = math.radians(60.0)
    rot = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(angle), -math.sin(angle)], [0.0, math.sin(angle), math.cos(angle)]])
    image = _image(CIRCLE, rot, np.array([0.0, 0.0, 0.5]))
    # A tall image ellipse crossing both lines maps to a hyperbola on either plane.
    stray = ellipse_to_matrix(Ellipse(320.0, 200.0, 650.0, 40.0, math.pi / 2))
    with pytest.raises(GeometryError, match="not coplanar"):
        circle_pose(K, image, RADIUS_MM, scale=MM, other_image_conic=stray)
