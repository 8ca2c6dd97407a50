"""Image / CompressedImage ⇄ ndarray: exact pixels, zero-copy views, one test per rejection."""

from __future__ import annotations

import array
import struct

import cv2
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import Header

from invariant_recognition.errors import InputError, MessageFormatError
from msg_adapters.image import (
    array_to_compressed,
    array_to_image,
    compressed_to_array,
    encoding_info,
    image_to_array,
    opencv_encoding,
    to_gray,
)

RNG = np.random.default_rng(20261213)

#: encoding -> (dtype, channels) as sensor_msgs/image_encodings.hpp defines them.
ENCODINGS = {
    "mono8": (np.uint8, 1),
    "mono16": (np.uint16, 1),
    "bgr8": (np.uint8, 3),
    "rgb8": (np.uint8, 3),
    "bgra8": (np.uint8, 4),
    "rgba8": (np.uint8, 4),
    "bgr16": (np.uint16, 3),
    "8UC1": (np.uint8, 1),
    "8UC3": (np.uint8, 3),
    "8UC4": (np.uint8, 4),
    "16UC1": (np.uint16, 1),
    "16UC3": (np.uint16, 3),
    "16SC1": (np.int16, 1),
    "32SC1": (np.int32, 1),
    "32FC1": (np.float32, 1),
    "64FC1": (np.float64, 1),
}


def _random_pixels(dtype: type, channels: int, height: int = 7, width: int = 5) -> np.ndarray:
    shape = (height, width) if channels == 1 else (height, width, channels)
    if np.issubdtype(dtype, np.floating):
        return RNG.normal(0.0, 1e3, shape).astype(dtype)
    info = np.iinfo(dtype)
    return RNG.integers(info.min, info.max, shape, dtype=dtype, endpoint=True)


def _image(encoding: str, height: int, width: int, step: int, data: bytes, big: int = 0) -> Image:
    msg = Image(height=height, width=width, encoding=encoding, step=step, is_bigendian=big)
    msg.data = array.array("B", data)
    return msg


def _through_cdr(msg: object) -> object:
    return deserialize_message(serialize_message(msg), type(msg))


@pytest.mark.parametrize("encoding", sorted(ENCODINGS))
def test_round_trip_through_serialisation_is_exact_and_zero_copy(encoding: str) -> None:
    dtype, channels = ENCODINGS[encoding]
    pixels = _random_pixels(dtype, channels)
    header = Header(frame_id="camera_optical_frame")
    header.stamp.sec, header.stamp.nanosec = 12, 345
    msg = _through_cdr(array_to_image(pixels, encoding, header))
    assert (msg.height, msg.width, msg.is_bigendian) == (7, 5, 0)
    assert msg.step == 5 * channels * np.dtype(dtype).itemsize
    assert (msg.header.frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec) == ("camera_optical_frame", 12, 345)
    out = image_to_array(msg)
    assert out.dtype == np.dtype(dtype) and out.shape == pixels.shape
    assert np.array_equal(out, pixels)
    assert np.shares_memory(out, msg.data)


def test_pixels_are_read_from_the_documented_byte_positions() -> None:
    # bgr8, 2 rows of 3 pixels, step 11 (2 bytes of padding): pixel (r, c, k) is byte r*11 + 3c + k.
    data = bytes(range(22))
    out = image_to_array(_image("bgr8", 2, 3, 11, data))
    for r in range(2):
        for c in range(3):
            for k in range(3):
                assert out[r, c, k] == data[r * 11 + 3 * c + k]


def test_padded_rows_are_skipped_without_copy() -> None:
    pixels = _random_pixels(np.uint8, 3, 480, 640)
    row = pixels.reshape(480, -1).tobytes()
    padding = b"\xee" * 64
    data = b"".join(row[i * 1920:(i + 1) * 1920] + padding for i in range(480))
    msg = _image("bgr8", 480, 640, 1920 + 64, data)
    out = image_to_array(msg)
    assert np.array_equal(out, pixels)
    assert np.shares_memory(out, msg.data)


