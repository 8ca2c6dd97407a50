"""Detections adapter: JSON layout of docs/architecture.md, PoseArray order, markers."""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseArray
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Header, String
from visualization_msgs.msg import Marker, MarkerArray

from invariant_recognition.errors import MessageFormatError
from invariant_recognition.objects.recognition import ObjectDetection
from invariant_recognition.pose.homography import PlanePose
from msg_adapters.detections import (
    OBJECT_AXIS_M,
    detections_to_markers,
    detections_to_pose_array,
    detections_to_string,
    parse_detections,
)


@dataclass
class _Pose:
    t: np.ndarray
    quaternion: np.ndarray
    slant_deg: float = 30.0
    tilt_deg: float = 10.0
    distance: float = 0.5


@dataclass
class _Det:
    label: str
    model_id: int
    score: float
    conics: list[int]
    invariants: list[float]
    pose: _Pose | None
    pose_alternatives: list[_Pose] = field(default_factory=list)


HEADER = Header(stamp=Time(sec=12, nanosec=345), frame_id="camera_optical_frame")
POSE = _Pose(np.array([0.1, -0.2, 0.6]), np.array([0.0, 0.0, 0.38268343, 0.92387953]))
DETS = [
    _Det("tape_label", 3, 0.97, [4, 7], [4.47, 5.46], POSE, [_Pose(np.array([0.1, -0.2, 0.61]), np.array([0, 0, 0, 1.0]))]),
    _Det("washer", 5, 0.8, [1, 2], [2.0, 2.0], None),
]


def test_json_has_the_design_layout() -> None:
    obj = json.loads(detections_to_string(HEADER, DETS).data)
    assert obj["version"] == 1
    assert obj["stamp"] == {"sec": 12, "nanosec": 345}
    assert obj["frame_id"] == "camera_optical_frame"
    first, second = obj["detections"]
    assert first["label"] == "tape_label" and first["model_id"] == 3 and first["conics"] == [4, 7]
    assert first["pose"]["position"] == pytest.approx([0.1, -0.2, 0.6])
    assert first["pose"]["orientation"] == pytest.approx([0.0, 0.0, 0.38268343, 0.92387953])
    assert set(first["pose"]) == {"position", "orientation", "slant_deg", "tilt_deg", "distance"}
    assert len(first["pose_alternatives"]) == 1
    assert second["pose"] is None
    assert parse_detections(detections_to_string(HEADER, DETS)) == obj


def test_pose_array_keeps_order_and_skips_unposed() -> None:
    msg = deserialize_message(serialize_message(detections_to_pose_array(HEADER, DETS)), PoseArray)
    assert msg.header.stamp.sec == 12 and msg.header.frame_id == "camera_optical_frame"
    assert len(msg.poses) == 1
    assert msg.poses[0].position.z == pytest.approx(0.6)
    assert msg.poses[0].orientation.w == pytest.approx(0.92387953)


def test_markers_outline_and_label() -> None:
    circle = np.column_stack([np.cos(np.linspace(0, 6, 20)) * 0.02, np.sin(np.linspace(0, 6, 20)) * 0.02, np.full(20, 0.6)])
    msg = detections_to_markers(HEADER, DETS, [[circle], []])
    assert isinstance(msg, MarkerArray)
    kinds = [m.type if m.action != Marker.DELETEALL else "clear" for m in msg.markers]
    assert kinds == ["clear", Marker.LINE_STRIP, Marker.TEXT_VIEW_FACING]
    strip = msg.markers[1]
    assert len(strip.points) == 21 and strip.points[0].x == strip.points[-1].x  # closed
    assert "tape_label" in msg.markers[2].text


def test_markers_reject_mismatched_outlines() -> None:
    with pytest.raises(MessageFormatError, match="outline lists"):
        detections_to_markers(HEADER, DETS, [[]])


def test_parse_rejects_non_json() -> None:
    with pytest.raises(MessageFormatError, match="not JSON"):
        parse_detections(String(data="{nope"))


def test_parse_rejects_unknown_version() -> None:
    with pytest.raises(MessageFormatError, match="version must be 1"):
        parse_detections('{"version": 2, "detections": []}')


def test_parse_rejects_missing_list() -> None:
    with pytest.raises(MessageFormatError, match="no 'detections' list"):
        parse_detections('{"version": 1}')


def test_parse_rejects_incomplete_detection() -> None:
    with pytest.raises(MessageFormatError, match="detection 0 has no 'pose'"):
        parse_detections('{"version": 1, "detections": [{"label": "a", "model_id": 1, "score": 1, "conics": []}]}')


def test_parse_rejects_oversized() -> None:
    with pytest.raises(MessageFormatError, match="more than"):
        parse_detections(" " * ((1 << 20) + 1))


