"""Poses, slant/tilt (Forsyth et al. Table IV), random views and trajectories."""

from __future__ import annotations

import math

import numpy as np
import pytest

from invariant_recognition.camera import Intrinsics
from invariant_recognition.render import (
    Placement,
    Pose,
    catalogue_item,
    fly_by,
    orbit,
    plane_angles,
    pose_from_plane_angles,
    random_view,
    render_frame,
    still_scenes,
    trajectory_scenes,
)
from invariant_recognition.render.camera_pose import quaternion_to_rotation, rotation_about
from invariant_recognition.render.trajectory import project_outline

K = np.array([[520.0, 0.0, 319.5], [0.0, 520.0, 239.5], [0.0, 0.0, 1.0]])
INTR = Intrinsics(640, 480, K)


def _fit_plane(points: np.ndarray) -> tuple[float, float, float]:
    """``p, q, r`` of ``z = p x + q y + r`` through camera-frame points (least squares)."""
    a = np.column_stack([points[:, 0], points[:, 1], np.ones(len(points))])
    p, q, r = np.linalg.lstsq(a, points[:, 2], rcond=None)[0]
    return float(p), float(q), float(r)


@pytest.mark.parametrize(("slant", "tilt", "spin"), [(0.0, 0.0, 0.0), (54.6, 85.0, 10.0), (35.0, -94.0, 200.0), (70.0, 179.0, 33.0)])
def test_slant_tilt_and_distance_agree_with_the_plane_through_the_card(slant, tilt, spin) -> None:
    t = np.array([0.02, -0.03, 0.3537])
    pose = pose_from_plane_angles(slant, tilt, spin, t)
    # Three card points in the camera frame define the plane z = p x + q y + r (§IV-B, Eq. 4).
    pts = pose.apply(np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0], [0.0, 0.04, 0.0], [0.03, 0.03, 0.0]]))
    p, q, r = _fit_plane(pts)
    angles = plane_angles(pose)
    assert angles.slant_deg == pytest.approx(math.degrees(math.acos((1 + p * p + q * q) ** -0.5)), abs=1e-9)
    assert angles.slant_deg == pytest.approx(slant, abs=1e-9)
    if slant > 0:
        assert angles.tilt_deg == pytest.approx(math.degrees(math.atan2(q, p)), abs=1e-9)
        assert angles.tilt_deg == pytest.approx(tilt, abs=1e-9)
    assert angles.distance == pytest.approx(r, abs=1e-12)
    assert angles.origin_distance == pytest.approx(np.linalg.norm(t), abs=1e-15)
    np.testing.assert_allclose(quaternion_to_rotation(pose.quaternion_xyzw()), pose.R, atol=1e-12)


def test_ground_truth_pose_fields_are_consistent() -> None:
    pose = pose_from_plane_angles(40.0, 25.0, 70.0, [0.01, 0.0, 0.42])
    card = render_frame(INTR, [Placement(catalogue_item("pair_02"), pose)]).truth.cards[0]
    np.testing.assert_allclose(card.pose.R, pose.R, atol=1e-15)
    np.testing.assert_allclose(quaternion_to_rotation(card.pose.quaternion_xyzw), pose.R, atol=1e-12)
    assert card.pose.quaternion_xyzw[3] >= 0
    assert card.pose.slant_deg == pytest.approx(40.0, abs=1e-9)
    assert card.pose.tilt_deg == pytest.approx(25.0, abs=1e-9)
    assert card.pose.origin_distance == pytest.approx(0.42 * math.sqrt(1 + (0.01 / 0.42) ** 2), rel=1e-12)
    # r: where the optical axis (x = y = 0) meets the card plane n . (x - t) = 0.
    n = pose.R[:, 2]
    assert card.pose.distance == pytest.approx(n @ pose.t / n[2], rel=1e-12)


def test_quaternion_of_a_known_rotation() -> None:
    # 90 degrees about z: (0, 0, sin 45, cos 45).
    q = Pose(rotation_about([0, 0, 1], math.pi / 2), np.zeros(3)).quaternion_xyzw()
    np.testing.assert_allclose(q, [0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)], atol=1e-12)


def test_random_views_respect_slant_distance_and_image_bounds() -> None:
    rng = np.random.default_rng(5)
    item = catalogue_item("wedge_60")
    for _ in range(15):
        pose = random_view(rng, INTR, item, slant_max_deg=40.0, distance_m=(0.4, 0.6), margin_px=5.0)
        assert plane_angles(pose).slant_deg <= 40.0 + 1e-9
        assert 0.4 <= np.linalg.norm(pose.t) <= 0.6
        px = project_outline(INTR, item, pose)
        assert px.min() >= 5.0 and px[:, 0].max() <= 634.0 and px[:, 1].max() <= 474.0


def test_still_scenes_place_one_to_three_non_overlapping_labels() -> None:
    names = ["pair_01", "pair_02", "ring_01", "concentric_01"]
    scenes = still_scenes(names, INTR, 6, seed=3, per_frame=(1, 3), distance_m=(0.5, 0.8))
    counts = [len(s) for s in scenes]
    assert min(counts) >= 1 and max(counts) <= 3 and len(set(counts)) > 1
    frame = render_frame(INTR, max(scenes, key=len))
    for card in frame.truth.cards:
        assert all(c.visible_fraction == 1.0 for c in card.conics), card.label


def _rotation_angle(a: np.ndarray, b: np.ndarray) -> float:
    return math.acos(max(-1.0, min(1.0, (np.trace(a.T @ b) - 1) / 2)))


@pytest.mark.parametrize("path", ["orbit", "fly_by"])
def test_trajectories_are_smooth(path: str) -> None:
    n = 40
    cams = orbit(n, 0.45, 35.0, -60.0, 120.0, distance_end_m=0.6) if path == "orbit" else fly_by(n, 0.5, 0.4, 0.05)
    poses = [placements[0].pose for placements in trajectory_scenes("ring_01", cams)]
    steps_t = np.array([np.linalg.norm(b.t - a.t) for a, b in zip(poses, poses[1:])])
    steps_r = np.array([_rotation_angle(a.R, b.R) for a, b in zip(poses, poses[1:])])
    # Continuous: every step is small; smooth: consecutive steps differ by
    # much less than a step (second differences of position << first).
    assert steps_t.max() < 0.02 and steps_r.max() < math.radians(4.0)
    second = np.array([np.linalg.norm(c.t - 2 * b.t + a.t) for a, b, c in zip(poses, poses[1:], poses[2:])])
    assert second.max() < 0.2 * steps_t.max()
    assert np.max(np.abs(np.diff(steps_r))) < 0.2 * steps_r.max()


def test_orbit_keeps_its_slant_and_eases_its_distance() -> None:
    cams = orbit(25, 0.45, 35.0, -60.0, 120.0, distance_end_m=0.6)
    poses = [p[0].pose for p in trajectory_scenes("ring_01", cams)]
    for pose in poses:
        # The camera looks at the card centre: it projects to the principal point.
        assert pose.t[0] == pytest.approx(0.0, abs=1e-12) and pose.t[1] == pytest.approx(0.0, abs=1e-12)
        assert plane_angles(pose).slant_deg == pytest.approx(35.0, abs=1e-9)
    distances = [plane_angles(p).origin_distance for p in poses]
    # Looking at the card centre, the optical axis meets the plane there: r = |t|.
    np.testing.assert_allclose([plane_angles(p).distance for p in poses], distances, rtol=1e-12)
    assert distances[0] == pytest.approx(0.45) and distances[-1] == pytest.approx(0.6)
    assert np.all(np.diff(distances) >= 0)
