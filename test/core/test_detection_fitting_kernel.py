"""The compiled conic-fit kernel against the numpy reference and against ground truth.

Tolerances: the kernel and numpy do the same arithmetic in a different
order and with different 6x6 eigen-solvers (Jacobi rotations and power
iteration against LAPACK), so they agree to rounding amplified by the
conditioning of the fits.  On random noisy arcs of 90-360 degrees (and a
few general curves and thin ellipses): matrices (unit Frobenius norm)
within 1e-8, residuals within 1e-9 relative or 1e-9 px, moments within
1e-12, eigenvalue ratios within 1e-6 relative or 1e-8, covariances within
1e-6 of their largest entry (sets with noise), semi-minor axes and mean
radii within 1e-7 relative (a noise-free 35-degree arc of a thin ellipse
reaches 1e-8).  Renderer-drawn ellipses found by ``detect_conics`` are the
same conics to 1e-7.  Noise-free points give the exact conic to 1e-8 (as
the numpy methods).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

from invariant_recognition import _conic_kernel as kernel
from invariant_recognition.conic import Ellipse, ellipse_to_matrix, matrix_to_ellipse, sample_ellipse
from invariant_recognition.detection import fitting
from invariant_recognition.detection.detector import detect_conics
from invariant_recognition.detection.fitting import (
    FitParams,
    fit_conic,
    fit_conics,
    fit_conics_and_invariants,
    fit_invariants,
    geometric_distances,
    kernel_available,
    scatter_eigen_ratio,
    set_moments,
    use_compiled_kernel,
)
from invariant_recognition.render import (
    Placement, RenderSettings, UniformBackground, catalogue_item, pose_from_plane_angles, render_frame,
)
from invariant_recognition.camera import Intrinsics

TRUTH = Ellipse(320.3, 240.7, 60.0, 30.0, 0.4)


def _random_sets(rng: np.random.Generator, count: int = 40) -> list[np.ndarray]:
    """Noisy elliptic arcs of 90-360 degrees, 3-80 px semi-axes, plus a few general curves and thin ellipses."""
    sets = []
    for _ in range(count):
        a = rng.uniform(6, 80)
        e = Ellipse(rng.uniform(50, 600), rng.uniform(50, 400), a, a * rng.uniform(0.3, 1.0), rng.uniform(0, math.pi))
        start = rng.uniform(0, 2 * math.pi)
        pts = sample_ellipse(e, int(rng.integers(12, 300)), start, start + math.radians(rng.uniform(90, 360)))
        sets.append(pts + rng.normal(0, rng.uniform(0.05, 1.0), pts.shape))
    t = np.linspace(0, 2 * math.pi, 120, endpoint=False)
    sets.append(np.column_stack([200 + 40 * np.sign(np.cos(t)) * np.abs(np.cos(t)) ** 0.5,
                                 200 + 25 * np.sign(np.sin(t)) * np.abs(np.sin(t)) ** 0.5]))  # a rounded rectangle
    sets.append(sample_ellipse(Ellipse(300, 200, 40, 2.2, 0.3), 160) + rng.normal(0, 0.05, (160, 2)))  # thin
    sets.append(sample_ellipse(Ellipse(300, 200, 40, 2.2, 0.3), 60, -0.3, 0.3))  # thin, one end only
    return sets


def _batch(sets: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    return np.concatenate(sets), np.concatenate([[0], np.cumsum([len(s) for s in sets])]).astype(np.int64)


def _both(call):
    with use_compiled_kernel(True):
        fast = call()
    with use_compiled_kernel(False):
        ref = call()
    return fast, ref


def _assert_same_fits(fast: fitting.ConicFits, ref: fitting.ConicFits) -> None:
    assert np.array_equal(np.isnan(fast.matrices), np.isnan(ref.matrices))
    ok = ref.valid
    assert np.max(np.abs(fast.matrices[ok] - ref.matrices[ok]), initial=0.0) <= 1e-8
    assert list(fast.methods) == list(ref.methods)
    assert np.array_equal(np.isnan(fast.rms), np.isnan(ref.rms))
    assert np.array_equal(np.isinf(fast.rms), np.isinf(ref.rms))
    fin = np.isfinite(ref.rms)
    assert np.allclose(fast.rms[fin], ref.rms[fin], rtol=1e-9, atol=1e-9)
    assert np.allclose(fast.eigen_ratio, ref.eigen_ratio, rtol=1e-6, atol=1e-8)
    assert np.array_equal(fast.support, ref.support)
    if ref.end_reach is not None:
        assert np.allclose(fast.end_reach, ref.end_reach, rtol=1e-9, equal_nan=True)
        assert np.array_equal(fast.sectors, ref.sectors)
    assert np.allclose(fast.minor_axes, ref.minor_axes, rtol=1e-7, equal_nan=True)
    assert np.allclose(fast.mean_radii, ref.mean_radii, rtol=1e-7, equal_nan=True)


def test_the_shipped_build_has_the_kernel() -> None:
    assert kernel_available()


@pytest.mark.parametrize("method", ["hyper", "taubin", "direct"])
@pytest.mark.parametrize("screen", [False, True])
def test_conic_fits_equal_the_numpy_reference(method: str, screen: bool) -> None:
    pts, off = _batch(_random_sets(np.random.default_rng(11)))
    params = FitParams(method=method)
    fast, ref = _both(lambda: fit_conics(pts, off, params, covariance=True, screen=screen))
    _assert_same_fits(fast, ref)
    both = np.isfinite(ref.covariance).all(axis=(1, 2)) & (ref.rms > 1e-6)  # noise-free sets: covariance ~ 0
    scale = np.abs(ref.covariance[both]).max(axis=(1, 2), keepdims=True)
    assert np.max(np.abs(fast.covariance[both] - ref.covariance[both]) / scale, initial=0.0) <= 1e-6
    assert np.allclose(fast.moments.moments, ref.moments.moments, rtol=1e-12, atol=1e-12)
    assert np.allclose(fast.moments.centre, ref.moments.centre, rtol=1e-13)
    assert np.array_equal(fast.moments.valid, ref.moments.valid)


def test_screened_fits_leave_out_what_the_reference_leaves_out() -> None:
    pts, off = _batch(_random_sets(np.random.default_rng(12)))
    fast, ref = _both(lambda: fit_conics(pts, off, screen=True))
    assert np.any(np.isnan(ref.rms))  # the set has sets the screen skips
    assert np.array_equal(fast.exact(), ref.exact())


def test_invariant_fits_equal_the_numpy_reference_with_and_without_known_moments() -> None:
    pts, off = _batch(_random_sets(np.random.default_rng(13)))
    fast, ref = _both(lambda: fit_invariants(pts, off, covariance=False))
    _assert_same_fits(fast, ref)
    moments = set_moments(pts, off)
    fast, ref = _both(lambda: fit_invariants(pts, off, covariance=False, moments=moments))
    _assert_same_fits(fast, ref)
    (c_fast, i_fast), (c_ref, i_ref) = _both(lambda: fit_conics_and_invariants(pts, off, None, pts, off))
    _assert_same_fits(c_fast, c_ref)
    _assert_same_fits(i_fast, i_ref)


def test_moments_ratios_and_distances_equal_the_numpy_reference() -> None:
    sets = _random_sets(np.random.default_rng(14))
    pts, off = _batch(sets)
    fast, ref = _both(lambda: set_moments(pts, off))
    assert np.allclose(fast.moments, ref.moments, rtol=1e-12, atol=1e-12)
    assert np.allclose(fast.scale, ref.scale, rtol=1e-13)
    assert np.allclose(fast.eigen_ratio, ref.eigen_ratio, rtol=1e-6, atol=1e-8)
    r_fast, r_ref = _both(lambda: scatter_eigen_ratio(sets[0]))
    assert r_fast == pytest.approx(r_ref, rel=1e-6, abs=1e-8)
    conic = ellipse_to_matrix(TRUTH)
    d_fast, d_ref = _both(lambda: geometric_distances(conic, sets[1]))
    assert np.allclose(d_fast, d_ref, rtol=1e-12, atol=1e-12)


def test_degenerate_sets_fail_as_in_the_reference() -> None:
    line = np.column_stack([np.arange(20.0), 2 * np.arange(20.0) + 1])
    same = np.full((8, 2), 5.0)
    good = sample_ellipse(TRUTH, 50)
    pts, off = _batch([line, same, good])
    fast, ref = _both(lambda: fit_conics(pts, off, covariance=False))
    assert list(fast.valid) == list(ref.valid) == [False, False, True]
    assert np.all(np.isinf(fast.rms[:2])) and np.all(np.isnan(fast.matrices[:2]))
    _assert_same_fits(fast, ref)


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize("arc", [90.0, 180.0, 360.0])
def test_noise_free_arcs_give_the_exact_ellipse(compiled: bool, arc: float) -> None:
    pts = sample_ellipse(TRUTH, 80, 0.3, 0.3 + math.radians(arc))
    with use_compiled_kernel(compiled):
        fit = fit_conic(pts)
    truth = ellipse_to_matrix(TRUTH)
    truth = truth / np.linalg.norm(truth) * np.sign(np.trace(truth[:2, :2]))
    assert np.max(np.abs(fit.matrix - truth)) <= 1e-8
    assert fit.rms <= 1e-8


@pytest.mark.parametrize("compiled", [True, False])
def test_noisy_full_ellipse_is_found_to_its_noise(compiled: bool) -> None:
    """Full ellipse, 400 points, noise 0.5 px: centre within 0.1 px, axes within 0.1 px, rms near sigma."""
    pts = sample_ellipse(TRUTH, 400) + np.random.default_rng(5).normal(0, 0.5, (400, 2))
    with use_compiled_kernel(compiled):
        fit = fit_conic(pts)
    found = matrix_to_ellipse(fit.matrix)
    assert math.hypot(found.cx - TRUTH.cx, found.cy - TRUTH.cy) <= 0.1
    assert abs(found.a - TRUTH.a) <= 0.1 and abs(found.b - TRUTH.b) <= 0.1
    assert fit.rms == pytest.approx(0.5, rel=0.08)


def test_rendered_ellipses_are_the_same_conics_with_the_kernel_and_match_the_truth() -> None:
    """Renderer ground truth (blur 0.7 px, noise 2 grey levels, lens distortion): a two-disk label and a ring.

    Both paths give the same conics; each true ellipse is found within 0.1 px in centre and 0.2 px in axes.
    """
    k = np.array([[600.0, 0.0, 319.5], [0.0, 600.0, 239.5], [0.0, 0.0, 1.0]])
    intr = Intrinsics(640, 480, k, np.array([-0.3, 0.1, 0.0005, -0.0005, 0.0]))
    placements = [Placement(catalogue_item(name), pose_from_plane_angles(35.0, 20.0, 15.0, np.array(t)))
                  for name, t in (("pair_01", (-0.07, 0.0, 0.5)), ("ring_01", (0.08, 0.02, 0.5)))]
    frame = render_frame(intr, placements, RenderSettings(supersampling=4, blur_sigma_px=0.7, noise_sigma=2.0),
                         UniformBackground((90, 90, 90)), seed=3)
    fast, ref = _both(lambda: detect_conics(frame.image, intr))
    assert len(fast.conics) == len(ref.conics) > 0
    for a, b in zip(fast.conics, ref.conics):
        assert (a.kind, a.method, a.support, a.curve_id) == (b.kind, b.method, b.support, b.curve_id)
        assert np.max(np.abs(a.matrix - b.matrix)) <= 1e-7
        assert a.rms == pytest.approx(b.rms, rel=1e-7, abs=1e-10)
    truths = [ct.ellipse for card in frame.truth.cards for ct in card.conics]
    assert len(truths) >= 4
    exact = [c.ellipse for c in fast.exact if c.ellipse is not None]
    for t in truths:
        e = min(exact, key=lambda e: math.hypot(e.cx - t.cx, e.cy - t.cy) + abs(e.a - t.a) + abs(e.b - t.b))
        assert math.hypot(e.cx - t.cx, e.cy - t.cy) <= 0.1
        assert abs(e.a - t.a) <= 0.2 and abs(e.b - t.b) <= 0.2


def test_use_compiled_kernel_restores_the_previous_choice() -> None:
    with use_compiled_kernel(False):
        assert fitting.kernel.active() is None
        with use_compiled_kernel(True):
            assert fitting.kernel.active() is kernel
        assert fitting.kernel.active() is None
    assert fitting.kernel.active() is kernel


def test_without_the_extension_the_package_fits_on_numpy_and_says_so_once() -> None:
    code = (
        "import logging, sys\n"
        "sys.modules['invariant_recognition._conic_kernel'] = None\n"  # the import fails as without a build
        "logging.basicConfig(level=logging.WARNING, format='%(levelname)s %(message)s')\n"
        "import importlib, numpy as np\n"
        "from invariant_recognition.detection import fitting\n"
        "importlib.import_module('invariant_recognition.detection.detector')\n"
        "from invariant_recognition.conic import Ellipse, sample_ellipse\n"
        "print(fitting.kernel_available(), fitting.kernel.active())\n"
        "fit = fitting.fit_conic(sample_ellipse(Ellipse(320.3, 240.7, 60.0, 30.0, 0.4), 80))\n"
        "print(repr(fit.matrix.tolist()), fit.rms)\n"
    )
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env)
    assert out.returncode == 0, out.stderr
    assert out.stderr.count("compiled kernel not importable: invariant_recognition._conic_kernel") == 1
    first, second = out.stdout.splitlines()
    assert first == "False None"
    with use_compiled_kernel(False):
        ref = fit_conic(sample_ellipse(TRUTH, 80))
    assert np.array_equal(np.array(eval(second.rsplit(" ", 1)[0])), ref.matrix)


# --------------------------------------------------------------------------
# The kernel's own input checks: one test per rejection path.

_PTS = sample_ellipse(TRUTH, 20)
_OFF = np.array([0, 10, 20], dtype=np.int64)
_FIT_ARGS = (0, True, True, 0.05, 1.5, 3.0, 0.8, 9)


def test_kernel_rejects_points_that_are_not_an_array() -> None:
    with pytest.raises(ValueError, match="points must be a numpy array"):
        kernel.conic_fits(_PTS.tolist(), _OFF, *_FIT_ARGS)


def test_kernel_rejects_points_of_another_dtype() -> None:
    with pytest.raises(ValueError, match="points must be float64, got float32"):
        kernel.conic_fits(_PTS.astype(np.float32), _OFF, *_FIT_ARGS)


def test_kernel_rejects_points_of_the_wrong_shape() -> None:
    with pytest.raises(ValueError, match=r"points must have shape \(n, 2\), got \(20, 3\)"):
        kernel.conic_fits(np.zeros((20, 3)), _OFF, *_FIT_ARGS)


def test_kernel_rejects_nan_points() -> None:
    pts = _PTS.copy()
    pts[4, 1] = np.nan
    with pytest.raises(ValueError, match="points have NaN or infinite values"):
        kernel.set_moments(pts, _OFF)


def test_kernel_rejects_offsets_of_another_dtype() -> None:
    with pytest.raises(ValueError, match="offsets must be int64, got int32"):
        kernel.conic_fits(_PTS, _OFF.astype(np.int32), *_FIT_ARGS)


def test_kernel_rejects_offsets_that_are_not_one_dimensional() -> None:
    with pytest.raises(ValueError, match=r"offsets must be 1-D .* got \(1, 3\)"):
        kernel.set_moments(_PTS, _OFF[None])


def test_kernel_rejects_offsets_that_do_not_span_the_points() -> None:
    with pytest.raises(ValueError, match="offsets must run from 0 to 20, got 0 to 19"):
        kernel.conic_fits(_PTS, np.array([0, 10, 19], dtype=np.int64), *_FIT_ARGS)
    with pytest.raises(ValueError, match="offsets must run from 0 to 20, got 2 to 20"):
        kernel.conic_fits(_PTS, np.array([2, 10, 20], dtype=np.int64), *_FIT_ARGS)


def test_kernel_rejects_sets_of_fewer_than_five_points() -> None:
    with pytest.raises(ValueError, match="each point set needs at least 5 points, set 0 has 3"):
        kernel.conic_fits(_PTS, np.array([0, 3, 20], dtype=np.int64), *_FIT_ARGS)
    with pytest.raises(ValueError, match="set 1 has -2"):  # decreasing offsets
        kernel.set_moments(_PTS, np.array([0, 12, 10, 20], dtype=np.int64))


def test_kernel_rejects_an_unknown_method_code() -> None:
    with pytest.raises(ValueError, match=r"method must be 0 \(hyper\), 1 \(taubin\) or 2 \(direct\), got 7"):
        kernel.conic_fits(_PTS, _OFF, 7, *_FIT_ARGS[1:])


def test_kernel_rejects_fewer_than_one_foot_point_iteration() -> None:
    with pytest.raises(ValueError, match="iterations must be at least 1, got 0"):
        kernel.distances(np.zeros((2, 3, 3)), _PTS, _OFF, 0)


def test_kernel_rejects_matrices_of_the_wrong_shape() -> None:
    with pytest.raises(ValueError, match=r"matrices must have shape \(2, 3, 3\), got \(3, 3, 3\)"):
        kernel.distances(np.zeros((3, 3, 3)), _PTS, _OFF)


def _moments() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    centre, scale, valid, moments, _ratio = kernel.set_moments(_PTS, _OFF)
    return centre, scale, valid, moments


def test_kernel_rejects_moments_of_the_wrong_shape() -> None:
    centre, scale, valid, moments = _moments()
    with pytest.raises(ValueError, match=r"moments must have shape \(2, 28\), got \(2, 27\)"):
        kernel.invariant_fits(_PTS, _OFF, centre, scale, valid, moments[:, :27].copy())
    with pytest.raises(ValueError, match=r"centre must have shape \(2, 2\), got \(1, 2\)"):
        kernel.invariant_fits(_PTS, _OFF, centre[:1].copy(), scale, valid, moments)
    with pytest.raises(ValueError, match=r"scale must have shape \(2,\), got \(3,\)"):
        kernel.invariant_fits(_PTS, _OFF, centre, np.ones(3), valid, moments)


def test_kernel_rejects_validity_flags_that_are_not_bool() -> None:
    centre, scale, valid, moments = _moments()
    with pytest.raises(ValueError, match="valid must be bool, got int64"):
        kernel.invariant_fits(_PTS, _OFF, centre, scale, valid.astype(np.int64), moments)


def test_kernel_rejects_nan_moments_and_non_positive_scales() -> None:
    centre, scale, valid, moments = _moments()
    bad = moments.copy()
    bad[1, 5] = np.nan
    with pytest.raises(ValueError, match="moments have NaN or infinite values"):
        kernel.eigen_ratios(centre, scale, valid, bad)
    with pytest.raises(ValueError, match="scale must be positive, set 0 has 0"):
        kernel.invariant_fits(_PTS, _OFF, centre, np.array([0.0, 1.0]), valid, moments)


def test_kernel_rejects_covariance_inputs_of_the_wrong_shape_or_dtype() -> None:
    centre, scale, valid, moments = _moments()
    counts = np.array([10, 10], dtype=np.int64)
    mats = np.stack([ellipse_to_matrix(TRUTH)] * 2)
    with pytest.raises(ValueError, match="counts must be int64, got int32"):
        kernel.covariances(mats, counts.astype(np.int32), centre, scale, valid, moments, np.ones(2))
    with pytest.raises(ValueError, match=r"matrices must have shape \(2, 3, 3\), got \(2, 9\)"):
        kernel.covariances(mats.reshape(2, 9), counts, centre, scale, valid, moments, np.ones(2))
    with pytest.raises(ValueError, match=r"rms must have shape \(2,\), got \(1,\)"):
        kernel.covariances(mats, counts, centre, scale, valid, moments, np.ones(1))
