"""End to end: bundled bags replayed into the real node processes, outputs recorded and checked.

Each test starts the nodes as separate processes (or the one-process
``pipeline``) in its own ROS domain, replays a bag from ``bags/`` with
``invariant-recognition bag play``, records ``/recognizer/detections`` and
``/recognizer/poses`` with ``invariant-recognition bag record`` and compares:

- with the ground truth beside the bag: labels exact per frame (orbit bag;
  on the still bag every label reported is one in view), plane position
  and normal within the per-bag tolerances of :data:`TOLERANCES` for the
  reported pose or one of its reported alternatives;
- with ``invariant-recognition process`` on the same bag and model base:
  the same detections (labels, model ids, conics, scores, poses);
- stamps and frame ids of every output equal to its image's;
- every process exits 0 after SIGINT (SIGTERM for the pipeline).
"""

from __future__ import annotations

import json
import signal
from pathlib import Path

import numpy as np
import pytest

from _replay import BAGS, model_base, process_offline, replay
from invariant_recognition.render import MODEL_BASE_15
from invariant_recognition.render.ground_truth import frames_from_document

#: Every test here replays a bag through node processes.
pytestmark = pytest.mark.slow

#: Pose tolerances per bag: (position error as a fraction of the true distance to the
#: plane origin, angle between recovered and true plane normal in degrees).  The
#: still bag is noisier (noise sigma 2, blur 0.8 px, clutter) and its labels smaller
#: (worst seen there: 1.2 % and 4.1°; on the orbit bag 0.18 % and 0.16°).
TOLERANCES = {"labels_orbit": (0.005, 1.0), "labels_still": (0.02, 6.0)}
#: Poses of the two paths agree to this, metres and quaternion units (the same float64
#: code on the same input, one BLAS thread: see ``_replay.DETERMINISTIC``).
SAME_POSE_M = 1e-9


def _truth(bag: Path) -> dict[int, object]:
    frames = frames_from_document(json.loads(bag.with_suffix("").with_suffix(".ground_truth.json").read_text()))
    return {f.stamp_ns: f for f in frames}


def _normal(quaternion_xyzw) -> np.ndarray:
    """Third column of the rotation of a unit quaternion (x, y, z, w): the plane's Z axis."""
    x, y, z, w = (float(v) for v in quaternion_xyzw)
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


def _pose_errors(pose: dict, card) -> tuple[float, float]:
    """(position error / true distance, normal angle in degrees) of one reported pose."""
    true_t = np.asarray(card.pose.t, dtype=float)
    error = np.linalg.norm(np.asarray(pose["position"]) - true_t) / np.linalg.norm(true_t)
    cosine = abs(_normal(pose["orientation"]) @ _normal(card.pose.quaternion_xyzw))
    return float(error), float(np.degrees(np.arccos(min(cosine, 1.0))))


def _check_pose(detection: dict, card, bag: Path) -> None:
    """The true pose is the reported pose or one of its reported alternatives (the two-fold
    ambiguity of a plane seen from one view, Forsyth et al. §IV), within TOLERANCES."""
    position_tolerance, normal_tolerance_deg = TOLERANCES[bag.stem]
    candidates = [detection["pose"], *detection["pose_alternatives"]]
    errors = [_pose_errors(p, card) for p in candidates]
    assert any(e <= position_tolerance and a <= normal_tolerance_deg for e, a in errors), \
        (detection["label"], errors)


def _same_detections(online: dict[int, dict], offline: dict[int, dict]) -> None:
    assert sorted(online) == sorted(offline)
    for stamp, obj in online.items():
        ref = offline[stamp]
        assert obj["frame_id"] == ref["frame_id"]
        assert [(d["label"], d["model_id"], d["conics"], d["score"]) for d in obj["detections"]] == \
            [(d["label"], d["model_id"], d["conics"], d["score"]) for d in ref["detections"]]
        for d, r in zip(obj["detections"], ref["detections"]):
            np.testing.assert_allclose(d["pose"]["position"], r["pose"]["position"], atol=SAME_POSE_M)
            np.testing.assert_allclose(d["pose"]["orientation"], r["pose"]["orientation"], atol=SAME_POSE_M)


@pytest.fixture
def database(tmp_path: Path) -> Path:
    return model_base(tmp_path / "models.sqlite", list(MODEL_BASE_15))


