"""The ``pipeline`` executable: all four nodes in one process on one executor.

``conic_detector``, ``invariant_descriptor``, ``model_base`` and
``recognizer`` are created as their own executables create them (same
names, topics, services and parameters), and spun together by one thread
(:func:`~._node_base.make_executor`'s executor: rclpy's
SingleThreadedExecutor by default): the stages' work runs on their own
worker threads, and rclpy 7's
multi-threaded executor costs CPU on every wake-up (see :mod:`.recognizer`).
Give per-node parameters
with a parameters file (``--ros-args --params-file p.yaml``, one section per
node name); a ``-p name:=value`` applies to every node that declares it.

rclpy has no intra-process transport, so inside the process the stages do
not talk over topics: the detector hands each frame's conics and edgels to
the descriptor node, which hands them on with the descriptors to the
recognizer (:class:`~._direct.DirectFrame` on the nodes' worker queues), and
the recognizer looks up in the model-base node directly
(:meth:`~.model_base.ModelBaseNode.lookup`).  Nothing is serialised
between the stages; ``conics`` and ``descriptors`` are published only while
someone outside subscribes (``~/edges`` and the debug images, as always,
only while watched), and ``~/lookup`` and the other services still answer
other clients.  The detector alone reads ``camera_info`` (it hands each
frame's on with it).  ``make_pipeline(direct=False)`` builds the nodes
linked by topics instead, exactly as the separate processes are.
"""

from __future__ import annotations

from rclpy.node import Node

from ._node_base import main_of
from .conic_detector import ConicDetectorNode
from .invariant_descriptor import InvariantDescriptorNode
from .model_base import ModelBaseNode
from .recognizer import RecognizerNode

__all__ = ["make_pipeline", "main"]


def make_pipeline(direct: bool = True, **kwargs) -> list[Node]:
    """The four nodes of the pipeline (``kwargs`` go to each ``rclpy.node.Node``).

    ``direct``: the stages hand each other their results in the process
    (see the module docstring); False: they are linked by topics.
    """
    models = ModelBaseNode(**kwargs)
    if not direct:
        return [models, ConicDetectorNode(**kwargs), InvariantDescriptorNode(**kwargs), RecognizerNode(**kwargs)]
    recognizer = RecognizerNode(direct=True, models=models, **kwargs)
    descriptor = InvariantDescriptorNode(downstream=recognizer.accept, **kwargs)
    # Upstream first: nodes are destroyed in this order, so a stage never hands a
    # frame to a destroyed one, and the model base goes last.
    return [ConicDetectorNode(downstream=descriptor.accept, **kwargs), descriptor, recognizer, models]


#: ``ros2 run invariant_recognition pipeline``.
main = main_of(make_pipeline)


if __name__ == "__main__":
    import sys

    sys.exit(main())
