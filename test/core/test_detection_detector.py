"""detect_conics on rendered cards (exact ground truth from the renderer).

Tolerances: on 640x480 renders (4x supersampling, blur 0.7 px, noise 2
grey levels) the centre of a detected label ellipse is within 0.1 px of the
true image conic's centre (measured 0.01-0.03 px).  Blur moves a curved
edge toward its centre of curvature by about sigma^2 / 2R, which would
shorten the major axis of a slanted ellipse (whose ends have radius
b^2 / a) by 0.1-0.3 px; the detector corrects this for its own blur, which
leaves semi-axes within 0.2 px (measured <= 0.15 px, the worst on a
b = 6 px ellipse whose ends have a 1.5 px radius, where the first-order
correction runs out) and the true curve within 0.08 px RMS of the detected
conic (measured 0.015-0.058 px; the renderer's own 0.7 px blur is the rest).
"""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from invariant_recognition.camera import Intrinsics
from invariant_recognition.conic import Ellipse, matrix_to_ellipse, sample_ellipse
from invariant_recognition.detection.detector import ConicDetections, DetectorParams, FittedConic, detect_conics
from invariant_recognition.detection.curves import link_edgels
from invariant_recognition.detection.detector.curvature import (
    PEAK_VARIANCE, THIN_BAND_SLACK_PX, band_half_widths, band_push, facing_bands, near_facing_edges,
    undo_curvature_bias,
)
from invariant_recognition.detection.detector.ellipses import same_ellipse, same_ellipses, similar_pairs
from invariant_recognition.detection.detector.evidence import (
    MIN_COUNTED_SHARE, MIXED_HALF_CHORD_PX, arc_coverage_deg, arc_evidence, polarity_share,
)
from invariant_recognition.detection.detector.straight_ends import (
    closed_complements, straight_end_lengths, within_reach,
)
from invariant_recognition.detection.edges import detect_edges
from invariant_recognition.errors import CalibrationError, InputError
from invariant_recognition.detection.fitting import fit_conic, fit_conics, geometric_distances
from invariant_recognition.recognition.verification import conic_distance_px
from invariant_recognition.render import (
    SCENE_INTRINSICS,
    Placement,
    RenderedFrame,
    RenderSettings,
    UniformBackground,
    catalogue_item,
    pose_from_plane_angles,
    render_frame,
    scene_class,
)

from _drawn_ellipses import draw_filled_ellipses

K = np.array([[600.0, 0.0, 319.5], [0.0, 600.0, 239.5], [0.0, 0.0, 1.0]])
PINHOLE = Intrinsics(640, 480, K)
BARREL = Intrinsics(640, 480, K, np.array([-0.3, 0.1, 0.0005, -0.0005, 0.0]))
SETTINGS = RenderSettings(supersampling=4, blur_sigma_px=0.7, noise_sigma=2.0)


def _render(name: str, intr: Intrinsics = PINHOLE, slant: float = 35.0, tilt: float = 20.0,
            t: tuple[float, float, float] = (0.0, 0.0, 0.45), seed: int = 1):
    pose = pose_from_plane_angles(slant, tilt, 15.0, np.array(t))
    return render_frame(intr, [Placement(catalogue_item(name), pose)], SETTINGS, UniformBackground((90, 90, 90)), seed=seed)


def _shape_error(conic, truth_ellipse) -> float:
    """RMS distance (px) of the true ellipse from a detected conic."""
    d = geometric_distances(conic.matrix, sample_ellipse(truth_ellipse, 200))
    return float(np.sqrt(np.mean(d * d)))


def _match(det: ConicDetections, truth_ellipse, tol: float = 0.08):
    """Exact detections within ``tol`` px RMS of a true ellipse."""
    return [c for c in det.exact if _shape_error(c, truth_ellipse) <= tol]


def _check_against_truth(det: ConicDetections, conic_truth, centre_tol: float = 0.1) -> None:
    found = _match(det, conic_truth.ellipse)
    assert len(found) == 1, f"expected one detection of {conic_truth.ellipse}, got {len(found)}"
    e, t = found[0].ellipse, conic_truth.ellipse
    assert math.hypot(e.cx - t.cx, e.cy - t.cy) <= centre_tol
    assert abs(e.a - t.a) <= 0.2 and abs(e.b - t.b) <= 0.2


@pytest.mark.parametrize(("name", "slant"), [("pair_01", 35.0), ("pair_03", 60.0), ("concentric_01", 20.0)])
def test_label_ellipses_match_the_ground_truth(name: str, slant: float) -> None:
    frame = _render(name, slant=slant)
    det = detect_conics(frame.image, PINHOLE)
    truths = frame.truth.cards[0].conics
    for ct in truths:
        _check_against_truth(det, ct)
    # Nothing else on the card is a conic: its outline breaks into straight sides.
    assert len(det.exact) == len(truths)
    assert len(det.conics) == len(truths)


def test_curvature_correction_removes_the_blur_bias() -> None:
    frame = _render("pair_02")
    truths = [ct.ellipse for ct in frame.truth.cards[0].conics]
    plain = detect_conics(frame.image, PINHOLE, DetectorParams(curvature_correction=False))
    own = detect_conics(frame.image, PINHOLE)
    # Told the renderer's blur too, the correction is (nearly) complete.
    full = detect_conics(frame.image, PINHOLE, DetectorParams(optics_blur_sigma=SETTINGS.blur_sigma_px))
    # Or estimating the blur from the frame's edges.
    estimated = detect_conics(frame.image, PINHOLE, DetectorParams(optics_blur_sigma=None))
    for t in truths:
        err = [min(_shape_error(c, t) for c in det.exact) for det in (plain, own, full, estimated)]
        assert err[0] > 0.08  # uncorrected: the major axis is short by 0.17-0.24 px
        assert err[1] < 0.6 * err[0]
        assert err[2] < 0.035
        assert err[3] < 0.035


def _blurred(img: np.ndarray, sigma: float = 0.7, noise: float = 2.0, seed: int = 1) -> np.ndarray:
    """``img`` blurred by a Gaussian of ``sigma`` px (the optics) with noise of ``noise`` grey levels."""
    out = cv2.GaussianBlur(img.astype(np.float64), (0, 0), sigma) if sigma > 0 else img.astype(np.float64)
    out = out + np.random.default_rng(seed).normal(0.0, noise, img.shape)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def test_own_smoothing_correction_leaves_no_curvature_bias_on_sharp_discs() -> None:
    # Sharp (area-sampled) discs: all the blur is the detector's own, so its
    # correction should leave no bias.  Measured mean radius error x r: -0.84
    # px^2 uncorrected, -0.45 with the Gaussian's and pixel's variance only,
    # +0.04 with the Sobel pair's and the sub-pixel step's too.
    rng = np.random.default_rng(5)
    for r in (5.0, 8.0, 12.0, 20.0):
        errors = {False: [], True: []}
        for _ in range(4):
            truth = Ellipse(60 + rng.uniform(-1, 1), 60 + rng.uniform(-1, 1), r, r, 0.0)
            img = draw_filled_ellipses((120, 120), [truth])
            for corrected in (False, True):
                det = detect_conics(img, params=DetectorParams(curvature_correction=corrected))
                (found,) = [c.ellipse for c in det.exact]
                errors[corrected].append((found.a + found.b) / 2 - r)
        assert np.mean(errors[False]) * r < -0.6
        assert abs(np.mean(errors[True])) * r <= 0.12


@pytest.mark.parametrize("gap", [2.0, 3.0, 4.0])
def test_two_ellipses_a_narrow_gap_apart_keep_their_axes(gap: float) -> None:
    # Blurred, the bright gap's two edges push each other into the ellipses (without
    # leaving the facing edgels out of the refit: b short by 0.28 px, centres 0.2 px
    # apart too far, at a 2 px gap).
    truths = [Ellipse(60, 60, 25, 7, 0.0), Ellipse(60, 60 + 14 + gap, 25, 7, 0.0)]
    img = _blurred(draw_filled_ellipses((140, 120), truths), sigma=1.0)
    found = sorted((c.ellipse for c in detect_conics(img).exact), key=lambda e: e.cy)
    assert len(found) == 2
    for e, t in zip(found, truths):
        assert math.hypot(e.cx - t.cx, e.cy - t.cy) <= 0.05
        assert abs(e.b - t.b) <= 0.05 and abs(e.a - t.a) <= 0.2


