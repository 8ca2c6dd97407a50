"""The compiled edge-probe kernel (``_kernels/edge_support.cpp``) against the numpy reference.

The kernel does the reference's arithmetic probe by probe (the same
expressions, pixels rounded half to even), so the distances and the evidence
are the same numbers, compared exactly; the probe-by-probe definition itself
is checked in ``test_recognition_verification.py`` on both paths.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from invariant_recognition import _edge_kernel as kernel
from invariant_recognition.camera import Intrinsics
from invariant_recognition.conic import Ellipse, ellipse_to_matrix, matrix_to_ellipse
from invariant_recognition.detection.edges import detect_edges
from invariant_recognition.recognition import verification
from invariant_recognition.recognition.verification import (
    VerificationParams,
    conic_edge_supports,
    kernel_available,
    use_compiled_kernel,
)
from invariant_recognition.render import Placement, RenderSettings, catalogue_item, pose_from_plane_angles, render_frame

K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
BARREL = Intrinsics(640, 480, K, np.array([-0.3, 0.1, 0.0, 0.0, 0.0]))


@pytest.fixture(scope="module")
def scene():
    pose = pose_from_plane_angles(30, 45, 0, np.array([0.13, 0.09, 0.45]))
    frame = render_frame(BARREL, [Placement(catalogue_item("pair_03"), pose)],
                         RenderSettings(blur_sigma_px=1.0, noise_sigma=2.0), seed=1)
    return frame, detect_edges(frame.image)


def test_the_kernel_is_built() -> None:
    assert kernel_available()


def test_supports_equal_the_numpy_reference(scene) -> None:
    frame, edgels = scene
    rng = np.random.default_rng(3)
    conics = []
    for card in frame.truth.cards:
        for truth in card.conics:
            e = matrix_to_ellipse(truth.image_conic)
            conics.append(truth.image_conic)
            for _ in range(20):  # near misses: shifted, grown, turned
                conics.append(ellipse_to_matrix(Ellipse(e.cx + rng.normal(0, 2), e.cy + rng.normal(0, 2),
                                                        e.a * rng.uniform(0.9, 1.1), e.b * rng.uniform(0.9, 1.1),
                                                        e.theta + rng.normal(0, 0.1))))
    for params in (VerificationParams(), VerificationParams(max_angle_deg=10.0, search_radius_px=1.5)):
        got = conic_edge_supports(conics, edgels, BARREL, params)
        with use_compiled_kernel(False):
            want = conic_edge_supports(conics, edgels, BARREL, params)
        assert got == want
        assert max(s.support for s in got) > 0.9 and min(s.support for s in got) < 0.5


def _args(edgels, n: int = 4) -> dict:
    points = edgels.positions[:n].copy()
    radius = 2.5
    return {"points": points, "normals": edgels.normals[:n].copy(), "padded": edgels.padded_index_map(4), "pad": 4,
            "positions": edgels.positions, "edgel_normals": edgels.normals,
            "offsets": np.linspace(-radius, radius, 11), "radius": radius, "min_cosine": math.cos(math.radians(30))}


def test_edgels_on_their_own_positions_are_found_at_distance_zero(scene) -> None:
    _, edgels = scene
    distance, evidence = kernel.edge_offsets(**_args(edgels))
    np.testing.assert_array_equal(distance, np.zeros(4))
    assert evidence.all()


@pytest.mark.parametrize(("change", "reason"), [
    ({"points": np.zeros((4, 3))}, "points must be an \\(n, 2\\) array"),
    ({"normals": np.zeros((3, 2))}, "normals must have one row per point"),
    ({"edgel_normals": np.zeros((2, 2))}, "edgel_normals must have one row per edgel position"),
    ({"positions": np.zeros(2)}, "positions must be an \\(n, 2\\) array"),
    ({"padded": np.zeros(5, dtype=np.int32)}, "padded must be a 2-D index map"),
    ({"offsets": np.zeros((2, 2))}, "offsets must be a 1-D array"),
    ({"pad": -1}, "pad must be >= 0"),
])
def test_bad_input_is_rejected(scene, change: dict, reason: str) -> None:
    _, edgels = scene
    with pytest.raises(ValueError, match=reason):
        kernel.edge_offsets(**{**_args(edgels), **change})


def test_an_index_beyond_the_edgels_is_rejected(scene) -> None:
    _, edgels = scene
    args = _args(edgels)
    with pytest.raises(ValueError, match="edgel index beyond"):
        kernel.edge_offsets(**{**args, "positions": edgels.positions[:1], "edgel_normals": edgels.normals[:1]})


def test_the_reference_is_what_the_package_uses_without_the_kernel(scene) -> None:
    _, edgels = scene
    with use_compiled_kernel(False):
        assert verification._switch.active is None
    assert verification._switch.active is kernel
