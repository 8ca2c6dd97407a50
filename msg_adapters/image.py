"""``sensor_msgs/Image`` and ``CompressedImage`` ⇄ numpy arrays (replaces cv_bridge).

Array layout: row-major, shape ``(height, width)`` for one channel and
``(height, width, channels)`` otherwise, pixel ``(0, 0)`` at the top-left,
channels in the order the encoding names them (``bgr8``: blue, green, red).
The element type comes from the encoding (``mono16``: uint16, ``32FC1``:
float32) and arrays returned are always in native byte order.

Supported encodings (``sensor_msgs/image_encodings.hpp`` names):
``mono8, mono16, bgr8, rgb8, bgra8, rgba8, bgr16, rgb16, bgra16, rgba16``
and the generic ``{8U,8S,16U,16S,32S,32F,64F}C{n}`` (``8UC3``, ``32FC1``, ...).
Bayer and YUV encodings are not supported (rejected as unknown).

Compressed images follow ``image_transport``'s ``compressed`` plugin: the
``format`` field is ``"jpeg"``/``"png"`` or ``"<encoding>; <codec> compressed
[<target encoding>]"``; colour pixels are stored in OpenCV's BGR order.

Malformed messages raise :class:`~invariant_recognition.errors.MessageFormatError`;
arrays that do not match the requested encoding raise
:class:`~invariant_recognition.errors.InputError`.
"""

from __future__ import annotations

import array as _array
import re
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import Header

from invariant_recognition.errors import InputError, MessageFormatError

__all__ = [
    "COMPRESSED_CODECS",
    "EncodingInfo",
    "encoding_info",
    "image_to_array",
    "array_to_image",
    "compressed_to_array",
    "message_to_gray",
    "array_to_compressed",
    "opencv_encoding",
    "to_gray",
]


@dataclass(frozen=True)
class EncodingInfo:
    """What one image encoding means for the array: element type and channel count.

    ``dtype`` is in native byte order; ``order`` names the channels
    (``"bgr"``, ``"rgba"``, ``"mono"``) or is ``""`` for the generic
    ``NxxCn`` encodings, whose channels have no colour meaning.
    """

    name: str
    dtype: np.dtype
    channels: int
    order: str


#: Colour and grey encodings: name -> (numpy type, channel order).
_NAMED = {
    f"{order}{bits}": (np.dtype(f"u{bits // 8}"), order)
    for order in ("mono", "bgr", "rgb", "bgra", "rgba")
    for bits in (8, 16)
}
#: Depth prefixes of the generic encodings (``8UC3`` etc.).
_GENERIC_DEPTHS: dict[str, np.dtype] = {
    "8U": np.dtype(np.uint8),
    "8S": np.dtype(np.int8),
    "16U": np.dtype(np.uint16),
    "16S": np.dtype(np.int16),
    "32S": np.dtype(np.int32),
    "32F": np.dtype(np.float32),
    "64F": np.dtype(np.float64),
}
_GENERIC = re.compile(r"^(8U|8S|16U|16S|32S|32F|64F)C([1-9][0-9]*)$")

#: Codecs of ``CompressedImage.format`` -> file extension given to ``cv2.imencode``.
COMPRESSED_CODECS = {"jpeg": ".jpg", "jpg": ".jpg", "png": ".png"}

#: ``cv2.cvtColor`` code turning an encoding's channel order into grey.
_TO_GRAY = {
    "bgr": cv2.COLOR_BGR2GRAY,
    "rgb": cv2.COLOR_RGB2GRAY,
    "bgra": cv2.COLOR_BGRA2GRAY,
    "rgba": cv2.COLOR_RGBA2GRAY,
}


def encoding_info(encoding: str) -> EncodingInfo:
    """Element type and channel count of ``encoding``; MessageFormatError if unknown."""
    if encoding in _NAMED:
        dtype, order = _NAMED[encoding]
        return EncodingInfo(encoding, dtype, 1 if order == "mono" else len(order), order)
    match = _GENERIC.match(encoding)
    if match is None:
        raise MessageFormatError(
            f"unknown image encoding {encoding!r}; known: {sorted(_NAMED)} and {{8U,8S,16U,16S,32S,32F,64F}}C<n>"
        )
    return EncodingInfo(encoding, _GENERIC_DEPTHS[match.group(1)], int(match.group(2)), "")


