"""Detections adapter: JSON layout of docs/architecture.md, PoseArray order, markers."""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseArray
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Header, String
from visualization_msgs.msg import Marker, MarkerArray

from invariant_recognition.errors import MessageFormatError
from msg_adapters.detections import (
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
