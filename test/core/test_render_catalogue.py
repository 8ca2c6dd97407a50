"""The catalogue: distinct labels, models that match the drawings, 3-D objects."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from invariant_recognition.camera import Intrinsics
from invariant_recognition.conic import transform_conic
from invariant_recognition.invariants.projective import conic_pair_invariants
from invariant_recognition.model_file import dump_model_file, load_model_file
from invariant_recognition.render import (
    GASKET_NAMES,
    LABEL_NAMES,
    MODEL_BASE_15,
    OBJECT_NAMES,
    Placement,
    catalogue_cards,
    catalogue_item,
    catalogue_names,
    model_specs,
    pose_from_plane_angles,
    render_frame,
)
from invariant_recognition.render.shapes import fit_conic_to_points

K = np.array([[520.0, 0.0, 319.5], [0.0, 520.0, 239.5], [0.0, 0.0, 1.0]])

#: Labels must differ by at least this in asinh(I/2) of their invariant pair
#: (about 10 % of the value for |I| > 4, 0.4 absolute near zero).
MIN_SEPARATION = 0.1


def _invariants(name: str) -> np.ndarray:
    spec = model_specs(name)[0]
    return np.array(conic_pair_invariants(spec.conics[0], spec.conics[1]))


def _separation(a: np.ndarray, b: np.ndarray) -> float:
    ga, gb = np.arcsinh(a / 2), np.arcsinh(b / 2)
    return float(min(np.linalg.norm(ga - gb), np.linalg.norm(ga - gb[::-1])))


def test_catalogue_has_twenty_labels_a_few_gaskets_and_the_papers_objects() -> None:
    assert len(LABEL_NAMES) >= 20 and len(GASKET_NAMES) >= 3 and len(OBJECT_NAMES) == 13
    assert len(set(catalogue_names())) == len(catalogue_names())
    assert len(MODEL_BASE_15) == 15 and set(MODEL_BASE_15) <= set(LABEL_NAMES)


def test_label_invariants_are_clearly_distinct() -> None:
    values = {name: _invariants(name) for name in LABEL_NAMES}
    worst = min(_separation(values[a], values[b]) for a, b in itertools.combinations(LABEL_NAMES, 2))
    assert worst >= MIN_SEPARATION


@pytest.mark.parametrize("name", ["pair_01", "ring_01", "concentric_01", "gasket_hex"])
def test_model_invariants_equal_those_of_the_rendered_image_conics(name: str) -> None:
    pose = pose_from_plane_angles(45.0, 10.0, 30.0, [0.0, 0.0, 0.5])
    truth = render_frame(Intrinsics(640, 480, K), [Placement(catalogue_item(name), pose)]).truth.cards[0]
    image_inv = conic_pair_invariants(truth.conics[0].image_conic, truth.conics[1].image_conic)
    np.testing.assert_allclose(image_inv, _invariants(name), rtol=1e-7)


@pytest.mark.parametrize("name", catalogue_names())
def test_model_specs_survive_a_model_file_round_trip(name: str, tmp_path) -> None:
    for spec, card in zip(model_specs(name), catalogue_cards(name)):
        assert spec.label == card.name and spec.units == "mm" and len(spec.conics) >= 2
        path = tmp_path / f"{spec.label}.yaml"
        dump_model_file(spec, path)
        back = load_model_file(path)
        assert back.label == spec.label
        for a, b in zip(back.conics, spec.conics):
            np.testing.assert_allclose(a, b, atol=1e-9)


def test_gasket_outline_conic_fit_moves_with_the_outline() -> None:
    # Frame independence (§III-B): fitting the moved curve gives the moved conic.
    edge = catalogue_item("gasket_flange").edges()[0]
    assert not edge.exact
    angle, shift = math.radians(37.0), np.array([12.0, -7.0])
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    moved = edge.points @ rot.T + shift
    motion = np.eye(3)
    motion[:2, :2], motion[:2, 2] = rot, shift
    np.testing.assert_allclose(fit_conic_to_points(moved), transform_conic(edge.conic, motion), atol=1e-9)


def test_gasket_outline_conic_is_close_to_the_outline() -> None:
    edge = catalogue_item("gasket_hex").edges()[0]
    hom = np.column_stack([edge.points, np.ones(len(edge.points))])
    grad = np.linalg.norm(2 * (hom @ edge.conic)[:, :2], axis=1)
    distance = np.abs(np.einsum("ij,jk,ik->i", hom, edge.conic, hom)) / grad
    # A rounded hexagon of circumradius 48 mm is within a few mm of its conic.
    assert distance.max() < 4.0


def test_circles_90_matches_table_viii_object_1() -> None:
    # Forsyth et al. Table VIII, object 1 "actual": angle 90, distance 49.5 mm,
    # theta_n1 = theta_n2 = 45, theta_u = 90 degrees.
    inv = catalogue_item("circles_90").euclidean_invariants()
    assert inv["angle_deg"] == pytest.approx(90.0, abs=1e-9)
    assert inv["d_c_mm"] == pytest.approx(49.5, abs=0.05)
    assert inv["theta_n1_deg"] == pytest.approx(45.0, abs=1e-9)
    assert inv["theta_n2_deg"] == pytest.approx(45.0, abs=1e-9)
    assert inv["theta_u_deg"] == pytest.approx(90.0, abs=1e-9)


def test_wedge_60_faces_are_at_60_degrees_and_share_the_hinge() -> None:
    obj = catalogue_item("wedge_60")
    assert obj.euclidean_invariants()["angle_deg"] == pytest.approx(60.0, abs=1e-9)
    left, right = obj.faces
    # The left card's right edge and the right card's left edge coincide (the hinge).
    w = left.card.width_mm / 2 * 1e-3
    h = left.card.height_mm / 2 * 1e-3
    for y in (-h, h):
        np.testing.assert_allclose(left.pose.apply(np.array([[w, y, 0.0]])), right.pose.apply(np.array([[-w, y, 0.0]])), atol=1e-15)