def image_to_array(msg: Image) -> np.ndarray:
    """Pixels of ``msg`` as an array of shape ``(h, w)`` or ``(h, w, c)``.

    Zero-copy: the result is a (writable) view on ``msg.data`` whenever the
    data are in native byte order, padded rows (``step`` larger than a row)
    included; writing to it changes the message.  It copies only when
    ``is_bigendian`` differs from the machine's order for a multi-byte type.

    Raises MessageFormatError for an unknown encoding, zero width or height,
    a ``step`` smaller than one row, or ``len(data) != step * height``.
    """
    info = encoding_info(msg.encoding)
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if height <= 0 or width <= 0:
        raise MessageFormatError(f"image size must be positive, got {width}x{height} ({msg.encoding})")
    row_bytes = width * info.channels * info.dtype.itemsize
    if step < row_bytes:
        raise MessageFormatError(
            f"step {step} is smaller than one row of {width} {msg.encoding} pixels ({row_bytes} bytes)"
        )
    if len(msg.data) != step * height:
        raise MessageFormatError(
            f"image data has {len(msg.data)} bytes, expected step*height = {step}*{height} = {step * height}"
        )
    big = bool(msg.is_bigendian) and info.dtype.itemsize > 1
    dtype = info.dtype.newbyteorder(">" if big else "<") if info.dtype.itemsize > 1 else info.dtype
    shape: tuple[int, ...] = (height, width)
    strides: tuple[int, ...] = (step, info.channels * info.dtype.itemsize)
    if info.channels > 1:
        shape += (info.channels,)
        strides += (info.dtype.itemsize,)
    pixels: np.ndarray = np.ndarray(shape, dtype=dtype, buffer=_buffer(msg.data), strides=strides)
    return pixels if dtype.isnative else pixels.astype(info.dtype)


def array_to_image(array: np.ndarray, encoding: str, header: Header | None = None) -> Image:
    """An ``Image`` holding a copy of ``array`` (inverse of :func:`image_to_array`).

    ``array`` must have the element type of ``encoding`` and shape ``(h, w)``
    (or ``(h, w, 1)``) for one channel, ``(h, w, c)`` for ``c`` channels.
    The message is packed (``step = w * c * itemsize``), little-endian
    (``is_bigendian = 0``) and carries ``header`` (a default header if None).

    Raises InputError when the array does not match the encoding or is empty,
    MessageFormatError for an unknown encoding.
    """
    info = encoding_info(encoding)
    pixels = np.asarray(array)
    if pixels.ndim not in (2, 3):
        raise InputError(f"image array must have 2 or 3 dimensions, got shape {pixels.shape}")
    channels = 1 if pixels.ndim == 2 else pixels.shape[2]
    if channels != info.channels:
        raise InputError(f"{encoding} has {info.channels} channel(s), array of shape {pixels.shape} has {channels}")
    if pixels.dtype.newbyteorder("=") != info.dtype.newbyteorder("="):
        raise InputError(f"{encoding} holds {info.dtype.name}, array is {pixels.dtype.name}")
    height, width = pixels.shape[:2]
    if height == 0 or width == 0:
        raise InputError(f"image array is empty, shape {pixels.shape}")
    packed = np.ascontiguousarray(pixels, dtype=info.dtype.newbyteorder("<"))
    msg = Image(
        height=height,
        width=width,
        encoding=encoding,
        is_bigendian=0,
        step=width * info.channels * info.dtype.itemsize,
    )
    msg.data = _bytes_array(packed)
    if header is not None:
        msg.header = header
    return msg


def compressed_to_array(msg: CompressedImage) -> np.ndarray:
    """Decode a JPEG or PNG ``CompressedImage`` (always a copy).

    Returns the pixels as OpenCV decodes them: ``(h, w)`` grey, ``(h, w, 3)``
    BGR or ``(h, w, 4)`` BGRA, uint8 or uint16 (16-bit PNG);
    :func:`opencv_encoding` names the result's encoding.  The original
    encoding in ``format`` (e.g. ``rgb8`` in ``"rgb8; jpeg compressed bgr8"``)
    is not restored: ``image_transport`` stores colour as BGR.  EXIF
    orientation is ignored (pixels come out as stored).

    Raises MessageFormatError for an unknown format or undecodable data.
    """
    _codec_of(msg.format)
    data = _buffer(msg.data)
    pixels = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) if len(data) else None
    if pixels is None:
        raise MessageFormatError(f"cannot decode {len(data)} bytes of compressed image data (format {msg.format!r})")
    return pixels


def array_to_compressed(array: np.ndarray, fmt: str = "png", header: Header | None = None) -> CompressedImage:
    """Encode ``array`` (grey, BGR or BGRA as OpenCV expects) as ``fmt`` (``png`` or ``jpeg``).

    JPEG takes uint8 grey or BGR (quality: OpenCV's default 95, lossy);
    PNG also uint16 and BGRA (lossless).  ``format`` is written as
    ``image_transport`` does, e.g. ``"bgr8; jpeg compressed bgr8"``.

    Raises InputError for an unknown codec or an array the codec cannot hold.
    """
    codec = fmt.strip().lower()
    if codec not in COMPRESSED_CODECS:
        raise InputError(f"unknown compression format {fmt!r}; known: {sorted(COMPRESSED_CODECS)}")
    pixels = np.asarray(array)
    encoding = opencv_encoding(pixels)
    if codec != "png" and (pixels.dtype != np.uint8 or encoding.startswith("bgra")):
        raise InputError(f"{codec} holds 8-bit grey or BGR images, not {encoding}")
    ok, encoded = cv2.imencode(COMPRESSED_CODECS[codec], pixels)
    if not ok:
        raise InputError(f"OpenCV could not encode a {encoding} array of shape {pixels.shape} as {codec}")
    codec_name = "jpeg" if codec == "jpg" else codec
    msg = CompressedImage(format=f"{encoding}; {codec_name} compressed {encoding}")
    msg.data = _bytes_array(encoded)
    if header is not None:
        msg.header = header
    return msg


