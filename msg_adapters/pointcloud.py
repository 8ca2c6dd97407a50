"""Tables as ``sensor_msgs/PointCloud2`` ⇄ numpy structured arrays.

A table is a 1-D structured array, one row per point (for this package: per
conic or per descriptor).  Each named field becomes one ``PointField`` at the
field's byte offset; a sub-array field (``("inv", "f8", (3,))``) becomes one
``PointField`` with ``count = 3``.  Field types are those ``PointField``
knows: int8/uint8/int16/uint16/int32/uint32/float32/float64.

Written clouds are packed as the array is laid out: ``point_step`` is the
dtype's ``itemsize`` (alignment padding included), ``height = 1``,
``width = n``, ``row_step = n * point_step``, little-endian.  Reading accepts
any valid cloud: gaps between fields, ``point_step`` larger than the fields,
padded rows (``row_step > width * point_step``), several rows, big-endian.

Malformed clouds raise :class:`~invariant_recognition.errors.MessageFormatError`;
arrays that cannot be written raise :class:`~invariant_recognition.errors.InputError`.
"""

from __future__ import annotations

import array as _array
from collections.abc import Mapping, Sequence
from functools import lru_cache
from typing import Literal, TypeAlias

import numpy as np
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

from invariant_recognition.errors import InputError, MessageFormatError

from .cloud_cdr import CloudView, cloud_bytes

#: What the readers take: a ``PointCloud2``, or a :class:`~msg_adapters.cloud_cdr.CloudView` of one
#: read from its serialised bytes.
CloudMessage: TypeAlias = "PointCloud2 | CloudView"

__all__ = ["POINTFIELD_DTYPES", "CloudMessage", "structured_to_pointcloud2", "structured_to_cloud_bytes",
           "pointcloud2_to_structured", "check_fields"]

#: ``PointField`` datatype constant -> numpy element type (native byte order).
POINTFIELD_DTYPES: dict[int, np.dtype] = {
    PointField.INT8: np.dtype(np.int8),
    PointField.UINT8: np.dtype(np.uint8),
    PointField.INT16: np.dtype(np.int16),
    PointField.UINT16: np.dtype(np.uint16),
    PointField.INT32: np.dtype(np.int32),
    PointField.UINT32: np.dtype(np.uint32),
    PointField.FLOAT32: np.dtype(np.float32),
    PointField.FLOAT64: np.dtype(np.float64),
}
_DATATYPE_OF = {dtype: code for code, dtype in POINTFIELD_DTYPES.items()}


def structured_to_pointcloud2(array: np.ndarray, header: Header | None = None,
                              is_dense: bool | None = None) -> PointCloud2:
    """A ``PointCloud2`` holding a copy of the table ``array`` (1-D structured).

    ``is_dense``: whether no float field holds NaN or infinity, for a caller
    that knows it from the arrays the table was filled from; None: found
    from the table.  An empty table gives ``width = 0`` and no data (a valid
    cloud).

    Raises InputError when ``array`` is not a 1-D structured array or has a
    field whose type ``PointField`` cannot describe (e.g. uint64, bool, nested
    records, empty sub-arrays).
    """
    table = np.asarray(array)
    if table.dtype.names is None or table.ndim != 1:
        raise InputError(f"a table must be a 1-D structured array, got shape {table.shape} dtype {table.dtype}")
    layout = _layout_of(table.dtype)
    packed = np.ascontiguousarray(table.astype(layout.little, copy=False))
    msg = PointCloud2(
        height=1,
        width=len(packed),
        # New PointField records per message: a cloud's fields may be changed by whoever holds it.
        fields=[PointField(name=name, offset=offset, datatype=code, count=count)
                for name, offset, code, count in layout.fields],
        is_bigendian=False,
        point_step=packed.dtype.itemsize,
        row_step=packed.dtype.itemsize * len(packed),
        is_dense=_is_dense(packed, layout.float_fields) if is_dense is None else bool(is_dense),
    )
    data = _array.array("B")
    data.frombytes(packed.view(np.uint8).data)
    msg.data = data
    if header is not None:
        msg.header = header
    return msg