def test_odd_step_of_a_16_bit_image_is_honoured() -> None:
    # step 7 for 3 mono16 pixels: every row after the first starts on an odd byte.
    values = np.array([[1, 258, 65535], [4660, 0, 43981]], dtype=np.uint16)
    data = b"".join(struct.pack("<3H", *row) + b"\x99" for row in values.tolist())
    out = image_to_array(_image("mono16", 2, 3, 7, data))
    assert np.array_equal(out, values)


def test_view_writes_through_to_the_message() -> None:
    msg = array_to_image(np.zeros((2, 3), np.uint8), "mono8")
    image_to_array(msg)[1, 2] = 200
    assert msg.data[1 * 3 + 2] == 200


@pytest.mark.parametrize("encoding,fmt", [("mono16", ">H"), ("16SC1", ">h"), ("32FC1", ">f"), ("64FC1", ">d")])
def test_big_endian_data_comes_back_in_native_order(encoding: str, fmt: str) -> None:
    dtype, _ = ENCODINGS[encoding]
    values = _random_pixels(dtype, 1, 3, 4)
    size = np.dtype(dtype).itemsize
    data = b"".join(struct.pack(fmt, v) for v in values.ravel().tolist())
    msg = _through_cdr(_image(encoding, 3, 4, 4 * size, data, big=1))
    out = image_to_array(msg)
    assert out.dtype == np.dtype(dtype) and out.dtype.isnative
    assert np.array_equal(out, values)
    assert not np.shares_memory(out, msg.data)  # the documented copy


def test_big_endian_flag_is_irrelevant_for_8_bit_data() -> None:
    msg = _image("mono8", 1, 4, 4, bytes([1, 2, 3, 4]), big=1)
    out = image_to_array(msg)
    assert out.tolist() == [[1, 2, 3, 4]] and np.shares_memory(out, msg.data)


def test_encoding_info_names_generic_types() -> None:
    info = encoding_info("16SC3")
    assert (info.dtype, info.channels, info.order) == (np.dtype(np.int16), 3, "")
    assert encoding_info("rgba16").channels == 4 and encoding_info("rgba16").order == "rgba"


# --- image_to_array rejections -------------------------------------------------------------


def test_rejects_data_length_not_step_times_height() -> None:
    with pytest.raises(MessageFormatError, match=r"11 bytes, expected step\*height = 4\*3 = 12"):
        image_to_array(_image("mono8", 3, 4, 4, bytes(11)))


def test_rejects_unknown_encoding() -> None:
    with pytest.raises(MessageFormatError, match="unknown image encoding 'yuv422'"):
        image_to_array(_image("yuv422", 2, 2, 4, bytes(8)))


def test_rejects_zero_width() -> None:
    with pytest.raises(MessageFormatError, match="size must be positive, got 0x2"):
        image_to_array(_image("mono8", 2, 0, 0, b""))


def test_rejects_zero_height() -> None:
    with pytest.raises(MessageFormatError, match="size must be positive, got 3x0"):
        image_to_array(_image("mono8", 0, 3, 3, b""))


def test_rejects_negative_sizes() -> None:
    # The generated class only range-checks fields when ROS_PYTHON_CHECK_FIELDS=1.
    with pytest.raises(MessageFormatError, match="size must be positive, got 2x-1"):
        image_to_array(_image("mono8", -1, 2, 2, b""))


def test_rejects_step_smaller_than_a_row() -> None:
    with pytest.raises(MessageFormatError, match=r"step 5 is smaller than one row of 2 bgr8 pixels \(6 bytes\)"):
        image_to_array(_image("bgr8", 2, 2, 5, bytes(10)))


# --- array_to_image rejections -------------------------------------------------------------


def test_array_to_image_rejects_wrong_dtype() -> None:
    with pytest.raises(InputError, match="mono8 holds uint8, array is uint16"):
        array_to_image(np.zeros((2, 2), np.uint16), "mono8")