def opencv_encoding(array: np.ndarray) -> str:
    """Encoding name of an OpenCV-ordered array: ``mono8/16``, ``bgr8/16``, ``bgra8/16``.

    Raises InputError for arrays that are not uint8/uint16 with 1, 3 or 4 channels.
    """
    pixels = np.asarray(array)
    bits = {np.dtype(np.uint8): 8, np.dtype(np.uint16): 16}.get(pixels.dtype.newbyteorder("="))
    channels = 1 if pixels.ndim == 2 else (pixels.shape[2] if pixels.ndim == 3 else 0)
    names = {1: "mono", 3: "bgr", 4: "bgra"}
    if bits is None or channels not in names or pixels.size == 0:
        raise InputError(
            f"not an OpenCV image: shape {pixels.shape}, dtype {pixels.dtype} (need uint8/uint16, 1, 3 or 4 channels)"
        )
    return f"{names[channels]}{bits}"


def message_to_gray(msg: Image | CompressedImage) -> np.ndarray:
    """The grey pixels (uint8 or uint16) of an ``Image`` or a ``CompressedImage`` (see :func:`to_gray`)."""
    if isinstance(msg, CompressedImage):
        pixels = compressed_to_array(msg)
        return to_gray(pixels, opencv_encoding(pixels))
    return to_gray(image_to_array(msg), msg.encoding)


def to_gray(array: np.ndarray, encoding: str) -> np.ndarray:
    """Single-channel uint8 or uint16 image for the detector.

    Grey input (``mono8``, ``mono16``, ``8UC1``, ``16UC1``) is returned as is
    (no copy).  Colour is converted with OpenCV's weights
    ``Y = 0.299 R + 0.587 G + 0.114 B`` (rounded), using the channel order of
    the encoding; the generic ``8UC3/8UC4/16UC3/16UC4`` are taken as BGR(A),
    OpenCV's order.  The depth is kept (8-bit in, 8-bit out).

    Raises MessageFormatError for an encoding with no grey meaning (signed or
    float types, 2 or more than 4 channels), InputError when ``array`` does
    not match ``encoding``.
    """
    info = encoding_info(encoding)
    pixels = np.asarray(array)
    if info.dtype not in (np.dtype(np.uint8), np.dtype(np.uint16)) or info.channels not in (1, 3, 4):
        raise MessageFormatError(f"cannot make a grey image from {encoding} (need 8/16-bit unsigned, 1, 3 or 4 channels)")
    channels = 1 if pixels.ndim == 2 else (pixels.shape[2] if pixels.ndim == 3 else -1)
    if channels != info.channels or pixels.dtype.newbyteorder("=") != info.dtype:
        raise InputError(f"array of shape {pixels.shape} and dtype {pixels.dtype} is not {encoding}")
    if info.channels == 1:
        grey = pixels if pixels.ndim == 2 else pixels[:, :, 0]
        return grey.astype(info.dtype, copy=False)
    order = info.order or ("bgr" if info.channels == 3 else "bgra")
    return cv2.cvtColor(pixels.astype(info.dtype, copy=False), _TO_GRAY[order])


def _codec_of(fmt: str) -> str:
    """The codec named by a ``CompressedImage.format`` string (``"jpeg"`` or ``"png"``)."""
    text = fmt.strip().lower()
    if ";" in text:
        # "<encoding>; <codec> compressed [<target>]" as image_transport writes it.
        words = text.split(";", 1)[1].split()
        codec = words[0] if len(words) >= 2 and words[1] == "compressed" else ""
    else:
        codec = text
    if codec not in COMPRESSED_CODECS:
        raise MessageFormatError(
            f"unknown compressed image format {fmt!r}; known codecs: {sorted(COMPRESSED_CODECS)}"
        )
    return codec


def _buffer(data: Any) -> bytes | bytearray | memoryview | _array.array | np.ndarray:
    """A buffer-protocol object for a message's byte field (array.array, bytes or a list)."""
    if isinstance(data, (bytes, bytearray, memoryview, _array.array, np.ndarray)):
        return data
    return bytes(data)


def _bytes_array(pixels: np.ndarray) -> _array.array:
    """``array('B')`` holding the bytes of a contiguous array: one copy, no per-byte check."""
    out = _array.array("B")
    out.frombytes(np.ascontiguousarray(pixels).reshape(-1).view(np.uint8).data)
    return out