def structured_to_cloud_bytes(array: np.ndarray, header: Header | None = None, is_dense: bool | None = None) -> bytes:
    """The serialised ``PointCloud2`` that :func:`structured_to_pointcloud2` gives for the same arguments,
    byte for byte as rclpy serialises it (:func:`msg_adapters.cloud_cdr.cloud_bytes`), for a publisher to
    send as it is.  Raises InputError as :func:`structured_to_pointcloud2` does."""
    table = np.asarray(array)
    if table.dtype.names is None or table.ndim != 1:
        raise InputError(f"a table must be a 1-D structured array, got shape {table.shape} dtype {table.dtype}")
    layout = _layout_of(table.dtype)
    packed = np.ascontiguousarray(table.astype(layout.little, copy=False))
    stamp = header.stamp if header is not None else None
    return cloud_bytes(int(stamp.sec) if stamp is not None else 0, int(stamp.nanosec) if stamp is not None else 0,
                       header.frame_id if header is not None else "", layout.fields, len(packed),
                       packed.dtype.itemsize, packed.view(np.uint8).data,
                       _is_dense(packed, layout.float_fields) if is_dense is None else bool(is_dense))


class _Layout:
    """What writing a table of one dtype needs: its little-endian dtype, its ``PointField`` values
    ``(name, offset, datatype, count)`` and the names of its float fields."""

    __slots__ = ("little", "fields", "float_fields")

    def __init__(self, dtype: np.dtype) -> None:
        columns: Mapping[str, tuple] = dtype.fields or {}
        self.little = dtype.newbyteorder("<")
        self.fields = tuple(_point_field(name, *columns[name][:2]) for name in dtype.names or ())
        self.float_fields = tuple(name for name in dtype.names or () if columns[name][0].base.kind == "f")


@lru_cache(maxsize=64)
def _layout_of(dtype: np.dtype) -> _Layout:
    """The :class:`_Layout` of ``dtype`` (a node writes a few dtypes, once per message each)."""
    return _Layout(dtype)


def pointcloud2_to_structured(msg: CloudMessage) -> np.ndarray:
    """The rows of ``msg`` as a 1-D structured array (``height * width`` rows, row-major).

    The dtype has one field per ``PointField`` (a sub-array of shape
    ``(count,)`` when ``count > 1``) at its offset, and ``itemsize =
    point_step``.  Zero-copy (a view on ``msg.data``, read-only for a
    :class:`~msg_adapters.cloud_cdr.CloudView`) when rows are not padded and
    the data are in native byte order; copies otherwise, and always returns
    native byte order.

    Raises MessageFormatError for an unknown datatype, a duplicate or empty
    field name, a count of 0, a field reaching beyond ``point_step``,
    ``row_step < width * point_step``, or ``len(data) != row_step * height``.
    """
    point_step, row_step = int(msg.point_step), int(msg.row_step)
    height, width = int(msg.height), int(msg.width)
    dtype = _read_dtype(tuple((field.name, int(field.offset), int(field.datatype), int(field.count))
                              for field in msg.fields), point_step, bool(msg.is_bigendian))
    if row_step < width * point_step:
        raise MessageFormatError(
            f"row_step {row_step} is smaller than width*point_step = {width}*{point_step} = {width * point_step}"
        )
    if len(msg.data) != row_step * height:
        raise MessageFormatError(
            f"point cloud data has {len(msg.data)} bytes, expected row_step*height = "
            f"{row_step}*{height} = {row_step * height}"
        )
    if height * width == 0:
        return np.zeros(0, dtype=dtype.newbyteorder("="))
    buffer = msg.data if isinstance(msg.data, (bytes, bytearray, memoryview, _array.array)) else bytes(msg.data)
    if row_step == width * point_step:
        rows = np.frombuffer(buffer, dtype=dtype, count=height * width)
    else:
        rows = np.ndarray((height, width), dtype=dtype, buffer=buffer, strides=(row_step, point_step)).reshape(-1)
    return rows if rows.dtype.isnative else rows.astype(dtype.newbyteorder("="))


