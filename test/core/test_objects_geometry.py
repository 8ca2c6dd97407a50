"""Euclidean invariants of two planes, against the renderer's objects and the paper's Table VIII."""

from __future__ import annotations

import math

import numpy as np
import pytest

from invariant_recognition.errors import InputError
from invariant_recognition.objects.geometry import face_pair_invariants, line_angle_deg
from invariant_recognition.render import catalogue_item
from invariant_recognition.render.camera_pose import rotation_about


def _hinged_circles(angle_deg: float, arm: float = 35.0) -> tuple[np.ndarray, ...]:
    """Normals and centres (mm) of two circles ``arm`` from a hinge on the Y axis, normals ``angle_deg`` apart."""
    half = math.radians(angle_deg) / 2
    out = []
    for sign in (-1.0, 1.0):
        rot = rotation_about([0.0, 1.0, 0.0], sign * half)
        out += [rot[:, 2], sign * arm * rot[:, 0]]
    return tuple(out)


@pytest.mark.parametrize(("angle", "d_c", "theta_n"), [(90.0, 49.5, 45.0), (45.0, 64.7, 67.5), (0.0, 70.0, 90.0)])
def test_hinged_circles_give_table_viii_actual_values(angle: float, d_c: float, theta_n: float) -> None:
    n1, c1, n2, c2 = _hinged_circles(angle)
    inv = face_pair_invariants(n1, c1, n2, c2, radius=20.0)
    # The table rounds to 0.1 mm and 0.1 degree.
    assert inv.values["angle_deg"] == pytest.approx(angle, abs=1e-9)
    assert inv.values["d_c"] == pytest.approx(d_c, abs=0.05)
    assert inv.values["theta_n1_deg"] == pytest.approx(theta_n, abs=1e-9)
    assert inv.values["theta_n2_deg"] == pytest.approx(theta_n, abs=1e-9)
    assert inv.values["radius_ratio"] == pytest.approx(20.0 / inv.values["d_c"], rel=1e-12)
    if angle > 0:
        assert inv.values["theta_u_deg"] == pytest.approx(90.0, abs=1e-9)
        assert not inv.parallel and "theta_u_deg" not in inv.degenerate
    else:
        assert inv.parallel and "theta_u_deg" not in inv.values
        assert "parallel" in inv.degenerate["theta_u_deg"]


def test_the_renderers_circles_90_object_agrees() -> None:
    obj = catalogue_item("circles_90")
    f1, f2 = obj.faces
    inv = face_pair_invariants(f1.pose.R[:, 2], f1.pose.t, f2.pose.R[:, 2], f2.pose.t)
    truth = obj.euclidean_invariants()
    for name in ("angle_deg", "theta_n1_deg", "theta_n2_deg", "theta_u_deg"):
        assert inv.values[name] == pytest.approx(truth[name], abs=1e-9)
    assert inv.values["d_c"] * 1e3 == pytest.approx(truth["d_c_mm"], rel=1e-12)  # faces are in metres
    assert "radius_ratio" not in inv.values  # no radius given


def test_the_invariants_do_not_change_with_a_rigid_motion() -> None:
    rng = np.random.default_rng(4)
    n1, c1, n2, c2 = _hinged_circles(60.0)
    ref = face_pair_invariants(n1, c1, n2, c2, radius=20.0)
    for _ in range(5):
        rot = rotation_about(rng.normal(size=3), float(rng.uniform(0, math.pi)))
        t = rng.normal(size=3) * 300.0
        moved = face_pair_invariants(rot @ n1, rot @ c1 + t, -(rot @ n2), rot @ c2 + t, radius=20.0)
        for name, value in ref.values.items():
            assert moved.values[name] == pytest.approx(value, abs=1e-9), name


def test_parallel_circles_give_the_separation_and_its_ratio_to_the_radius() -> None:
    # A glass: rim of radius 32 mm 38 mm above a liquid surface, centres on the axis (Table IX, upper).
    n = np.array([0.0, 0.0, 1.0])
    inv = face_pair_invariants(n, [0.0, 0.0, 38.0], -n, [0.0, 0.0, 0.0], radius=32.0)
    assert inv.parallel
    assert inv.values["separation"] == pytest.approx(38.0, abs=1e-12)
    assert inv.values["separation_ratio"] == pytest.approx(38.0 / 32.0, abs=1e-12)
    assert inv.values["theta_n1_deg"] == pytest.approx(0.0, abs=1e-12)


def test_measured_normals_a_little_apart_can_be_taken_as_parallel() -> None:
    tilt = rotation_about([1.0, 0.0, 0.0], math.radians(2.5))
    n = np.array([0.0, 0.0, 1.0])
    inv = face_pair_invariants(n, [0.0, 0.0, 38.0], tilt @ n, [0.0, 0.0, 0.0], radius=32.0, parallel=True)
    assert inv.values["angle_deg"] == pytest.approx(2.5, abs=1e-9)
    assert "theta_u_deg" in inv.degenerate
    assert inv.values["separation"] == pytest.approx(38.0 * math.cos(math.radians(1.25)), rel=1e-9)
    assert "separation" not in face_pair_invariants(n, [0, 0, 38.0], tilt @ n, [0, 0, 0.0]).values


def test_coincident_centres_are_named_degenerate_not_given_a_number() -> None:
    n1, _, n2, _ = _hinged_circles(90.0)
    inv = face_pair_invariants(n1, [1.0, 2.0, 3.0], n2, [1.0, 2.0, 3.0], radius=20.0)
    assert inv.values == {"angle_deg": pytest.approx(90.0), "d_c": 0.0}
    assert set(inv.degenerate) == {"theta_n1_deg", "theta_n2_deg", "theta_u_deg", "radius_ratio"}
    assert all("coincident" in reason for reason in inv.degenerate.values())


def test_line_angles_are_folded_and_exact_near_zero() -> None:
    assert line_angle_deg(np.array([1.0, 0, 0]), np.array([-1.0, 0, 0])) == 0.0
    assert line_angle_deg(np.array([1.0, 0, 0]), np.array([-1.0, 1e-9, 0])) == pytest.approx(math.degrees(1e-9), rel=1e-6)
    assert line_angle_deg(np.array([1.0, 1.0, 0]), np.array([0, -1.0, 0])) == pytest.approx(45.0)


def test_a_zero_normal_is_refused() -> None:
    with pytest.raises(InputError, match="n2 must be a finite non-zero 3-vector"):
        face_pair_invariants([0, 0, 1.0], [0, 0, 0.0], [0, 0, 0.0], [1.0, 0, 0])


def test_a_non_finite_centre_is_refused() -> None:
    with pytest.raises(InputError, match="c1 must be a finite 3-vector"):
        face_pair_invariants([0, 0, 1.0], [np.nan, 0, 0.0], [0, 1.0, 0.0], [1.0, 0, 0])


def test_a_radius_that_is_not_positive_is_refused() -> None:
    with pytest.raises(InputError, match="radius must be positive"):
        face_pair_invariants([0, 0, 1.0], [0, 0, 0.0], [0, 1.0, 0.0], [1.0, 0, 0], radius=0.0)


def test_line_angle_of_a_zero_vector_is_refused() -> None:
    with pytest.raises(InputError, match="two finite non-zero vectors"):
        line_angle_deg(np.zeros(3), np.ones(3))
