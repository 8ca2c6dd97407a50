"""rclpy glue: the package's nodes and the reusable ROS-side pieces they are built from.

Everything here may import rclpy and message types; the algorithms stay in
the core and message layouts in ``msg_adapters``.  Modules: ``params``
(declared parameters), ``stats`` and ``sync`` (helpers without ROS),
``bag_player`` (:class:`~invariant_recognition.nodes.bag_player.BagPlayer`)
and ``bag_recorder`` (:class:`~invariant_recognition.nodes.bag_recorder.BagRecorder`).
"""

__all__: list[str] = []