def test_array_to_image_rejects_wrong_channel_count() -> None:
    with pytest.raises(InputError, match=r"bgr8 has 3 channel\(s\), array of shape \(2, 2, 4\) has 4"):
        array_to_image(np.zeros((2, 2, 4), np.uint8), "bgr8")


def test_array_to_image_rejects_wrong_dimensionality() -> None:
    with pytest.raises(InputError, match=r"2 or 3 dimensions, got shape \(4,\)"):
        array_to_image(np.zeros(4, np.uint8), "mono8")


def test_array_to_image_rejects_empty_array() -> None:
    with pytest.raises(InputError, match=r"empty, shape \(0, 3\)"):
        array_to_image(np.zeros((0, 3), np.uint8), "mono8")


def test_array_to_image_rejects_unknown_encoding() -> None:
    with pytest.raises(MessageFormatError, match="unknown image encoding 'bayer_rggb8'"):
        array_to_image(np.zeros((2, 2), np.uint8), "bayer_rggb8")


def test_array_to_image_accepts_single_channel_3d_and_non_contiguous_arrays() -> None:
    pixels = _random_pixels(np.uint8, 3, 6, 8)
    assert np.array_equal(image_to_array(array_to_image(pixels[:, :, 1:2], "mono8")), pixels[:, :, 1])
    assert np.array_equal(image_to_array(array_to_image(pixels[::2, ::-1], "bgr8")), pixels[::2, ::-1])


# --- compressed ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "dtype,channels", [(np.uint8, 1), (np.uint16, 1), (np.uint8, 3), (np.uint16, 3), (np.uint8, 4)]
)
def test_png_round_trip_is_exact(dtype: type, channels: int) -> None:
    pixels = _random_pixels(dtype, channels, 9, 11)
    msg = _through_cdr(array_to_compressed(pixels, "png"))
    encoding = opencv_encoding(pixels)
    assert msg.format == f"{encoding}; png compressed {encoding}"
    out = compressed_to_array(msg)
    assert out.dtype == np.dtype(dtype) and np.array_equal(out, pixels)


def _smooth_bgr(height: int = 48, width: int = 64) -> np.ndarray:
    y, x = np.mgrid[0:height, 0:width]
    return np.stack([2 * x + 40, 3 * y + 30, x + y + 60], axis=-1).astype(np.uint8)


def test_jpeg_round_trip_is_close_on_a_smooth_image() -> None:
    # JPEG is lossy; on a smooth ramp at OpenCV's quality 95 every channel stays within 6 levels.
    pixels = _smooth_bgr()
    msg = _through_cdr(array_to_compressed(pixels, "jpeg"))
    assert msg.format == "bgr8; jpeg compressed bgr8"
    out = compressed_to_array(msg)
    assert out.shape == pixels.shape and out.dtype == np.uint8
    assert np.abs(out.astype(int) - pixels).max() <= 6


@pytest.mark.parametrize(
    "fmt", ["png", "jpeg", "PNG", "bgr8; png compressed bgr8", "rgb8; jpeg compressed bgr8", "mono8; png compressed "]
)
def test_formats_written_by_image_transport_are_understood(fmt: str) -> None:
    pixels = _smooth_bgr()
    codec = ".png" if "png" in fmt.lower() else ".jpg"
    ok, encoded = cv2.imencode(codec, pixels)
    assert ok
    msg = CompressedImage(format=fmt)
    msg.data = array.array("B", encoded.tobytes())
    out = compressed_to_array(msg)
    assert out.shape == pixels.shape and np.abs(out.astype(int) - pixels).max() <= 6


def test_compressed_rejects_undecodable_data() -> None:
    msg = CompressedImage(format="png")
    msg.data = array.array("B", b"\x89PNG\r\n\x1a\n but then garbage")
    with pytest.raises(MessageFormatError, match="cannot decode 25 bytes"):
        compressed_to_array(msg)


