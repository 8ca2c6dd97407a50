"""Exact ground truth of a rendered frame, and its JSON-ready form.

For every card drawn (a label, a gasket or one face of a 3-D object):

- its pose: the plane frame in the camera optical frame (REP 103, metres),
  as ``R`` (3x3), ``t``, quaternion ``(x, y, z, w)``, slant and tilt in
  degrees as Forsyth et al. Table IV define them, ``distance`` (the
  paper's ``r``: depth where the optical axis meets the plane, m) and
  ``origin_distance`` (``|t|``, m), as :mod:`invariant_recognition.pose`
  reports them;
- ``homography``: card millimetres to undistorted pixels, ``K [r1 r2 t]``
  with the mm-to-m scale, normalised to ``H[2, 2] = 1``;
- for each edge conic: the plane conic (mm), the image conic in undistorted
  pixels (docs/architecture.md convention ``x^T C x = 0``, pixel centres at integers,
  unit Frobenius norm, negative inside), its ellipse parameters in the
  image, and its visible fraction (share of the curve's image length that
  is inside the distorted image and not covered by a card drawn over it);
- derived from those: ``size_px`` (how far across its image conics reach,
  px) and ``least_visible_fraction`` (the smallest visible fraction of its
  conics), written to the dict for readers and recomputed when read back.

:meth:`FrameTruth.to_dict` gives plain lists and floats (``json.dumps``
ready; ellipse angles as ``theta_deg``) and :meth:`FrameTruth.from_dict`
reads it back.  A whole sequence (what ``invariant-recognition render``
writes as ``<name>.ground_truth.json``) is :func:`sequence_document`::

    {"version": 1, "name": ..., "frame_id": ..., "topics": {...},
     "rate_hz": 30.0, "settings": {...}, "frames": [<FrameTruth.to_dict()>, ...]}
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from ..camera import Intrinsics
from ..conic import Ellipse, sample_ellipse
from ..errors import InputError
from .camera_pose import Pose, plane_angles

__all__ = [
    "GROUND_TRUTH_VERSION",
    "PoseTruth",
    "ConicTruth",
    "CardTruth",
    "ObjectTruth",
    "FrameTruth",
    "pose_truth",
    "intrinsics_to_dict",
    "intrinsics_from_dict",
    "sequence_document",
    "frames_from_document",
]

#: Version of the dict layout written by :meth:`FrameTruth.to_dict`.
GROUND_TRUTH_VERSION = 1

#: Points per image ellipse when measuring a card's size (even: antipodes included).
_SIZE_SAMPLES = 96


@dataclass(frozen=True, eq=False)
class PoseTruth:
    """A plane frame in the camera optical frame; see the module docstring."""

    R: np.ndarray
    t: np.ndarray
    quaternion_xyzw: np.ndarray
    slant_deg: float
    tilt_deg: float
    distance: float
    origin_distance: float

    @property
    def pose(self) -> Pose:
        """As a :class:`Pose`."""
        return Pose(self.R, self.t)


@dataclass(frozen=True, eq=False)
class ConicTruth:
    """One edge conic of a card as the camera sees it.

    ``exact``: False for a conic fitted to a non-conic outline (gaskets).
    ``plane_conic``: mm in the card frame; ``image_conic``: undistorted
    pixels; ``ellipse``: ``image_conic`` as an ellipse (px, theta rad), or
    None if the image conic is not an ellipse.
    """

    index: int
    exact: bool
    plane_conic: np.ndarray
    image_conic: np.ndarray
    ellipse: Ellipse | None
    visible_fraction: float


@dataclass(frozen=True, eq=False)
class CardTruth:
    """One card in a frame.

    ``label``: the card's model label; ``kind``: label / gasket / face;
    ``object``, ``face``: the 3-D object and face index it belongs to (or
    None); ``corners_px``: its four corners (order of
    :meth:`Card.corners_mm`) in undistorted pixels; ``draw_order``: 0 is
    drawn first (farthest).
    """

    label: str
    kind: str
    object: str | None
    face: int | None
    pose: PoseTruth
    homography: np.ndarray
    corners_px: np.ndarray
    conics: tuple[ConicTruth, ...]
    draw_order: int

    @property
    def least_visible_fraction(self) -> float:
        """The smallest visible fraction of the card's conics (1.0 for a card without conics)."""
        return min((c.visible_fraction for c in self.conics), default=1.0)

    @property
    def size_px(self) -> float:
        """How far across the card's conics reach in the image: the largest distance
        between two points of its image ellipses (undistorted pixels; 0 without any)."""
        pts = [sample_ellipse(c.ellipse, _SIZE_SAMPLES) for c in self.conics if c.ellipse is not None]
        if not pts:
            return 0.0
        cloud = np.vstack(pts).astype(np.float32)
        hull = cv2.convexHull(cloud).reshape(-1, 2).astype(np.float64)
        return float(np.max(np.linalg.norm(hull[:, None] - hull[None], axis=2)))


