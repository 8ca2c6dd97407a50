"""Cards (planar objects) and rigid 3-D objects made of several cards.

A :class:`Card` is a rectangle ``width_mm`` x ``height_mm`` centred on the
origin of its plane frame (X, Y on the plane in mm, Z its normal), with
:mod:`shapes <invariant_recognition.render.shapes>` printed on it in order
(later shapes cover earlier ones).  Its *edges* are the boundaries of those
shapes, each with a conic; its *model* is its name plus those conics in mm
(what a model file holds).  A *transparent* card is clear film: only its
shapes are drawn, and what lies behind it shows through elsewhere (the rim
of a glass over the liquid inside it, Forsyth et al. Fig. 11).

A :class:`RigidObject` is two or more cards (:class:`Face`) rigidly joined,
each at a fixed pose in the object frame (metres), e.g. two planes at 60
degrees carrying conic-pair labels (Forsyth et al. Fig. 9) or two planes at
90 degrees carrying circles (Fig. 10).  Its Euclidean invariants (§V) are
computed from that geometry: :meth:`RigidObject.face_pair_invariants`
gives those of :mod:`invariant_recognition.objects.geometry` between the
origins of two faces (where their labels or circles are centred).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..conic import conic_centre
from ..errors import InputError
from ..objects.geometry import FacePairInvariants, face_pair_invariants
from .camera_pose import Pose
from .shapes import Annulus, Colour, EdgeCurve, FilledEllipse, Gasket

__all__ = ["Shape", "Card", "Face", "RigidObject", "Item"]

#: Anything a card can carry.
Shape = FilledEllipse | Annulus | Gasket


@dataclass(frozen=True, eq=False)
class Card:
    """A printed rectangular card (plane frame origin at its centre, mm).

    ``name``: the label it carries (model label).  ``kind``: ``"label"``,
    ``"gasket"`` or ``"face"`` (a face of a 3-D object), for bookkeeping.
    ``colour``: BGR paper colour, grey levels.  ``transparent``: clear
    film instead of paper (``colour`` unused): only the shapes are drawn.
    """

    name: str
    width_mm: float
    height_mm: float
    shapes: tuple[Shape, ...]
    kind: str = "label"
    colour: Colour = (225.0, 225.0, 225.0)
    transparent: bool = False

    def __post_init__(self) -> None:
        if not (self.width_mm > 0 and self.height_mm > 0):
            raise InputError(f"card {self.name!r}: size must be positive, got {self.width_mm} x {self.height_mm} mm")
        if not self.name:
            raise InputError("a card needs a non-empty name")
        for shape in self.shapes:
            x0, y0, x1, y1 = shape.bounds()
            if x0 < -self.width_mm / 2 or x1 > self.width_mm / 2 or y0 < -self.height_mm / 2 or y1 > self.height_mm / 2:
                raise InputError(
                    f"card {self.name!r}: shape bounds ({x0:.1f}, {y0:.1f})..({x1:.1f}, {y1:.1f}) mm "
                    f"leave the {self.width_mm} x {self.height_mm} mm card"
                )

    def corners_mm(self) -> np.ndarray:
        """Card corners ``(4, 2)`` in mm: (-w/2,-h/2), (w/2,-h/2), (w/2,h/2), (-w/2,h/2)."""
        w, h = self.width_mm / 2, self.height_mm / 2
        return np.array([[-w, -h], [w, -h], [w, h], [-w, h]])

    def edges(self) -> list[EdgeCurve]:
        """Every shape's edges, in shape order."""
        return [edge for shape in self.shapes for edge in shape.edges()]

    def model_conics(self) -> list[np.ndarray]:
        """The conics of :meth:`edges`, mm in the plane frame (the card's model)."""
        return [edge.conic for edge in self.edges()]


@dataclass(frozen=True, eq=False)
class Face:
    """One card of a rigid object and its pose in the object frame (metres).

    ``circle_radius_mm``: when the face stands for one circle centred at the
    card's origin (a circle object's face), its radius in mm; None for a
    face that carries a label.
    """

    card: Card
    pose: Pose
    circle_radius_mm: float | None = None

    def __post_init__(self) -> None:
        r = self.circle_radius_mm
        if r is not None and not (math.isfinite(r) and r > 0):
            raise InputError(f"face {self.card.name!r}: circle radius must be positive and finite, got {r!r} mm")


@dataclass(frozen=True, eq=False)
class RigidObject:
    """Cards rigidly joined; poses of the faces in the object frame."""

    name: str
    faces: tuple[Face, ...]
    description: str = field(default="")

    def __post_init__(self) -> None:
        if len(self.faces) < 2:
            raise InputError(f"object {self.name!r}: a 3-D object needs two or more faces, got {len(self.faces)}")

    def euclidean_invariants(self) -> dict[str, float]:
        """Euclidean invariants of the first two faces (Forsyth et al. §V).

        ``angle_deg``: angle between the face planes (between their normals,
        folded to [0, 90]).  ``d_c_mm``: distance between the centres of the
        first conic of each face; ``theta_n1_deg``, ``theta_n2_deg``: angle
        between the line joining those centres and each face normal, folded
        to [0, 90]; ``theta_u_deg``: angle between that line and ``n1 x n2``
        (absent when the planes are parallel).  For circles the conic centre
        is the circle's centre.
        """
        f1, f2 = self.faces[0], self.faces[1]
        n1, n2 = f1.pose.R[:, 2], f2.pose.R[:, 2]
        out = {"angle_deg": _line_angle_deg(n1, n2)}
        c1 = f1.pose.apply(_centre_m(f1.card))
        c2 = f2.pose.apply(_centre_m(f2.card))
        joint = c2 - c1
        out["d_c_mm"] = float(np.linalg.norm(joint) * 1e3)
        out["theta_n1_deg"] = _line_angle_deg(joint, n1)
        out["theta_n2_deg"] = _line_angle_deg(joint, n2)
        u = np.cross(n1, n2)
        if np.linalg.norm(u) > 1e-9:
            out["theta_u_deg"] = _line_angle_deg(joint, u)
        return out

    def face_pair_invariants(self, first: int = 0, second: int = 1) -> FacePairInvariants:
        """Euclidean invariants of faces ``first`` and ``second`` (:func:`~invariant_recognition.objects.geometry.face_pair_invariants`).

        Normals are the faces' Z axes, centres the faces' origins in mm (the
        label's or circle's centre), ``radius`` the first face's circle
        radius in mm when it has one: ``d_c`` and ``separation`` in mm.
        """
        count = len(self.faces)
        if not (0 <= first < count and 0 <= second < count and first != second):
            raise InputError(f"object {self.name!r}: faces {first}, {second} are not two of its {count} faces")
        f1, f2 = self.faces[first], self.faces[second]
        return face_pair_invariants(f1.pose.R[:, 2], f1.pose.t * 1e3, f2.pose.R[:, 2], f2.pose.t * 1e3,
                                    radius=f1.circle_radius_mm)


#: What a scene can place: a single card or a rigid object.
Item = Card | RigidObject


def _centre_m(card: Card) -> np.ndarray:
    centre = conic_centre(card.model_conics()[0])
    return np.array([centre[0] * 1e-3, centre[1] * 1e-3, 0.0])


def _line_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    cos = abs(float(a @ b)) / (np.linalg.norm(a) * np.linalg.norm(b))
    return math.degrees(math.acos(min(1.0, float(cos))))
