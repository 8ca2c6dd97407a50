"""The ``pipeline`` executable: all four nodes in one process on a multi-threaded executor.

``conic_detector``, ``invariant_descriptor``, ``model_base`` and
``recognizer`` are created exactly as their own executables create them
(same names, topics, services and parameters), and spun together on one
:class:`rclpy.executors.MultiThreadedExecutor`.  Give per-node parameters
with a parameters file (``--ros-args --params-file p.yaml``, one section per
node name); a ``-p name:=value`` applies to every node that declares it.
Messages between the nodes still go through the middleware (rclpy has no
intra-process transport), so what is published is what the separate
processes publish.
"""

from __future__ import annotations

import os

from rclpy.node import Node

from ._node_base import main_of
from .conic_detector import ConicDetectorNode
from .invariant_descriptor import InvariantDescriptorNode
from .model_base import ModelBaseNode
from .recognizer import RecognizerNode

__all__ = ["make_pipeline", "main"]


def make_pipeline(**kwargs) -> list[Node]:
    """The four nodes of the pipeline (``kwargs`` go to each ``rclpy.node.Node``)."""
    return [ModelBaseNode(**kwargs), ConicDetectorNode(**kwargs), InvariantDescriptorNode(**kwargs),
            RecognizerNode(**kwargs)]


#: ``ros2 run invariant_recognition pipeline`` (one thread per CPU, at least four).
main = main_of(make_pipeline, threads=max(4, os.cpu_count() or 1))


if __name__ == "__main__":
    import sys

    sys.exit(main())
