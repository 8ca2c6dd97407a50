"""msg_adapters: the only code that knows ROS message layouts.

Converts between ROS 2 messages and the core types of
``invariant_recognition`` (ndarrays, :class:`~invariant_recognition.camera.Intrinsics`,
structured arrays), and reads and writes rosbag2-compatible MCAP bags.
Imports go one way: this package may import the core, never the reverse.
"""
