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

A recognised 3-D object (:class:`invariant_recognition.objects.recognition.ObjectDetection`)
is one more entry, after the plane detections, with ``"kind": "object"``;
``model_id`` is null (objects are named by their label), ``faces`` lists
the indices, in this message's ``detections``, of the plane detections it
was built from, ``conics`` the image conics of its circle faces, ``pose``
the object frame (same layout), ``invariants`` its measured Euclidean
invariants (``value`` in degrees or the object model's length unit,
``sigma`` its first-order standard deviation, ``focal_rate`` its change per
+1 % focal length error; null when unknown), ``degenerate`` the invariants
the view does not define, with why, and ``solutions`` the number of
candidate solutions::

    {"kind": "object", "label": "wedge_60", "model_id": null, "score": 0.93,
     "faces": [0, 1], "conics": [], "pose": {...}, "pose_alternatives": [],
     "invariants": {"angle_deg": {"value": 60.4, "sigma": 0.3, "focal_rate": 0.01}, ...},
     "degenerate": {}, "solutions": 4}

Plane detections have no ``kind`` key (readers take its absence as a plane).
``~/poses`` holds the object poses after the plane poses, and ``~/markers``
draws each posed object's frame axes (red X, green Y, blue Z, 5 cm) and a
line joining its faces' origins.

A detection is any object with the attributes ``label``, ``model_id``,
``score``, ``conics`` (indices into the frame's conics), ``invariants``,
``pose`` (``None`` or a pose with ``t`` (3,) metres, ``quaternion`` (4,)
xyzw, ``slant_deg``, ``tilt_deg``, ``distance``) and ``pose_alternatives``;
an object detection has ``label``, ``score``, ``faces``, ``conics``,
``pose``, ``invariants`` (name to a record with ``value``, ``sigma``,
``focal_rate``), ``degenerate``, ``solutions`` and ``face_centres``
((k, 3) metres, camera frame).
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
    "OBJECT_AXIS_M",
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


def _number(value: Any) -> float | None:
    """``value`` as a float, or None (JSON null) when it is not finite."""
    v = float(value)
    return v if math.isfinite(v) else None


def _object_dict(obj: Any) -> dict[str, Any]:
    return {
        "kind": "object",
        "label": str(obj.label),
        "model_id": None,
        "score": round(float(obj.score), 6),
        "faces": [int(i) for i in obj.faces],
        "conics": [int(i) for i in obj.conics],
        "pose": _pose_dict(obj.pose),
        "pose_alternatives": [],
        "invariants": {str(name): {"value": _number(m.value), "sigma": _number(m.sigma),
                                   "focal_rate": _number(m.focal_rate)}
                       for name, m in obj.invariants.items()},
        "degenerate": {str(name): str(reason) for name, reason in obj.degenerate.items()},
        "solutions": int(obj.solutions),
    }


def detections_to_json(header: Header, detections: Sequence[Any], objects: Sequence[Any] = ()) -> dict[str, Any]:
    """The version-1 ``~/detections`` object for one image (a plain dict); ``objects`` follow the planes."""
    _check_faces(detections, objects)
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
        ] + [_object_dict(o) for o in objects],
    }


def _check_faces(detections: Sequence[Any], objects: Sequence[Any]) -> None:
    for k, obj in enumerate(objects):
        bad = [int(i) for i in obj.faces if not 0 <= int(i) < len(detections)]
        if bad:
            raise MessageFormatError(f"object {k} ({obj.label!r}) names plane detections {bad}, "
                                     f"but there are {len(detections)}")


def detections_to_string(header: Header, detections: Sequence[Any], objects: Sequence[Any] = ()) -> String:
    """``detections_to_json`` serialised into a ``std_msgs/String``."""
    return String(data=json.dumps(detections_to_json(header, detections, objects), separators=(",", ":"),
                                  allow_nan=False))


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
        if det.get("kind") == "object":
            for key, kind in (("faces", list), ("invariants", dict), ("degenerate", dict), ("solutions", int)):
                if not isinstance(det.get(key), kind):
                    raise MessageFormatError(f"object detection {i} has no {key!r} {kind.__name__}")
    return obj


