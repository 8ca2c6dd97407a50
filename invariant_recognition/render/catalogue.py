"""The catalogue of named objects the renderer can draw (Forsyth et al. §III–§V).

- 24 **labels**: cards carrying a pair of conics — 21 pairs of filled
  ellipses (``pair_01`` .. ``pair_21``, like the labels of Fig. 3), one pair
  of concentric circles (``concentric_01``: a dark disc with a mid-grey
  disc inside) and two circles drawn with a thick stroke (``ring_01``,
  ``ring_02``: each stroke gives two concentric edge circles).  Their
  conic-pair invariants are well apart (``test_render_catalogue.py``
  measures the separation); :data:`MODEL_BASE_15` names the 15 used by the
  model-base benchmark, as in the paper's model base of 15 labels.
- 13 **layouts** (:mod:`.layouts`): labels of 2 to 8 conics made of
  elliptical rings, nested rings and disks; :data:`MODEL_BASE_LAYOUTS`
  names them for a model base.
- 4 **gaskets** (§III-C, Fig. 5/8): dark parts with non-conic outlines
  (superellipses, rounded polygons) and circular holes; their model conics
  are the conic fitted to the outline and the holes.
- 12 **3-D objects** (§V), the objects of Tables VI-IX:

  - ``wedge_00``, ``wedge_15``, ..., ``wedge_90`` (:data:`WEDGE_NAMES`):
    two 110 x 80 mm planes hinged at 0 to 90 degrees in 15 degree steps,
    each carrying an ellipse-pair label (Fig. 9, Table VI).  All of them
    carry the same two labels, ``wedge_60_left`` and ``wedge_60_right``, as
    the paper's objects do: the angle between the planes tells them apart;
  - ``circles_eq_00``, ``circles_eq_45``, ``circles_eq_90``
    (:data:`CIRCLES_EQ_NAMES`): a filled disc of radius 20 mm centred on
    each of two 70 mm square planes hinged at 0, 45 and 90 degrees, centres
    35 mm from the hinge, so 70.0, 64.7 and 49.5 mm apart (Fig. 10, Tables
    VII-VIII);
  - ``circles_90``: as ``circles_eq_90`` but each plane carries a ring
    (edges at 24/16 and 22/18 mm) instead of a disc;
  - ``glass_upper``, ``glass_lower`` (:data:`GLASS_NAMES`): a glass seen
    from above (Fig. 11, Table IX): the rim, a band whose inner edge is a
    circle of radius 32 mm, and the liquid surface below it, a disc of
    radius 30 mm, on parallel planes 38 and 84 mm apart.  Both are drawn on
    transparent cards, so the liquid shows through the rim.

  Each face of a circle object records its circle's radius
  (:attr:`~.cards.Face.circle_radius_mm`).

Lengths are millimetres on the card, angles in the tables are degrees.
:func:`model_specs` turns an entry into model-file records
(:class:`invariant_recognition.model_file.ModelSpec`, units mm) and
:func:`object_spec` a 3-D object into its object model record
(:class:`invariant_recognition.objects.model_file.ObjectSpec`, units mm).
"""

from __future__ import annotations

import math

import numpy as np

from ..conic import Ellipse
from ..errors import InputError
from ..model_file import ModelSpec
from ..objects.model_file import FaceSpec, ObjectSpec, checked_object
from .cards import Card, Face, Item, RigidObject
from .layouts import LAYOUT_NAMES, MODEL_BASE_LAYOUTS, layout_cards
from .camera_pose import Pose, rotation_about
from .shapes import Annulus, FilledEllipse, Gasket, RoundedPolygon, Superellipse, ring

__all__ = [
    "LABEL_NAMES",
    "LAYOUT_NAMES",
    "GASKET_NAMES",
    "OBJECT_NAMES",
    "MODEL_BASE_15",
    "MODEL_BASE_LAYOUTS",
    "WEDGE_ANGLES_DEG",
    "WEDGE_NAMES",
    "CIRCLES_EQ_ANGLES_DEG",
    "CIRCLES_EQ_NAMES",
    "GLASS_SEPARATIONS_MM",
    "GLASS_NAMES",
    "GLASS_RIM_RADIUS_MM",
    "GLASS_LIQUID_RADIUS_MM",
    "catalogue_names",
    "catalogue_item",
    "catalogue_cards",
    "model_specs",
    "object_spec",
]

_INK = (30.0, 30.0, 30.0)
_MID = (130.0, 130.0, 130.0)