# --- 3-D objects -------------------------------------------------------------------------------------------------

class _Measured(NamedTuple):
    value: float
    sigma: float
    focal_rate: float


def _object(faces=(0,), pose: PlanePose | None = None) -> ObjectDetection:
    rot = rotation_about_y(math.radians(20.0))
    return ObjectDetection(
        label="wedge_60", score=0.9, faces=tuple(faces), conics=(), solutions=4,
        pose=pose if pose is not None else PlanePose.from_rt(rot, np.array([0.02, -0.01, 0.5])),
        invariants={"angle_deg": _Measured(60.4, 0.3, 0.01), "d_c": _Measured(101.0, float("nan"), 0.5)},
        degenerate={"theta_u_deg": "parallel planes: n1 x n2 has no direction"},
        model_faces=(0, 1), face_centres=np.array([[0.0, 0.0, 0.5], [0.05, 0.0, 0.52]]),
    )


def rotation_about_y(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def test_object_entry_follows_the_planes_with_its_invariants() -> None:
    obj = json.loads(detections_to_string(HEADER, DETS, [_object()]).data)
    plane, _, entry = obj["detections"]
    assert "kind" not in plane  # plane detections keep their layout
    assert entry["kind"] == "object" and entry["label"] == "wedge_60" and entry["model_id"] is None
    assert entry["faces"] == [0] and entry["conics"] == [] and entry["solutions"] == 4
    assert entry["pose"]["position"] == pytest.approx([0.02, -0.01, 0.5])
    assert entry["pose"]["slant_deg"] == pytest.approx(20.0)
    assert entry["invariants"]["angle_deg"] == {"value": 60.4, "sigma": 0.3, "focal_rate": 0.01}
    assert entry["invariants"]["d_c"]["sigma"] is None  # NaN is not JSON
    assert entry["degenerate"] == {"theta_u_deg": "parallel planes: n1 x n2 has no direction"}
    assert parse_detections(detections_to_string(HEADER, DETS, [_object()])) == obj


def test_object_naming_a_missing_plane_detection_is_refused() -> None:
    with pytest.raises(MessageFormatError, match=r"names plane detections \[2\], but there are 2"):
        detections_to_string(HEADER, DETS, [_object(faces=(0, 2))])


def test_pose_array_carries_the_object_pose_after_the_planes() -> None:
    msg = detections_to_pose_array(HEADER, DETS, [_object()])
    assert len(msg.poses) == 2
    assert msg.poses[1].position.x == pytest.approx(0.02) and msg.poses[1].position.z == pytest.approx(0.5)
    assert msg.poses[1].orientation.y == pytest.approx(math.sin(math.radians(10.0)))


def test_object_markers_show_its_axes_and_join_its_faces() -> None:
    obj = _object()
    msg = detections_to_markers(HEADER, DETS, [[], []], objects=[obj])
    axes, joint, text = msg.markers[-3:]
    assert axes.type == Marker.LINE_LIST and len(axes.points) == 6
    for k in range(3):
        start = np.array([axes.points[2 * k].x, axes.points[2 * k].y, axes.points[2 * k].z])
        tip = np.array([axes.points[2 * k + 1].x, axes.points[2 * k + 1].y, axes.points[2 * k + 1].z])
        np.testing.assert_allclose(start, obj.pose.t, atol=1e-12)
        np.testing.assert_allclose(tip - start, OBJECT_AXIS_M * obj.pose.R[:, k], atol=1e-12)
    assert [(c.r, c.g, c.b) for c in axes.colors[::2]] == [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)]
    assert joint.type == Marker.LINE_STRIP
    np.testing.assert_allclose([[p.x, p.y, p.z] for p in joint.points], obj.face_centres, atol=1e-12)
    assert text.type == Marker.TEXT_VIEW_FACING and "wedge_60" in text.text and "60.4 deg" in text.text
    assert len({m.id for m in msg.markers[1:]}) == len(msg.markers) - 1


def test_unposed_object_has_no_markers_nor_pose() -> None:
    unposed = dataclasses.replace(_object(), pose=None)
    planes_only = len(detections_to_markers(HEADER, DETS, [[], []]).markers)
    assert len(detections_to_markers(HEADER, DETS, [[], []], objects=[unposed]).markers) == planes_only
    assert len(detections_to_pose_array(HEADER, DETS, [unposed]).poses) == 1


@pytest.mark.parametrize("key", ["faces", "invariants", "degenerate", "solutions"])
def test_parse_rejects_an_object_entry_without_its_keys(key: str) -> None:
    entry = json.loads(detections_to_string(HEADER, [], [_object(faces=())]).data)
    del entry["detections"][0][key]
    with pytest.raises(MessageFormatError, match=f"object detection 0 has no '{key}'"):
        parse_detections(json.dumps(entry))