def test_facing_edges_are_marked_only_across_a_narrow_band_of_the_other_polarity() -> None:
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    circle = lambda cx, r: np.column_stack([cx + r * np.cos(t), 50 + r * np.sin(t)])  # noqa: E731
    conic = lambda cx, r: np.array([[1.0, 0, -cx], [0, 1.0, -50.0], [-cx, -50.0, cx * cx + 2500.0 - r * r]])  # noqa: E731
    outward = np.column_stack([np.cos(t), np.sin(t)])
    # Two dark discs of radius 20 px, 3 px apart: bright outside both (gradients point outward).
    pts = np.vstack([circle(0, 20), circle(43, 20)])
    marked = near_facing_edges(np.stack([conic(0, 20), conic(43, 20)]), pts, np.vstack([outward, outward]),
                               np.array([200, 200]), blur_var=1.0)
    gap_side = np.concatenate([np.cos(t) > 0.95, np.cos(t) < -0.95])
    assert np.all(marked[gap_side]) and not np.any(marked[np.concatenate([np.cos(t) < 0, np.cos(t) > 0])])
    # Dark disc, mid-grey gap, light disc (the second disc's gradients point inward): a staircase, not a band.
    assert not np.any(near_facing_edges(np.stack([conic(0, 20), conic(43, 20)]), pts,
                                        np.vstack([outward, -outward]), np.array([200, 200]), blur_var=1.0))
    # A thin dark ring (edges at 20 and 23 px): its edges face each other all round, and all are kept.
    ring = np.vstack([circle(0, 20), circle(0, 23)])
    assert not np.any(near_facing_edges(np.stack([conic(0, 20), conic(0, 23)]), ring, np.vstack([-outward, outward]),
                                        np.array([200, 200]), blur_var=1.0))


def _band_edge_maximum(half_width: float, var: float) -> float:
    """Where the gradient magnitude of a band ``2 half_width`` px wide, blurred by a Gaussian of variance ``var``, peaks."""
    y = np.linspace(0.0, half_width + 4 * math.sqrt(var), 200001)
    s = math.sqrt(var)
    grad = np.exp(-0.5 * ((y - half_width) / s) ** 2) - np.exp(-0.5 * ((y + half_width) / s) ** 2)
    return float(y[np.argmax(grad)])


@pytest.mark.parametrize("half_width", [0.8, 1.0, 1.5, 2.0])
def test_the_two_edges_of_a_thin_ring_are_moved_back_to_its_true_width(half_width: float) -> None:
    # A dark ring of mean radius 300 px (curvature negligible), seen where the edges' normals
    # are along the axes; the edgels lie where the blurred band's gradient peaks, with the
    # sub-pixel step's extra spread (PEAK_VARIANCE) on top of the smoothing.
    blur_var = 2.0
    var = blur_var + 1.0 / 3.0 + PEAK_VARIANCE  # across an axis-aligned edge: blur, Sobel pair, peak step
    measured = _band_edge_maximum(half_width, var)
    assert measured > half_width + 0.05  # the two edges are pushed apart
    angles = np.radians([0.0, 90.0, 180.0, 270.0])
    outward = np.column_stack([np.cos(angles), np.sin(angles)])
    radii = [300.0 - measured, 300.0 + measured]
    pts = np.vstack([r * outward for r in radii])
    mats = np.stack([np.diag([1.0, 1.0, -r * r]) for r in radii])
    grads = np.vstack([-outward, outward])  # dark ring: bright inside the hole and outside
    counts = np.array([4, 4])
    bands = facing_bands(mats, pts, grads, counts, reach=8.0)
    np.testing.assert_allclose(np.abs(bands), 2 * measured, atol=1e-9)
    plain = np.hypot(*undo_curvature_bias(mats, pts, counts, blur_var).T)
    corrected = np.hypot(*undo_curvature_bias(mats, pts, counts, blur_var, bands).T)
    np.testing.assert_allclose(plain, np.repeat(radii, 4), atol=0.01)
    # The push is capped where the separation stops telling the width: at that of a band
    # 0.75 sigma wide either side (no cap reached: back to the truth up to the curvature term).
    h_min = 0.75 * math.sqrt(var)
    cap = _band_edge_maximum(h_min, var) - h_min
    expected = half_width if half_width >= h_min else measured - cap
    np.testing.assert_allclose(corrected, np.repeat([300.0 - expected, 300.0 + expected], 4), atol=0.01)
    # Told a larger blur than the edges saw, the push is taken larger.
    wider = np.hypot(*undo_curvature_bias(mats, pts, counts, blur_var, bands, facing_blur_var=blur_var + 0.5).T)
    assert np.all(np.abs(wider - 300.0) < np.abs(corrected - 300.0) - 0.005)


def test_band_push_is_the_blurred_bands_gradient_maximum() -> None:
    for h, var in [(0.9, 2.7), (1.5, 2.7), (2.5, 2.0), (4.0, 3.5)]:
        assert band_push(np.array(h), np.array(var)) == pytest.approx(_band_edge_maximum(h, var) - h, abs=1e-3)
        measured = np.array(_band_edge_maximum(h, var))
        assert band_half_widths(measured, np.array(var)) == pytest.approx(h, abs=2e-3)


@pytest.mark.parametrize("width", [2.2, 3.0, 4.0])
@pytest.mark.parametrize("angle_deg", [0.0, 30.0])
def test_band_push_matches_the_edgels_of_rendered_straight_bands(width: float, angle_deg: float) -> None:
    # A dark straight band, area-sampled from 16x supersampling, blurred 1 px: its edgels
    # stand band_push (at the smoothing across the edge plus PEAK_VARIANCE) outside its edges.
    s, size, centre = 16, 120, 60.0
    c, sn = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    pushes = []
    for offset in (0.0, 0.25, 0.5, 0.75):
        y, x = (np.mgrid[0 : size * s, 0 : size * s] + 0.5) / s - 0.5
        across = -sn * (x - centre) + c * (y - centre) - offset
        fine = np.where(np.abs(across) < width / 2, 40.0, 200.0)
        image = _blurred(cv2.resize(fine, (size, size), interpolation=cv2.INTER_AREA), sigma=1.0, noise=0.0)
        edgels = detect_edges(image)
        p = edgels.positions
        inner = np.all(np.abs(p - centre) < 30, axis=1)
        pushes.append(np.mean(np.abs(-sn * (p[inner, 0] - centre) + c * (p[inner, 1] - centre) - offset)) - width / 2)
    var = 1.0 + edgels.sigma**2 + 1.0 / 12 + 1.0 / 3.0 + math.sin(math.radians(2 * angle_deg)) ** 2 / 12
    assert np.mean(pushes) == pytest.approx(float(band_push(np.array(width / 2), np.array(var + PEAK_VARIANCE))), abs=0.03)


@pytest.mark.parametrize("band", [1.5, 2.0, 3.0])
def test_narrow_band_correction_brings_a_thin_rings_edges_toward_their_true_axes(band: float) -> None:
    # A dark elliptical ring band px wide on a light card, blurred 1 px (told to the detector).
    outer = Ellipse(80, 70, 40, 12, 0.3)
    inner = Ellipse(80, 70, 40 - band, 12 - band, 0.3)
    ring = draw_filled_ellipses((140, 160), [outer]).astype(np.float64)
    hole = draw_filled_ellipses((140, 160), [inner]).astype(np.float64)
    img = _blurred(np.clip(ring + (hole.max() - hole), 0, 255).astype(np.uint8), sigma=1.0)
    errors = {}
    for corrected in (False, True):
        params = DetectorParams(optics_blur_sigma=1.0, narrow_band_correction=corrected)
        found = [c.ellipse for c in detect_conics(img, params=params).exact]
        assert len(found) == 2
        errors[corrected] = []
        for truth in (outer, inner):
            e = min(found, key=lambda e: abs(e.a - truth.a) + abs(e.b - truth.b))
            assert math.hypot(e.cx - truth.cx, e.cy - truth.cy) <= 0.1
            errors[corrected] += [abs(e.a - truth.a), abs(e.b - truth.b)]
    # Uncorrected, the band's two edges sit more than 0.5 px too far apart on each axis.
    assert min(errors[False]) > 0.5
    assert all(c < 0.75 * p for c, p in zip(errors[True], errors[False]))


def _thin_rings(slant: float, tilt: float, spin: float, depth: float):
    """A frame of the two-ring label (homothetic elliptical rings) at a steep slant, blur 1 px, noise 2."""
    pose = pose_from_plane_angles(slant, tilt, spin, np.array((0.0, 0.0, depth)))
    return render_frame(SCENE_INTRINSICS, [Placement(catalogue_item("two_rings_01"), pose)],
                        RenderSettings(blur_sigma_px=1.0, noise_sigma=2.0), UniformBackground((90, 90, 90)), seed=1)


def _truth_distances(frame, params: DetectorParams) -> list[float]:
    """Per true conic of the frame's card, the RMS distance (px) of the nearest exact conic found."""
    found = detect_conics(frame.image, params=params).exact
    return [min((conic_distance_px(t.image_conic, c.matrix, t.ellipse) for c in found), default=math.inf)
            for t in frame.truth.cards[0].conics]


