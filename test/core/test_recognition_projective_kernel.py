"""The compiled pair-homography kernel (``_kernels/pair_homographies.cpp``) against the numpy reference.

The kernel scales eigenvectors otherwise than LAPACK, so its sign choices
enumerate the solutions in another order, and solutions whose residuals tie
to rounding (the up to four of a pair map it identically) may come in
another order: a pair's solutions are compared as sets, each homography
(unit Frobenius norm) within 1e-9 of one of the reference's, and the sorted
residuals within 1e-9 (and 1e-8 relative); for an image pencil whose eigenvalues come within a
relative gap g of each other, within 1e-11 / g (eigenvectors, LAPACK's as
the kernel's, are good to rounding over the gap).  Pairs the kernel hands back to the numpy path are
counted where the kernel is meant to solve them itself.  Ground truth: the
homography the image conics were made with (exact conics), and the renderer's
frames for fitted ones.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from invariant_recognition import _homography_kernel as kernel
from invariant_recognition.camera import Intrinsics
from invariant_recognition.conic import Ellipse, ellipse_to_matrix, matrix_to_ellipse, transform_conic
from invariant_recognition.detection.detector import detect_conics
from invariant_recognition.errors import GeometryError
from invariant_recognition.frame import FrameParams
from invariant_recognition.modelbase import model_from_spec
from invariant_recognition.recognition import projective
from invariant_recognition.recognition.projective import (
    PairHomography,
    pair_homographies,
    pair_homographies_many,
    use_compiled_kernel,
)
from invariant_recognition.render import (
    Placement,
    RenderSettings,
    catalogue_item,
    make_background,
    model_specs,
    pose_from_plane_angles,
    render_frame,
)

H_TRUE = np.array([[8.0, 0.5, 320.0], [0.3, 7.0, 240.0], [0.001, 0.002, 1.0]])
DISJOINT = (Ellipse(0, 0, 40, 25, 0.2), Ellipse(70, 10, 20, 15, 1.0))
NESTED = (Ellipse(0, 0, 40, 25, 0.2), Ellipse(5, 2, 15, 8, 1.1))
CROSSING = (Ellipse(0, 0, 40, 25, 0.3), Ellipse(20, 0, 45, 10, 0.3))
RING_SET = tuple(Ellipse(0.0, 0.0, 40.0 * s, 27.0 * s, 0.5) for s in (1.0, 0.72, 0.54, 0.28))
TOLERANCE = 1e-9

Pair = tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def _unit(h: np.ndarray) -> np.ndarray:
    h = h / np.linalg.norm(h)
    return -h if h[2, 2] < 0 else h


def _both(pairs: list[Pair]) -> tuple[list, list]:
    """``pair_homographies_many(pairs)`` on the numpy path, then on the kernel."""
    with use_compiled_kernel(False):
        assert projective._switch.active is None
        want = pair_homographies_many(pairs)
    with use_compiled_kernel(True):
        assert projective._switch.active is kernel
        got = pair_homographies_many(pairs)
    return want, got


def _tolerance(pair: Pair) -> float:
    """TOLERANCE, or 1e-11 over the relative eigenvalue gap of the pair's image pencil when that is larger."""
    with np.errstate(invalid="ignore"):
        _, conditioned, normal = projective._conditioned(np.array([pair[1]], dtype=float))
    if not normal.all():
        return TOLERANCE
    gap = projective._min_gap(np.linalg.eigvals(np.linalg.solve(conditioned[0, 0], conditioned[0, 1])))
    return max(TOLERANCE, 1e-11 / max(gap, 1e-300))


def _assert_same(want: list[PairHomography] | None, got: list[PairHomography] | None, tolerance: float) -> None:
    """The same solutions as sets: each within ``tolerance`` of one of the other's, residuals alike."""
    assert (want is None) == (got is None)
    if want is None or got is None:
        return
    assert len(got) == len(want)
    for a in got:
        assert min(np.linalg.norm(a.H - b.H) for b in want) < tolerance
    np.testing.assert_allclose(sorted(s.residual for s in got), sorted(s.residual for s in want),
                               rtol=10 * tolerance, atol=tolerance)
    assert [s.degenerate for s in got] == [s.degenerate for s in want]
    assert [s.residual for s in got] == sorted(s.residual for s in got)  # best first