#: Ellipse pairs: (a1, b1, theta1_deg, a2, b2, theta2_deg, separation) in mm;
#: ellipse 1 is centred at (-separation/2, 0), ellipse 2 at (+separation/2, 0)
#: on a 130 x 84 mm card.  Chosen greedily from random candidates for the
#: largest spread of their invariants.
_PAIRS: dict[str, tuple[float, ...]] = {
    "pair_01": (25, 11, 90, 18, 6, 75, 51),
    "pair_02": (18, 6, -15, 24, 11, 75, 48),
    "pair_03": (24, 17, 45, 24, 23, 0, 54),
    "pair_04": (12, 7, 15, 19, 9, 75, 41),
    "pair_05": (23, 22, -15, 19, 8, -15, 46),
    "pair_06": (19, 14, -75, 14, 8, 90, 42),
    "pair_07": (26, 17, -75, 12, 6, -15, 48),
    "pair_08": (21, 17, 75, 24, 11, 15, 56),
    "pair_09": (14, 6, 30, 14, 6, 75, 38),
    "pair_10": (16, 12, 75, 12, 9, 60, 33),
    "pair_11": (24, 23, 15, 24, 17, 0, 52),
    "pair_12": (23, 8, 0, 20, 14, 75, 49),
    "pair_13": (25, 13, 0, 24, 14, -75, 53),
    "pair_14": (18, 8, 75, 14, 13, 15, 40),
    "pair_15": (26, 12, -60, 24, 9, 60, 60),
    "pair_16": (12, 7, -15, 22, 8, 90, 41),
    "pair_17": (24, 10, -75, 22, 12, 15, 52),
    "pair_18": (26, 9, 60, 16, 7, -15, 49),
    "pair_19": (14, 13, 15, 11, 6, -15, 30),
    "pair_20": (14, 6, -30, 17, 9, 60, 36),
    "pair_21": (12, 11, -15, 24, 9, -15, 44),
}

#: Faces of wedge_60 (same layout on a 110 x 80 mm card).
_WEDGE_PAIRS: dict[str, tuple[float, ...]] = {
    "wedge_60_left": (14, 12, -15, 24, 9, 75, 49),
    "wedge_60_right": (18, 16, 0, 21, 17, 0, 43),
}

_PAIR_CARD_MM = (130.0, 84.0)
_ROUND_CARD_MM = (84.0, 84.0)
_GASKET_CARD_MM = (120.0, 110.0)

#: The 15 labels of the model-base benchmark (the paper's model base size).
MODEL_BASE_15: tuple[str, ...] = tuple(f"pair_{i:02d}" for i in range(1, 14)) + ("concentric_01", "ring_01")


def _pair_card(name: str, params: tuple[float, ...], size: tuple[float, float], kind: str = "label") -> Card:
    a1, b1, t1, a2, b2, t2, sep = params
    e1 = Ellipse(-sep / 2, 0.0, a1, b1, math.radians(t1))
    e2 = Ellipse(sep / 2, 0.0, a2, b2, math.radians(t2))
    return Card(name, size[0], size[1], (FilledEllipse(e1, _INK), FilledEllipse(e2, _INK)), kind)


def _labels() -> dict[str, Card]:
    out = {name: _pair_card(name, p, _PAIR_CARD_MM) for name, p in _PAIRS.items()}
    w, h = _ROUND_CARD_MM
    out["concentric_01"] = Card(
        "concentric_01", w, h,
        (FilledEllipse(Ellipse(0, 0, 32, 32, 0), _INK), FilledEllipse(Ellipse(0, 0, 10, 10, 0), _MID)),
    )
    out["ring_01"] = Card("ring_01", w, h, (ring(0, 0, 21.0, 18.0, _INK),))  # edges at 30 and 12 mm
    out["ring_02"] = Card("ring_02", w, h, (ring(0, 0, 24.0, 16.0, _INK),))  # edges at 32 and 16 mm
    return out


def _gaskets() -> dict[str, Card]:
    w, h = _GASKET_CARD_MM
    ink = (45.0, 45.0, 45.0)
    parts = {
        "gasket_flange": Gasket(
            Superellipse(0, 0, 48, 34, 4.0), (Ellipse(-12, 0, 16, 16, 0), Ellipse(31, 0, 6, 6, 0)), ink),
        "gasket_hex": Gasket(RoundedPolygon(0, 0, 6, 48, 9.0), (Ellipse(4, 3, 20, 20, 0),), ink),
        "gasket_tri": Gasket(
            RoundedPolygon(0, 8, 3, 50, 10.0, -math.pi / 2), (Ellipse(0, 8, 12, 12, 0), Ellipse(0, -20, 5, 5, 0)), ink),
        "gasket_oval": Gasket(
            Superellipse(0, 0, 52, 28, 3.0, 0.0), (Ellipse(-28, 0, 9, 9, 0), Ellipse(26, 0, 12, 7, math.radians(20))), ink),
    }
    return {name: Card(name, w, h, (part,), "gasket") for name, part in parts.items()}


