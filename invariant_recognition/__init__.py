"""invariant_recognition: object recognition and pose from invariant descriptors.

The core of this package (every module here except ``nodes/`` and ``cli/``)
uses only numpy and OpenCV: arrays in, arrays and dataclasses out.  ROS
message layouts live in the sibling package ``msg_adapters``; the rclpy nodes
in ``invariant_recognition.nodes`` and the command line in
``invariant_recognition.cli`` are thin glue over both.
"""

__all__ = ["__version__"]

__version__ = "0.1.0"
