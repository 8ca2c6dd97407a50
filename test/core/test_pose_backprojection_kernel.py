"""The compiled pose kernel (``_kernels/pose_refine.cpp``) against the numpy reference and against ground truth.

Tolerances: the kernel does the reference's arithmetic sample by sample; its
foot-point iteration stops per sample (numpy's when every sample of the
array has converged) and its linear solves are its own Gaussian elimination
(LAPACK in numpy), so the two agree to rounding: residuals within 1e-9 px,
refined rotations within 1e-7 degree, translations within 1e-9 relative.
Exact conics give back the true pose to 1e-6 degree and 1e-8 relative.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from _pose_scenes import MM, K, random_pose

from invariant_recognition import _pose_kernel as kernel
from invariant_recognition.conic import Ellipse, ellipse_to_matrix, transform_conic
from invariant_recognition.pose import backprojection, homography_from_pose, rotation_angle
from invariant_recognition.pose.backprojection import (
    BackProjection,
    kernel_available,
    refine_and_score_pose,
    refine_pose_and_focal,
    refine_pose_converged,
    score_pose,
    score_poses_with_starts,
    use_compiled_kernel,
)

MODEL_MM = (ellipse_to_matrix(Ellipse(0, 0, 40, 25, 0.2)), ellipse_to_matrix(Ellipse(70, 10, 20, 15, 1.0)))
MODEL_M = tuple(transform_conic(c, np.diag([MM, MM, 1.0])) for c in MODEL_MM)


def _turn(angle: float, axis: int) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    i, j = [k for k in range(3) if k != axis]
    out = np.eye(3)
    out[i, i], out[i, j], out[j, i], out[j, j] = c, -s, s, c
    return out


def _scene(seed: int, noise_px: float = 0.0) -> tuple[np.ndarray, np.ndarray, BackProjection]:
    """A true pose and the back-projection data of its image conics (each image ellipse's axes grown by a
    random fraction ``noise_px`` px off the truth, so the residual at the truth is not zero)."""
    rng = np.random.default_rng(seed)
    rot, trans = random_pose(rng, max_slant_deg=60.0, distance=(0.3, 0.8))
    hom = homography_from_pose(K, rot, trans, scale=MM)
    image = [transform_conic(c, hom) for c in MODEL_MM]
    if noise_px:
        from invariant_recognition.conic import matrix_to_ellipse

        grown = []
        for conic in image:
            e = matrix_to_ellipse(conic)
            grown.append(ellipse_to_matrix(Ellipse(e.cx + rng.normal(0, noise_px), e.cy + rng.normal(0, noise_px),
                                                   e.a + rng.normal(0, noise_px), e.b + rng.normal(0, noise_px),
                                                   e.theta)))
        image = grown
    return rot, trans, BackProjection.build(MODEL_M, image)


def _starts(rot: np.ndarray, trans: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(_turn(0.03, 0) @ rot, trans + np.array([0.01, -0.005, 0.02])),
            (_turn(-0.05, 1) @ _turn(0.02, 2) @ rot, trans + np.array([-0.004, 0.008, -0.03])),
            (rot, trans)]


def test_the_kernel_is_built() -> None:
    assert kernel_available()


@pytest.mark.parametrize("seed", [40, 41, 42])
def test_residuals_match_the_numpy_reference(seed: int) -> None:
    rot, trans, data = _scene(seed, noise_px=0.5)
    poses = _starts(rot, trans) + [(_turn(math.pi, 0) @ rot, trans)]  # a half turn: samples behind the camera
    rots = np.stack([r for r, _ in poses])
    transs = np.stack([t for _, t in poses])
    want = backprojection._sample_residuals(data, K, rots, transs)
    res, roots = kernel.residuals(data.points, data.targets, K, rots, transs)
    np.testing.assert_allclose(res, want.res, rtol=1e-9, atol=1e-9)
    finite = want.res < 1e6
    np.testing.assert_allclose(roots[finite], want.roots[finite], rtol=1e-9)
    # Started from those roots, the same residuals.
    again, _ = kernel.residuals(data.points, data.targets, K, rots, transs, roots)
    np.testing.assert_allclose(again, res, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("seed", [43, 44, 45, 46])
def test_refinement_matches_the_numpy_reference(seed: int) -> None:
    rot, trans, data = _scene(seed, noise_px=0.3)
    for start_r, start_t in _starts(rot, trans):
        for iterations in (2, 20):
            with use_compiled_kernel(False):
                want_r, want_t, want_done = refine_pose_converged(data, K, start_r, start_t, iterations)
                want_score = refine_and_score_pose(data, K, start_r, start_t, iterations)[2]
            got_r, got_t, got_done = refine_pose_converged(data, K, start_r, start_t, iterations)
            got_score = refine_and_score_pose(data, K, start_r, start_t, iterations)[2]
            assert got_done == want_done
            assert math.degrees(rotation_angle(got_r, want_r)) < 1e-7
            np.testing.assert_allclose(got_t, want_t, rtol=1e-9, atol=1e-12)
            assert got_score == pytest.approx(want_score, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("factor", [0.93, 1.08])
def test_free_focal_refinement_matches_the_numpy_reference(factor: float) -> None:
    rot, trans, data = _scene(47, noise_px=0.2)
    guess = np.array(K, dtype=float)
    guess[0, 0] = guess[1, 1] = factor * K[0, 0]
    focal_range = (0.5 * K[0, 0], 2.0 * K[0, 0])
    with use_compiled_kernel(False):
        start_r, start_t = refine_pose_converged(data, guess, rot, trans, 20)[:2]
        want_r, want_t, want_k = refine_pose_and_focal(data, guess, start_r, start_t, 30, focal_range)
    got_r, got_t, got_k = refine_pose_and_focal(data, guess, start_r, start_t, 30, focal_range)
    assert math.degrees(rotation_angle(got_r, want_r)) < 1e-7
    np.testing.assert_allclose(got_t, want_t, rtol=1e-9)
    assert got_k[0, 0] == got_k[1, 1] == pytest.approx(want_k[0, 0], rel=1e-9)
    assert got_k[0, 2] == K[0, 2] and got_k[1, 2] == K[1, 2]


def test_refinement_from_a_stacked_score_matches_one_from_scratch() -> None:
    rot, trans, data = _scene(48, noise_px=0.3)
    poses = _starts(rot, trans)
    scores, starts = score_poses_with_starts(data, K, poses)
    with use_compiled_kernel(False):
        want_scores = score_poses_with_starts(data, K, poses)[0]
    assert scores == pytest.approx(want_scores, rel=1e-9, abs=1e-12)
    for k, (r, t) in enumerate(poses):
        got = refine_and_score_pose(data, K, r, t, iterations=20, start=starts[k])
        want = refine_and_score_pose(data, K, r, t, iterations=20)
        assert got[2] == pytest.approx(want[2], rel=1e-9, abs=1e-12)
        assert math.degrees(rotation_angle(got[0], want[0])) < 1e-9
    # Kernel starts used by the numpy reference: it evaluates from their roots.
    with use_compiled_kernel(False):
        got = refine_and_score_pose(data, K, *poses[0], iterations=20, start=starts[0])
    assert got[2] == pytest.approx(refine_and_score_pose(data, K, *poses[0], iterations=20)[2], rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("seed", [49, 50])
def test_refinement_of_exact_conics_recovers_the_true_pose(seed: int) -> None:
    rot, trans, data = _scene(seed)
    start_r, start_t = _starts(rot, trans)[1]
    got_r, got_t, converged = refine_pose_converged(data, K, start_r, start_t, 50)
    assert converged
    assert math.degrees(rotation_angle(got_r, rot)) < 1e-6
    np.testing.assert_allclose(got_t, trans, rtol=1e-8)
    assert score_pose(data, K, got_r, got_t) < 1e-6


def _arrays(data: BackProjection) -> dict[str, np.ndarray]:
    return {"points": data.points, "targets": data.targets}


@pytest.mark.parametrize(("change", "reason"), [
    ({"points": np.zeros((5, 3))}, "points must be an \\(n, 2\\) array"),
    ({"targets": np.zeros((5, 6))}, "targets must be an \\(n, 6\\) array"),
    ({"K": np.eye(2)}, "K must be 3x3"),
    ({"K": np.full((3, 3), np.nan)}, "K must be finite"),
    ({"R": np.eye(3)[None]}, "R must be 3x3"),
    ({"t": np.zeros(2)}, "t must have 3 entries"),
    ({"start": np.zeros(3)}, "start must be \\(n,\\) roots"),
    ({"points": np.zeros((0, 2)), "targets": np.zeros((0, 6))}, "no samples"),
])
def test_refine_rejects_bad_input(change: dict, reason: str) -> None:
    rot, trans, data = _scene(51)
    args = {**_arrays(data), "K": K, "R": rot, "t": trans, "iterations": 5, "start": None, **change}
    with pytest.raises(ValueError, match=reason):
        kernel.refine(args["points"], args["targets"], args["K"], args["R"], args["t"], args["iterations"], None,
                      args["start"])


@pytest.mark.parametrize(("change", "reason"), [
    ({"R": np.eye(3)}, "R must be \\(m, 3, 3\\)"),
    ({"t": np.zeros((2, 3))}, "t must be \\(m, 3\\)"),
    ({"start": np.zeros((1, 3))}, "start must be \\(m, n\\) roots"),
    ({"R": np.full((1, 3, 3), np.inf)}, "R must be finite"),
])
def test_residuals_reject_bad_input(change: dict, reason: str) -> None:
    rot, trans, data = _scene(52)
    args = {**_arrays(data), "K": K, "R": rot[None], "t": trans[None], "start": None, **change}
    with pytest.raises(ValueError, match=reason):
        kernel.residuals(args["points"], args["targets"], args["K"], args["R"], args["t"], args["start"])