@pytest.mark.parametrize(("slant", "tilt", "spin", "depth"), [(63.0, 70.0, 0.0, 0.52), (60.0, 30.0, 20.0, 0.6)])
def test_thin_rings_conics_lie_near_the_rendered_truth(slant: float, tilt: float, spin: float, depth: float) -> None:
    # Dark bands 2-4 px wide across the minor axes: without the band correction their two
    # edges are fitted apart, the conics 0.2 px or more off, too far for a pose of all four.
    frame = _thin_rings(slant, tilt, spin, depth)
    assert min(t.ellipse.b for t in frame.truth.cards[0].conics) < 4.0
    plain = _truth_distances(frame, DetectorParams(narrow_band_correction=False))
    corrected = _truth_distances(frame, DetectorParams())
    assert max(plain) > 0.2
    assert max(corrected) <= min(0.2, 0.6 * max(plain))


def test_a_thin_rings_inner_edge_measured_below_the_minor_limit_is_kept() -> None:
    # The inner ellipse of the thinner ring (b 2.1 px) is measured with b below 1.5 px, pushed
    # in by the 1.7 px band: it is found once its edges are corrected, and then corrects its partner.
    frame = _thin_rings(72.0, 30.0, 0.0, 0.6)
    assert 1.5 < min(t.ellipse.b for t in frame.truth.cards[0].conics) < 2.3
    plain = _truth_distances(frame, DetectorParams(narrow_band_correction=False))
    corrected = _truth_distances(frame, DetectorParams())
    assert max(plain) > 1.0  # not found
    assert max(corrected) <= 0.3


def test_a_thin_conic_facing_no_band_all_round_is_not_let_through() -> None:
    # A light slit (b 1.9 px) in a dark bar 1.8 px wider on each side: its edges are pushed in,
    # its first fit is exact but for the minor-axis limit; the bar is no conic, so it stays out.
    truth = Ellipse(80.3, 60.6, 14.0, 1.9, 0.4)
    scale = 8
    bar = np.full((120 * scale, 160 * scale), 200, np.uint8)
    corners = cv2.boxPoints(((80.3 * scale + 3.5, 60.6 * scale + 3.5), (40 * scale, 2 * 3.7 * scale), math.degrees(0.4)))
    cv2.fillPoly(bar, [corners.astype(np.int32)], 40)
    base = cv2.resize(bar, (160, 120), interpolation=cv2.INTER_AREA).astype(np.float64)
    inside = (draw_filled_ellipses((120, 160), [truth]).astype(np.float64) - 50) / 150  # 200 inside, 50 outside
    img = _blurred((base * (1 - inside) + 200 * inside).astype(np.uint8), sigma=1.0)
    params = DetectorParams()
    edgels = detect_edges(img, params.edges)
    chains = link_edgels(edgels, params.curves)
    relaxed = replace(params.fit, min_minor_axis=params.fit.min_minor_axis - THIN_BAND_SLACK_PX)
    on_probation = 0
    for k in range(len(chains.offsets) - 1):
        pts = edgels.positions[chains.edgel_index[chains.offsets[k] : chains.offsets[k + 1]]]
        if len(pts) < params.curves.min_length:
            continue
        fits = fit_conics(pts, np.array([0, len(pts)]), relaxed, covariance=False, screen=True)
        on_probation += int(fits.exact(relaxed)[0] and not fits.exact(params.fit)[0])
    assert on_probation == 1
    assert not detect_conics(img, params=params).exact


def test_no_facing_band_between_a_staircase_of_edges() -> None:
    angles = np.radians([0.0, 90.0, 180.0, 270.0])
    outward = np.column_stack([np.cos(angles), np.sin(angles)])
    pts = np.vstack([297.0 * outward, 303.0 * outward])
    mats = np.stack([np.diag([1.0, 1.0, -r * r]) for r in (297.0, 303.0)])
    # Dark hole, mid-grey ring, light outside: both gradients point outward.
    assert np.all(np.isnan(facing_bands(mats, pts, np.vstack([outward, outward]), np.array([4, 4]), reach=8.0)))
    # Farther apart than the reach.
    assert np.all(np.isnan(facing_bands(mats, pts, np.vstack([-outward, outward]), np.array([4, 4]), reach=5.0)))


@pytest.mark.parametrize("minor", [2.0, 2.5])
@pytest.mark.parametrize("theta", [0.3, 1.1])
def test_thin_ellipse_is_an_exact_conic_with_its_axes(minor: float, theta: float) -> None:
    # b = 2 px, a = 15 px under 0.7 px optics blur (not told to the detector):
    # measured a +0.15..+0.82 px (the optics' pull at the 0.27 px tips is
    # uncorrected), b +0.02..+0.16 px, centre <= 0.08 px.
    truth = Ellipse(80.3, 60.6, 15.0, minor, theta)
    det = detect_conics(_blurred(draw_filled_ellipses((120, 160), [truth])))
    (found,) = [c.ellipse for c in det.exact]
    assert math.hypot(found.cx - truth.cx, found.cy - truth.cy) <= 0.15
    assert abs(found.a - truth.a) <= 0.07 * truth.a
    assert abs(found.b - truth.b) <= 0.25
    assert abs(math.remainder(found.theta - truth.theta, math.pi)) <= math.radians(2.0)


def _stroke(width: float, length: float, theta: float, round_caps: bool, samples: int = 8) -> np.ndarray:
    """160x120 image of a straight stroke (light on dark) ``width`` px wide, ``length`` px between its cap centres."""
    h, w = 120, 160
    ys, xs = np.mgrid[0 : h * samples, 0 : w * samples]
    x = (xs + 0.5) / samples - 0.5 - 80.3
    y = (ys + 0.5) / samples - 0.5 - 60.6
    u = x * math.cos(theta) + y * math.sin(theta)
    v = -x * math.sin(theta) + y * math.cos(theta)
    if round_caps:
        inside = np.clip(np.abs(u) - length / 2, 0, None) ** 2 + v**2 < (width / 2) ** 2
    else:
        inside = (np.abs(u) < (length + width) / 2) & (np.abs(v) < width / 2)
    return _blurred(np.where(inside, 200.0, 50.0).reshape(h, samples, w, samples).mean(axis=(1, 3)), seed=2)


@pytest.mark.parametrize("width", [3.0, 4.0, 5.0, 6.0, 8.0])
@pytest.mark.parametrize("round_caps", [True, False])
def test_thick_straight_stroke_is_not_an_exact_conic(width: float, round_caps: bool) -> None:
    # Its two long edges fit a needle ellipse closely near the minor vertices
    # only.  (A short round-capped stroke is nearly an ellipse: 5 x 30 px
    # passes as one of b = 2.7 px, rms 0.33 px.)
    for length in (40.0, 80.0):
        det = detect_conics(_stroke(width, length, 0.4, round_caps))
        assert det.exact == [], [(c.ellipse, c.rms) for c in det.exact]


def test_thick_ring_gives_two_separate_exact_conics() -> None:
    frame = _render("ring_01")
    det = detect_conics(frame.image, PINHOLE)
    outer, inner = frame.truth.cards[0].conics
    for ct in (outer, inner):
        _check_against_truth(det, ct)
    assert len(det.exact) == 2
    a, b = det.exact
    assert a.curve_id != b.curve_id
    assert not np.intersect1d(det.curve_edgels[det.curve_offsets[a.curve_id]:det.curve_offsets[a.curve_id + 1]],
                              det.curve_edgels[det.curve_offsets[b.curve_id]:det.curve_offsets[b.curve_id + 1]]).size
    # Under perspective the images of concentric circles are not concentric:
    # the detected centres are apart as the true ones are.
    true_gap = np.subtract([outer.ellipse.cx, outer.ellipse.cy], [inner.ellipse.cx, inner.ellipse.cy])
    big, small = sorted([a, b], key=lambda c: -c.ellipse.a)
    gap = np.subtract([big.ellipse.cx, big.ellipse.cy], [small.ellipse.cx, small.ellipse.cy])
    assert np.linalg.norm(true_gap) > 0.5
    assert np.linalg.norm(gap - true_gap) <= 0.1