def _hinged(name: str, left: Card, right: Card, angle_deg: float, description: str,
            circle_radius_mm: float | None = None) -> RigidObject:
    """Two cards sharing the object's Y axis as hinge, their normals ``angle_deg`` apart.

    The left card's right edge and the right card's left edge lie on the
    hinge; each card is turned by half the angle about Y, so both face a
    camera looking along +Z of the object frame (a valley seen from inside).
    ``circle_radius_mm``: the radius of the circle each face carries, if any.
    """
    half = math.radians(angle_deg) / 2
    faces = []
    for card, sign in ((left, -1.0), (right, 1.0)):
        rot = rotation_about([0.0, 1.0, 0.0], sign * half)
        centre = sign * (card.width_mm / 2 * 1e-3) * rot[:, 0]
        faces.append(Face(card, Pose(rot, centre), circle_radius_mm))
    return RigidObject(name, tuple(faces), description)


#: Angles between the planes of the two-label objects of Table VI, degrees.
WEDGE_ANGLES_DEG: tuple[float, ...] = (0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 90.0)
#: Their names, in the order of :data:`WEDGE_ANGLES_DEG`.
WEDGE_NAMES: tuple[str, ...] = tuple(f"wedge_{a:02.0f}" for a in WEDGE_ANGLES_DEG)
#: Angles between the planes of the equal-circle objects of Tables VII-VIII, degrees.
CIRCLES_EQ_ANGLES_DEG: tuple[float, ...] = (0.0, 45.0, 90.0)
#: Their names, in the order of :data:`CIRCLES_EQ_ANGLES_DEG`.
CIRCLES_EQ_NAMES: tuple[str, ...] = tuple(f"circles_eq_{a:02.0f}" for a in CIRCLES_EQ_ANGLES_DEG)
#: Radius of the glass's rim (the band's inner edge) and of its liquid surface, mm (Table IX).
GLASS_RIM_RADIUS_MM = 32.0
GLASS_LIQUID_RADIUS_MM = 30.0
#: Distance between the rim's plane and the liquid's, mm (Table IX: upper and lower liquid level).
GLASS_SEPARATIONS_MM: dict[str, float] = {"glass_upper": 38.0, "glass_lower": 84.0}
#: The glass objects' names.
GLASS_NAMES: tuple[str, ...] = tuple(GLASS_SEPARATIONS_MM)

#: Width of the glass rim's band outside the rim circle, mm.
_RIM_BAND_MM = 4.0
#: Colours of the rim (glass) and of the liquid.
_GLASS = (30.0, 30.0, 30.0)
_LIQUID = (170.0, 170.0, 170.0)
#: Radius of the equal circles and side of their square faces, mm (Fig. 10).
_CIRCLE_RADIUS_MM = 20.0
_CIRCLE_FACE_MM = 70.0


def _glass(name: str, separation_mm: float) -> RigidObject:
    """The rim at the object origin, the liquid ``separation_mm`` further along +Z (away from the camera)."""
    outer = GLASS_RIM_RADIUS_MM + _RIM_BAND_MM
    rim = Card(f"{name}_rim", 2 * outer + 2, 2 * outer + 2,
               (Annulus(Ellipse(0, 0, outer, outer, 0), Ellipse(0, 0, GLASS_RIM_RADIUS_MM, GLASS_RIM_RADIUS_MM, 0), _GLASS),),
               "face", transparent=True)
    r = GLASS_LIQUID_RADIUS_MM
    liquid = Card(f"{name}_liquid", 2 * r + 2, 2 * r + 2, (FilledEllipse(Ellipse(0, 0, r, r, 0), _LIQUID),),
                  "face", transparent=True)
    faces = (
        Face(rim, Pose.identity(), GLASS_RIM_RADIUS_MM),
        Face(liquid, Pose(np.eye(3), np.array([0.0, 0.0, separation_mm * 1e-3])), GLASS_LIQUID_RADIUS_MM),
    )
    return RigidObject(name, faces, f"a glass: rim of radius {GLASS_RIM_RADIUS_MM:g} mm, liquid surface of radius "
                                    f"{GLASS_LIQUID_RADIUS_MM:g} mm {separation_mm:g} mm below it (Forsyth et al. Fig. 11)")


