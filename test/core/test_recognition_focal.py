"""Focal length that makes a plane homography rigid (recognition.focal), and its use without calibration."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from invariant_recognition.conic import transform_conic
from invariant_recognition.errors import InputError
from invariant_recognition.frame import FrameParams, process_frame
from invariant_recognition.modelbase import ModelBase, model_from_spec
from invariant_recognition.pose.homography import homography_from_pose
from invariant_recognition.recognition import RecognitionParams
from invariant_recognition.recognition.focal import grid_non_rigidities, non_rigidity, rigid_focal
from invariant_recognition.render import model_specs, pose_from_plane_angles

WIDTH, HEIGHT = 640, 480
# Shear plus anisotropic scale: a projectivity that no pinhole view with
# square pixels and a centred principal point produces (mm -> px).
SHEAR = np.array([[6.0, 2.5, 320.0], [0.0, 2.2, 240.0], [0.0, 0.0, 1.0]])


def _draw(conics: list[np.ndarray], supersampling: int = 4) -> np.ndarray:
    """Dark filled conics (``x^T C x < 0`` inside) on a light image, area-sampled, blurred 1 px."""
    step = 1.0 / supersampling
    offsets = (np.arange(supersampling) + 0.5) * step - 0.5
    ys, xs = np.mgrid[0:HEIGHT, 0:WIDTH].astype(float)
    cover = np.zeros((HEIGHT, WIDTH))
    for dy in offsets:
        for dx in offsets:
            hom = np.stack([xs + dx, ys + dy, np.ones_like(xs)], axis=-1)
            inside = np.zeros((HEIGHT, WIDTH), bool)
            for conic in conics:
                c = conic if np.trace(conic[:2, :2]) > 0 else -conic  # negative inside
                inside |= np.einsum("...i,ij,...j->...", hom, c, hom) < 0
            cover += inside
    image = 200.0 - 160.0 * cover / supersampling**2
    return np.clip(np.rint(cv2.GaussianBlur(image, (0, 0), 1.0)), 0, 255).astype(np.uint8)


def _k(f: float) -> np.ndarray:
    return np.array([[f, 0.0, (WIDTH - 1) / 2], [0.0, f, (HEIGHT - 1) / 2], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("focal", [300.0, 600.0, 1500.0])
def test_focal_of_a_rigid_view_is_recovered(focal: float) -> None:
    pose = pose_from_plane_angles(40, 30, 10, np.array([0.02, -0.01, 0.5]))
    h = homography_from_pose(_k(focal), pose.R, pose.t, 1e-3)
    f, residual, k = rigid_focal([SHEAR, h], (WIDTH, HEIGHT), (0.3 * WIDTH, 5 * WIDTH))
    assert k == 1
    assert f == pytest.approx(focal, rel=0.01)
    assert residual < 1e-3


def test_sheared_view_is_not_rigid_at_any_focal_length() -> None:
    _, residual, _ = rigid_focal([SHEAR], (WIDTH, HEIGHT), (0.3 * WIDTH, 5 * WIDTH))
    assert residual > 0.2
    assert non_rigidity(SHEAR, _k(600.0)) > 0.2


def test_bad_focal_range_is_rejected() -> None:
    with pytest.raises(InputError, match="focal_range"):
        rigid_focal([SHEAR], (WIDTH, HEIGHT), (600.0, 300.0))


def test_grid_non_rigidities_bad_focal_range_is_rejected() -> None:
    with pytest.raises(InputError, match="focal_range"):
        grid_non_rigidities(SHEAR[None], (WIDTH, HEIGHT), (0.0, 300.0))


def test_grid_non_rigidities_bound_the_polished_values_and_rank_rigid_views_first() -> None:
    # Rigid views at focal lengths across the range, and the shear: each grid value is the closed-form
    # non-rigidity at one grid focal length (so at least the polished minimum of rigid_focal), a rigid view
    # stays near 0 (the grid's spacing in log f bounds how far off its focal length the nearest point is)
    # and the shear keeps its value at every focal length.
    focal_range = (0.3 * WIDTH, 5 * WIDTH)
    views = [homography_from_pose(_k(f), pose_from_plane_angles(slant, 30, 10, np.array([0.02, -0.01, 0.5])).R,
                                  np.array([0.02, -0.01, 0.5]), 1e-3)
             for f, slant in ((250.0, 55.0), (600.0, 40.0), (2500.0, 25.0))]
    stack = np.stack([*views, SHEAR])
    values = grid_non_rigidities(stack, (WIDTH, HEIGHT), focal_range)
    polished = [rigid_focal([h], (WIDTH, HEIGHT), focal_range)[1] for h in stack]
    assert values.shape == (4,)
    assert np.all(values >= np.array(polished) - 1e-12)
    assert np.all(values[:3] < 0.05)
    assert values[3] == pytest.approx(polished[3], abs=0.01)
    assert values[3] > 0.2
    assert grid_non_rigidities(np.zeros((0, 3, 3)), (WIDTH, HEIGHT), focal_range).shape == (0,)


def test_uncalibrated_recognition_rejects_a_projective_only_lookalike(tmp_path) -> None:
    # pair_01's two ellipses drawn through SHEAR: the same pair invariants
    # (a projectivity keeps them) but no rigid view makes this picture.
    spec = model_specs("pair_01")[0]
    image = _draw([transform_conic(c, SHEAR) for c in spec.conics])
    with ModelBase.open(tmp_path / "m.sqlite", writable=True) as base:
        base.add(model_from_spec(spec, tolerance=0.05))
        projective_only = FrameParams(recognition=RecognitionParams(self_calibrate=False))
        assert [d.label for d in process_frame(image, None, base, projective_only).detections] == ["pair_01"]
        assert process_frame(image, None, base).detections == ()
