"""``descriptors`` as ``sensor_msgs/PointCloud2``: one row per invariant descriptor.

Under the image's header; row ``k`` is the frame's descriptor ``k``
(:class:`invariant_recognition.invariants.descriptor.Descriptor`):

==========  ==========  ==================================================
field       type        meaning
==========  ==========  ==================================================
x, y, z     float32     display position, px (mean of the features'
                        centres; z = 0; NaN when unknown), for viewers
kind        uint8       :class:`~invariant_recognition.invariants.descriptor.DescriptorKind`:
                        1 conic pair, 2 five points, 3 cross ratio
n_features  uint8       how many entries of ``features`` are used
n_values    uint8       how many entries of ``values``/``sigmas`` are used
features    uint32×5    indices of the features (for conic pairs: rows of
                        the frame's ``conics`` cloud); unused: 2³²−1
values      float64×4   the invariants (conic pair: ``I1, I2, S1, S2`` with
                        ``det C = 1``, dimensionless); unused: NaN
sigmas      float64×4   their first-order standard deviations (same
                        units); NaN where unknown or unused
==========  ==========  ==================================================

Used ``values`` must be finite; ``kind`` and the counts must agree
(conic pair: 2 features, 4 values).  Bad rows raise
:class:`~invariant_recognition.errors.MessageFormatError` naming the row.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import cast

import numpy as np
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header

from invariant_recognition.invariants.descriptor import MAX_FEATURES, MAX_VALUES, Descriptor, DescriptorKind
from invariant_recognition.errors import InvariantRecognitionError, MessageFormatError

from .pointcloud import CloudMessage, check_fields, pointcloud2_to_structured, structured_to_cloud_bytes, structured_to_pointcloud2

__all__ = ["DESCRIPTOR_DTYPE", "UNUSED_FEATURE", "descriptors_to_pointcloud2", "descriptors_to_cloud_bytes",
           "pointcloud2_to_descriptors"]

#: Row layout of ``descriptors``.
DESCRIPTOR_DTYPE = np.dtype([
    ("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
    ("kind", "u1"), ("n_features", "u1"), ("n_values", "u1"),
    ("features", "<u4", (MAX_FEATURES,)),
    ("values", "<f8", (MAX_VALUES,)),
    ("sigmas", "<f8", (MAX_VALUES,)),
])

#: Value of an unused ``features`` entry.
UNUSED_FEATURE = 2**32 - 1

_REQUIRED = ("kind", "n_features", "n_values", "features", "values", "sigmas")


def descriptors_to_pointcloud2(header: Header | None, descriptors: Sequence[Descriptor]) -> PointCloud2:
    """The ``descriptors`` cloud of a frame's descriptors, in their order."""
    return structured_to_pointcloud2(_descriptors_table(descriptors), header)


def descriptors_to_cloud_bytes(header: Header | None, descriptors: Sequence[Descriptor]) -> bytes:
    """The serialised ``descriptors`` cloud of :func:`descriptors_to_pointcloud2`, for a publisher to send as it is."""
    return structured_to_cloud_bytes(_descriptors_table(descriptors), header)


def _descriptors_table(descriptors: Sequence[Descriptor]) -> np.ndarray:
    """The table of :func:`descriptors_to_pointcloud2`."""
    table = np.zeros(len(descriptors), dtype=DESCRIPTOR_DTYPE)
    table["features"] = UNUSED_FEATURE
    table["values"] = math.nan
    table["sigmas"] = math.nan
    if not descriptors:
        return table
    # Column by column (row by row costs ~4 us a descriptor: 0.65 ms for 171).
    table["x"], table["y"] = np.array([d.position for d in descriptors], dtype=float).reshape(-1, 2).T
    table["kind"] = [int(d.kind) for d in descriptors]
    table["n_features"] = [len(d.features) for d in descriptors]
    table["n_values"] = [len(d.values) for d in descriptors]
    # The rows of one shape (a frame's descriptors are usually all conic pairs) at once.
    shapes: dict[tuple[int, int, int], list[int]] = {}
    for k, d in enumerate(descriptors):
        shapes.setdefault((len(d.features), len(d.values), len(d.sigmas)), []).append(k)
    for (n_features, n_values, n_sigmas), rows in shapes.items():
        chosen = [descriptors[k] for k in rows]
        if n_features:
            table["features"][rows, :n_features] = [d.features for d in chosen]
        if n_values:
            table["values"][rows, :n_values] = [d.values for d in chosen]
        if n_sigmas:
            table["sigmas"][rows, :n_sigmas] = [d.sigmas for d in chosen]
    return table


def pointcloud2_to_descriptors(msg: CloudMessage) -> list[Descriptor]:
    """The descriptors of a ``descriptors`` cloud; MessageFormatError naming the bad row."""
    table = pointcloud2_to_structured(msg)
    names = check_fields(table, DESCRIPTOR_DTYPE, _REQUIRED, "descriptors")
    has_position = "x" in names and "y" in names
    # Whole columns to Python lists once: indexing the structured rows one by
    # one costs ~10 us a row (170 rows: 2 ms a frame).
    counts = zip(table["n_features"].tolist(), table["n_values"].tolist())
    columns = (table["kind"].tolist(), table["features"].tolist(), table["values"].astype(float).tolist(),
               table["sigmas"].astype(float).tolist())
    positions = (zip(table["x"].astype(float).tolist(), table["y"].astype(float).tolist()) if has_position
                 else itertools.repeat((math.nan, math.nan)))
    # The first row of each (kind, counts) is checked by Descriptor itself; the others of that
    # shape are made without its checks (Descriptor.from_checked), which depend only on the
    # shape apart from the finite values checked here and the indices, unsigned in the cloud:
    # its constructor costs ~3 us a row, 0.5 ms for a frame's 170.
    out: list[Descriptor | None] = []
    same: dict[tuple[int, int, int], tuple[DescriptorKind, list]] = {}  # shape -> (kind, rows of its other rows)
    for k, ((n_features, n_values), kind, features, values, sigmas, position) in enumerate(
            zip(counts, *columns, positions)):
        if n_features > MAX_FEATURES or n_values > MAX_VALUES:
            raise MessageFormatError(f"descriptors row {k} claims {n_features} features and {n_values} values")
        values = tuple(values[:n_values])
        if not all(map(math.isfinite, values)):
            raise MessageFormatError(f"descriptors row {k} has non-finite invariant values {list(values)}")
        fields = (tuple(features[:n_features]), values, tuple(sigmas[:n_values]), tuple(position))
        shape = (kind, n_features, n_values)
        if shape not in same:
            try:
                first = Descriptor(DescriptorKind(kind), *fields)
            except (ValueError, InvariantRecognitionError) as exc:
                raise MessageFormatError(f"descriptors row {k}: {exc}") from None
            same[shape] = (first.kind, [])
            out.append(first)
        else:
            same[shape][1].append((k, fields))
            out.append(None)
    for kind, rows in same.values():
        if rows:
            made = Descriptor.from_checked(kind, *(list(column) for column in zip(*(f for _, f in rows))))
            for (k, _), desc in zip(rows, made):
                out[k] = desc
    return cast("list[Descriptor]", out)  # every None was filled in just above