def test_distorted_image_gives_conics_in_undistorted_pixels() -> None:
    frame = _render("pair_01", BARREL, slant=30.0, t=(0.09, 0.06, 0.45))
    with_lens = detect_conics(frame.image, BARREL)
    for ct in frame.truth.cards[0].conics:
        _check_against_truth(with_lens, ct, centre_tol=0.15)
    # Ignoring the lens, the same curves are off the true conics by pixels.
    ignoring = detect_conics(frame.image)
    for ct in frame.truth.cards[0].conics:
        near = [c for c in ignoring.conics if c.ellipse is not None
                and math.hypot(c.ellipse.cx - ct.ellipse.cx, c.ellipse.cy - ct.ellipse.cy) < 20]
        assert near
        d = geometric_distances(near[0].matrix, sample_ellipse(ct.ellipse, 200))
        assert np.sqrt(np.mean(d * d)) > 1.0


def test_gasket_outline_is_an_invariant_fit_and_its_holes_are_exact() -> None:
    frame = _render("gasket_flange", slant=25.0)
    det = detect_conics(frame.image, PINHOLE)
    outline, *holes = frame.truth.cards[0].conics
    assert not outline.exact and all(h.exact for h in holes)
    for hole in holes:
        _check_against_truth(det, hole)
    assert len(det.exact) == len(holes)
    fits = [c for c in det.conics if c.kind == "invariant_fit"
            and c.ellipse is not None
            and math.hypot(c.ellipse.cx - outline.ellipse.cx, c.ellipse.cy - outline.ellipse.cy) < 10]
    assert len(fits) == 1
    assert fits[0].rms > 0.35  # the outline is not a conic
    assert fits[0].method == "invariant"


def test_result_fields_are_consistent() -> None:
    frame = _render("gasket_flange", slant=25.0)  # exact conics and invariant fits
    det = detect_conics(frame.image, PINHOLE)
    assert det.image_shape == (480, 640)
    assert set(det.timings_ms) == {"edges", "curves", "undistort", "fits", "total"}
    assert all(v >= 0 for v in det.timings_ms.values())
    assert det.edgels.shape == (len(det.edgel_curve), 2)
    again = detect_edges(frame.image, DetectorParams().edges)  # the edges the conics were found in
    assert np.array_equal(det.edges.positions, again.positions) and np.array_equal(det.edges.normals, again.normals)
    assert np.array_equal(det.edges.index_map, again.index_map)
    for c in det.conics:
        assert c.kind in ("exact", "invariant_fit")
        assert np.linalg.norm(c.matrix) == pytest.approx(1.0)
        assert c.covariance.shape == (6, 6) and np.allclose(c.covariance, c.covariance.T)
        assert np.linalg.eigvalsh(c.covariance).min() >= -1e-9 * np.abs(c.covariance).max()
        if c.ellipse is not None:  # the conic's own ellipse parameters
            ref = matrix_to_ellipse(c.matrix)
            assert np.allclose([c.ellipse.cx, c.ellipse.cy, c.ellipse.a, c.ellipse.b],
                               [ref.cx, ref.cy, ref.a, ref.b], rtol=1e-9)
            turn = (c.ellipse.theta - ref.theta) % math.pi
            assert min(turn, math.pi - turn) <= 1e-6 or abs(ref.a - ref.b) < 1e-6 * ref.a
        pts = det.curve_points(c.curve_id)
        assert len(pts) == c.support
        d = geometric_distances(c.matrix, pts)
        assert np.sqrt(np.mean(d * d)) == pytest.approx(c.rms, rel=1e-9)
    for c in det.exact:
        assert np.all(det.edgel_curve[det.curve_edgels[det.curve_offsets[c.curve_id]:det.curve_offsets[c.curve_id + 1]]]
                      == c.curve_id)


def test_detections_are_bitwise_the_same_from_any_thread() -> None:
    """Nodes detect in a worker thread; their conics must equal the core's."""
    import threading

    frame = _render("ring_01", BARREL, t=(0.05, 0.03, 0.45))
    here = detect_conics(frame.image, BARREL)
    there: list[ConicDetections] = []
    worker = threading.Thread(target=lambda: there.append(detect_conics(frame.image, BARREL)))
    worker.start()
    worker.join()
    assert len(here.conics) == len(there[0].conics) >= 2
    for a, b in zip(here.conics, there[0].conics):
        assert np.array_equal(a.matrix, b.matrix) and np.array_equal(a.covariance, b.covariance)


def test_ellipse_cut_by_a_stripe_is_merged_into_one_exact_conic() -> None:
    """The two halves are exact conics of their own; merged, their union is
    the fit of the (curvature-corrected) edgels of both, in that order."""
    truth = Ellipse(320.3, 240.7, 90.0, 60.0, 0.0)
    img = draw_filled_ellipses((480, 640), [truth], noise=2.0, seed=1)
    img[:, 316:324] = 50  # a dark stripe through the middle
    halves = detect_conics(img, params=DetectorParams(merge_duplicates=False, group_arcs=False)).exact
    merged = detect_conics(img)
    assert len(halves) == 2 and len(merged.exact) == len(merged.conics) == 1
    one = merged.exact[0]
    assert one.support == sum(h.support for h in halves)
    assert math.hypot(one.ellipse.cx - truth.cx, one.ellipse.cy - truth.cy) <= 0.05
    assert abs(one.ellipse.a - truth.a) <= 0.05 and abs(one.ellipse.b - truth.b) <= 0.05
    again = fit_conic(merged.curve_points(one.curve_id), covariance=False)
    assert np.allclose(again.matrix, one.matrix, rtol=0, atol=1e-12)
    assert again.rms == pytest.approx(one.rms, rel=1e-12)


def test_ellipse_cut_into_four_arcs_by_a_cross_is_grouped_from_two_of_them() -> None:
    """Two bands of another grey cross the ellipse: each visible arc, joined to the bands' edges,
    is no exact conic (nor covers 120 deg); two of them together are the ellipse."""
    truth = Ellipse(320.3, 240.7, 90.0, 60.0, 0.3)
    img = draw_filled_ellipses((480, 640), [truth], noise=2.0, seed=1)
    img[:, 306:334] = 120
    img[226:254, :] = 120
    assert detect_conics(img, params=DetectorParams(group_arcs=False)).exact == []
    (one,) = detect_conics(img).exact
    e = one.ellipse
    # Grouped arcs are fitted to the edgels as measured (no curvature correction): tenths of a px.
    assert math.hypot(e.cx - truth.cx, e.cy - truth.cy) <= 0.3
    assert abs(e.a - truth.a) <= 0.3 and abs(e.b - truth.b) <= 0.3
    assert abs(e.theta - truth.theta) <= 0.01


def _assert_grouped_fit(found, truth: Ellipse) -> None:
    """A grouped ellipse within a quarter px of the truth (RMS), its centre within 0.15 px, its axes within 0.35 px.

    Grouped arcs are fitted to the edgels as measured: the blur's curvature bias remains (tenths of a px).
    """
    assert _shape_error(found, truth) <= 0.25
    e = found.ellipse
    assert math.hypot(e.cx - truth.cx, e.cy - truth.cy) <= 0.15
    assert abs(e.a - truth.a) <= 0.35 and abs(e.b - truth.b) <= 0.35


def test_outline_whose_chain_runs_on_along_an_occluder_is_grouped_from_clean_arcs() -> None:
    """Frame 16 of the occluded class, seed 3: a blank card covers a quarter of pair_08's second
    ellipse (b = 11.6 px), whose edge chain runs on along the card's edge.  Arcs that take in the
    card's edgels at their ends fit an ellipse to half a px but no union of them is exact; arcs
    held to a quarter px leave those edgels out, and two of them are the ellipse."""
    frame = scene_class("occluded").render(3, 16)
    truth = next(c for c in frame.truth.cards if c.label == "pair_08").conics[1]
    assert 0.5 <= truth.visible_fraction <= 0.8
    (found,) = [c for c in detect_conics(frame.image, SCENE_INTRINSICS).exact if _shape_error(c, truth.ellipse) <= 1.0]
    _assert_grouped_fit(found, truth.ellipse)


def test_half_covered_ellipse_whose_clean_arc_is_exact_is_grouped_with_the_arc_beyond_the_occluder() -> None:
    """Frame 0 of the occluded class, seed 3: a blank card covers about 40 % of pair_02's first
    ellipse (b = 8.5 px).  One visible arc is an exact conic by itself, but covers only about half
    the ellipse, and its fit puts the hidden half px away; the rest of the visible outline runs on
    from the card's edge in another chain.  Grouped with that chain's elliptic arc, the ellipse is
    within a quarter px of the truth."""
    frame = scene_class("occluded").render(3, 0)
    truth = next(c for c in frame.truth.cards if c.label == "pair_02").conics[0]
    assert 0.5 <= truth.visible_fraction <= 0.7
    (found,) = [c for c in detect_conics(frame.image, SCENE_INTRINSICS).exact if _shape_error(c, truth.ellipse) <= 5.0]
    _assert_grouped_fit(found, truth.ellipse)


