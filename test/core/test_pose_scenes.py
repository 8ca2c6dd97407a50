"""The pose scenes of :mod:`_pose_scenes` are what they claim to be."""

from __future__ import annotations

import numpy as np

from invariant_recognition.conic import Ellipse, ellipse_to_matrix
from invariant_recognition.pose import PlanePose

from _pose_scenes import noisy_conic, random_pose


def test_random_pose_is_a_rotation_with_the_drawn_slant_and_depth() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        rot, trans = random_pose(rng, max_slant_deg=60.0, distance=(0.5, 1.0))
        np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
        assert np.linalg.det(rot) > 0
        pose = PlanePose.from_rt(rot, trans)
        assert 0.0 <= pose.slant_deg <= 60.0
        assert 0.5 <= trans[2] <= 1.0
        assert rot[:, 2] @ trans > 0  # Z away from the camera


def test_noisy_conic_without_noise_is_the_conic() -> None:
    conic = ellipse_to_matrix(Ellipse(300.0, 200.0, 80.0, 30.0, 0.4))
    refit = noisy_conic(conic, 0.0, np.random.default_rng(0))
    # float32 points: agreement to ~1e-7 relative.
    np.testing.assert_allclose(refit, conic, atol=1e-7)
