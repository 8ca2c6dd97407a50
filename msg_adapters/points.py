"""Point-set clouds: tracked features in, the invariant shape out (``sensor_msgs/PointCloud2``).

``features`` — one row per tracked image feature: ``x``, ``y`` (float32:
pixels, pixel centres at integer coordinates), ``z`` (float32, 0, so viewers
can draw it), ``id`` (uint32: the feature's track id, the same in every frame
that follows it).

``~/shape`` — one row per point of the learned set: ``x``, ``y``, ``z``
(float32: the Cartesian shape ``Q b``, in units of the first basis
vector's length: the first basis point is at ``(1, 0, 0)``), ``id``
(uint32: the feature's track id).
"""

from __future__ import annotations

import numpy as np
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header

from invariant_recognition.errors import MessageFormatError

from .pointcloud import check_fields, pointcloud2_to_structured, structured_to_pointcloud2

__all__ = ["POINT_DTYPE", "points_to_pointcloud2", "pointcloud2_to_points"]

#: Row layout of both clouds.
POINT_DTYPE = np.dtype([("x", np.float32), ("y", np.float32), ("z", np.float32), ("id", np.uint32)])


def points_to_pointcloud2(header: Header | None, ids: np.ndarray, positions: np.ndarray) -> PointCloud2:
    """A cloud of ``ids`` ``(n,)`` at ``positions`` ``(n, 2)`` (features, ``z`` = 0) or ``(n, 3)`` (a shape)."""
    values = np.asarray(positions, dtype=np.float64)
    table = np.zeros(len(values), dtype=POINT_DTYPE)
    table["x"], table["y"] = values[:, 0], values[:, 1]
    if values.shape[1] == 3:
        table["z"] = values[:, 2]
    table["id"] = np.asarray(ids, dtype=np.int64)
    return structured_to_pointcloud2(table, header)


def pointcloud2_to_points(msg: PointCloud2) -> tuple[np.ndarray, np.ndarray]:
    """``(ids, positions)`` of a ``features`` cloud: int64 ``(n,)`` and float64 ``(n, 2)``.

    Raises MessageFormatError for missing fields, non-finite positions or an id given twice.
    """
    table = pointcloud2_to_structured(msg)
    check_fields(table, POINT_DTYPE, ("x", "y", "id"), "features")
    positions = np.stack([table["x"], table["y"]], axis=1).astype(np.float64) if len(table) else np.zeros((0, 2))
    if not np.isfinite(positions).all():
        raise MessageFormatError("features cloud has a non-finite position")
    ids = np.asarray(table["id"], dtype=np.int64) if len(table) else np.zeros(0, np.int64)
    if len(np.unique(ids)) != len(ids):
        raise MessageFormatError("features cloud gives one id twice")
    return ids, positions
