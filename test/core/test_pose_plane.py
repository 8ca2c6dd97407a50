"""Slant, tilt and distance as Forsyth et al. Table IV defines them (pose.plane)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from invariant_recognition.errors import GeometryError
from invariant_recognition.pose import PlanePose, optical_axis_depth, plane_gradient, slant_tilt_deg
from invariant_recognition.pose.plane import cross3, vector_norm


def _normal(p: float, q: float) -> np.ndarray:
    # z = p x + q y + r  <=>  p x + q y - z = -r: normal (p, q, -1).
    n = np.array([p, q, -1.0])
    return n / np.linalg.norm(n)


@pytest.mark.parametrize(
    ("p", "q", "slant", "tilt"),
    [
        (1.0, 0.0, 45.0, 0.0),
        (0.0, math.sqrt(3.0), 60.0, 90.0),
        (-1.0, -1.0, math.degrees(math.acos(1 / math.sqrt(3.0))), -135.0),
        (0.0, 0.0, 0.0, 0.0),
    ],
)
def test_slant_and_tilt_of_a_known_plane(p: float, q: float, slant: float, tilt: float) -> None:
    for sign in (1.0, -1.0):  # either orientation of the normal
        got_slant, got_tilt = slant_tilt_deg(sign * _normal(p, q))
        assert got_slant == pytest.approx(slant, abs=1e-12)
        assert got_tilt == pytest.approx(tilt, abs=1e-12)
    assert plane_gradient(_normal(p, q)) == pytest.approx((p, q), abs=1e-15)


def test_depth_on_the_optical_axis() -> None:
    # Plane z = 0.5 x - 2 y + 0.75 through the point (1, 1, -0.75).
    normal = _normal(0.5, -2.0)
    assert optical_axis_depth(normal, np.array([1.0, 1.0, -0.75])) == pytest.approx(0.75, rel=1e-14)
    assert optical_axis_depth(-normal, np.array([0.0, 0.0, 0.75])) == pytest.approx(0.75, rel=1e-14)


def test_table_iv_plane_round_trips_through_a_pose() -> None:
    # Table IV, conic pair row: sigma 54.6 deg, tau 85.0 deg, r 353.7 mm.
    sigma, tau, r = math.radians(54.6), math.radians(85.0), 0.3537
    p, q = math.tan(sigma) * math.cos(tau), math.tan(sigma) * math.sin(tau)
    z_axis = -_normal(p, q)  # away from the camera
    x_axis = np.cross([0.0, 1.0, 0.0], z_axis)
    x_axis /= np.linalg.norm(x_axis)
    rot = np.column_stack([x_axis, np.cross(z_axis, x_axis), z_axis])
    origin = np.array([0.02, -0.01, r + p * 0.02 - q * 0.01])  # a point of z = p x + q y + r
    pose = PlanePose.from_rt(rot, origin)
    assert pose.slant_deg == pytest.approx(54.6, abs=1e-9)
    assert pose.tilt_deg == pytest.approx(85.0, abs=1e-9)
    assert pose.distance == pytest.approx(0.3537, rel=1e-12)
    assert pose.origin_distance == pytest.approx(np.linalg.norm(origin), rel=1e-15)


def test_edge_on_plane_has_no_gradient() -> None:
    with pytest.raises(GeometryError, match="edge-on"):
        plane_gradient(np.array([1.0, 0.0, 0.0]))


def test_edge_on_plane_never_meets_the_optical_axis() -> None:
    assert optical_axis_depth(np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.2, 1.0])) == math.inf


def test_zero_normal_is_rejected() -> None:
    with pytest.raises(GeometryError, match="non-zero 3-vector"):
        slant_tilt_deg(np.zeros(3))


def test_cross3_and_vector_norm_are_numpys_to_the_last_bit() -> None:
    # The pose solvers' fast stand-ins for np.cross and np.linalg.norm must not move a pose by one ulp.
    rng = np.random.default_rng(11)
    for scale in (1e-9, 1.0, 1e6):
        for a, b in zip(rng.normal(size=(500, 3)) * scale, rng.normal(size=(500, 3))):
            assert np.array_equal(cross3(a, b), np.cross(a, b))
            assert vector_norm(a) == np.linalg.norm(a)
    assert np.array_equal(cross3([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]), [0.0, 0.0, 1.0])
    for quaternion in rng.normal(size=(200, 4)):  # rotation_to_quaternion normalises a 4-vector with it
        assert vector_norm(quaternion) == np.linalg.norm(quaternion)