def test_orbit_bag_through_separate_processes_matches_ground_truth_and_process(ros_env, database, tmp_path) -> None:
    bag = BAGS / "labels_orbit.mcap"
    result = replay(bag, database, tmp_path, ros_env)
    assert result.exit_codes == {name: 0 for name in result.exit_codes}, result.logs
    truth = _truth(bag)
    assert sorted(result.detections) == sorted(truth)
    for stamp, obj in result.detections.items():
        frame = truth[stamp]
        assert obj["frame_id"] == "camera_optical_frame"
        assert sorted(d["label"] for d in obj["detections"]) == sorted(c.label for c in frame.cards)
        cards = {c.label: c for c in frame.cards}
        for d in obj["detections"]:
            _check_pose(d, cards[d["label"]], bag)
        poses = result.poses[stamp]
        assert poses.header.frame_id == obj["frame_id"]
        assert [[p.position.x, p.position.y, p.position.z] for p in poses.poses] == \
            [d["pose"]["position"] for d in obj["detections"]]
    _same_detections(result.detections, process_offline(bag, database, tmp_path, ros_env))


def test_still_bag_through_the_one_process_pipeline_matches_process(ros_env, database, tmp_path) -> None:
    bag = BAGS / "labels_still.mcap"
    result = replay(bag, database, tmp_path, ros_env, one_process=True, stop_signal=signal.SIGTERM)
    assert result.exit_codes == {name: 0 for name in result.exit_codes}, result.logs
    truth = _truth(bag)
    assert sorted(result.detections) == sorted(truth)
    reported = 0
    for stamp, obj in result.detections.items():
        cards = {c.label: c for c in truth[stamp].cards}
        for d in obj["detections"]:
            assert d["label"] in cards, (stamp, d["label"], sorted(cards))
            _check_pose(d, cards[d["label"]], bag)
            reported += 1
    assert reported > 0
    _same_detections(result.detections, process_offline(bag, database, tmp_path, ros_env))


#: The object bag's tolerances against the truth: angle between the planes (degrees), object origin (fraction
#: of its distance), object rotation (degrees).  Its faces are small and it has clutter, noise sigma 1.5.
OBJECT_TOLERANCES = (1.5, 0.02, 3.0)


def _rotation_deg(quaternion_xyzw, R: np.ndarray) -> float:
    x, y, z, w = (float(v) for v in quaternion_xyzw)
    q = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    return float(np.degrees(np.arccos(np.clip((np.trace(q.T @ R) - 1) / 2, -1.0, 1.0))))


def test_object_bag_gives_its_3d_objects_with_their_pose_and_angle(ros_env, tmp_path) -> None:
    bag = BAGS / "object3d.mcap"
    database = model_base(tmp_path / "models.sqlite", ["wedge_60_left", "wedge_60_right", "circles_90_a",
                                                         "circles_90_b", "wedge_60", "circles_90"])
    result = replay(bag, database, tmp_path, ros_env)
    assert result.exit_codes == {name: 0 for name in result.exit_codes}, result.logs
    truth = _truth(bag)
    assert sorted(result.detections) == sorted(truth)
    angle_tol, position_tol, rotation_tol = OBJECT_TOLERANCES
    found = 0
    for stamp, obj in result.detections.items():
        objects = {o.name: o for o in truth[stamp].objects}
        planes = [d for d in obj["detections"] if d.get("kind") != "object"]
        for d in obj["detections"]:
            if d.get("kind") != "object":
                continue
            assert d["label"] in objects, (stamp, d["label"], sorted(objects))
            true_object = objects[d["label"]]
            # Built from two of this message's plane detections, the object's faces.
            assert sorted(planes[k]["label"] for k in d["faces"]) == sorted(
                c.label for c in truth[stamp].cards if c.label.startswith(d["label"]))
            assert abs(d["invariants"]["angle_deg"]["value"] - true_object.invariants["angle_deg"]) <= angle_tol
            true_t = np.asarray(true_object.pose.t)
            assert np.linalg.norm(np.asarray(d["pose"]["position"]) - true_t) <= position_tol * np.linalg.norm(true_t)
            assert _rotation_deg(d["pose"]["orientation"], true_object.pose.R) <= rotation_tol
            found += 1
    shown = sum(len(truth[s].objects) for s in truth)
    assert found >= 0.6 * shown, (found, shown)
    _same_detections(result.detections, process_offline(bag, database, tmp_path, ros_env))
