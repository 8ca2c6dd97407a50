"""point_recognizer node: the point-set models of the model base recognised in frames of features."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String

from _node_rig import Rig, fast_diagnostics, header
from invariant_recognition.modelbase import ModelBase
from invariant_recognition.nodes.model_base import ModelBaseNode
from invariant_recognition.nodes.point_recognizer import PointRecognizerNode
from invariant_recognition.render.point_views import random_rotations, view_points
from invariant_recognition.shape.acquire import acquire_point_set
from msg_adapters.detections import parse_detections
from msg_adapters.pointcloud import pointcloud2_to_structured, structured_to_pointcloud2
from msg_adapters.points import points_to_pointcloud2

NODE = "/point_recognizer"
SHAPES = {f"set{k}": np.random.default_rng(k).uniform(0, 1, (7, 3)) for k in range(1, 4)}


def _view(shape: np.ndarray, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return view_points(shape, random_rotations(rng, 1), 4.0, projection="weak_perspective", noise_px=0.2, rng=rng).tracks[0]


@pytest.fixture
def rig(ros_env, tmp_path) -> Iterator[Rig]:
    database = tmp_path / "models.sqlite"
    with ModelBase.open(database, writable=True) as base:
        for k, (label, shape) in enumerate(SHAPES.items()):
            rng = np.random.default_rng(50 + k)
            tracks = view_points(shape, random_rotations(rng, 10), 4.0, projection="weak_perspective").tracks
            base.add(acquire_point_set(tracks, label, basis=[0, 1, 2, 3]))
    rig = Rig(lambda ctx: [PointRecognizerNode(context=ctx, parameter_overrides=fast_diagnostics()),
                           ModelBaseNode(context=ctx, parameter_overrides=[Parameter("database", value=str(database))])])
    rig.listen("/point_recognizer/detections", String)
    rig.wait_subscribed("/point_recognizer/detections")
    rig.wait_counter(NODE, "models.read")
    yield rig
    rig.close()


def _send(rig: Rig, msg: PointCloud2, count: int) -> dict:
    """Publish until a detections message for it arrives (sensor-data QoS may drop one after discovery)."""
    for _ in range(20):
        rig.publish("/features", msg)
        try:
            rig.wait_for(lambda: len(rig.messages("/point_recognizer/detections")) >= count, "detections", timeout=1.0)
            break
        except AssertionError:
            continue
    return parse_detections(rig.messages("/point_recognizer/detections")[count - 1])


def test_a_stored_model_is_recognised_with_its_correspondences(rig: Rig) -> None:
    rng = np.random.default_rng(9)
    points = np.concatenate([_view(SHAPES["set2"], 5), rng.uniform(100, 540, (3, 2))])
    order = rng.permutation(len(points))
    where = np.argsort(order)
    answer = _send(rig, points_to_pointcloud2(header(77), np.arange(len(points)), points[order]), 1)
    assert answer["stamp"]["nanosec"] == 77
    (detection,) = [d for d in answer["detections"] if d["label"] == "set2"]
    assert detection["kind"] == "point_set" and detection["pose"] is None and detection["score"] == 1.0
    assert detection["basis"] == [int(where[p]) for p in range(4)]
    assert sorted(map(tuple, detection["matches"])) == [(p, int(where[p])) for p in range(4, 7)]
    assert all(d["label"] == "set2" for d in answer["detections"])


def test_a_frame_of_clutter_gives_an_empty_list(rig: Rig) -> None:
    points = np.random.default_rng(3).uniform(100, 540, (9, 2))
    answer = _send(rig, points_to_pointcloud2(header(5), np.arange(9), points), 1)
    assert answer["detections"] == []


def test_a_features_cloud_with_nan_is_dropped_and_the_node_goes_on(rig: Rig) -> None:
    table = pointcloud2_to_structured(points_to_pointcloud2(None, np.arange(7), _view(SHAPES["set1"], 2))).copy()
    table["y"][0] = np.nan
    rig.publish("/features", structured_to_pointcloud2(table, header(1)))
    assert rig.wait_reason(NODE, "search.MessageFormatError", "non-finite position")
    answer = _send(rig, points_to_pointcloud2(header(2), np.arange(7), _view(SHAPES["set1"], 2)), 1)
    assert [d["label"] for d in answer["detections"]] == ["set1"]


def test_more_features_than_max_points_are_cut_with_a_note(rig: Rig) -> None:
    points = np.random.default_rng(3).uniform(100, 540, (20, 2))
    _send(rig, points_to_pointcloud2(header(5), np.arange(20), points), 1)
    assert rig.wait_reason(NODE, "too_many_points", "searched the first 12 of 20 features")