def test_outline_that_runs_on_into_a_cards_straight_edge_is_cut_to_its_arc() -> None:
    """Frame 10 of the occluded class, seed 3: a blank card covers about 40 % of pair_12's second
    ellipse (b = 11.6 px); at one end the visible arc meets the card's edge at an obtuse angle, so
    arc and edge are one chain with no corner, a general curve.  Cut off, the straight edge leaves
    the arc, an exact ellipse within a quarter px of the truth (fitted to the edgels as measured)."""
    frame, truth = _occluded_second_conic(3, 10, "pair_12", 0.5, 0.7)
    untrimmed = detect_conics(frame.image, SCENE_INTRINSICS, DetectorParams(trim_straight_ends=False))
    assert [c for c in untrimmed.exact if _shape_error(c, truth) <= 1.0] == []
    assert _shape_error(_only_exact_near(frame, truth, 1.0), truth) <= 0.25


@pytest.mark.parametrize(("seed", "index", "label", "conic"),
                         [(1, 5, "ring_01", 0), (11, 7, "pair_08", 0), (2, 8, "concentric_01", 0)])
def test_closed_outline_cut_by_a_cards_edge_inside_the_chain_is_cut_to_its_arc(seed: int, index: int, label: str,
                                                                              conic: int) -> None:
    """Occluded frames where a blank card covers 17-26 % of an ellipse (b = 14-47 px) and the chain of what is
    left closes on itself: arc and card edge make one loop, the straight run inside it, not at an end (in
    the concentric label's, a low-contrast edge of about 50 edgels of which the windows' test finds 15
    straight: the run is followed on along its line).  Cut out, the rest of the loop (read across the
    chain's start) is an exact ellipse within a quarter px of the truth; without the cut, no exact conic
    lies within 1 px."""
    frame = scene_class("occluded").render(seed, index)
    truth = next(c for c in frame.truth.cards if c.label == label).conics[conic]
    assert 0.7 <= truth.visible_fraction <= 0.85
    untrimmed = detect_conics(frame.image, SCENE_INTRINSICS, DetectorParams(trim_straight_ends=False))
    assert [c for c in untrimmed.exact if _shape_error(c, truth.ellipse) <= 1.0] == []
    assert _shape_error(_only_exact_near(frame, truth.ellipse, 1.0), truth.ellipse) <= 0.25


def test_arc_bent_toward_a_cards_edge_at_its_ends_loses_the_bent_edgels() -> None:
    """Frame 0 of the occluded class, seed 1: a blank card covers about 40 % of pair_08's first ellipse
    (b = 21.3 px); where the arc meets the card's edge, blur bends its last 8-10 edgels toward that edge
    (residuals up to 1 px from the arc's ellipse), so the arc cut from the card's straight run is no exact
    conic.  Cut back where its ends leave its refit, it is one within a quarter px of the truth."""
    frame = scene_class("occluded").render(1, 0)
    truth = next(c for c in frame.truth.cards if c.label == "pair_08").conics[0]
    assert 0.5 <= truth.visible_fraction <= 0.65
    untrimmed = detect_conics(frame.image, SCENE_INTRINSICS, DetectorParams(trim_straight_ends=False))
    assert [c for c in untrimmed.exact if _shape_error(c, truth.ellipse) <= 1.0] == []
    assert _shape_error(_only_exact_near(frame, truth.ellipse, 1.0), truth.ellipse) <= 0.25


def test_closed_complements_are_the_loop_less_its_straight_run() -> None:
    """A closed loop of a 270-degree elliptic arc (a = 30, b = 18 px, 1 px steps) and the chord closing
    it, read from the middle of the arc: the one piece is the arc, read across the chain's start, less the
    4-edgel margin beside each end of the chord's straight run; an arc alone (open, or closed with no
    straight run) has none."""
    rng = np.random.default_rng(2)
    t = np.linspace(0.0, 1.5 * np.pi, 120)
    arc = np.c_[30 * np.cos(t), 18 * np.sin(t)]
    chord = np.linspace(arc[-1], arc[0], 36)[1:-1]
    loop = np.concatenate([arc[60:], chord, arc[:60]]) + rng.normal(0.0, 0.03, (120 + 34, 2))
    curve = np.arange(len(loop))
    (piece,) = closed_complements(curve, loop, 20)
    on_arc = (piece < 60) | (piece >= 60 + 34)
    assert on_arc.all() and 120 - 2 * (4 + 2) <= len(piece) <= 120
    assert closed_complements(np.arange(120), np.concatenate([arc[60:], arc[:60]]), 20) == []
    closed = np.c_[30 * np.cos(np.linspace(0, 2 * np.pi, 150, endpoint=False)),
                   18 * np.sin(np.linspace(0, 2 * np.pi, 150, endpoint=False))]
    assert closed_complements(np.arange(150), closed, 20) == []


def test_arc_that_leaves_for_an_occluders_edges_at_blunt_reverse_turns_is_cut_out() -> None:
    """Frame 13 of the occluded class, seed 3: a blank card covers about 45 % of pair_13's second
    ellipse (b = 12.3 px); its visible arc is one chain with the card's edges, which it meets at turns
    of 45 to 51 degrees (no corner) the other way round.  Cut at those turns (the label's other
    ellipse lies near), the arc is an exact ellipse within a quarter px of the truth."""
    frame, truth = _occluded_second_conic(3, 13, "pair_13", 0.5, 0.6)
    assert _shape_error(_only_exact_near(frame, truth, 1.0), truth) <= 0.25


def test_short_arc_between_sharp_reverse_turns_is_cut_by_the_curves_own_sense_of_turning() -> None:
    """Frame 0 of the occluded class, seed 5: a blank card covers about 47 % of pair_01's second
    ellipse (b = 6.2 px); its visible arc (29 edgels) turns gently one way and the card's edges leave it
    at turns of 30 to 56 degrees the other way, which outweigh it in a sum of turning.  Cut at those
    turns, the arc is an exact ellipse within 1 px RMS of the truth (half its outline fixes it that
    well)."""
    frame, truth = _occluded_second_conic(5, 0, "pair_01", 0.5, 0.6)
    assert _shape_error(_only_exact_near(frame, truth, 3.0), truth) <= 1.0


def _occluded_second_conic(seed: int, index: int, label: str, low: float, high: float) -> tuple[RenderedFrame, Ellipse]:
    """Frame ``index`` of the occluded class at ``seed`` and the true image ellipse of ``label``'s second
    conic, whose visible fraction must lie in ``[low, high]``."""
    frame = scene_class("occluded").render(seed, index)
    truth = next(c for c in frame.truth.cards if c.label == label).conics[1]
    assert low <= truth.visible_fraction <= high
    return frame, truth.ellipse


def _only_exact_near(frame: RenderedFrame, truth: Ellipse, reach: float) -> FittedConic:
    """The one exact conic detected in ``frame`` within ``reach`` (shape error) of ``truth``."""
    (found,) = [c for c in detect_conics(frame.image, SCENE_INTRINSICS).exact if _shape_error(c, truth) <= reach]
    return found


def test_a_piece_cut_at_reverse_turns_is_within_reach_only_of_an_ellipse_close_for_its_size() -> None:
    """Reach: centre distance <= 3.5 (a + min(a_found, a)); a large ellipse counts as long as the piece."""
    piece = np.array([[100.0, 100.0, 10.0, 7.0, 0.0]])
    near = np.array([[100.0 + 3.5 * 20.0 - 0.1, 100.0, 10.0, 5.0, 0.3]])  # just within 3.5 (10 + 10) px
    far = np.array([[100.0 + 3.5 * 20.0 + 0.1, 100.0, 10.0, 5.0, 0.3]])
    large = np.array([[100.0, 100.0 + 3.5 * 20.0 + 0.1, 90.0, 40.0, 0.0]])  # 3.5 (10 + 90) px would reach
    not_ellipse = np.array([[100.0, 100.0, np.nan, np.nan, np.nan]])
    assert within_reach(piece, near).tolist() == [True]
    assert within_reach(piece, far).tolist() == [False]
    assert within_reach(piece, large).tolist() == [False]
    assert within_reach(piece, not_ellipse).tolist() == [False]
    assert within_reach(piece, np.zeros((0, 5))).tolist() == [False]
    assert within_reach(np.array([[100.0, 100.0, np.nan, np.nan, np.nan]]), near).tolist() == [False]