@lru_cache(maxsize=64)
def _read_dtype(fields: tuple[tuple[str, int, int, int], ...], point_step: int, big_endian: bool) -> np.dtype:
    """The row dtype of a cloud with ``fields`` ``(name, offset, datatype, count)``; MessageFormatError
    when they do not make one (a stream's clouds share a layout, so it is built once)."""
    order: Literal["<", ">"] = ">" if big_endian else "<"
    names: list[str] = []
    formats: list[np.dtype] = []
    offsets: list[int] = []
    for name, offset, datatype, count in fields:
        names.append(_checked_name(name, names))
        formats.append(_field_format(name, offset, datatype, count, point_step, order))
        offsets.append(offset)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step})


def check_fields(table: np.ndarray, layout: np.dtype, required: Sequence[str], what: str) -> tuple[str, ...]:
    """The field names of ``table`` after checking them against the cloud's ``layout``.

    Every name in ``required`` must be there, and every field of ``table``
    that ``layout`` names must have the layout's count (a sub-array shape)
    and a type of its kind: an integer where the layout has one (indices,
    counts, codes), any number where it has a float.  Other fields are
    left alone.  MessageFormatError names the ``what`` cloud and the field.
    """
    names: tuple[str, ...] = table.dtype.names or ()
    missing = [n for n in required if n not in names]
    if missing:
        raise MessageFormatError(f"{what} cloud lacks field(s) {', '.join(missing)}")
    known = layout.names or ()
    for name in names:
        if name not in known:
            continue
        got, want = table.dtype[name], layout[name]
        if got.shape != want.shape:
            raise MessageFormatError(f"{what} cloud field {name!r} has count {int(np.prod(got.shape))}, expected "
                                     f"{int(np.prod(want.shape))}")
        allowed = "iu" if want.base.kind in "iu" else "fiu"
        if got.base.kind not in allowed:
            kind = "an integer" if allowed == "iu" else "a number"
            raise MessageFormatError(f"{what} cloud field {name!r} is of type {got.base}, expected {kind} type "
                                     f"(as {want.base})")
    return names


def _point_field(name: str, dtype: np.dtype, offset: int) -> tuple[str, int, int, int]:
    """``(name, offset, datatype, count)`` of the ``PointField`` describing one field of a table's dtype."""
    base, shape = (dtype.base, dtype.shape) if dtype.subdtype is not None else (dtype, ())
    count = int(np.prod(shape)) if shape else 1
    code = _DATATYPE_OF.get(base.newbyteorder("="))
    if code is None or count == 0:
        raise InputError(
            f"field {name!r} of type {dtype} has no PointField datatype "
            f"(need count >= 1 of {sorted(str(d) for d in _DATATYPE_OF)})"
        )
    return name, int(offset), code, count


def _checked_name(name: str, seen: list[str]) -> str:
    """``name`` if it is a new, non-empty field name; MessageFormatError otherwise."""
    if not name:
        raise MessageFormatError("point cloud has a field with an empty name")
    if name in seen:
        raise MessageFormatError(f"point cloud has a duplicate field name {name!r}")
    return name


def _field_format(name: str, offset: int, datatype: int, count: int, point_step: int,
                  order: Literal["<", ">"]) -> np.dtype:
    """numpy type of one ``PointField`` in byte order ``order``, checked against ``point_step``."""
    base = POINTFIELD_DTYPES.get(datatype)
    if base is None:
        raise MessageFormatError(f"point cloud field {name!r} has unknown datatype {datatype}")
    if count < 1:
        raise MessageFormatError(f"point cloud field {name!r} has count {count}")
    end = offset + base.itemsize * count
    if end > point_step:
        raise MessageFormatError(
            f"point cloud field {name!r} (offset {offset}, {count} x {base.name}) "
            f"ends at byte {end}, beyond point_step {point_step}"
        )
    typed = base.newbyteorder(order) if base.itemsize > 1 else base
    return np.dtype((typed, (count,))) if count > 1 else typed


def _is_dense(table: np.ndarray, float_fields: Sequence[str]) -> bool:
    """True when every float field (``float_fields``) of ``table`` is finite (PointCloud2's ``is_dense``)."""
    return all(np.isfinite(table[name]).all() for name in float_fields)