def _handed_back(pairs: list[Pair]) -> int:
    """How many of ``pairs`` (image conics normal, model sides usable) the kernel hands back to numpy."""
    sides = [projective._model_side(projective._model_key(m)) for m, _ in pairs]
    t_image, conditioned, normal = projective._conditioned(np.array([i for _, i in pairs], dtype=float))
    assert normal.all() and all(s is not None for s in sides)
    packed = np.stack([s.packed for s in sides if s is not None])
    return int(kernel.solve_pairs(packed, t_image, conditioned[:, 0], conditioned[:, 1])[3].sum())


def _random_ellipse(rng: np.random.Generator) -> Ellipse:
    a = rng.uniform(10.0, 40.0)
    return Ellipse(rng.uniform(-60, 60), rng.uniform(-60, 60), a, a * rng.uniform(0.3, 0.95), rng.uniform(0, np.pi))


def _random_homography(rng: np.random.Generator) -> np.ndarray:
    h = np.diag([rng.uniform(3, 10), rng.uniform(3, 10), 1.0]) + rng.normal(0.0, 0.4, (3, 3)) * [[1, 1, 0], [1, 1, 0],
                                                                                                [0.003, 0.003, 0]]
    h[:2, 2] = rng.uniform(100, 500, 2)
    return h


def _noisy(conic: np.ndarray, rng: np.random.Generator, px: float) -> np.ndarray:
    e = matrix_to_ellipse(conic)
    du, dv, da, db = rng.normal(0.0, px, 4)
    return ellipse_to_matrix(Ellipse(e.cx + du, e.cy + dv, e.a + da, e.b + db, e.theta + rng.normal(0.0, px / 30)))


@pytest.mark.parametrize("seed", range(4))
def test_random_pairs_give_the_reference_s_solutions(seed: int) -> None:
    # Disjoint, nested and crossing pairs (real and complex pencil eigenvalues), exact, fitted with noise and
    # wrongly matched (the image of another pair), in one stack.
    rng = np.random.default_rng(seed)
    pairs: list[Pair] = []
    exact: list[tuple[int, np.ndarray]] = []
    for _ in range(60):
        model = (ellipse_to_matrix(_random_ellipse(rng)), ellipse_to_matrix(_random_ellipse(rng)))
        h = _random_homography(rng)
        image = tuple(transform_conic(m, h) for m in model)
        exact.append((len(pairs), h))
        pairs.append((model, (image[0], image[1])))
        pairs.append((model, (_noisy(image[0], rng, 0.3), _noisy(image[1], rng, 0.3))))
    pairs += [(pairs[k][0], pairs[k + 2][1]) for k in range(0, 100, 2)]
    want, got = _both(pairs)
    for pair, a, b in zip(pairs, want, got):
        _assert_same(a, b, _tolerance(pair))
    assert sum(len(s or []) for s in got) > 2 * len(pairs)
    for k, h in exact:  # the homography the image was made with is among the kernel's solutions
        assert min(np.linalg.norm(s.H - _unit(h)) for s in got[k] or []) < 1e-8
        assert all(s.residual < 1e-8 for s in got[k] or [])
    assert _handed_back(pairs) <= len(pairs) // 50  # only the pairs of nearly repeated image eigenvalues


@pytest.mark.parametrize(("shapes", "count"), [(DISJOINT, 4), (NESTED, 4), (CROSSING, 2)],
                         ids=["disjoint", "nested", "crossing"])
def test_exact_conics_give_the_true_homography_on_the_kernel(shapes: tuple[Ellipse, Ellipse], count: int) -> None:
    model = tuple(ellipse_to_matrix(e) for e in shapes)
    image = tuple(transform_conic(m, H_TRUE) for m in model)
    pairs: list[Pair] = [((model[0], model[1]), (image[0], image[1]))]
    want, got = _both(pairs)
    _assert_same(want[0], got[0], TOLERANCE)
    assert got[0] is not None and len(got[0]) == count
    assert min(np.linalg.norm(s.H - _unit(H_TRUE)) for s in got[0]) < 1e-8
    assert _handed_back(pairs) == 0


