"""A frame handed from stage to stage inside the one-process ``pipeline``, without messages.

rclpy has no intra-process transport: nodes in one process that talk over
topics still serialise every message and parse it again.  In the
``pipeline`` executable the detector hands each frame's conics and edgels
to the descriptor node, which adds the descriptors and hands the frame to
the recognizer, as :class:`DirectFrame` objects on the nodes' worker
queues; the topics are still published for anyone outside who subscribes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sensor_msgs.msg import CameraInfo
from std_msgs.msg import Header

from ..invariants.descriptor import Descriptor
from ..detection.edges import Edgels
from ..detection.detector import FittedConic

__all__ = ["DirectFrame"]


@dataclass(frozen=True)
class DirectFrame:
    """One frame's results so far: its image's header and camera_info, the conics, the edgels
    they were found in (None without conics), after the descriptor stage the descriptors, and
    the grey image (for the 3-D objects' conics, refined on it)."""

    header: Header
    camera_info: CameraInfo
    conics: list[FittedConic]
    edgels: Edgels | None
    descriptors: list[Descriptor] | None = None
    image: np.ndarray | None = None
