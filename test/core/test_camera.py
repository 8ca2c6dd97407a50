"""Camera intrinsics: validation and (un)distortion of pixel positions."""

from __future__ import annotations

import numpy as np
import pytest

from invariant_recognition.camera import Intrinsics
from invariant_recognition.errors import CalibrationError

K = np.array([[520.0, 0, 319.5], [0, 515.0, 239.5], [0, 0, 1]])
GRID = np.stack(np.meshgrid(np.linspace(0, 639, 9), np.linspace(0, 479, 7)), -1).reshape(-1, 2)


@pytest.mark.parametrize(
    "model,coeffs",
    [
        ("plumb_bob", [-0.25, 0.08, 0.001, -0.0005, 0.0]),
        ("rational_polynomial", [-0.2, 0.05, 0.001, 0.001, 0.0, 0.01, 0.0, 0.0]),
        ("equidistant", [-0.02, 0.004, 0.0, 0.0]),
    ],
)
def test_undistort_inverts_distort(model: str, coeffs: list[float]) -> None:
    cam = Intrinsics(640, 480, K, np.array(coeffs), model)
    distorted = cam.distort_points(GRID)
    assert np.abs(distorted - GRID).max() > 1.0  # the model really moves points
    assert np.abs(cam.undistort_points(distorted) - GRID).max() < 1e-6


def test_no_distortion_is_identity() -> None:
    cam = Intrinsics(640, 480, K)
    assert not cam.has_distortion
    assert np.array_equal(cam.undistort_points(GRID), GRID)
    assert cam.P.shape == (3, 4) and np.array_equal(cam.P[:, :3], K)


def test_rejects_uncalibrated() -> None:
    with pytest.raises(CalibrationError, match="uncalibrated"):
        Intrinsics(640, 480, np.zeros((3, 3)))


def test_rejects_nan_k() -> None:
    with pytest.raises(CalibrationError, match="NaN"):
        Intrinsics(640, 480, np.full((3, 3), np.nan))


def test_rejects_bad_k() -> None:
    with pytest.raises(CalibrationError, match="not a camera matrix"):
        Intrinsics(640, 480, np.diag([-1.0, 1.0, 1.0]))


def test_rejects_bad_shape() -> None:
    with pytest.raises(CalibrationError, match="3x3"):
        Intrinsics(640, 480, np.eye(4))


def test_rejects_bad_size() -> None:
    with pytest.raises(CalibrationError, match="image size"):
        Intrinsics(0, 480, K)


def test_rejects_unknown_model() -> None:
    with pytest.raises(CalibrationError, match="unknown distortion model"):
        Intrinsics(640, 480, K, np.zeros(5), "kannala")


def test_rejects_wrong_coefficient_count() -> None:
    with pytest.raises(CalibrationError, match="takes 4 coefficients"):
        Intrinsics(640, 480, K, np.zeros(5), "equidistant")


def test_rejects_nan_distortion() -> None:
    with pytest.raises(CalibrationError, match="distortion coefficients"):
        Intrinsics(640, 480, K, np.array([np.nan, 0, 0, 0, 0]))


def test_rejects_bad_projection() -> None:
    with pytest.raises(CalibrationError, match="P must be 3x4"):
        Intrinsics(640, 480, K, P=np.eye(3))
