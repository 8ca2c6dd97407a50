"""Recognised objects → ``~/detections`` JSON, ``~/poses`` and ``~/markers``.

``~/detections`` is a ``std_msgs/String`` holding one JSON object per image,
version 1::

    {"version": 1, "stamp": {"sec": 0, "nanosec": 0}, "frame_id": "camera_optical_frame",
     "detections": [
       {"label": "tape_label", "model_id": 3, "score": 0.97,
        "conics": [4, 7], "invariants": [4.47, 5.46],
        "pose": {"position": [x, y, z], "orientation": [qx, qy, qz, qw],
                 "slant_deg": 41.2, "tilt_deg": 12.0, "distance": 0.53},
        "pose_alternatives": []}]}

Positions are metres in the camera optical frame (REP 103), the orientation
is the model's plane frame (X, Y on the plane, Z its normal) in that frame as
a unit quaternion ``x, y, z, w``; ``pose`` is ``null`` without calibration.

``~/poses`` (``geometry_msgs/PoseArray``) holds the ``pose`` of every
detection that has one, in the order of the JSON list (detections without a
pose are skipped).  ``~/markers`` (``visualization_msgs/MarkerArray``) starts
with a DELETEALL marker, then for each posed detection one LINE_STRIP per
model outline (points in the camera frame, metres) and a text label.

The point recognizer's detections (``"kind": "point_set"``) have the same
keys, with ``conics`` empty, ``pose`` null, ``invariants`` ``[f_B, f_b]``
(Eq. 9 and 10), ``score`` the share of the model's non-basis points
matched, and two more: ``basis`` (the image indices of the origin and the
three basis points) and ``matches`` (``[model point, image point]`` pairs
of the other points)::

    {"kind": "point_set", "label": "dinosaur", "model_id": 7, "score": 0.75, "conics": [],
     "invariants": [0.012, 0.008], "pose": null, "pose_alternatives": [],
     "basis": [3, 0, 5, 9], "matches": [[4, 1], [6, 8], [7, 2]]}

A detection is any object with the attributes ``label``, ``model_id``,
``score``, ``conics`` (indices into the frame's conics), ``invariants``,
``pose`` (``None`` or a pose with ``t`` (3,) metres, ``quaternion`` (4,)
xyzw, ``slant_deg``, ``tilt_deg``, ``distance``) and ``pose_alternatives``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point, Pose, PoseArray, Quaternion
from std_msgs.msg import ColorRGBA, Header, String
from visualization_msgs.msg import Marker, MarkerArray

from invariant_recognition.errors import MessageFormatError

__all__ = [
    "DETECTIONS_VERSION",
    "detections_to_json",
    "detections_to_string",
    "parse_detections",
    "detections_to_pose_array",
    "detections_to_markers",
    "point_detections_to_string",
]

DETECTIONS_VERSION = 1

#: Largest ``~/detections`` JSON text accepted by :func:`parse_detections`, bytes.
MAX_JSON_BYTES = 1 << 20


def _pose_dict(pose: Any) -> dict[str, Any] | None:
    if pose is None:
        return None
    return {
        "position": [float(v) for v in np.asarray(pose.t, dtype=float).ravel()],
        "orientation": [float(v) for v in np.asarray(pose.quaternion, dtype=float).ravel()],
        "slant_deg": float(pose.slant_deg),
        "tilt_deg": float(pose.tilt_deg),
        "distance": float(pose.distance),
    }


def detections_to_json(header: Header, detections: Sequence[Any]) -> dict[str, Any]:
    """The version-1 ``~/detections`` object for one image (a plain dict)."""
    return {
        "version": DETECTIONS_VERSION,
        "stamp": {"sec": int(header.stamp.sec), "nanosec": int(header.stamp.nanosec)},
        "frame_id": header.frame_id,
        "detections": [
            {
                "label": str(d.label),
                "model_id": int(d.model_id),
                "score": round(float(d.score), 6),
                "conics": [int(i) for i in d.conics],
                "invariants": [float(v) for v in d.invariants],
                "pose": _pose_dict(d.pose),
                "pose_alternatives": [_pose_dict(p) for p in (d.pose_alternatives or [])],
            }
            for d in detections
        ],
    }


def detections_to_string(header: Header, detections: Sequence[Any]) -> String:
    """``detections_to_json`` serialised into a ``std_msgs/String``."""
    return String(data=json.dumps(detections_to_json(header, detections), separators=(",", ":"), allow_nan=False))


def point_detections_to_string(header: Header, detections: Sequence[Any], points_of: dict[int, int]) -> String:
    """The ``~/detections`` message of recognised point sets (:class:`~invariant_recognition.shape.recognition.PointDetection`).

    ``points_of``: each model's number of non-basis points (for ``score``).
    """
    obj = {
        "version": DETECTIONS_VERSION,
        "stamp": {"sec": int(header.stamp.sec), "nanosec": int(header.stamp.nanosec)},
        "frame_id": header.frame_id,
        "detections": [
            {"kind": "point_set", "label": str(d.label), "model_id": int(d.model_id),
             "score": round(d.matched / max(points_of.get(int(d.model_id), d.matched), 1), 6), "conics": [],
             "invariants": [float(d.f_B), float(d.f_b)], "pose": None, "pose_alternatives": [],
             "basis": [int(i) for i in d.basis], "matches": [[int(m), int(i)] for m, i in d.matches]}
            for d in detections
        ],
    }
    return String(data=json.dumps(obj, separators=(",", ":"), allow_nan=False))


def parse_detections(msg: String | str) -> dict[str, Any]:
    """Parse and check a ``~/detections`` message; raises :class:`MessageFormatError`."""
    text = msg.data if isinstance(msg, String) else msg
    if len(text) > MAX_JSON_BYTES:
        raise MessageFormatError(f"detections JSON is {len(text)} bytes, more than {MAX_JSON_BYTES}")
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MessageFormatError(f"detections is not JSON: {exc}") from None
    if not isinstance(obj, dict) or obj.get("version") != DETECTIONS_VERSION:
        found = obj.get("version") if isinstance(obj, dict) else type(obj).__name__
        raise MessageFormatError(f"detections version must be {DETECTIONS_VERSION}, got {found!r}")
    if not isinstance(obj.get("detections"), list):
        raise MessageFormatError("detections JSON has no 'detections' list")
    for i, det in enumerate(obj["detections"]):
        for key in ("label", "model_id", "score", "conics", "pose"):
            if not isinstance(det, dict) or key not in det:
                raise MessageFormatError(f"detection {i} has no {key!r}")
    return obj


def _pose_msg(pose: Any) -> Pose:
    t = np.asarray(pose.t, dtype=float).ravel()
    q = np.asarray(pose.quaternion, dtype=float).ravel()
    return Pose(
        position=Point(x=float(t[0]), y=float(t[1]), z=float(t[2])),
        orientation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
    )


def detections_to_pose_array(header: Header, detections: Sequence[Any]) -> PoseArray:
    """The poses of the posed detections, in order, under the image header."""
    return PoseArray(header=header, poses=[_pose_msg(d.pose) for d in detections if d.pose is not None])


def _colour(label: str) -> ColorRGBA:
    # A stable colour per label (hue from a string hash that does not vary per run).
    hue = (sum(ord(c) * 31**i for i, c in enumerate(label)) % 360) / 360.0
    r, g, b = (0.5 + 0.5 * math.cos(2 * math.pi * (hue + k / 3)) for k in range(3))
    return ColorRGBA(r=float(r), g=float(g), b=float(b), a=1.0)


def detections_to_markers(
    header: Header,
    detections: Sequence[Any],
    outlines: Sequence[Sequence[np.ndarray]],
    lifetime_s: float = 0.5,
    namespace: str = "invariant_recognition",
) -> MarkerArray:
    """RViz/Foxglove markers: each posed detection's outlines and label.

    ``outlines[i]`` lists, for detection ``i``, arrays of shape ``(n, 3)``:
    points of the model's curves in the camera optical frame, metres (empty
    for detections without a pose).  ``lifetime_s``: how long a marker stays
    if no newer one replaces it, seconds.
    """
    if len(outlines) != len(detections):
        raise MessageFormatError(f"{len(detections)} detections but {len(outlines)} outline lists")
    life = Duration(sec=int(lifetime_s), nanosec=int((lifetime_s % 1) * 1e9))
    markers = [Marker(header=header, ns=namespace, action=Marker.DELETEALL)]
    next_id = 0
    for det, curves in zip(detections, outlines):
        if det.pose is None:
            continue
        colour = _colour(str(det.label))
        for curve in curves:
            pts = np.asarray(curve, dtype=float).reshape(-1, 3)
            strip = Marker(header=header, ns=namespace, id=next_id, type=Marker.LINE_STRIP, action=Marker.ADD, lifetime=life, color=colour)
            strip.pose.orientation.w = 1.0
            strip.scale.x = 0.002  # line width, metres
            strip.points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in np.vstack([pts, pts[:1]])]
            markers.append(strip)
            next_id += 1
        text = Marker(header=header, ns=namespace, id=next_id, type=Marker.TEXT_VIEW_FACING, action=Marker.ADD, lifetime=life, color=colour)
        text.pose = _pose_msg(det.pose)
        text.scale.z = 0.02  # text height, metres
        text.text = f"{det.label} ({float(det.score):.2f})"
        markers.append(text)
        next_id += 1
    return MarkerArray(markers=markers)