def test_within_reach_leaves_out_the_excluded_ellipses_of_each_piece() -> None:
    """``exclude[i, j]``: ``found[j]`` does not count for ``pieces[i]`` (as if it were left out of ``found``)."""
    rng = np.random.default_rng(3)
    pieces = np.column_stack([rng.uniform(0, 1500, (40, 2)), rng.uniform(5, 30, 40), rng.uniform(2, 5, 40),
                              rng.uniform(0, 3, 40)])
    found = np.vstack([pieces[:20], np.column_stack([rng.uniform(0, 1500, (20, 2)), rng.uniform(5, 30, 20),
                                                     rng.uniform(-1, 5, 20), rng.uniform(0, 3, 20)])])
    found[25] = np.nan  # not an ellipse
    exclude = rng.random((40, 40)) < 0.3
    got = within_reach(pieces, found, exclude=exclude)
    want = [bool(within_reach(pieces[i][None], found[~exclude[i]])[0]) for i in range(40)]
    assert got.tolist() == want and 0 < sum(want) < 40
    # Each piece's own row left out: only the others count.
    itself = np.eye(40, dtype=bool)[:, :40]
    alone = within_reach(pieces, found, exclude=itself)
    assert alone.tolist() == [bool(within_reach(pieces[i][None], np.delete(found, i, axis=0))[0]) for i in range(40)]


def test_ellipse_on_a_clipped_white_background_is_found_from_its_relocated_edgels() -> None:
    """Frame 23 of the lighting class, seed 3: pair_05's second ellipse (b = 10.5 px) lies on a
    background clipped at 255 grey levels all round, so every edgel of its outline is relocated by the
    clipped-step fit; with a step of about 100 grey levels the fitted centre's std is a few tenths of a
    px at most, and the edgels that keep the outline one chain must count as reliable."""
    frame = scene_class("lighting").render(3, 23)
    truth = next(c for c in frame.truth.cards if c.label == "pair_05").conics[1]
    (found,) = [c for c in detect_conics(frame.image, SCENE_INTRINSICS).exact if _shape_error(c, truth.ellipse) <= 1.0]
    assert _shape_error(found, truth.ellipse) <= 0.35


@pytest.mark.parametrize("name", ["pair_01", "pair_07", "pair_05"])
@pytest.mark.parametrize(("motion", "motion_deg"), [(4.0, 30.0), (6.0, 100.0)])
def test_curvature_correction_takes_in_the_motion_blur_the_frame_shows(name: str, motion: float,
                                                                      motion_deg: float) -> None:
    """A label card (slant 35-55 degrees, b = 6-19 px) rendered with 1 px blur and a linear motion blur of
    4-6 px: the motion's variance along each edge pulls it toward its centre of curvature as a blur along it
    would, unevenly round the ellipse; corrected with the motion the frame's edges show, every conic of the
    card is an exact ellipse within 0.07 px RMS of the truth (the same frames uncorrected: up to 0.14 px)."""
    pose = pose_from_plane_angles({"pair_01": 35.0, "pair_07": 50.0, "pair_05": 55.0}[name], 20.0, 15.0,
                                  np.array((0.0, 0.0, 0.45)))
    settings = RenderSettings(supersampling=4, blur_sigma_px=1.0, noise_sigma=2.0, motion_blur_px=motion,
                              motion_blur_angle_deg=motion_deg)
    frame = render_frame(PINHOLE, [Placement(catalogue_item(name), pose)], settings, UniformBackground((90, 90, 90)),
                         seed=1)
    det = detect_conics(frame.image, PINHOLE)
    for truth in frame.truth.cards[0].conics:
        assert min(_shape_error(c, truth.ellipse) for c in det.exact) <= 0.07


def test_straight_end_lengths_finds_the_straight_run_at_either_end_of_a_curve() -> None:
    """A 30-edgel line joined (tangentially, no corner) to an arc of radius 20 px: the head is the line
    and 4 edgels beyond it (a 12-edgel window is straight while it holds at most a few arc edgels);
    the arc's end is not straight.  Reversed, the tail.  A whole arc, and a line too short to be a run
    (12 edgels), have no straight end."""
    rng = np.random.default_rng(5)
    line = np.c_[np.arange(-30.0, 0.0), np.zeros(30)]
    t = np.arange(1, 41) / 20.0
    arc = np.c_[20 * np.sin(t), 20 * (1 - np.cos(t))]
    curve = np.concatenate([line, arc]) + rng.normal(0.0, 0.03, (70, 2))
    short = np.concatenate([line[-12:], arc]) + rng.normal(0.0, 0.03, (52, 2))
    sets = [curve, curve[::-1], arc, short]
    offsets = np.concatenate([[0], np.cumsum([len(s) for s in sets])])
    head, tail = straight_end_lengths(np.concatenate(sets), offsets)
    # Where the straight windows stop depends on how much arc a window takes in before its RMS reaches
    # the limit: 30 line edgels plus 2 to 5 of the arc, plus the 4-edgel margin.
    assert 34 <= head[0] <= 39 and tail[0] == 0
    assert head[1] == 0 and 34 <= tail[1] <= 39
    assert head[2] == 0 and tail[2] == 0
    assert head[3] == 0 and tail[3] == 0


def test_straight_runs_of_many_sets_equal_the_one_set_definition() -> None:
    """Random window flags of sets of 1-60 windows (runs crossing set boundaries, sets straight
    throughout, sets with none): heads and tails of all sets at once are each set's own."""
    from invariant_recognition.detection.detector.straight_ends import _straight_run, _straight_runs

    rng = np.random.default_rng(1)
    for _ in range(200):
        counts = rng.integers(1, 60, rng.integers(1, 30))
        flags = rng.random(counts.sum()) < rng.uniform(0.3, 1.0)
        first = np.cumsum(counts) - counts
        head = _straight_runs(flags, first, counts, forward=True)
        tail = _straight_runs(flags, first, counts, forward=False)
        for i, (a, n) in enumerate(zip(first, counts)):
            assert head[i] == _straight_run(flags[a : a + n])
            assert tail[i] == _straight_run(flags[a : a + n][::-1])


def test_arc_coverage_counts_the_10_degree_bins_of_the_parametric_angle_holding_edgels() -> None:
    e = Ellipse(50.0, 40.0, 30.0, 12.0, 0.4)
    row = np.array([[e.cx, e.cy, e.a, e.b, e.theta]])
    whole = sample_ellipse(e, 360)
    # Parametric angles 0.25 to 179.75 deg: the bins from 0 to 180 deg, 18 of the 36.
    half = sample_ellipse(e, 360, math.radians(0.25), math.radians(180.25))
    pts = np.concatenate([whole, half])
    got = arc_coverage_deg(pts, np.concatenate([row, row]), np.array([len(whole), len(half)]))
    assert got.tolist() == [360.0, 180.0]


def test_small_ellipse_under_motion_blur_keeps_its_normal_evidence() -> None:
    """Frame 8 of the motion-blur class, seed 3: pair_06's second ellipse (a = 15 px, b = 3.8 px)
    under a motion blur of several px.  Near its ends the opposite edge is within the blur's reach
    and bends the gradients by tens of degrees; those edgels are not counted, and the ellipse is
    exact, its shape within 0.15 px RMS of the truth (the blur lengthens it)."""
    frame = scene_class("motion-blur").render(3, 8)
    truth = next(c for c in frame.truth.cards if c.label == "pair_06").conics[1]
    assert 3.0 < truth.ellipse.b < 4.5
    (found,) = [c for c in detect_conics(frame.image, SCENE_INTRINSICS).exact if _shape_error(c, truth.ellipse) <= 1.0]
    assert _shape_error(found, truth.ellipse) <= 0.15
    assert math.hypot(found.ellipse.cx - truth.ellipse.cx, found.ellipse.cy - truth.ellipse.cy) <= 0.1


def test_edgels_near_the_opposite_edge_neither_agree_nor_disagree() -> None:
    # A 30 x 6 px ellipse: normals 40 deg off wherever the chord along the normal is under 2 * 4 px
    # (MIXED_HALF_CHORD_PX) leave it agreeing; the same turn where the chord is longer does not.
    e = Ellipse(50.0, 40.0, 30.0, 6.0, 0.3)
    pts, normals = _ring_with_normals(e, 0.0, n=400)
    _, turned = _ring_with_normals(e, 40.0, n=400)
    t = np.linspace(0.0, 2 * math.pi, len(pts), endpoint=False)
    g = np.stack([np.cos(t) / e.a, np.sin(t) / e.b], axis=1)  # (u / a^2, v / b^2) on the ellipse
    half_chord = np.linalg.norm(g, axis=1) ** 3 / (g[:, 0] ** 2 / e.a**2 + g[:, 1] ** 2 / e.b**2)
    near = half_chord < max(MIXED_HALF_CHORD_PX, DetectorParams().fit.thin_minor_axis)
    assert 0.15 <= near.mean() <= 0.5
    row = np.array([[e.cx, e.cy, e.a, e.b, e.theta]])
    bent = normals.copy()
    bent[near] = turned[near]
    assert arc_evidence(pts, bent, row, np.array([len(pts)]), DetectorParams()).tolist() == [True]
    far = np.nonzero(~near)[0][: int(near.sum())]
    bent = normals.copy()
    bent[far] = turned[far]
    assert arc_evidence(pts, bent, row, np.array([len(pts)]), DetectorParams()).tolist() == [False]


