"""Edge support of projected conics (recognition.verification) on rendered labels."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from invariant_recognition.camera import Intrinsics
from invariant_recognition.conic import Ellipse, ellipse_to_matrix, matrix_to_ellipse
from invariant_recognition.detection.edges import detect_edges
from invariant_recognition.errors import InputError
from invariant_recognition.invariants.concentric import ellipse_shapes
from invariant_recognition.recognition.verification import (
    polarity_alternates,
    unexplained_band_partner,
    ConicSupport,
    VerificationParams,
    _perimeter_samples,
    conic_distance_px,
    conic_edge_support,
    conic_edge_supports,
    conic_set_support,
)
from invariant_recognition.render import Placement, RenderSettings, catalogue_item, pose_from_plane_angles, render_frame

K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
PINHOLE = Intrinsics(640, 480, K)
BARREL = Intrinsics(640, 480, K, np.array([-0.3, 0.1, 0.0, 0.0, 0.0]))
POSE = pose_from_plane_angles(30, 45, 0, np.array([0.05, 0.04, 0.45]))
CORNER_POSE = pose_from_plane_angles(30, 45, 0, np.array([0.13, 0.09, 0.45]))  # where barrel distortion is strong


def _render(intrinsics: Intrinsics, pose=POSE):
    settings = RenderSettings(blur_sigma_px=1.0, noise_sigma=2.0)
    return render_frame(intrinsics, [Placement(catalogue_item("pair_03"), pose)], settings, seed=1)


@pytest.fixture(scope="module")
def pinhole():
    frame = _render(PINHOLE)
    return frame, detect_edges(frame.image)


@pytest.fixture(scope="module")
def barrel():
    frame = _render(BARREL, CORNER_POSE)
    return frame, detect_edges(frame.image)


def _shifted(conic: np.ndarray, du: float) -> np.ndarray:
    e = matrix_to_ellipse(conic)
    return ellipse_to_matrix(Ellipse(e.cx + du, e.cy, e.a, e.b, e.theta))


def _grown(conic: np.ndarray, d: float) -> np.ndarray:
    """Both semi-axes longer by ``d`` px: about ``d`` px off the curve all round."""
    e = matrix_to_ellipse(conic)
    return ellipse_to_matrix(Ellipse(e.cx, e.cy, e.a + d, e.b + d, e.theta))


def test_true_conics_are_supported(pinhole) -> None:
    frame, edgels = pinhole
    for truth in frame.truth.card("pair_03").conics:
        s = conic_edge_support(truth.image_conic, edgels)
        assert s.usable and s.visible == 1.0
        assert s.support > 0.9


def test_support_falls_with_the_offset(pinhole) -> None:
    frame, edgels = pinhole
    conic = frame.truth.card("pair_03").conics[0].image_conic
    supports = [conic_edge_support(_grown(conic, d), edgels).support for d in (0.0, 1.0, 2.0, 4.0)]
    assert supports[0] > supports[1] > supports[2] > supports[3]
    # Weight 1 - (d / 2.5)^2: about 0.84 at 1 px, 0.36 at 2 px, nothing beyond 2.5 px.
    assert supports[1] == pytest.approx(0.84, abs=0.1)
    assert supports[2] == pytest.approx(0.36, abs=0.15)
    assert supports[3] < 0.05


def test_absent_conic_is_not_supported(pinhole) -> None:
    _, edgels = pinhole
    s = conic_edge_support(ellipse_to_matrix(Ellipse(80.0, 400.0, 30.0, 20.0, 0.0)), edgels)
    assert s.usable and s.support < 0.05


def test_conic_mostly_outside_the_image_is_not_usable(pinhole) -> None:
    _, edgels = pinhole
    s = conic_edge_support(ellipse_to_matrix(Ellipse(700.0, 240.0, 100.0, 60.0, 0.0)), edgels)
    assert not s.usable and 0.0 < s.visible < 0.5


def test_hyperbola_is_unsupported(pinhole) -> None:
    _, edgels = pinhole
    hyperbola = np.array([[1.0, 0.0, -320.0], [0.0, -1.0, 240.0], [-320.0, 240.0, 320.0**2 - 240.0**2 - 100.0]])
    s = conic_edge_support(hyperbola, edgels)
    assert s.usable and s.support == 0.0


@pytest.mark.parametrize("which", ["pinhole", "barrel"])
def test_batched_supports_equal_one_by_one(which, request) -> None:
    frame, edgels = request.getfixturevalue(which)
    intrinsics = BARREL if which == "barrel" else PINHOLE
    true_conics = [c.image_conic for c in frame.truth.card("pair_03").conics]
    conics = [
        *true_conics,
        _grown(true_conics[0], 1.5),  # partly supported
        ellipse_to_matrix(Ellipse(80.0, 400.0, 30.0, 20.0, 0.0)),  # absent
        ellipse_to_matrix(Ellipse(700.0, 240.0, 100.0, 60.0, 0.0)),  # mostly outside: not usable
        ellipse_to_matrix(Ellipse(200.0, 200.0, 30.0, 1.0, 0.0)),  # thinner than min_axis_px
        np.array([[1.0, 0.0, -320.0], [0.0, -1.0, 240.0], [-320.0, 240.0, 320.0**2 - 240.0**2 - 100.0]]),
    ]
    batched = conic_edge_supports(conics, edgels, intrinsics)
    assert batched == [conic_edge_support(c, edgels, intrinsics) for c in conics]
    assert [s.usable for s in batched] == [True, True, True, True, False, True, True]
    assert batched[0].support > 0.9 and 0.05 < batched[2].support < batched[0].support


def test_conics_that_are_not_finite_3x3_matrices_are_unsupported(pinhole) -> None:
    frame, edgels = pinhole
    true_conic = frame.truth.card("pair_03").conics[0].image_conic
    nan_conic = true_conic.copy()
    nan_conic[0, 2] = np.nan
    found = conic_edge_supports([nan_conic, true_conic, np.eye(2), np.full((3, 3), np.inf)], edgels)
    assert found[0] == found[2] == found[3] == ConicSupport(0.0, 0.0, True)
    assert found[1].usable and found[1].support > 0.9


def test_perimeter_samples_lie_on_their_ellipses_with_outward_unit_normals() -> None:
    ellipses = [Ellipse(100.0, 50.0, 40.0, 10.0, 0.3), Ellipse(-20.0, 300.0, 5.0, 4.0, -1.2),
                Ellipse(0.0, 0.0, 3000.0, 2.0, 2.0)]
    params = VerificationParams()
    points, normals, weights, counts = _perimeter_samples(
        np.array([(e.cx, e.cy, e.a, e.b, e.theta) for e in ellipses]), params)
    # One sample per sample_spacing_px of perimeter (the first; the second has too few for min_samples,
    # the third too many for max_samples).
    t = np.linspace(0.0, 2 * np.pi, 200001)
    perimeters = [np.trapz(np.hypot(e.a * np.sin(t), e.b * np.cos(t)), t) for e in ellipses]
    assert perimeters[1] / params.sample_spacing_px < params.min_samples
    assert perimeters[2] / params.sample_spacing_px > params.max_samples
    assert counts.tolist() == [math.ceil(perimeters[0] / params.sample_spacing_px), params.min_samples,
                               params.max_samples]
    start = 0
    for e, n in zip(ellipses, counts.tolist()):
        p, nrm, w = points[start:start + n], normals[start:start + n], weights[start:start + n]
        start += n
        c, s = np.cos(e.theta), np.sin(e.theta)
        u = (p[:, 0] - e.cx) * c + (p[:, 1] - e.cy) * s  # along the major axis
        v = -(p[:, 0] - e.cx) * s + (p[:, 1] - e.cy) * c
        np.testing.assert_allclose((u / e.a) ** 2 + (v / e.b) ** 2, 1.0, rtol=1e-9)
        np.testing.assert_allclose(np.hypot(nrm[:, 0], nrm[:, 1]), 1.0, rtol=1e-12)
        # Outward: along the gradient of (u/a)^2 + (v/b)^2, perpendicular to the tangent.
        grad = np.column_stack([u / e.a**2 * c - v / e.b**2 * s, u / e.a**2 * s + v / e.b**2 * c])
        cosine = np.einsum("ij,ij->i", grad, nrm) / np.hypot(grad[:, 0], grad[:, 1])
        np.testing.assert_allclose(cosine, 1.0, rtol=1e-9)
        # Arc-length weights: |d point / d t| with t at equal steps of 2 pi / n.
        t = np.arange(n) * (2 * np.pi / n)
        np.testing.assert_allclose(w, np.hypot(e.a * np.sin(t), e.b * np.cos(t)), rtol=1e-12)


def test_lens_distortion_is_applied_before_looking_up_edgels(barrel) -> None:
    frame, edgels = barrel
    # Ground-truth conics are in undistorted pixels; the edges are distorted.
    for truth in frame.truth.card("pair_03").conics:
        assert conic_edge_support(truth.image_conic, edgels, BARREL).support > 0.9
    outer = frame.truth.card("pair_03").conics[0].image_conic
    assert conic_edge_support(outer, edgels, None).support < 0.5


def test_conic_set_support_finds_the_detected_conic(pinhole) -> None:
    frame, _ = pinhole
    conics = [c.image_conic for c in frame.truth.card("pair_03").conics]
    assert conic_set_support(_shifted(conics[0], 0.5), conics).support == 1.0
    assert conic_set_support(_shifted(conics[0], 5.0), conics).support == 0.0
    assert conic_distance_px(_shifted(conics[0], 1.0), conics[0]) == pytest.approx(1.0 / np.sqrt(2), rel=0.2)


def test_bad_parameters_are_rejected() -> None:
    with pytest.raises(InputError, match="search_radius_px"):
        VerificationParams(search_radius_px=0.0)
    with pytest.raises(InputError, match="max_angle_deg"):
        VerificationParams(max_angle_deg=120.0)


def _edge_offsets_by_probe(points, normals, edgels, params: VerificationParams) -> tuple[np.ndarray, np.ndarray]:
    """The definition, sample by sample and probe by probe: the reference for _edge_offsets."""
    h, w = edgels.index_map.shape
    radius = params.search_radius_px
    probes = np.linspace(-radius, radius, 2 * int(math.ceil(2 * radius)) + 1)
    out = np.full(len(points), np.inf)
    evidence = np.zeros(len(points), dtype=bool)
    for k, (p, n) in enumerate(zip(points, normals)):
        for o in probes:
            x, y = (int(v) for v in np.rint(p + o * n))
            if not (0 <= x < w and 0 <= y < h) or edgels.index_map[y, x] < 0:
                continue
            evidence[k] = True
            e = edgels.index_map[y, x]
            offset = abs(float((edgels.positions[e] - p) @ n))
            if abs(float(edgels.normals[e] @ n)) >= math.cos(math.radians(params.max_angle_deg)) and offset <= radius:
                out[k] = min(out[k], offset)
    return out, evidence


@pytest.mark.parametrize("compiled", [True, False], ids=["kernel", "numpy"])
def test_edge_offsets_match_the_probe_by_probe_definition_up_to_the_image_border(compiled: bool) -> None:
    # Edges along all four borders (the detector leaves a one-pixel frame clear: it is drawn inside it),
    # samples anywhere in the image, most within the search radius of a border.
    from invariant_recognition.recognition.verification import _edge_offsets, use_compiled_kernel

    image = np.full((120, 160), 60, np.uint8)
    image[2:-2, 2:-2] = 200
    image[40:80, 50:110] = 30
    edgels = detect_edges(image)
    params = VerificationParams()
    rng = np.random.default_rng(7)
    near = rng.uniform(0.0, 4.0, (3000, 2))
    points = np.column_stack([np.where(rng.random(3000) < 0.5, near[:, 0], 159.0 - near[:, 0]),
                              rng.uniform(0.0, 119.0, 3000)])
    points[1500:] = points[1500:, ::-1] * [160 / 120, 120 / 160]  # near the top and bottom too
    points = np.vstack([points, rng.uniform([0.0, 0.0], [159.0, 119.0], (1000, 2))])
    angle = rng.uniform(0.0, 2 * math.pi, len(points))
    normals = np.column_stack([np.cos(angle), np.sin(angle)])
    with use_compiled_kernel(compiled):
        got, evidence = _edge_offsets(points, normals, edgels, params)
    ref, ref_evidence = _edge_offsets_by_probe(points, normals, edgels, params)
    np.testing.assert_array_equal(np.isfinite(got), np.isfinite(ref))  # the same samples find an edgel
    np.testing.assert_allclose(got[np.isfinite(ref)], ref[np.isfinite(ref)], rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(evidence, ref_evidence)  # and the same meet any edgel at all
    assert np.isfinite(got).sum() > 500  # most near-border samples found their edge
    assert (evidence & ~np.isfinite(got)).sum() > 100  # samples whose probes cross edges at an angle


@pytest.mark.parametrize("compiled", [True, False], ids=["kernel", "numpy"])
def test_a_sample_without_a_finite_normal_finds_no_edgel(pinhole, compiled: bool) -> None:
    from invariant_recognition.recognition.verification import _edge_offsets, use_compiled_kernel

    frame, edgels = pinhole
    on_edge = edgels.positions[:3]
    normals = edgels.normals[:3].copy()
    normals[1] = np.nan
    with use_compiled_kernel(compiled):
        got, evidence = _edge_offsets(on_edge, normals, edgels, VerificationParams())
    assert np.isfinite(got[0]) and np.isfinite(got[2]) and got[1] == np.inf
    assert evidence.tolist() == [True, False, True]


def _covered(frame, cover: float, pattern: str) -> tuple[np.ndarray, float]:
    """The frame's image with the right ``cover`` share (of its width) of pair_03's first ellipse painted over,
    a uniform grey or a checkerboard of 3 px squares, and the share of that ellipse's perimeter left in view."""
    conic = frame.truth.card("pair_03").conics[0].image_conic
    e = matrix_to_ellipse(conic)
    half = math.hypot(e.a * math.cos(e.theta), e.b * math.sin(e.theta))  # half-width of the bounding box
    x0 = int(round(e.cx + half - 2 * half * cover))
    image = frame.image.copy()
    if pattern == "uniform":
        image[:, x0:] = 150
    else:
        ys, xs = np.mgrid[0:image.shape[0], x0:image.shape[1]]
        image[:, x0:] = np.where(((xs // 3) + (ys // 3)) % 2 == 0, 70, 220)
    points, _, weights, _ = _perimeter_samples(np.array([[e.cx, e.cy, e.a, e.b, e.theta]]), VerificationParams())
    left = points[:, 0] < x0 - 2.5  # in view and clear of the cover's own edge
    return image, float(weights[left].sum() / weights.sum())


def test_an_outline_hidden_by_a_uniform_surface_is_left_out(pinhole) -> None:
    # 35 % of the width covered: the hidden arc has no edgel at all and is left out, where counting every
    # visible sample would give about the share still in view.
    frame, _ = pinhole
    image, in_view = _covered(frame, 0.35, "uniform")
    edgels = detect_edges(image)
    conic = frame.truth.card("pair_03").conics[0].image_conic
    assert 0.5 < in_view < 0.8
    assert conic_edge_support(conic, edgels).support > 0.9
    every_sample = conic_edge_support(conic, edgels, params=VerificationParams(min_evidence=1.0)).support
    assert every_sample == pytest.approx(in_view, abs=0.1)


def test_the_hidden_share_is_at_most_one_minus_min_evidence(pinhole) -> None:
    # 80 % covered: at most half the perimeter is left out, so the support is about the share in view over 0.5
    # (with any support of the rest accepted), and with the default that rest is not seen well enough.
    frame, _ = pinhole
    image, in_view = _covered(frame, 0.8, "uniform")
    edgels = detect_edges(image)
    conic = frame.truth.card("pair_03").conics[0].image_conic
    support = conic_edge_support(conic, edgels, params=VerificationParams(min_rest_support=0.0)).support
    assert in_view < 0.4
    assert support == pytest.approx(in_view / 0.5, abs=0.12)
    every_sample = conic_edge_support(conic, edgels, params=VerificationParams(min_evidence=1.0)).support
    assert conic_edge_support(conic, edgels).support == every_sample


def test_a_missing_outline_where_the_image_has_edges_counts_against(pinhole) -> None:
    # The same 35 % under a checkerboard: its edges are evidence (nothing is left out as hidden, so the
    # support is what counting every sample gives), and they do not follow the outline.
    frame, _ = pinhole
    image, in_view = _covered(frame, 0.35, "checkerboard")
    edgels = detect_edges(image)
    conic = frame.truth.card("pair_03").conics[0].image_conic
    support = conic_edge_support(conic, edgels).support
    every_sample = conic_edge_support(conic, edgels, params=VerificationParams(min_evidence=1.0)).support
    assert support == pytest.approx(every_sample, abs=0.02)
    assert support < 0.8


def test_longest_runs_wrap_round_each_conic() -> None:
    from invariant_recognition.recognition.verification import _longest_runs

    flags = np.array([1, 1, 0, 1, 1, 1, 0, 1,   0, 0, 1, 0,   1, 1, 1,   0, 0], dtype=bool)
    counts = np.array([8, 4, 3, 2])
    weights = np.arange(1.0, len(flags) + 1.0)
    # Conic 0: runs {0, 1, 7} (wrapping: 1 + 2 + 8) and {3, 4, 5} (4 + 5 + 6); conic 1: {10};
    # conic 2: every sample; conic 3: none.
    np.testing.assert_allclose(_longest_runs(flags, weights, counts), [15.0, 11.0, 13.0 + 14.0 + 15.0, 0.0])
    np.testing.assert_allclose(_longest_runs(np.zeros(4, dtype=bool), np.ones(4), np.array([4])), [0.0])


def test_min_evidence_must_be_a_positive_fraction() -> None:
    with pytest.raises(InputError, match="min_evidence"):
        VerificationParams(min_evidence=0.0)
    with pytest.raises(InputError, match="min_evidence"):
        VerificationParams(min_evidence=1.5)


def test_min_rest_support_must_be_a_fraction() -> None:
    with pytest.raises(InputError, match="min_rest_support"):
        VerificationParams(min_rest_support=-0.1)


def test_no_arc_is_left_out_of_an_outline_that_is_not_otherwise_seen(pinhole) -> None:
    # The true conic shifted 2 px (weight about 0.36 where the edge is) with 35 % of it under a uniform
    # cover: the rest is not supported well enough for the blank arc to be an occlusion, so every visible
    # sample counts.
    frame, _ = pinhole
    image, _ = _covered(frame, 0.35, "uniform")
    edgels = detect_edges(image)
    conic = _grown(frame.truth.card("pair_03").conics[0].image_conic, 2.0)
    default = conic_edge_support(conic, edgels).support
    every_sample = conic_edge_support(conic, edgels, params=VerificationParams(min_evidence=1.0)).support
    assert default == every_sample
    assert default < 0.4
    relaxed = conic_edge_support(conic, edgels, params=VerificationParams(min_rest_support=0.0)).support
    assert relaxed > default + 0.1


def _ring_frame(gap: float) -> list[np.ndarray]:
    """Frame conics: a disk's outline, a conic nested ``gap`` px inside it, and a conic far away."""
    outline = Ellipse(200.0, 150.0, 30.0, 20.0, 0.4)
    inner = Ellipse(200.3, 149.8, 30.0 - gap, 20.0 - gap * 20.0 / 30.0, 0.4)
    return [ellipse_to_matrix(e) for e in (outline, inner, Ellipse(400.0, 300.0, 27.0, 17.0, 0.4))]


@pytest.mark.parametrize("gap", [2.0, 4.0, 7.5])
def test_a_band_partner_no_model_conic_explains_is_found(gap: float) -> None:
    conics = _ring_frame(gap)
    shapes = ellipse_shapes(conics)
    # The model projects one outline onto conic 0: conic 1, nested inside it, is the band's other edge.
    assert unexplained_band_partner([0], [conics[0]], conics, shapes) == 1
    # A model with both edges (a ring) explains it; so does a hypothesis that holds it.
    assert unexplained_band_partner([0], [conics[0], conics[1]], conics, shapes) is None
    assert unexplained_band_partner([0, 1], [conics[0], conics[1]], conics, shapes) is None


@pytest.mark.parametrize("gap", [0.5, 12.0])
def test_no_band_partner_for_one_edge_fitted_twice_or_a_wide_ring(gap: float) -> None:
    conics = _ring_frame(gap)
    assert unexplained_band_partner([0], [conics[0]], conics, ellipse_shapes(conics)) is None


def test_no_band_partner_for_a_conic_of_another_shape_or_centre() -> None:
    outline = ellipse_to_matrix(Ellipse(200.0, 150.0, 30.0, 20.0, 0.4))
    turned = ellipse_to_matrix(Ellipse(200.0, 150.0, 27.0, 17.0, 1.4))
    shifted = ellipse_to_matrix(Ellipse(206.0, 150.0, 27.0, 17.0, 0.4))
    conics = [outline, turned, shifted]
    assert unexplained_band_partner([0], [outline], conics, ellipse_shapes(conics)) is None


def _two_rings(shade_a: float, shade_b: float) -> tuple[np.ndarray, list[np.ndarray]]:
    """Two elliptical rings (bands of the given grey levels) on a grey card, and their four edge conics."""
    rings = [(Ellipse(110.0, 120.0, 40.0, 26.0, 0.3), 0.55, shade_a), (Ellipse(230.0, 120.0, 36.0, 24.0, -0.2), 0.5, shade_b)]
    img = np.full((240, 340), 128.0)
    conics = []
    for outer, k, shade in rings:
        inner = Ellipse(outer.cx, outer.cy, k * outer.a, k * outer.b, outer.theta)
        band = (_disk((240, 340), outer) - _disk((240, 340), inner)).clip(0, 1)
        img = img * (1 - band) + shade * band
        conics += [ellipse_to_matrix(outer), ellipse_to_matrix(inner)]
    blurred = cv2.GaussianBlur(img, (0, 0), 1.0) + np.random.default_rng(3).normal(0, 2.0, img.shape)
    return np.clip(np.rint(blurred), 0, 255).astype(np.uint8), conics


def _disk(shape: tuple[int, int], e: Ellipse) -> np.ndarray:
    """1 inside the ellipse, 0 outside, area-sampled (8x8 per pixel)."""
    y, x = (np.mgrid[0 : shape[0] * 8, 0 : shape[1] * 8] + 0.5) / 8 - 0.5
    c, s = math.cos(e.theta), math.sin(e.theta)
    u, v = (c * (x - e.cx) + s * (y - e.cy)) / e.a, (-s * (x - e.cx) + c * (y - e.cy)) / e.b
    return (u * u + v * v < 1).reshape(shape[0], 8, shape[1], 8).mean(axis=(1, 3))


@pytest.mark.parametrize(("shade_a", "shade_b", "alternates"), [(30.0, 30.0, True), (230.0, 230.0, True),
                                                                 (30.0, 230.0, False)])
def test_contrast_across_nested_outlines_alternates_for_one_ink(shade_a: float, shade_b: float,
                                                                 alternates: bool) -> None:
    # Two rings of one ink (dark or light on the card) alternate; a dark ring beside a light one does not.
    img, conics = _two_rings(shade_a, shade_b)
    assert polarity_alternates(conics, detect_edges(img)) is alternates


def test_conics_off_any_edge_do_not_count_for_the_contrast() -> None:
    img, conics = _two_rings(30.0, 230.0)
    far = [ellipse_to_matrix(Ellipse(170.0, 215.0, 20.0, 10.0, 0.0))]  # on the blank card
    assert polarity_alternates(conics[:2] + far, detect_edges(img))