def test_compressed_rejects_empty_data() -> None:
    with pytest.raises(MessageFormatError, match="cannot decode 0 bytes"):
        compressed_to_array(CompressedImage(format="jpeg"))


@pytest.mark.parametrize("fmt", ["tiff", "", "16UC1; compressedDepth png", "bgr8; jpeg"])
def test_compressed_rejects_unknown_format(fmt: str) -> None:
    msg = array_to_compressed(_smooth_bgr(), "png")
    msg.format = fmt
    with pytest.raises(MessageFormatError, match="unknown compressed image format"):
        compressed_to_array(msg)


def test_array_to_compressed_rejects_unknown_codec() -> None:
    with pytest.raises(InputError, match="unknown compression format 'webp'"):
        array_to_compressed(_smooth_bgr(), "webp")


def test_array_to_compressed_rejects_16_bit_jpeg() -> None:
    with pytest.raises(InputError, match="jpeg holds 8-bit grey or BGR images, not mono16"):
        array_to_compressed(np.zeros((4, 4), np.uint16), "jpeg")


def test_opencv_encoding_rejects_non_images() -> None:
    with pytest.raises(InputError, match="not an OpenCV image"):
        opencv_encoding(np.zeros((4, 4, 2), np.uint8))


# --- to_gray -------------------------------------------------------------------------------


def _luma(red: np.ndarray, green: np.ndarray, blue: np.ndarray) -> np.ndarray:
    return 0.299 * red + 0.587 * green + 0.114 * blue


@pytest.mark.parametrize(
    "encoding,dtype",
    [("bgr8", np.uint8), ("rgb8", np.uint8), ("bgra8", np.uint8), ("rgba8", np.uint8),
     ("8UC3", np.uint8), ("bgr16", np.uint16), ("rgba16", np.uint16)],
)
def test_to_gray_follows_the_channel_order_of_the_encoding(encoding: str, dtype: type) -> None:
    channels = encoding_info(encoding).channels
    pixels = _random_pixels(dtype, channels, 16, 16)
    order = encoding_info(encoding).order or "bgr"
    plane = {name: pixels[:, :, order.index(name)].astype(float) for name in "rgb"}
    grey = to_gray(pixels, encoding)
    assert grey.dtype == np.dtype(dtype) and grey.shape == (16, 16)
    # OpenCV uses fixed-point weights: within 1 level at 8 bits, 2 levels (3e-5 of full scale) at 16.
    tolerance = 1.0 if dtype == np.uint8 else 2.0
    assert np.abs(grey - _luma(plane["r"], plane["g"], plane["b"])).max() <= tolerance


def test_to_gray_passes_grey_through_without_copy() -> None:
    msg = array_to_image(_random_pixels(np.uint16, 1), "mono16")
    view = image_to_array(msg)
    grey = to_gray(view, "mono16")
    assert grey.dtype == np.uint16 and np.shares_memory(grey, msg.data)


def test_to_gray_takes_a_padded_row_view() -> None:
    pixels = _random_pixels(np.uint8, 3, 5, 4)
    data = b"".join(row.tobytes() + b"\x00\x00\x00" for row in pixels)
    view = image_to_array(_image("rgb8", 5, 4, 15, data))
    expected = _luma(pixels[:, :, 0].astype(float), pixels[:, :, 1].astype(float), pixels[:, :, 2].astype(float))
    assert np.abs(to_gray(view, "rgb8") - expected).max() <= 1.0


def test_to_gray_rejects_encoding_without_grey_meaning() -> None:
    with pytest.raises(MessageFormatError, match="cannot make a grey image from 32FC1"):
        to_gray(np.zeros((2, 2), np.float32), "32FC1")


def test_to_gray_rejects_array_not_matching_encoding() -> None:
    with pytest.raises(InputError, match=r"shape \(2, 2\) and dtype uint8 is not bgr8"):
        to_gray(np.zeros((2, 2), np.uint8), "bgr8")
