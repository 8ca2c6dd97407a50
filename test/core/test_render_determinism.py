"""Same seed, same frames; the ground truth survives JSON."""

from __future__ import annotations

import json

import numpy as np

from invariant_recognition.camera import Intrinsics
from invariant_recognition.render import (
    ClutterBackground,
    FrameTruth,
    RenderSettings,
    render_frame,
    still_scenes,
)

K = np.array([[520.0, 0.0, 319.5], [0.0, 520.0, 239.5], [0.0, 0.0, 1.0]])
INTR = Intrinsics(640, 480, K, np.array([-0.1, 0.02, 0.0, 0.0, 0.0]))
NAMES = ["pair_04", "ring_02", "gasket_tri", "circles_90"]
SETTINGS = RenderSettings(blur_sigma_px=0.8, noise_sigma=2.0)


def _frames(seed: int) -> list:
    scenes = still_scenes(NAMES, INTR, 2, seed=seed)
    return [render_frame(INTR, s, SETTINGS, ClutterBackground(seed=seed * 100 + k), seed=seed * 100 + k, index=k)
            for k, s in enumerate(scenes)]


def test_rendering_is_deterministic_in_the_seed() -> None:
    a, b, c = _frames(11), _frames(11), _frames(12)
    for fa, fb in zip(a, b):
        assert np.array_equal(fa.image, fb.image)
        assert json.dumps(fa.truth.to_dict()) == json.dumps(fb.truth.to_dict())
    assert not np.array_equal(a[0].image, c[0].image)


def test_noise_has_the_requested_sigma() -> None:
    scenes = still_scenes(NAMES, INTR, 1, seed=4)
    clean = render_frame(INTR, scenes[0], RenderSettings(), ClutterBackground(seed=1), seed=1)
    noisy = render_frame(INTR, scenes[0], RenderSettings(noise_sigma=2.0), ClutterBackground(seed=1), seed=1)
    diff = noisy.image.astype(float) - clean.image.astype(float)
    # Rounding both images adds 1/12 grey level^2 of variance to the difference.
    assert abs(np.std(diff) - np.sqrt(4.0 + 1 / 6)) < 0.05


def test_ground_truth_round_trips_through_json() -> None:
    frame = _frames(3)[0]
    data = json.loads(json.dumps(frame.truth.to_dict()))
    back = FrameTruth.from_dict(data)
    _assert_same(back.to_dict(), data)
    assert [c.label for c in back.cards] == [c.label for c in frame.truth.cards]
    np.testing.assert_allclose(back.cards[0].homography, frame.truth.cards[0].homography)
    np.testing.assert_allclose(back.intrinsics.D, INTR.D)


def _assert_same(a, b, where: str = "") -> None:
    """Equal structure and values; floats to 1e-12 relative (degrees <-> radians)."""
    assert type(a) is type(b) or {type(a), type(b)} <= {int, float}, where
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            _assert_same(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, list):
        assert len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b)):
            _assert_same(x, y, f"{where}[{k}]")
    elif isinstance(a, float):
        assert a == b or abs(a - b) <= 1e-12 * max(abs(a), abs(b)), where
    else:
        assert a == b, where


def test_colour_encodings_agree_with_each_other() -> None:
    scene = still_scenes(NAMES, INTR, 1, seed=8)[0]
    bgr = render_frame(INTR, scene, RenderSettings(encoding="bgr8"), ClutterBackground(seed=2)).image
    rgb = render_frame(INTR, scene, RenderSettings(encoding="rgb8"), ClutterBackground(seed=2)).image
    mono = render_frame(INTR, scene, RenderSettings(encoding="mono8"), ClutterBackground(seed=2)).image
    assert bgr.shape == (480, 640, 3) and mono.shape == (480, 640)
    assert np.array_equal(bgr[..., ::-1], rgb)
    luma = bgr.astype(float) @ np.array([0.114, 0.587, 0.299])
    # Mono renders the luma of the colours: equal up to rounding (0.5) and
    # OpenCV's anti-aliasing of the distractors.
    diff = np.abs(luma - mono)
    assert np.median(diff) < 0.5 and np.percentile(diff, 99) < 1.5