def test_ellipse_whose_edgels_mostly_face_their_opposite_edge_has_no_normal_test() -> None:
    # A 12 x 3.6 px ellipse: more than two thirds of its edgels have their opposite edge within
    # 2 * 4 px along the normal; with every normal 40 deg off it still shows the evidence, while a
    # 30 x 12 px ellipse, whose edgels are all counted, does not.
    for e, evidence in ((Ellipse(50.0, 40.0, 12.0, 3.6, 0.3), True), (Ellipse(50.0, 40.0, 30.0, 12.0, 0.3), False)):
        pts, _ = _ring_with_normals(e, 0.0, n=400)
        _, turned = _ring_with_normals(e, 40.0, n=400)
        t = np.linspace(0.0, 2 * math.pi, len(pts), endpoint=False)
        g = np.stack([np.cos(t) / e.a, np.sin(t) / e.b], axis=1)
        half_chord = np.linalg.norm(g, axis=1) ** 3 / (g[:, 0] ** 2 / e.a**2 + g[:, 1] ** 2 / e.b**2)
        assert ((half_chord >= MIXED_HALF_CHORD_PX).mean() < MIN_COUNTED_SHARE) == evidence
        row = np.array([[e.cx, e.cy, e.a, e.b, e.theta]])
        assert arc_evidence(pts, turned, row, np.array([len(pts)]), DetectorParams()).tolist() == [evidence]


def test_small_thin_ellipse_under_strong_motion_blur_is_exact() -> None:
    """Frame 31 of the motion-blur class, seed 3: pair_06's second ellipse (a = 12 px, b = 4.2 px)
    under motion blur; the opposite edge, 6 to 8 px away along the normal, turns the gradients near
    both ends by 20 to 35 degrees.  Those edgels are not counted, and the ellipse is exact, within
    a quarter px RMS of the truth."""
    frame = scene_class("motion-blur").render(3, 31)
    truth = next(c for c in frame.truth.cards if c.label == "pair_06").conics[1]
    assert 4.0 < truth.ellipse.b < 4.5
    (found,) = [c for c in detect_conics(frame.image, SCENE_INTRINSICS).exact if _shape_error(c, truth.ellipse) <= 1.0]
    assert _shape_error(found, truth.ellipse) <= 0.25


def test_elongated_ellipse_need_not_reach_an_end_the_image_cuts_off() -> None:
    # A 30 x 5 px ellipse along x whose points stop at u = 0.4 a on the +x side (short of the 0.8 a
    # reach): in a 100 px wide image whose edge the +x end (x = 110) lies beyond, that end is excused;
    # in a 200 px wide one, the end lies inside and the ellipse fails; without a shape, too.
    e = Ellipse(80.0, 40.0, 30.0, 5.0, 0.0)
    pts, normals = _ring_with_normals(e, 0.0, n=400)
    keep = pts[:, 0] - e.cx <= 0.4 * e.a
    pts, normals = pts[keep], normals[keep]
    row = np.array([[e.cx, e.cy, e.a, e.b, e.theta]])
    counts = np.array([len(pts)])
    params = DetectorParams(min_arc_coverage_deg=0.0)
    assert arc_evidence(pts, normals, row, counts, params, (80, 100)).tolist() == [True]
    assert arc_evidence(pts, normals, row, counts, params, (80, 200)).tolist() == [False]
    assert arc_evidence(pts, normals, row, counts, params).tolist() == [False]


def test_elongated_ellipse_cut_by_the_frame_edge_is_exact() -> None:
    """Frame 38 of the frame-cut class, seed 5: the image's bottom edge cuts one end of pair_02's
    first ellipse (a = 26 px, b = 4.6 px, about 64 % visible) off; its visible edgels fit it to a
    twentieth of a px RMS, and it is exact."""
    frame = scene_class("frame-cut").render(5, 38)
    truth = next(c for c in frame.truth.cards if c.label == "pair_02").conics[0]
    assert 0.5 <= truth.visible_fraction <= 0.7 and truth.ellipse.a >= 5 * truth.ellipse.b
    (found,) = [c for c in detect_conics(frame.image, SCENE_INTRINSICS).exact if _shape_error(c, truth.ellipse) <= 1.0]
    assert _shape_error(found, truth.ellipse) <= 0.1


def test_polarity_share_is_one_for_an_outline_and_half_for_mixed_edges() -> None:
    e = Ellipse(50.0, 40.0, 30.0, 12.0, 0.4)
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    pts = sample_ellipse(e, len(t))
    # Outward normals of the ellipse at the samples: gradient of (u/a)^2 + (v/b)^2.
    c, s = math.cos(e.theta), math.sin(e.theta)
    nu, nv = np.cos(t) / e.a, np.sin(t) / e.b
    normals = np.stack([nu * c - nv * s, nu * s + nv * c], axis=1)
    normals /= np.hypot(normals[:, 0], normals[:, 1])[:, None]
    row = np.array([[e.cx, e.cy, e.a, e.b, e.theta]])
    counts = np.array([len(t)])
    assert polarity_share(pts, normals, row, counts)[0] == pytest.approx(1.0)
    assert polarity_share(pts, -normals, row, counts)[0] == pytest.approx(1.0)  # dark inside or bright inside
    mixed = normals * np.where(np.arange(len(t)) % 2 == 0, 1.0, -1.0)[:, None]
    assert polarity_share(pts, mixed, row, counts)[0] == pytest.approx(0.5)


def test_same_ellipse_allows_half_the_minor_axis_in_centre_and_30_percent_in_the_axes() -> None:
    e = np.array([100.0, 100.0, 50.0, 20.0, 0.0])
    assert same_ellipse(e, np.array([109.0, 100.0, 62.0, 24.0, 0.5]))
    assert not same_ellipse(e, np.array([111.0, 100.0, 50.0, 20.0, 0.0]))  # centre 11 px off, b/2 = 10
    assert not same_ellipse(e, np.array([100.0, 100.0, 75.0, 20.0, 0.0]))  # a 50 % longer


def test_same_ellipses_is_same_ellipse_for_every_pair_of_rows() -> None:
    rng = np.random.default_rng(5)
    e = np.column_stack([rng.uniform(90, 110, 30), rng.uniform(90, 110, 30), rng.uniform(40, 60, 30),
                         rng.uniform(15, 25, 30), rng.uniform(-1.5, 1.5, 30)])
    table = same_ellipses(e[:12], e[12:])
    assert table.shape == (12, 18)
    assert table.tolist() == [[same_ellipse(a, b) for b in e[12:]] for a in e[:12]]
    assert 0 < table.sum() < table.size  # both answers occur
    assert same_ellipses(e[:3], np.zeros((0, 5))).shape == (3, 0)


@pytest.mark.parametrize("slack", [0.0, 0.5])
def test_similar_pairs_are_every_pair_within_the_limit(slack: float) -> None:
    """The pairs found through the centres' x window are those of the test on every pair, in row order."""
    rng = np.random.default_rng(11)
    n = 80
    # Centres on a coarse grid (many ties and pairs at the limit), a tenth of the rows no ellipse.
    e = np.column_stack([rng.integers(0, 12, n) * 0.5, rng.integers(0, 12, n) * 0.5, rng.uniform(1, 6, n),
                         rng.uniform(0.5, 6, n), np.zeros(n)])
    e[rng.random(n) < 0.1] = np.nan
    lim = lambda i, j: max(0.15 * min(e[i, 3], e[j, 3]), 1.0) + slack  # noqa: E731
    every = [(i, j) for i in range(n) for j in range(i + 1, n)
             if e[i, 3] > 0 and e[j, 3] > 0 and math.hypot(e[i, 0] - e[j, 0], e[i, 1] - e[j, 1]) <= lim(i, j)
             and abs(e[i, 2] - e[j, 2]) <= lim(i, j) and abs(e[i, 3] - e[j, 3]) <= lim(i, j)]
    assert len(every) > 20
    assert similar_pairs(e, slack) == every
    assert similar_pairs(e[:1], slack) == []


