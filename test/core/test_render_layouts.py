"""Layout labels: rings of ellipses, nested rings, disks and rings mixed.

Their models are what is drawn (edges measured on a clean render lie on
the model conics mapped by the true homography, 0.3 px as in
``test_render_geometry.py``), their rings really are concentric homothetic
non-circular ellipses, and every layout owns a conic pair that no other
label of the catalogue has.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from invariant_recognition.camera import Intrinsics
from invariant_recognition.conic import conic_centre, matrix_to_ellipse, sample_ellipse, transform_conic
from invariant_recognition.errors import InputError
from invariant_recognition.invariants.projective import conic_pair_invariants
from invariant_recognition.render import (
    LABEL_NAMES,
    LAYOUT_NAMES,
    MODEL_BASE_LAYOUTS,
    Placement,
    RenderSettings,
    UniformBackground,
    catalogue_item,
    catalogue_names,
    model_specs,
    pose_from_plane_angles,
    render_frame,
)
from invariant_recognition.render.layouts import SIGNATURE_SEPARATION, RingSet, _ring_shapes

from _render_edges import conic_normals, edge_offsets

K = np.array([[520.0, 0.0, 319.5], [0.0, 520.0, 239.5], [0.0, 0.0, 1.0]])
#: Edge positions must lie within this distance of the model conics, px.
EDGE_TOL_PX = 0.3


def _conics(name: str) -> list[np.ndarray]:
    return model_specs(name)[0].conics


def _concentric_pairs(conics: list[np.ndarray]) -> list[tuple[int, int]]:
    centres = [conic_centre(c) for c in conics]
    return [(i, j) for i, j in itertools.combinations(range(len(conics)), 2)
            if np.linalg.norm(centres[i] - centres[j]) < 1e-9]


def _pair_values(name: str) -> np.ndarray:
    return np.array([np.arcsinh(np.array(conic_pair_invariants(a, b)) / 2)
                     for a, b in itertools.combinations(_conics(name), 2)])


def test_layouts_are_catalogue_labels_of_two_to_eight_conics() -> None:
    assert MODEL_BASE_LAYOUTS == LAYOUT_NAMES and set(LAYOUT_NAMES) <= set(catalogue_names())
    assert not set(LAYOUT_NAMES) & set(LABEL_NAMES)
    counts = {name: len(_conics(name)) for name in LAYOUT_NAMES}
    assert min(counts.values()) == 2 and max(counts.values()) == 8
    for name in LAYOUT_NAMES:
        assert catalogue_item(name).kind == "label"


def test_layouts_cover_annulus_beside_disk_two_rings_nested_and_mixed() -> None:
    kinds = set()
    for name in LAYOUT_NAMES:
        conics = _conics(name)
        groups: dict[int, set[int]] = {}
        for i, j in _concentric_pairs(conics):
            groups.setdefault(i, {i}).add(j)
        sizes = sorted(len(g) for g in groups.values())
        singles = len(conics) - sum(sizes)
        if 2 in sizes and singles >= 1:
            kinds.add("annulus beside a disk")
        if sizes.count(2) >= 2:
            kinds.add("two rings")
        if sizes and sizes[-1] >= 3:
            kinds.add("nested")
        if sizes and singles >= 2:
            kinds.add("mixed")
    assert kinds == {"annulus beside a disk", "two rings", "nested", "mixed"}


@pytest.mark.parametrize("name", LAYOUT_NAMES)
def test_concentric_conics_are_homothetic_non_circular_ellipses(name: str) -> None:
    conics = _conics(name)
    pairs = _concentric_pairs(conics)
    assert pairs
    for i, j in pairs:
        qi, qj = conics[i][:2, :2], conics[j][:2, :2]
        # Homothetic about the common centre: proportional quadratic parts.
        np.testing.assert_allclose(qi / np.linalg.norm(qi), qj / np.linalg.norm(qj), atol=1e-9)
        for k in (i, j):
            e = matrix_to_ellipse(conics[k])
            assert e.b / e.a < 0.9


def test_every_layout_owns_a_pair_no_other_label_has() -> None:
    names = list(LABEL_NAMES) + list(LAYOUT_NAMES)
    values = {n: _pair_values(n) for n in names}
    for name in LAYOUT_NAMES:
        others = np.vstack([values[n] for n in names if n != name])
        swapped = others[:, ::-1]
        nearest = [min(np.linalg.norm(others - v, axis=1).min(), np.linalg.norm(swapped - v, axis=1).min())
                   for v in values[name]]
        assert max(nearest) >= SIGNATURE_SEPARATION, name


@pytest.mark.parametrize("name", LAYOUT_NAMES)
def test_drawn_edges_lie_on_the_model_conics(name: str) -> None:
    intr = Intrinsics(640, 480, K)
    pose = pose_from_plane_angles(30.0, 40.0, 20.0, [0.0, 0.0, 0.32])
    frame = render_frame(intr, [Placement(catalogue_item(name), pose)], RenderSettings(), UniformBackground((60, 60, 60)))
    truth = frame.truth.cards[0]
    specs = model_specs(name)
    assert len(specs) == 1 and len(truth.conics) == len(specs[0].conics)
    for conic in specs[0].conics:
        image_conic = transform_conic(conic, truth.homography)
        image_conic = -image_conic if np.trace(image_conic[:2, :2]) < 0 else image_conic
        pts = sample_ellipse(matrix_to_ellipse(image_conic), 90)
        offsets = edge_offsets(frame.image, pts, conic_normals(image_conic, pts))
        assert np.max(np.abs(offsets)) < EDGE_TOL_PX
    assert all(c.visible_fraction == pytest.approx(1.0) for c in truth.conics)


def test_ring_scales_must_start_at_one_and_decrease() -> None:
    with pytest.raises(InputError, match="must start at 1.0 and decrease"):
        _ring_shapes(RingSet(0, 0, 20, 10, 0, (1.0, 0.6, 0.7)))