@pytest.mark.parametrize("noise_px", [0.0, 0.02, 0.2])
def test_a_ring_set_s_pairs_get_the_first_conic_s_conjugate_basis(noise_px: float) -> None:
    # Concentric homothetic ellipses: a repeated pencil eigenvalue, whose plane both paths give the basis
    # conjugate for the first conic; noise splits the image eigenvalue into two close reals or a complex pair.
    rng = np.random.default_rng(11)
    model = [ellipse_to_matrix(e) for e in RING_SET]
    truths = [transform_conic(m, H_TRUE) for m in model]
    pairs: list[Pair] = []
    for _ in range(8):
        fitted = [_noisy(t, rng, noise_px) if noise_px else t for t in truths]
        pairs += [((model[i], model[j]), (fitted[i], fitted[j])) for i, j in itertools.permutations(range(4), 2)]
    want, got = _both(pairs)
    for pair, a, b in zip(pairs, want, got):
        _assert_same(a, b, _tolerance(pair))
        assert b and all(s.degenerate for s in b)
    if noise_px == 0.0:  # exact conics: the member returned maps every ring of the set onto its image
        for (pair, _), solutions in zip(pairs, got):
            assert min(max(projective.conic_mismatch(transform_conic(m, s.H), t) for m, t in zip(model, truths))
                       for s in solutions or []) < 1e-8
    assert _handed_back(pairs) == 0


def test_concentric_circles_are_handed_back_and_solved_as_the_reference() -> None:
    # Circles seen head-on: the first conic is a circle on the repeated eigenvalue's plane, so no basis of it is
    # conjugate more than another; the kernel leaves those pairs to the numpy path, whose member it returns.
    circles = (ellipse_to_matrix(Ellipse(0, 0, 30, 30, 0.0)), ellipse_to_matrix(Ellipse(0, 0, 18, 18, 0.0)))
    scale = np.diag([5.0, 5.0, 1.0])
    scale[:2, 2] = (300.0, 200.0)
    pairs: list[Pair] = [(circles, (transform_conic(circles[0], scale), transform_conic(circles[1], scale)))]
    assert _handed_back(pairs) == 1
    want, got = _both(pairs)
    assert got[0] is not None and want[0] is not None
    assert [(s.H.tolist(), s.residual) for s in got[0]] == [(s.H.tolist(), s.residual) for s in want[0]]


def test_rendered_pairs_give_the_reference_s_solutions() -> None:
    # Fitted conics of rendered views (a label of two ellipses, a ring label) against every pair of the labels'
    # models, right and wrong correspondences alike.
    k = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
    intrinsics = Intrinsics(640, 480, k)
    settings = RenderSettings(blur_sigma_px=1.0, noise_sigma=2.0)
    labels = ("pair_03", "ring_01", "pair_07")
    models = [model_from_spec(model_specs(name)[0]) for name in labels]
    placements = [Placement(catalogue_item(name), pose_from_plane_angles(30 + 10 * n, -60 + 50 * n, 20 * n,
                                                                         np.array([-0.08 + 0.08 * n, 0.0, 0.55])))
                  for n, name in enumerate(labels)]
    frame = render_frame(intrinsics, placements, settings, make_background("clutter", 3), seed=2)
    conics = [c.matrix for c in detect_conics(frame.image, intrinsics, FrameParams().detector).conics]
    assert len(conics) >= 6
    model_pairs = [(m.conics[i], m.conics[j]) for m in models for i, j in itertools.permutations(range(len(m.conics)), 2)]
    image_pairs = list(itertools.permutations(conics, 2))[:60]
    pairs: list[Pair] = [(mp, ip) for mp in model_pairs for ip in image_pairs]
    want, got = _both(pairs)
    for pair, a, b in zip(pairs, want, got):
        _assert_same(a, b, _tolerance(pair))
    assert sum(len(s or []) for s in got) > len(pairs)


def test_bad_input_is_rejected_as_on_the_reference() -> None:
    good = tuple(ellipse_to_matrix(e) for e in DISJOINT)
    image = tuple(transform_conic(m, H_TRUE) for m in good)
    nan = image[0].copy()
    nan[0, 0] = np.nan
    line_pair = np.diag([1.0, -1.0, 0.0])
    pairs: list[Pair] = [(good, (image[0], image[1])), (good, (nan, image[1])), (good, (line_pair, image[1])),
                         ((line_pair, good[1]), (image[0], image[1])), (good, (np.zeros((3, 3)), image[1])),
                         (good, (image[1], image[0]))]
    want, got = _both(pairs)
    assert [s is None for s in got] == [s is None for s in want] == [False, True, True, True, True, False]
    for pair, a, b in zip(pairs, want, got):
        _assert_same(a, b, _tolerance(pair))
    for flag in (False, True):
        with use_compiled_kernel(flag):
            for bad in pairs[1:5]:
                with pytest.raises(GeometryError):
                    pair_homographies(*bad)
    with pytest.raises(ValueError):
        kernel.solve_pairs(np.zeros((2, 64)), np.zeros((2, 3, 3)), np.zeros((2, 3, 3)), np.zeros((2, 3, 3)))
