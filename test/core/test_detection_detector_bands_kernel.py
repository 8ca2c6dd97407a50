"""The compiled facing-band kernel (``_kernels/facing_bands.cpp``) against the numpy reference.

The kernel evaluates the reference's expressions in the same order (built
without fused multiply-adds) and breaks ties between partners as its
stable sort does, so the distances are the same numbers, compared exactly
(NaN where there is none); the band geometry itself is checked against
ground truth in ``test_detection_detector.py`` and here on thin rings.
"""

from __future__ import annotations

import numpy as np
import pytest

from invariant_recognition import _band_kernel as kernel
from invariant_recognition.conic import Ellipse, ellipse_to_matrix, sample_ellipse
from invariant_recognition.detection.detector.curvature import facing_bands, kernel_available, use_compiled_kernel


def test_the_kernel_is_built() -> None:
    assert kernel_available()


def _scene(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Thin rings (two concentric ellipses 1.5-5 px apart) and loose ellipses crowding them."""
    ellipses = []
    for _ in range(6):
        cx, cy = rng.uniform(40, 260, 2)
        a, b, theta = rng.uniform(12, 40), rng.uniform(6, 12), rng.uniform(0, np.pi)
        gap = rng.uniform(1.5, 5.0)
        ellipses += [Ellipse(cx, cy, a, b, theta), Ellipse(cx, cy, a + gap, b + gap, theta)]
    for _ in range(10):
        cx, cy = rng.uniform(40, 260, 2)
        ellipses.append(Ellipse(cx, cy, rng.uniform(5, 30), rng.uniform(3, 5), rng.uniform(0, np.pi)))
    pts, grads, counts = [], [], []
    for n, e in enumerate(ellipses):
        p = sample_ellipse(e, int(rng.integers(20, 120))) + rng.normal(0, 0.2, (1, 2))
        outward = p - [e.cx, e.cy]
        outward /= np.linalg.norm(outward, axis=1, keepdims=True)
        sign = -1.0 if n % 2 == 0 and n < 12 else rng.choice([-1.0, 1.0])  # ring inner edges: bright inside
        pts.append(p)
        grads.append(sign * outward + rng.normal(0, 0.3, p.shape))
        counts.append(len(p))
    mats = np.stack([ellipse_to_matrix(e) for e in ellipses])
    return mats, np.vstack(pts), np.vstack(grads), np.array(counts)


@pytest.mark.parametrize("seed", range(4))
def test_bands_equal_the_reference(seed: int) -> None:
    mats, pts, grads, counts = _scene(np.random.default_rng(seed))
    for reach in (3.0, 6.0, 12.0):
        got = facing_bands(mats, pts, grads, counts, reach)
        with use_compiled_kernel(False):
            want = facing_bands(mats, pts, grads, counts, reach)
        assert np.isfinite(want).sum() > 20
        np.testing.assert_array_equal(got, want)


def test_a_thin_ring_faces_itself_across_its_width() -> None:
    """Concentric circles of radii 30 and 33 px, a dark ring between: every point faces the other edge 3 px away."""
    t = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    outward = np.column_stack([np.cos(t), np.sin(t)])
    pts = np.vstack([100 + 30 * outward, 100 + 33 * outward])
    mats = np.stack([ellipse_to_matrix(Ellipse(100, 100, r, r, 0.0)) for r in (30.0, 33.0)])
    bands = facing_bands(mats, pts, np.vstack([-outward, outward]), np.array([90, 90]), reach=8.0)
    np.testing.assert_allclose(np.abs(bands), 3.0, atol=1e-9)


def _args() -> dict:
    mats, pts, grads, counts = _scene(np.random.default_rng(0))
    k = len(counts)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return dict(pts=pts, normals=np.zeros_like(pts), gradients=grads, offsets=offsets, coef=np.zeros((k, 6)),
                polarity=np.ones(k), lo=np.zeros((k, 2)), hi=np.zeros((k, 2)),
                pairs=np.array([[0, 1]], dtype=np.int64), reach=5.0, min_px=1.0)


def test_offsets_that_do_not_cover_the_points_are_rejected() -> None:
    args = _args()
    args["offsets"] = args["offsets"][:-1]
    with pytest.raises(ValueError, match="coef must be an"):
        kernel.facing(**args)
    args = _args()
    args["offsets"][-1] += 1
    with pytest.raises(ValueError, match="from 0 to the number of points"):
        kernel.facing(**args)


def test_decreasing_offsets_are_rejected() -> None:
    args = _args()
    args["offsets"][1] = args["offsets"][2] + 1
    with pytest.raises(ValueError, match="must not decrease"):
        kernel.facing(**args)


def test_pairs_naming_no_conic_are_rejected() -> None:
    args = _args()
    args["pairs"] = np.array([[0, 99]], dtype=np.int64)
    with pytest.raises(ValueError, match="name conics"):
        kernel.facing(**args)


def test_normals_of_the_wrong_shape_are_rejected() -> None:
    args = _args()
    args["normals"] = args["normals"][:-1]
    with pytest.raises(ValueError, match="normals must be an"):
        kernel.facing(**args)


def test_polarity_of_the_wrong_length_is_rejected() -> None:
    args = _args()
    args["polarity"] = args["polarity"][:-1]
    with pytest.raises(ValueError, match="polarity must be"):
        kernel.facing(**args)