@dataclass(frozen=True, eq=False)
class ObjectTruth:
    """A 3-D object in a frame: its frame's pose and its Euclidean invariants."""

    name: str
    pose: PoseTruth
    invariants: dict[str, float]


@dataclass(frozen=True, eq=False)
class FrameTruth:
    """Everything known about one rendered frame."""

    index: int
    stamp_ns: int
    intrinsics: Intrinsics
    cards: tuple[CardTruth, ...]
    objects: tuple[ObjectTruth, ...] = field(default_factory=tuple)
    encoding: str = "mono8"

    def card(self, label: str) -> CardTruth:
        """The card with ``label``; :class:`InputError` when it is not in the frame."""
        for card in self.cards:
            if card.label == label:
                return card
        raise InputError(f"no card {label!r} in frame {self.index}; present: {[c.label for c in self.cards]}")

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form (see the module docstring)."""
        return {
            "version": GROUND_TRUTH_VERSION,
            "index": self.index,
            "stamp_ns": int(self.stamp_ns),
            "encoding": self.encoding,
            "intrinsics": intrinsics_to_dict(self.intrinsics),
            "cards": [_card_to_dict(c) for c in self.cards],
            "objects": [
                {"name": o.name, "pose": _pose_to_dict(o.pose), "invariants": {k: float(v) for k, v in o.invariants.items()}}
                for o in self.objects
            ],
        }

    @staticmethod
    def from_dict(data: dict[str, Any]) -> "FrameTruth":
        """Inverse of :meth:`to_dict`; :class:`InputError` on another version or missing keys."""
        try:
            if data["version"] != GROUND_TRUTH_VERSION:
                raise InputError(f"ground truth version {data['version']!r} is not {GROUND_TRUTH_VERSION}")
            return FrameTruth(
                index=int(data["index"]),
                stamp_ns=int(data["stamp_ns"]),
                intrinsics=intrinsics_from_dict(data["intrinsics"]),
                cards=tuple(_card_from_dict(c) for c in data["cards"]),
                objects=tuple(
                    ObjectTruth(o["name"], _pose_from_dict(o["pose"]), dict(o["invariants"])) for o in data["objects"]
                ),
                encoding=str(data["encoding"]),
            )
        except (KeyError, TypeError) as exc:
            raise InputError(f"ground truth dict is missing or mistypes {exc}") from None


def pose_truth(pose: Pose) -> PoseTruth:
    """All pose descriptions of ``pose`` (plane frame in camera frame)."""
    angles = plane_angles(pose)
    return PoseTruth(pose.R.copy(), pose.t.copy(), pose.quaternion_xyzw(), angles.slant_deg, angles.tilt_deg,
                     angles.distance, angles.origin_distance)


def intrinsics_to_dict(intr: Intrinsics) -> dict[str, Any]:
    """``width, height, K (3x3), D, distortion_model, P (3x4)`` as lists."""
    return {
        "width": intr.width,
        "height": intr.height,
        "K": intr.K.tolist(),
        "D": intr.D.tolist(),
        "distortion_model": intr.distortion_model,
        "P": np.asarray(intr.P).tolist(),
    }


def intrinsics_from_dict(data: dict[str, Any]) -> Intrinsics:
    """Inverse of :func:`intrinsics_to_dict`."""
    return Intrinsics(int(data["width"]), int(data["height"]), np.array(data["K"]), np.array(data["D"], dtype=float),
                      data["distortion_model"], np.array(data["P"]))


def _pose_to_dict(p: PoseTruth) -> dict[str, Any]:
    return {
        "R": p.R.tolist(), "t": p.t.tolist(), "quaternion_xyzw": p.quaternion_xyzw.tolist(),
        "slant_deg": p.slant_deg, "tilt_deg": p.tilt_deg, "distance": p.distance, "origin_distance": p.origin_distance,
    }


def _pose_from_dict(d: dict[str, Any]) -> PoseTruth:
    return PoseTruth(np.array(d["R"]), np.array(d["t"]), np.array(d["quaternion_xyzw"]), float(d["slant_deg"]),
                     float(d["tilt_deg"]), float(d["distance"]), float(d["origin_distance"]))


def _ellipse_to_dict(e: Ellipse | None) -> dict[str, float] | None:
    if e is None:
        return None
    return {"cx": e.cx, "cy": e.cy, "a": e.a, "b": e.b, "theta_deg": math.degrees(e.theta)}


def _card_to_dict(c: CardTruth) -> dict[str, Any]:
    return {
        "label": c.label, "kind": c.kind, "object": c.object, "face": c.face, "draw_order": c.draw_order,
        "size_px": c.size_px, "least_visible_fraction": c.least_visible_fraction,
        "pose": _pose_to_dict(c.pose),
        "homography": c.homography.tolist(),
        "corners_px": c.corners_px.tolist(),
        "conics": [
            {
                "index": k.index, "exact": k.exact, "plane_conic_mm": k.plane_conic.tolist(),
                "image_conic": k.image_conic.tolist(), "ellipse": _ellipse_to_dict(k.ellipse),
                "visible_fraction": k.visible_fraction,
            }
            for k in c.conics
        ],
    }


def _card_from_dict(d: dict[str, Any]) -> CardTruth:
    conics = []
    for k in d["conics"]:
        e = k["ellipse"]
        ellipse = None if e is None else Ellipse(e["cx"], e["cy"], e["a"], e["b"], math.radians(e["theta_deg"]))
        conics.append(ConicTruth(int(k["index"]), bool(k["exact"]), np.array(k["plane_conic_mm"]),
                                 np.array(k["image_conic"]), ellipse, float(k["visible_fraction"])))
    return CardTruth(d["label"], d["kind"], d["object"], d["face"], _pose_from_dict(d["pose"]),
                     np.array(d["homography"]), np.array(d["corners_px"]), tuple(conics), int(d["draw_order"]))


def sequence_document(
    name: str, frames: list[FrameTruth], frame_id: str, topics: dict[str, str], rate_hz: float,
    settings: dict[str, Any],
) -> dict[str, Any]:
    """The ground truth of a whole sequence as one JSON-ready dict (see the module docstring)."""
    return {
        "version": GROUND_TRUTH_VERSION,
        "name": name,
        "frame_id": frame_id,
        "topics": dict(topics),
        "rate_hz": float(rate_hz),
        "settings": dict(settings),
        "frames": [f.to_dict() for f in frames],
    }


def frames_from_document(document: dict[str, Any]) -> list[FrameTruth]:
    """The frames of a :func:`sequence_document`; :class:`InputError` when malformed."""
    if not isinstance(document, dict) or document.get("version") != GROUND_TRUTH_VERSION:
        version = document.get("version") if isinstance(document, dict) else None
        raise InputError(f"not a version {GROUND_TRUTH_VERSION} ground truth document (version {version!r})")
    frames = document.get("frames")
    if not isinstance(frames, list):
        raise InputError("ground truth document has no list of frames")
    return [FrameTruth.from_dict(f) for f in frames]
