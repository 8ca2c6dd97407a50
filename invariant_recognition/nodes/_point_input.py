"""The input of the point-set nodes: tracked features (``PointCloud2``) or images, by their ``input`` parameter.

Both nodes subscribe, with sensor-data QoS, either ``features``
(:mod:`msg_adapters.points`) or ``image`` (``image/compressed`` with
``image_transport:=compressed``), and turn an image into 8-bit grey for
OpenCV's corner detectors (16-bit images scaled by their largest value).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeAlias, Union

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import CompressedImage, Image, PointCloud2

from msg_adapters.image import message_to_gray

from ._node_base import image_topic, input_qos, overrides, subscription_events

__all__ = ["PointInput", "subscribe_point_input", "grey_uint8"]

#: What the point-set nodes receive.
PointInput: TypeAlias = Union[Image, CompressedImage, PointCloud2]


def subscribe_point_input(node: Node, source: str, transport: str, callback: Callable[[PointInput], None]) -> None:
    """Subscribe ``callback`` to ``features`` (``source == "features"``) or to the images of ``transport``."""
    if source == "image":
        node.create_subscription(CompressedImage if transport == "compressed" else Image, image_topic(node, transport),
                                 callback, input_qos(), qos_overriding_options=overrides(),
                                 event_callbacks=subscription_events())
    else:
        node.create_subscription(PointCloud2, "features", callback, input_qos(), qos_overriding_options=overrides(),
                                 event_callbacks=subscription_events())


def grey_uint8(msg: Image | CompressedImage) -> np.ndarray:
    """The message's image as 8-bit grey."""
    grey = message_to_gray(msg)
    if grey.dtype != np.uint8:
        grey = (grey.astype(np.float64) * (255.0 / max(float(grey.max()), 1.0))).astype(np.uint8)
    return grey
