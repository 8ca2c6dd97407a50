"""Sample messages for the bag tests: small Image, CameraInfo, String and PointCloud2, a different one per index."""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import CameraInfo, Image, PointCloud2, PointField
from std_msgs.msg import Header, String

__all__ = ["image", "camera_info", "string", "pointcloud", "sample_messages"]


def _header(i: int) -> Header:
    return Header(stamp=Time(sec=1_700_000_000 + i, nanosec=123_456_789), frame_id="camera_optical_frame")


def image(i: int, width: int = 8, height: int = 6) -> Image:
    """A mono8 image whose pixels depend on ``i``."""
    pixels = (np.arange(width * height, dtype=np.uint32) * (i + 3) % 251).astype(np.uint8)
    return Image(header=_header(i), height=height, width=width, encoding="mono8", is_bigendian=0, step=width,
                 data=pixels.tobytes())


def camera_info(i: int) -> CameraInfo:
    msg = CameraInfo(header=_header(i), width=8, height=6, distortion_model="plumb_bob")
    msg.d = [0.1 * i, -0.01, 0.001, 0.0, 0.0002]
    msg.k = [500.0 + i, 0.0, 4.0, 0.0, 501.0, 3.0, 0.0, 0.0, 1.0]
    msg.p = [500.0, 0.0, 4.0, 0.0, 0.0, 501.0, 3.0, 0.0, 0.0, 0.0, 1.0, 0.0]
    return msg


def string(i: int) -> String:
    return String(data=f"message {i}: ünïcode ✓")


def pointcloud(i: int) -> PointCloud2:
    points = np.array([[i, 2.5, -1.0], [0.25, i * 0.5, 3.0]], dtype=np.float32)
    fields = [PointField(name=n, offset=4 * k, datatype=PointField.FLOAT32, count=1) for k, n in enumerate("xyz")]
    return PointCloud2(header=_header(i), height=1, width=2, fields=fields, is_bigendian=False, point_step=12,
                       row_step=24, data=points.tobytes(), is_dense=True)


def sample_messages(n: int = 4) -> list[tuple[str, object, int]]:
    """``(topic, message, log_time_ns)`` rows, 10 ms apart, four topics interleaved."""
    makers = [("/camera/image_raw", image), ("/camera/camera_info", camera_info), ("/chatter", string),
              ("/conics", pointcloud)]
    rows = []
    for i in range(n):
        for k, (topic, make) in enumerate(makers):
            rows.append((topic, make(i), 1_700_000_000_000_000_000 + i * 10_000_000 + k * 1_000))
    return rows
