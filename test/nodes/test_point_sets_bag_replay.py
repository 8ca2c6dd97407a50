"""A bag of a turning object replayed into shape_acquisition, stored, then recognised by point_recognizer."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.srv import AddDiagnostics
from rclpy.parameter import Parameter
from std_msgs.msg import String

from _node_rig import Rig, call_answered, fast_diagnostics, header
from invariant_recognition.modelbase import ModelBase
from invariant_recognition.nodes.bag_player import BagPlayer, PlayOptions
from invariant_recognition.nodes.model_base import ModelBaseNode
from invariant_recognition.nodes.point_recognizer import PointRecognizerNode
from invariant_recognition.nodes.shape_acquisition import ShapeAcquisitionNode
from invariant_recognition.render.point_views import draw_points, turntable, view_points
from msg_adapters.bag import BagReader, BagWriter
from msg_adapters.detections import parse_detections
from msg_adapters.image import array_to_image

CUBE = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
OBJECT = np.concatenate([CUBE, [[0.5, 0.5, 0.0], [0.5, 0.0, 0.5], [0.0, 0.5, 0.5], [0.5, 0.5, 1.0]]])
FRAMES = 24


def _bag(path: Path) -> Path:
    """A 30 Hz bag of the object turning 2 degrees a frame, its corners marked, in 640x480 mono8 images."""
    views = view_points(OBJECT, turntable(FRAMES, 2.0, tilt_deg=20), 30.0, focal_px=5000.0)
    rng = np.random.default_rng(0)
    with BagWriter(path) as bag:
        bag.add_topic("/camera/image_raw", "sensor_msgs/msg/Image")
        for k, positions in enumerate(views.tracks):
            stamp = 1_700_000_000 * 10**9 + k * 33_333_333
            bag.write("/camera/image_raw", array_to_image(draw_points(positions, noise=1.0, rng=rng), "mono8",
                                                          header(stamp)), stamp)
    return path


def _play(rig: Rig, bag: Path) -> None:
    player = rclpy.create_node("player", context=rig.context)
    try:
        options = PlayOptions(rate=0.5, remap={"/camera/image_raw": "/image"}, wait_for_subscribers=1, depth=FRAMES)
        assert BagPlayer(player, BagReader(bag), options).play().published == FRAMES
    finally:
        player.destroy_node()


@pytest.mark.slow
def test_a_model_learned_from_a_bag_is_stored_and_recognised_in_the_same_bag(ros_env, tmp_path) -> None:
    bag = _bag(tmp_path / "turntable.mcap")
    database = tmp_path / "models.sqlite"
    ModelBase.open(database, writable=True).close()
    learn = [*fast_diagnostics(), Parameter("warmup_frames", value=6), Parameter("max_features", value=20),
             Parameter("quality", value=0.1), Parameter("queue_size", value=FRAMES)]
    rig = Rig(lambda ctx: [ShapeAcquisitionNode(context=ctx, parameter_overrides=learn),
                           ModelBaseNode(context=ctx, parameter_overrides=[
                               Parameter("database", value=str(database)), Parameter("allow_writes", value=True)])])
    try:
        _play(rig, bag)
        rig.wait_for(lambda: rig.nodes[0].idle() and rig.nodes[0]._learner.frames >= FRAMES - 2, "the bag's frames",
                     timeout=60.0)
        store = rig.probe.create_client(AddDiagnostics, "/shape_acquisition/store")
        assert store.wait_for_service(timeout_sec=10.0)
        answer = call_answered(store, AddDiagnostics.Request(load_namespace=json.dumps({"version": 1, "label": "cube"})))
        assert answer.success, answer.message
    finally:
        rig.close()
    with ModelBase.open(database) as base:
        _, spec = base.get_point_set("cube")
    assert len(spec.b) >= 9

    recognise = [*fast_diagnostics(), Parameter("input", value="image"), Parameter("quality", value=0.1),
                 Parameter("queue_size", value=FRAMES)]
    rig = Rig(lambda ctx: [PointRecognizerNode(context=ctx, parameter_overrides=recognise),
                           ModelBaseNode(context=ctx, parameter_overrides=[Parameter("database", value=str(database))])])
    try:
        rig.listen("/point_recognizer/detections", String)
        rig.wait_subscribed("/point_recognizer/detections")
        rig.wait_counter("/point_recognizer", "models.read")
        _play(rig, bag)
        rig.wait_for(lambda: len(rig.messages("/point_recognizer/detections")) >= FRAMES - 2, "detections per frame",
                         timeout=60.0)  # a loaded machine recognises slowly; the wait ends as soon as they are in
        answers = [parse_detections(m) for m in rig.messages("/point_recognizer/detections")]
        labels = [[d["label"] for d in a["detections"]] for a in answers]
        assert sum(ls == ["cube"] for ls in labels) >= 0.8 * len(labels), labels
        assert all(set(ls) <= {"cube"} for ls in labels)
    finally:
        rig.close()
