"""Rigid checks of conic-pair hypotheses (recognition.rigid) on exact conics.

The image pair is the model pair of ``pair_05`` (mm) mapped by ``K [s r1,
s r2, t]`` of a known pose (f = 600 px, 0.5 m, slant 40 degrees), so the
true pose, its homography and its residual (0 px) are known exactly.
"""

from __future__ import annotations

import numpy as np
import pytest

from invariant_recognition.conic import Ellipse, ellipse_to_matrix, transform_conic
from invariant_recognition.pose import homography_from_pose, rotation_angle
from invariant_recognition.recognition import best_non_rigidity, fast_pair_poses, pair_homographies
from invariant_recognition.render import model_specs, pose_from_plane_angles

K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
MM = 1e-3
POSE = pose_from_plane_angles(40, 30, 15, np.array([0.03, -0.02, 0.5]))
MODEL = tuple(model_specs("pair_05")[0].conics)
H_TRUE = homography_from_pose(K, POSE.R, POSE.t, MM)
IMAGE = tuple(transform_conic(c, H_TRUE) for c in MODEL)
ACCEPT_PX = 0.1


def test_fast_pose_recovers_the_exact_pose() -> None:
    poses = fast_pair_poses(K, MODEL, IMAGE, MM, ACCEPT_PX)
    assert poses is not None
    best = poses[0]
    assert rotation_angle(best.R, POSE.R) < 1e-6
    np.testing.assert_allclose(best.t, POSE.t, atol=1e-8)
    assert best.residual < 1e-6


def test_fast_pose_defers_when_no_rigid_view_fits() -> None:
    # The second model ellipse 15 % larger than the one that made the image.
    grown = ellipse_to_matrix(Ellipse(23.0, 0.0, 19.0 * 1.15, 8.0 * 1.15, np.radians(-15.0)))
    assert fast_pair_poses(K, (MODEL[0], grown), IMAGE, MM, ACCEPT_PX) is None


def test_fast_pose_defers_for_concentric_circles() -> None:
    circles = tuple(ellipse_to_matrix(Ellipse(0.0, 0.0, r, r, 0.0)) for r in (22.0, 18.0))
    image = tuple(transform_conic(c, H_TRUE) for c in circles)
    assert fast_pair_poses(K, circles, image, MM, ACCEPT_PX) is None


def test_true_pair_is_rigid_and_an_affine_stretch_is_not() -> None:
    solutions = [s.H for s in pair_homographies(MODEL, IMAGE)]
    assert best_non_rigidity(solutions, K) < 1e-6
    # Stretch the image by 1.5 along x about the principal point: still a
    # projective image of the pair, but no rigid view under K makes it.
    stretch = np.array([[1.5, 0.0, -0.5 * 320.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    stretched = tuple(transform_conic(c, stretch) for c in IMAGE)
    far = best_non_rigidity([s.H for s in pair_homographies(MODEL, stretched)], K)
    assert far > 0.15


def test_no_homography_is_not_rigid() -> None:
    assert best_non_rigidity([], K) == 1.0
