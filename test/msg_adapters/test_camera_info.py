"""CameraInfo ⇄ Intrinsics: exact round trips, binning/ROI geometry, one test per rejection."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import CameraInfo
from std_msgs.msg import Header

from invariant_recognition.camera import Intrinsics
from invariant_recognition.errors import CalibrationError
from msg_adapters.camera_info import IntrinsicsCache, camera_info_to_intrinsics, intrinsics_to_camera_info, is_calibrated

K = np.array([[612.25, 0.5, 321.75], [0.0, 608.5, 238.125], [0.0, 0.0, 1.0]])
COEFFS = {
    "plumb_bob": [-0.25, 0.08, 0.001, -0.0005, 0.01],
    "rational_polynomial": [-0.2, 0.05, 0.001, 0.001, 0.0, 0.01, 0.002, 0.0003],
    "equidistant": [-0.02, 0.004, 0.0005, -0.0001],
}


def _driver_info(**fields: object) -> CameraInfo:
    """A CameraInfo as a calibrated driver publishes it (640x480, plumb_bob, P = [K|0])."""
    values: dict[str, object] = dict(
        height=480,
        width=640,
        distortion_model="plumb_bob",
        d=COEFFS["plumb_bob"],
        k=K.ravel(),
        r=np.eye(3).ravel(),
        p=np.hstack([K, np.zeros((3, 1))]).ravel(),
    )
    values.update(fields)
    return CameraInfo(**values)


@pytest.mark.parametrize("model", sorted(COEFFS))
def test_round_trip_through_serialisation_is_exact(model: str) -> None:
    p = np.hstack([K * [[1.01], [1.02], [1.0]], [[-36.5], [0.0], [0.0]]])  # a stereo right camera
    intr = Intrinsics(640, 480, K, np.array(COEFFS[model]), model, p)
    header = Header(frame_id="camera_optical_frame")
    msg = deserialize_message(serialize_message(intrinsics_to_camera_info(intr, header)), CameraInfo)
    assert msg.header.frame_id == "camera_optical_frame"
    assert np.array_equal(np.asarray(msg.r).reshape(3, 3), np.eye(3))
    back = camera_info_to_intrinsics(msg)
    assert (back.width, back.height, back.distortion_model) == (640, 480, model)
    assert np.array_equal(back.K, K) and np.array_equal(back.P, p)
    assert np.array_equal(back.D, COEFFS[model])


def test_driver_message_fields_land_in_the_right_places() -> None:
    intr = camera_info_to_intrinsics(_driver_info())
    assert (intr.K[0, 0], intr.K[1, 1], intr.K[0, 2], intr.K[1, 2], intr.K[0, 1]) == (612.25, 608.5, 321.75, 238.125, 0.5)
    assert intr.D.tolist() == COEFFS["plumb_bob"] and intr.has_distortion


def test_empty_model_with_empty_d_means_no_distortion() -> None:
    intr = camera_info_to_intrinsics(_driver_info(distortion_model="", d=[]))
    assert not intr.has_distortion and intr.D.size == 0


def test_zero_p_defaults_to_k_with_zero_translation() -> None:
    intr = camera_info_to_intrinsics(_driver_info(p=np.zeros(12)))
    assert np.array_equal(intr.P, np.hstack([K, np.zeros((3, 1))]))


def test_no_distortion_is_written_as_plumb_bob_zeros() -> None:
    msg = intrinsics_to_camera_info(Intrinsics(640, 480, K))
    assert msg.distortion_model == "plumb_bob" and list(msg.d) == [0.0] * 5
    assert not camera_info_to_intrinsics(msg).has_distortion


def test_binning_and_roi_map_sensor_pixels_to_published_pixels() -> None:
    # ROI x=100 y=60 400x300 of the sensor, binned 2x2: published pixel (j, i) is the
    # mean of sensor pixels x = 100 + 2j + {0, 1}, y = 60 + 2i + {0, 1}, centred on
    # sensor coordinates (100 + 2j + 0.5, 60 + 2i + 0.5).  A ray through that centre
    # must project to (j, i) with the adjusted camera matrix.
    msg = _driver_info(binning_x=2, binning_y=2)
    msg.roi.x_offset, msg.roi.y_offset, msg.roi.width, msg.roi.height = 100, 60, 400, 300
    intr = camera_info_to_intrinsics(msg)
    assert (intr.width, intr.height) == (200, 150)
    j, i = np.meshgrid(np.arange(0, 200, 13.0), np.arange(0, 150, 11.0))
    sensor = np.stack([100 + 2 * j + 0.5, 60 + 2 * i + 0.5, np.ones_like(j)], axis=-1)
    rays = sensor @ np.linalg.inv(K).T
    projected = rays @ intr.K.T
    assert np.abs(projected[..., 0] / projected[..., 2] - j).max() < 1e-9
    assert np.abs(projected[..., 1] / projected[..., 2] - i).max() < 1e-9
    assert np.array_equal(intr.D, COEFFS["plumb_bob"])  # normalised coordinates: unchanged


def test_is_calibrated() -> None:
    assert is_calibrated(_driver_info())
    assert not is_calibrated(CameraInfo(width=640, height=480))


# --- rejections ----------------------------------------------------------------------------


def test_rejects_uncalibrated_camera() -> None:
    with pytest.raises(CalibrationError, match=r"uncalibrated \(K is all zero\); not used"):
        camera_info_to_intrinsics(CameraInfo(width=640, height=480))


def test_rejects_unknown_distortion_model() -> None:
    with pytest.raises(CalibrationError, match="unknown distortion model 'fov'"):
        camera_info_to_intrinsics(_driver_info(distortion_model="fov", d=[0.9]))


def test_rejects_wrong_number_of_coefficients() -> None:
    with pytest.raises(CalibrationError, match="equidistant takes 4 coefficients, got 5"):
        camera_info_to_intrinsics(_driver_info(distortion_model="equidistant"))


def test_rejects_nan_in_k() -> None:
    k = K.copy()
    k[0, 2] = np.nan
    with pytest.raises(CalibrationError, match="K has NaN or infinite entries"):
        camera_info_to_intrinsics(_driver_info(k=k.ravel()))


def test_rejects_nan_in_d() -> None:
    with pytest.raises(CalibrationError, match="D has NaN or infinite entries"):
        camera_info_to_intrinsics(_driver_info(d=[-0.25, float("nan"), 0.0, 0.0, 0.0]))


def test_rejects_infinite_p() -> None:
    p = np.hstack([K, np.zeros((3, 1))]).ravel()
    p[3] = np.inf
    with pytest.raises(CalibrationError, match="P has NaN or infinite entries"):
        camera_info_to_intrinsics(_driver_info(p=p))


def test_rejects_empty_model_with_coefficients() -> None:
    with pytest.raises(CalibrationError, match=r"empty distortion_model but D = \[-0.25"):
        camera_info_to_intrinsics(_driver_info(distortion_model=""))


def test_rejects_roi_outside_the_image() -> None:
    msg = _driver_info()
    msg.roi.x_offset, msg.roi.width, msg.roi.height = 300, 400, 100
    with pytest.raises(CalibrationError, match="roi x=300 y=0 400x100 is empty or outside the 640x480 image"):
        camera_info_to_intrinsics(msg)


def test_rejects_zero_image_size() -> None:
    with pytest.raises(CalibrationError, match="image size must be positive, got 0x0"):
        camera_info_to_intrinsics(_driver_info(width=0, height=0))


def _same_intrinsics(a: Intrinsics, b: Intrinsics) -> bool:
    return ((a.width, a.height, a.distortion_model) == (b.width, b.height, b.distortion_model)
            and np.array_equal(a.K, b.K) and np.array_equal(a.D, b.D) and np.array_equal(a.P, b.P))


@pytest.mark.parametrize("change", [
    {"k": (K * [[1.0], [1.0], [1.0]] + [[0.0, 0.0, 0.25], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]).ravel()},
    {"d": [-0.25, 0.08, 0.001, -0.0005, 0.02]},
    {"p": np.hstack([K, [[-36.5], [0.0], [0.0]]]).ravel()},
    {"distortion_model": "equidistant", "d": COEFFS["equidistant"]},
    {"binning_x": 2, "binning_y": 2},
    {"width": 1280, "height": 960},
])
def test_cache_gives_the_conversion_of_each_message_and_sees_every_field_change(change: dict) -> None:
    cache = IntrinsicsCache()
    first, second = _driver_info(), _driver_info(**change)
    for msg in (first, first, second, second, first):  # the same twice, a change, and back
        assert _same_intrinsics(cache.get(msg), camera_info_to_intrinsics(msg))
    assert not _same_intrinsics(camera_info_to_intrinsics(first), camera_info_to_intrinsics(second))


def test_cache_sees_a_roi_change() -> None:
    cache = IntrinsicsCache()
    full, window = _driver_info(), _driver_info()
    window.roi.x_offset, window.roi.y_offset, window.roi.width, window.roi.height = 64, 32, 320, 240
    assert cache.get(full).width == 640
    got = cache.get(window)
    assert (got.width, got.height) == (320, 240) and _same_intrinsics(got, camera_info_to_intrinsics(window))


def test_cache_raises_for_every_uncalibrated_message_then_converts_a_calibrated_one() -> None:
    cache = IntrinsicsCache()
    uncalibrated = _driver_info(k=np.zeros(9))
    for _ in range(3):
        with pytest.raises(CalibrationError, match="uncalibrated"):
            cache.get(uncalibrated)
    assert _same_intrinsics(cache.get(_driver_info()), camera_info_to_intrinsics(_driver_info()))