def _objects() -> dict[str, RigidObject]:
    w, h = 110.0, 80.0
    left = _pair_card("wedge_60_left", _WEDGE_PAIRS["wedge_60_left"], (w, h), "face")
    right = _pair_card("wedge_60_right", _WEDGE_PAIRS["wedge_60_right"], (w, h), "face")
    out: dict[str, RigidObject] = {}
    for name, angle in zip(WEDGE_NAMES, WEDGE_ANGLES_DEG):
        out[name] = _hinged(name, left, right, angle,
                            f"two planes at {angle:g} degrees, an ellipse-pair label on each (Forsyth et al. Fig. 9)")
    side = _CIRCLE_FACE_MM
    for name, angle in zip(CIRCLES_EQ_NAMES, CIRCLES_EQ_ANGLES_DEG):
        disc = (FilledEllipse(Ellipse(0, 0, _CIRCLE_RADIUS_MM, _CIRCLE_RADIUS_MM, 0), _INK),)
        out[name] = _hinged(
            name, Card(f"{name}_a", side, side, disc, "face"), Card(f"{name}_b", side, side, disc, "face"), angle,
            f"two planes at {angle:g} degrees, a disc of radius {_CIRCLE_RADIUS_MM:g} mm on each (Forsyth et al. Fig. 10)",
            circle_radius_mm=_CIRCLE_RADIUS_MM,
        )
    # Circle centres 35 mm from the hinge on planes at 90 degrees: 35*sqrt(2) = 49.5 mm apart.
    out["circles_90"] = _hinged(
        "circles_90",
        Card("circles_90_a", side, side, (ring(0, 0, 20.0, 8.0, _INK),), "face"),
        Card("circles_90_b", side, side, (ring(0, 0, 20.0, 4.0, _INK),), "face"),
        90.0, "two planes at 90 degrees, a ring of radius 20 mm on each (Forsyth et al. Fig. 10)",
    )
    for name, separation in GLASS_SEPARATIONS_MM.items():
        out[name] = _glass(name, separation)
    return out


_LABELS = _labels()
_LAYOUTS = layout_cards()
_GASKETS = _gaskets()
_OBJECTS = _objects()

#: Names of the labels, gaskets and 3-D objects, in catalogue order.
LABEL_NAMES: tuple[str, ...] = tuple(_LABELS)
GASKET_NAMES: tuple[str, ...] = tuple(_GASKETS)
OBJECT_NAMES: tuple[str, ...] = tuple(_OBJECTS)


def catalogue_names() -> list[str]:
    """Every entry's name: labels, then gaskets, then 3-D objects, then layouts."""
    return [*LABEL_NAMES, *GASKET_NAMES, *OBJECT_NAMES, *LAYOUT_NAMES]


def catalogue_item(name: str) -> Item:
    """The card or rigid object called ``name``; :class:`InputError` if unknown."""
    for table in (_LABELS, _GASKETS, _OBJECTS, _LAYOUTS):
        if name in table:
            return table[name]
    raise InputError(f"unknown catalogue entry {name!r}; known: {', '.join(catalogue_names())}")


def catalogue_cards(name: str) -> list[Card]:
    """The cards of entry ``name``: the card itself, or each face of an object."""
    item = catalogue_item(name)
    return [face.card for face in item.faces] if isinstance(item, RigidObject) else [item]


def model_specs(name: str) -> list[ModelSpec]:
    """Model-file records of entry ``name``: one per card, conics in mm.

    A 3-D object gives one model per face that carries a label (each is a
    label of its own); a face that stands for one circle
    (:attr:`~.cards.Face.circle_radius_mm`) is no plane model.
    """
    item = catalogue_item(name)
    cards = [f.card for f in item.faces if f.circle_radius_mm is None] if isinstance(item, RigidObject) else [item]
    return [ModelSpec(label=card.name, units="mm", conics=[np.array(c) for c in card.model_conics()]) for card in cards]


def object_spec(name: str) -> ObjectSpec:
    """The object model record of 3-D object ``name``: faces in the object frame, mm, default tolerances.

    A face carrying a label names it (its card's name, the plane model of
    :func:`model_specs`); a circle face gives its radius.  Face names are the
    cards' names.  :class:`InputError` for an entry that is not a 3-D object.
    """
    item = catalogue_item(name)
    if not isinstance(item, RigidObject):
        raise InputError(f"catalogue entry {name!r} is a card, not a 3-D object; objects: {', '.join(OBJECT_NAMES)}")
    faces = tuple(
        FaceSpec(face.card.name, face.pose.R.copy(), face.pose.t * 1e3,
                 label=face.card.name if face.circle_radius_mm is None else None,
                 circle_radius=face.circle_radius_mm)
        for face in item.faces
    )
    return checked_object(ObjectSpec(item.name, "mm", faces))
