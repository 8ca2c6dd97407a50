"""The rclpy nodes: parameters, QoS, synchronisation, timing and diagnostics around the core.

Each node module exposes its node class and a ``main`` console-script entry
point (``ros2 run invariant_recognition <node>``, or ``python -m
invariant_recognition.nodes.<node>``).  Nodes convert messages through
``msg_adapters`` and call the core; they hold no algorithms.

=======================  ==========================================================
executable               what it does
=======================  ==========================================================
``conic_detector``       ``image`` (or ``image/compressed``) + ``camera_info`` → ``conics``, ``~/edges``,
                         ``~/debug_image``
``invariant_descriptor`` ``conics`` → ``descriptors``
``model_base``           the SQLite library; ``~/lookup``, ``~/add_model``,
                         ``~/remove_model``, ``~/list_models``
``recognizer``           ``descriptors`` + ``conics`` + ``conic_detector/edges`` +
                         ``camera_info`` → ``~/detections``, ``~/poses``,
                         ``~/markers``, ``~/debug_image``
``pipeline``             all four in one process, the stages handing frames on in it
=======================  ==========================================================

(:mod:`.bag_player` and :mod:`.bag_recorder` serve ``invariant-recognition bag play|record``.)

All four are lifecycle nodes that configure and activate themselves
(``autostart``, default true).  To bring the pipeline up in order with a
lifecycle manager, start them with ``autostart:=false`` and activate
``model_base`` (its *configure* opens the database and fails with the
reason if it cannot), then ``recognizer``, ``invariant_descriptor`` and
``conic_detector`` last, so no frame is processed before the stages after
it can take it.  Shared pieces: :mod:`._node_base` (QoS, ``/diagnostics``,
rate-limited reasons, lifecycle gate, main loop), :mod:`._worker` (bounded
per-node work queue), :mod:`._joiner` (the recognizer's stamp join),
:mod:`._model_client` (lookups through the service), and
:mod:`.params`, :mod:`.stats`, :mod:`.sync`.
"""
