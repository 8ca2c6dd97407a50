"""The per-frame pipeline: ``describe``, ``recognize`` and ``process_frame`` (invariant_recognition.frame)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from invariant_recognition.conic import Ellipse, ellipse_to_matrix, matrix_to_ellipse, transform_conic
from invariant_recognition.invariants.descriptor import Descriptor, DescriptorKind
from invariant_recognition.detection.detector import FittedConic
from invariant_recognition.errors import InputError
from invariant_recognition.frame import FrameParams, describe, process_frame, recognize
from invariant_recognition.invariants.projective import conic_pair_invariants
from invariant_recognition.modelbase import ModelBase
from invariant_recognition.invariants.uncertainty import pair_invariants_covariance

# Pixel conics of very different sizes far from the origin (conditioning matters).
H = np.array([[5.0, 0.3, 900.0], [-0.2, 4.0, 700.0], [1e-4, 2e-4, 1.0]])
PLANE = [Ellipse(0, 0, 40, 25, 0.2), Ellipse(70, 10, 2, 1.5, 1.0), Ellipse(-30, 60, 90, 30, -0.4), Ellipse(5, -50, 9, 9, 0)]
CONICS = [transform_conic(ellipse_to_matrix(e), H) for e in PLANE]


def _fitted(matrix: np.ndarray, kind: str, support: int, covariance: np.ndarray | None = None) -> FittedConic:
    cov = np.eye(6) * 1e-10 if covariance is None else covariance
    return FittedConic(matrix=matrix, ellipse=None, rms=0.05, support=support, curve_id=0, kind=kind, covariance=cov)


def test_describe_gives_every_pair_with_its_invariants() -> None:
    descriptors = describe(CONICS, pair_reach=math.inf)
    assert [d.features for d in descriptors] == [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
    for d in descriptors:
        assert d.kind == DescriptorKind.CONIC_PAIR
        i1, i2 = conic_pair_invariants(CONICS[d.features[0]], CONICS[d.features[1]])
        assert d.values[0] == pytest.approx(i1, rel=1e-9, abs=1e-9)
        assert d.values[1] == pytest.approx(i2, rel=1e-9, abs=1e-9)
        assert d.values[2] == pytest.approx(i1 + i2, rel=1e-9, abs=1e-9)
        assert d.values[3] == pytest.approx(i1 * i2, rel=1e-9, abs=1e-9)
        assert all(math.isnan(s) for s in d.sigmas)


def test_describe_pairs_only_conics_close_together_for_their_size() -> None:
    # Paired when the centre distance d <= reach * (a_i + a_j), a the semi-major axes in px.
    small = [ellipse_to_matrix(Ellipse(0, 0, 10, 6, 0.3)), ellipse_to_matrix(Ellipse(100, 0, 15, 9, -0.5)),
             ellipse_to_matrix(Ellipse(100, 200, 40, 30, 0.0))]
    # d(0, 1) = 100, a 10 + 15; d(1, 2) = 200, a 15 + 40; d(0, 2) = 223.6, a 10 + 40.
    assert [d.features for d in describe(small, pair_reach=4.1)] == [(0, 1), (1, 2)]
    assert [d.features for d in describe(small, pair_reach=3.8)] == [(1, 2)]
    assert describe(small, pair_reach=3.5) == []
    assert [d.features for d in describe(small, pair_reach=math.inf)] == [(0, 1), (0, 2), (1, 2)]


def test_describe_pairs_a_conic_only_with_its_nearest_neighbours() -> None:
    # Eight ellipses in a row, 10 px apart, semi-major axes 5 px: conic i's nearest are i -+ 1, then i -+ 2
    # (nearness d / (a_i + a_j) = |i - j|).  With two neighbours, the ends' second nearest is two along.
    row = [ellipse_to_matrix(Ellipse(10.0 * i, 0.0, 5.0, 4.0, 0.1 * i)) for i in range(8)]
    kept = {d.features for d in describe(row, pair_reach=math.inf, pair_neighbours=2)}
    assert kept == {(i, i + 1) for i in range(7)} | {(0, 2), (5, 7)}
    every = {d.features for d in describe(row, pair_reach=math.inf, pair_neighbours=7)}
    assert len(every) == 28  # as many neighbours as there are other conics: every pair
    assert {d.features for d in describe(row, pair_reach=1.5, pair_neighbours=2)} == {(i, i + 1) for i in range(7)}


@pytest.mark.parametrize("neighbours", [0, -1, 2.5, True])
def test_describe_refuses_a_bad_pair_neighbours(neighbours) -> None:
    with pytest.raises(InputError, match="pair_neighbours must be a positive integer"):
        describe(CONICS, pair_neighbours=neighbours)
    with pytest.raises(InputError, match="pair_neighbours must be a positive integer"):
        FrameParams(pair_neighbours=neighbours)


@pytest.mark.parametrize("reach", [0.0, -1.0, math.nan, True])
def test_describe_refuses_a_bad_pair_reach(reach: float) -> None:
    with pytest.raises(InputError, match="pair_reach must be a positive number"):
        describe(CONICS, pair_reach=reach)
    with pytest.raises(InputError, match="pair_reach must be a positive number"):
        FrameParams(pair_reach=reach)


def test_describe_invariants_do_not_depend_on_the_view() -> None:
    other = np.array([[0.7, -0.1, 100.0], [0.05, 0.9, 50.0], [-3e-4, 1e-4, 1.0]])
    moved = describe([transform_conic(c, other) for c in CONICS], pair_reach=math.inf)
    for a, b in zip(describe(CONICS, pair_reach=math.inf), moved):
        np.testing.assert_allclose(a.values, b.values, rtol=1e-7)


def test_describe_position_is_the_mean_centre() -> None:
    [d] = describe(CONICS[:2])
    centres = [np.array([e.cx, e.cy]) for e in (matrix_to_ellipse(CONICS[0]), matrix_to_ellipse(CONICS[1]))]
    np.testing.assert_allclose(d.position, (centres[0] + centres[1]) / 2, atol=1e-6)


def test_describe_pairs_exact_conics_only_unless_asked() -> None:
    records = [_fitted(CONICS[0], "exact", 100), _fitted(CONICS[1], "invariant_fit", 90), _fitted(CONICS[2], "exact", 80)]
    assert [d.features for d in describe(records)] == [(0, 2)]
    assert [d.features for d in describe(records, use_invariant_fits=True)] == [(0, 1), (0, 2), (1, 2)]


def test_describe_keeps_the_best_supported_conics() -> None:
    records = [_fitted(c, "exact", s) for c, s in zip(CONICS, (10, 40, 30, 20))]
    assert [d.features for d in describe(records, max_conics=2)] == [(1, 2)]


def test_describe_sigmas_are_the_propagated_ones() -> None:
    cov = np.diag([1e-9, 2e-9, 1e-9, 5e-8, 5e-8, 1e-7])
    records = [_fitted(CONICS[0], "exact", 10, cov), _fitted(CONICS[2], "exact", 10, cov)]
    [d] = describe(records, sigmas=True)
    _, expected = pair_invariants_covariance(CONICS[0], cov, CONICS[2], cov)
    assert d.sigmas[0] == pytest.approx(math.sqrt(expected[0, 0]), rel=1e-9)
    assert d.sigmas[1] == pytest.approx(math.sqrt(expected[1, 1]), rel=1e-9)
    g = np.array([1.0, 1.0])
    assert d.sigmas[2] == pytest.approx(math.sqrt(g @ expected @ g), rel=1e-9)
    i1, i2 = d.values[:2]
    g = np.array([i2, i1])  # S2 = I1 I2
    assert d.sigmas[3] == pytest.approx(math.sqrt(g @ expected @ g), rel=1e-9)


def test_describe_sigmas_follow_each_conics_own_covariance() -> None:
    # Every conic its own covariance (the stack of a frame's records): each pair's sigmas are the per-pair law's.
    rng = np.random.default_rng(4)
    covs = []
    for _ in CONICS:
        root = rng.normal(size=(6, 6)) * 1e-5
        covs.append(root @ root.T + np.eye(6) * 1e-11)
    records = [_fitted(c, "exact", 10, cov) for c, cov in zip(CONICS, covs)]
    found = describe(records, pair_reach=math.inf)
    assert len(found) == 6
    for d in found:
        i, j = d.features
        _, expected = pair_invariants_covariance(CONICS[i], covs[i], CONICS[j], covs[j])
        assert d.sigmas[:2] == pytest.approx(np.sqrt(np.diag(expected)), rel=1e-9)
        g = np.array([d.values[1], d.values[0]])  # S2 = I1 I2
        assert d.sigmas[3] == pytest.approx(math.sqrt(g @ expected @ g), rel=1e-9)


def test_describe_gives_descriptors_the_checked_constructor_accepts_as_they_are() -> None:
    # describe builds its records without Descriptor's per-record checks: they must be what
    # the checks would have made (Python ints and floats, equal field by field).
    cov = np.diag([1e-9, 2e-9, 1e-9, 5e-8, 5e-8, 1e-7])
    records = [_fitted(c, "exact", 10, cov) for c in CONICS]
    for sigmas in (True, False):
        found = describe(records, sigmas=sigmas, pair_reach=math.inf)
        assert len(found) == 6
        for d in found:
            assert d == Descriptor(d.kind, d.features, d.values, d.sigmas, d.position)
            assert type(d.kind) is DescriptorKind
            assert all(type(v) is int for v in d.features)
            assert all(type(v) is float for v in (*d.values, *d.sigmas, *d.position))
            assert all(math.isnan(s) for s in d.sigmas) != sigmas


@pytest.mark.parametrize("bad", ["nan", "shape", "none"])
def test_describe_sigmas_are_nan_only_for_pairs_with_a_conic_without_covariance(bad: str) -> None:
    cov = np.diag([1e-9, 2e-9, 1e-9, 5e-8, 5e-8, 1e-7])
    records = [_fitted(c, "exact", 10, cov) for c in CONICS]
    unusable = {"nan": np.full((6, 6), np.nan), "shape": np.eye(5) * 1e-9, "none": None}[bad]
    records[1] = FittedConic(matrix=CONICS[1], ellipse=None, rms=0.05, support=10, curve_id=0, kind="exact",
                             covariance=unusable)
    for d in describe(records):
        assert all(math.isnan(s) for s in d.sigmas) == (1 in d.features), d.features
        assert all(math.isfinite(s) for s in d.sigmas) == (1 not in d.features), d.features


def test_describe_of_fewer_than_two_conics_is_empty() -> None:
    assert describe([]) == []
    assert describe([_fitted(CONICS[0], "exact", 10)]) == []
    assert describe([_fitted(CONICS[0], "exact", 10)], sigmas=False) == []


def test_unchecked_descriptors_of_the_wrong_shape_are_refused() -> None:
    with pytest.raises(InputError, match="CONIC_PAIR takes 2 features and 4 values"):
        Descriptor.from_checked(DescriptorKind.CONIC_PAIR, [(0, 1, 2)], [(1.0, 2.0, 3.0, 2.0)],
                                 [(0.0,) * 4], [(0.0, 0.0)])
    with pytest.raises(InputError, match="CONIC_PAIR takes 2 features and 4 values"):
        Descriptor.from_checked(DescriptorKind.CONIC_PAIR, [(0, 1)], [(1.0, 2.0)], [(0.0,) * 4], [(0.0, 0.0)])
    with pytest.raises(InputError, match="one of each per descriptor"):
        Descriptor.from_checked(DescriptorKind.CONIC_PAIR, [(0, 1), (0, 2)], [(1.0, 2.0, 3.0, 2.0)] * 2,
                                [(0.0,) * 4] * 2, [(0.0, 0.0)])


def test_describe_is_not_thrown_by_a_far_fetched_ellipse() -> None:
    # A straight edge pair fitted as an "ellipse" 77 000 px long, centred far
    # off the image (seen on bench_recognition seed 5, frame 95): the other
    # conics' pairs must keep their invariants (1e-9 relative).
    far = ellipse_to_matrix(Ellipse(-67218.0, 31121.0, 76944.5, 6.57, -0.43))
    descriptors = describe([*CONICS, far / np.linalg.norm(far)], pair_reach=math.inf)
    found = {d.features: d.values[:2] for d in descriptors}
    for i in range(len(CONICS)):
        for j in range(i + 1, len(CONICS)):
            assert found[(i, j)] == pytest.approx(conic_pair_invariants(CONICS[i], CONICS[j]), rel=1e-9)


def test_describe_skips_degenerate_conics() -> None:
    line_pair = np.diag([1.0, -1.0, 0.0])
    assert [d.features for d in describe([CONICS[0], line_pair, CONICS[1]])] == [(0, 2)]


def test_describe_rejects_a_non_finite_conic() -> None:
    bad = CONICS[0].copy()
    bad[0, 0] = np.nan
    with pytest.raises(InputError, match="conic 1 must be a finite 3x3 matrix"):
        describe([CONICS[1], bad])


@pytest.mark.parametrize("bad", ["nan", "shape"])
def test_recognize_rejects_a_bad_conic_by_its_index(bad: str) -> None:
    wrong = CONICS[0].copy()
    if bad == "nan":
        wrong[1, 2] = np.inf
    else:
        wrong = wrong[:2]
    with pytest.raises(InputError, match="conic 2 must be a finite 3x3 matrix"):
        recognize([], [CONICS[0], CONICS[1], wrong, CONICS[0][:1]], None)


def test_constant_image_gives_empty_results_and_timings(tmp_path) -> None:
    with ModelBase.open(tmp_path / "m.sqlite", writable=True) as base:
        result = process_frame(np.full((120, 160), 128, np.uint8), None, base)
    assert result.conics == () and result.descriptors == () and result.detections == ()
    assert result.edgels is None
    assert {"detect_total", "describe", "recognize", "total"} <= set(result.timings)
    assert all(v >= 0 for v in result.timings.values())


def test_frame_params_reject_too_few_conics() -> None:
    with pytest.raises(InputError, match="max_conics"):
        FrameParams(max_conics=1)