def test_arcs_of_curves_whose_own_fit_is_known_are_the_arcs_found_without_it() -> None:
    """The curves' own fits (level 0 of the halving, kept from the chains' fitting round) give the
    arcs that fitting every level again gives, on the frames of the occluded class."""
    from invariant_recognition.detection.detector.arcs import split_into_arcs
    from invariant_recognition.detection.detector.builder import Builder
    from invariant_recognition.detection.detector.chains import fit_chains
    from invariant_recognition.detection.curves import link_edgels
    from invariant_recognition.detection.edges import detect_edges
    from invariant_recognition.render.scene_classes import scene_class

    params = DetectorParams()
    checked = 0
    for k in range(3):
        image = scene_class("occluded").render(3, k).image
        edgels = detect_edges(image, params.edges)
        positions = np.array(edgels.positions, dtype=np.float64)
        builder = Builder(positions, edgels.sigma**2 + 1.0 / 12.0, params.fit)
        fit_chains(edgels, link_edgels(edgels, params.curves), positions, params, builder)
        general = [e for e in builder.fits if e.kind != "exact" and len(builder.curves[e.curve_id]) >= 20]
        curves = [builder.curves[e.curve_id] for e in general]
        own = [(e.own, e.own_row) for e in general]
        assert all(fits is not None for fits, _ in own)
        with_own = split_into_arcs(builder, curves, params, own)
        without = split_into_arcs(builder, curves, params, [(None, -1)] * len(curves))
        assert [a.tolist() for a in with_own] == [a.tolist() for a in without]
        checked += len(with_own)
    assert checked > 0


def test_uint16_and_float_images_give_the_uint8_conics() -> None:
    frame = _render("pair_01")
    ref = detect_conics(frame.image)
    for img in (frame.image.astype(np.uint16) * 257, frame.image.astype(np.float32) / 255.0):
        got = detect_conics(img)
        assert len(got.exact) == len(ref.exact)
        for a, b in zip(got.exact, ref.exact):
            assert np.allclose(a.matrix, b.matrix, atol=1e-6)


def test_without_invariant_fits_only_exact_conics_are_returned() -> None:
    frame = _render("gasket_flange", slant=25.0)
    det = detect_conics(frame.image, PINHOLE, DetectorParams(invariant_fits=False))
    assert det.conics and all(c.kind == "exact" for c in det.conics)


def test_constant_image_gives_an_empty_result() -> None:
    det = detect_conics(np.full((480, 640), 128, np.uint8))
    assert det.conics == [] and len(det.edgels) == 0


def test_tiny_image_gives_an_empty_result() -> None:
    det = detect_conics(np.random.default_rng(0).integers(0, 255, (12, 15), dtype=np.uint8))
    assert det.conics == [] and det.image_shape == (12, 15)


def test_empty_image_is_rejected() -> None:
    with pytest.raises(InputError, match="empty"):
        detect_conics(np.zeros((0, 640), np.uint8))


def test_huge_image_is_rejected() -> None:
    huge = np.broadcast_to(np.uint8(0), (6000, 8000))  # no 48 MB allocation
    with pytest.raises(InputError, match="8000x6000 px exceeds max_pixels"):
        detect_conics(huge)


def test_nan_image_is_rejected() -> None:
    img = np.full((480, 640), 0.5, np.float32)
    img[100:110, 200] = np.nan
    with pytest.raises(InputError, match="10 NaN"):
        detect_conics(img)


def test_colour_image_is_rejected() -> None:
    with pytest.raises(InputError, match="grey image"):
        detect_conics(np.zeros((480, 640, 3), np.uint8))


def test_calibration_of_another_size_is_rejected() -> None:
    with pytest.raises(CalibrationError, match="calibration is for 640x480 px, image is 320x240"):
        detect_conics(np.zeros((240, 320), np.uint8), PINHOLE)


def test_bad_detector_params_are_rejected() -> None:
    with pytest.raises(InputError, match="min_side"):
        DetectorParams(min_side=2)


def test_negative_optics_blur_is_rejected() -> None:
    with pytest.raises(InputError, match="optics_blur_sigma"):
        DetectorParams(optics_blur_sigma=-0.5)


def test_short_arc_is_a_general_curve_not_an_exact_ellipse() -> None:
    # A disc mostly off the image: its visible edge covers about 100 deg of the ellipse.
    img = _blurred(draw_filled_ellipses((120, 160), [Ellipse(-40.0, 60.0, 60.0, 50.0, 0.2)]))
    (arc,) = detect_conics(img).conics
    assert arc.kind == "invariant_fit"
    (exact,) = detect_conics(img, None, DetectorParams(min_arc_coverage_deg=0.0)).conics
    assert exact.kind == "exact" and exact.ellipse.a == pytest.approx(60.0, abs=0.5)
    # Without invariant fits the demoted arc gives nothing.
    assert detect_conics(img, None, DetectorParams(invariant_fits=False)).conics == []


def _ring_with_normals(ellipse: Ellipse, turn_deg: float, n: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """Points of ``ellipse`` and their true unit normals turned by ``turn_deg``."""
    t = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    c, s = math.cos(ellipse.theta), math.sin(ellipse.theta)
    u, v = ellipse.a * np.cos(t), ellipse.b * np.sin(t)
    pts = np.stack([ellipse.cx + c * u - s * v, ellipse.cy + s * u + c * v], axis=1)
    nu, nv = np.cos(t) / ellipse.a, np.sin(t) / ellipse.b
    ang = np.arctan2(s * nu + c * nv, c * nu - s * nv) + math.radians(turn_deg)
    return pts, np.stack([np.cos(ang), np.sin(ang)], axis=1)


@pytest.mark.parametrize(("turn_deg", "agrees"), [(0.0, True), (180.0, True), (8.0, True), (25.0, False)])
def test_edge_gradients_must_follow_the_ellipse_normal(turn_deg: float, agrees: bool) -> None:
    # A 40 x 30 px ellipse: its curvature adds at most atan(0.5 px * 40 / 30^2) = 1.3 deg to the 10 deg tolerance.
    e = Ellipse(50.0, 40.0, 40.0, 30.0, 0.5)
    pts, normals = _ring_with_normals(e, turn_deg)
    row = np.array([[e.cx, e.cy, e.a, e.b, e.theta]])
    assert arc_evidence(pts, normals, row, np.array([len(pts)]), DetectorParams()).tolist() == [agrees]


@pytest.mark.parametrize(("b", "reach", "shows"), [
    (6.0, 0.2, False),  # a / b = 5: one end missing, a bar's edges and its rounded end
    (6.0, 0.9, True),  # both ends reached to 0.8 a
    (7.0, 0.2, True),  # a / b = 4.3: not elongated, its edgels' curvature fixes the far end
])
def test_an_elongated_ellipse_must_reach_both_ends_of_its_major_axis(b: float, reach: float, shows: bool) -> None:
    e = Ellipse(60.0, 50.0, 30.0, b, 0.2)
    pts, normals = _ring_with_normals(e, 0.0, n=400)
    u = (pts[:, 0] - e.cx) * math.cos(e.theta) + (pts[:, 1] - e.cy) * math.sin(e.theta)
    keep = u <= reach * e.a + 1e-9  # the edgels up to ``reach`` of the major axis on one side
    row = np.array([[e.cx, e.cy, e.a, e.b, e.theta]])
    found = arc_evidence(pts[keep], normals[keep], row, np.array([int(keep.sum())]), DetectorParams())
    assert found.tolist() == [shows]


def test_a_thin_ellipse_has_a_wider_normal_tolerance_at_its_ends() -> None:
    # Normals 30 deg off at the fifth of the points nearest the ends of the major axis: a b = 2 px,
    # a = 15 px ellipse's ends (curvature up to 3.75 /px) allow it; a 40 x 30 px one's do not.
    for e, agrees in ((Ellipse(50.0, 40.0, 15.0, 2.0, 0.3), True), (Ellipse(50.0, 40.0, 40.0, 30.0, 0.3), False)):
        pts, normals = _ring_with_normals(e, 0.0)
        _, turned = _ring_with_normals(e, 30.0)
        t = np.linspace(0.0, 2 * math.pi, len(pts), endpoint=False)
        ends = np.abs(np.cos(t)) >= np.quantile(np.abs(np.cos(t)), 0.8)
        normals[ends] = turned[ends]
        row = np.array([[e.cx, e.cy, e.a, e.b, e.theta]])
        assert arc_evidence(pts, normals, row, np.array([len(pts)]), DetectorParams()).tolist() == [agrees]


@pytest.mark.parametrize(("field", "value"), [("min_arc_coverage_deg", -1.0), ("min_arc_coverage_deg", 361.0),
                                              ("max_normal_error_deg", 0.0), ("max_normal_error_deg", 91.0),
                                              ("min_normal_agreement", -0.1), ("min_normal_agreement", 1.5)])
def test_bad_arc_evidence_params_are_rejected(field: str, value: float) -> None:
    with pytest.raises(InputError, match=field):
        DetectorParams(**{field: value})