def _pose_msg(pose: Any) -> Pose:
    t = np.asarray(pose.t, dtype=float).ravel()
    q = np.asarray(pose.quaternion, dtype=float).ravel()
    return Pose(
        position=Point(x=float(t[0]), y=float(t[1]), z=float(t[2])),
        orientation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
    )


def detections_to_pose_array(header: Header, detections: Sequence[Any], objects: Sequence[Any] = ()) -> PoseArray:
    """The poses of the posed detections, then of the posed objects, in order, under the image header."""
    return PoseArray(header=header, poses=[_pose_msg(d.pose) for d in [*detections, *objects] if d.pose is not None])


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
    objects: Sequence[Any] = (),
) -> MarkerArray:
    """RViz/Foxglove markers: each posed detection's outlines and label, then each posed object.

    ``outlines[i]`` lists, for detection ``i``, arrays of shape ``(n, 3)``:
    points of the model's curves in the camera optical frame, metres (empty
    for detections without a pose).  ``lifetime_s``: how long a marker stays
    if no newer one replaces it, seconds.  An object gets a LINE_LIST of
    its frame axes (:data:`OBJECT_AXIS_M` long, X red, Y green, Z blue), a
    LINE_STRIP joining its faces' origins and a text label.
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
    for obj in objects:
        if obj.pose is None:
            continue
        markers += _object_markers(header, namespace, next_id, life, obj)
        next_id += 3
    return MarkerArray(markers=markers)


#: Length of the object frame axes drawn in ``~/markers``, metres.
OBJECT_AXIS_M = 0.05

_AXIS_COLOURS = (ColorRGBA(r=1.0, g=0.0, b=0.0, a=1.0), ColorRGBA(r=0.0, g=1.0, b=0.0, a=1.0),
                 ColorRGBA(r=0.0, g=0.0, b=1.0, a=1.0))


def _object_markers(header: Header, namespace: str, first_id: int, life: Duration, obj: Any) -> list[Marker]:
    """The axes (LINE_LIST), the face line (LINE_STRIP) and the label (TEXT) of one posed object."""
    origin = np.asarray(obj.pose.t, dtype=float).reshape(3)
    rot = np.asarray(obj.pose.R, dtype=float).reshape(3, 3)
    colour = _colour(str(obj.label))
    axes = Marker(header=header, ns=namespace, id=first_id, type=Marker.LINE_LIST, action=Marker.ADD, lifetime=life,
                  color=colour)
    axes.pose.orientation.w = 1.0
    axes.scale.x = 0.003  # line width, metres
    for k in range(3):
        tip = origin + OBJECT_AXIS_M * rot[:, k]
        axes.points += [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in (origin, tip)]
        axes.colors += [_AXIS_COLOURS[k], _AXIS_COLOURS[k]]
    joint = Marker(header=header, ns=namespace, id=first_id + 1, type=Marker.LINE_STRIP, action=Marker.ADD,
                   lifetime=life, color=colour)
    joint.pose.orientation.w = 1.0
    joint.scale.x = 0.002  # line width, metres
    centres = np.asarray(obj.face_centres, dtype=float).reshape(-1, 3)
    joint.points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in centres]
    text = Marker(header=header, ns=namespace, id=first_id + 2, type=Marker.TEXT_VIEW_FACING, action=Marker.ADD,
                  lifetime=life, color=colour)
    text.pose = _pose_msg(obj.pose)
    text.scale.z = 0.02  # text height, metres
    angle = obj.invariants.get("angle_deg")
    text.text = f"{obj.label} ({float(obj.score):.2f})" + (
        f" {float(angle.value):.1f} deg" if angle is not None and math.isfinite(float(angle.value)) else "")
    return [axes, joint, text]
