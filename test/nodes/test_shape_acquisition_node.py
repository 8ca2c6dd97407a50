"""shape_acquisition node: tracked features or images in, the invariant shape out, the model stored on request."""

from __future__ import annotations

import json
from collections.abc import Iterator

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from diagnostic_msgs.srv import AddDiagnostics
from rclpy.parameter import Parameter
from sensor_msgs.msg import PointCloud2

from _node_rig import Rig, call_answered, fast_diagnostics, header, model_base_file
from invariant_recognition.modelbase import ModelBase
from invariant_recognition.nodes.model_base import ModelBaseNode
from invariant_recognition.nodes.shape_acquisition import ShapeAcquisitionNode
from invariant_recognition.render.point_views import draw_points, random_rotations, turntable, view_points
from invariant_recognition.shape.factorization import aligned_rms
from msg_adapters.image import array_to_image
from msg_adapters.pointcloud import pointcloud2_to_structured, structured_to_pointcloud2
from msg_adapters.points import points_to_pointcloud2

NODE = "/shape_acquisition"
POINTS = np.random.default_rng(1).uniform(0, 1, (9, 3))
IDS = np.arange(40, 49)


def _views(count: int, seed: int = 2, noise_px: float = 0.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return view_points(POINTS, random_rotations(rng, count), 4.0, projection="weak_perspective", noise_px=noise_px,
                       rng=rng).tracks


def _shape(msg: PointCloud2) -> tuple[np.ndarray, np.ndarray]:
    table = pointcloud2_to_structured(msg)
    return table["id"].astype(np.int64), np.stack([table["x"], table["y"], table["z"]], axis=1).astype(float)


@pytest.fixture
def rig(ros_env, tmp_path) -> Iterator[Rig]:
    database = model_base_file(tmp_path / "models.sqlite")
    overrides = [*fast_diagnostics(), Parameter("input", value="features"), Parameter("warmup_frames", value=4)]
    rig = Rig(lambda ctx: [ShapeAcquisitionNode(context=ctx, parameter_overrides=overrides),
                           ModelBaseNode(context=ctx, parameter_overrides=[
                               Parameter("database", value=str(database)), Parameter("allow_writes", value=True)])])
    rig.database = database
    rig.listen("/shape_acquisition/shape", PointCloud2)
    rig.wait_subscribed("/shape_acquisition/shape")
    yield rig
    rig.close()


def _received(rig: Rig) -> int:
    node = rig.nodes[0]
    with node._kit.lock:
        return int(node._kit.stats.counters.get("received.input", 0))


def _send(rig: Rig, topic: str, msg) -> None:
    """Publish ``msg`` until the node has received it (sensor-data QoS may drop a message right after discovery),
    then wait for its frame to be processed."""
    before = _received(rig)
    for _ in range(20):
        rig.publish(topic, msg)
        try:
            rig.wait_for(lambda: _received(rig) > before, "the node to receive the frame", timeout=0.5)
            break
        except AssertionError:
            continue
    rig.wait_for(lambda: rig.nodes[0].idle(), "the frame to be processed")


def _feed(rig: Rig, views: np.ndarray, start: int = 1) -> None:
    for k, view in enumerate(views):
        _send(rig, "/features", points_to_pointcloud2(header(start + k), IDS, view))


def test_the_shape_of_the_tracked_points_is_published_after_the_warm_up(rig: Rig) -> None:
    _feed(rig, _views(8))
    shapes = rig.wait_messages("/shape_acquisition/shape", 5)
    ids, shape = _shape(shapes[-1])
    assert list(ids) == list(IDS)
    assert aligned_rms(shape, POINTS) < 1e-5  # float32 in the cloud
    assert shapes[-1].header.stamp.nanosec == 8
    rig.wait_for(lambda: "over 8 views" in _status(rig).message, "B after 8 views on /diagnostics")
    status = _status(rig)
    assert "rigidity residual" in status.message and status.level == DiagnosticStatus.OK


def _status(rig: Rig) -> DiagnosticStatus:
    statuses = [s for a in rig.messages("/diagnostics") for s in a.status if s.name == NODE]
    return statuses[-1] if statuses else DiagnosticStatus()


def test_a_store_request_puts_the_model_in_the_model_base(rig: Rig) -> None:
    _feed(rig, _views(8, noise_px=0.2))
    rig.wait_messages("/shape_acquisition/shape", 5)
    client = rig.probe.create_client(AddDiagnostics, "/shape_acquisition/store")
    assert client.wait_for_service(timeout_sec=10.0)
    response = call_answered(client, AddDiagnostics.Request(load_namespace=json.dumps({"version": 1, "label": "nine"})))
    assert response.success, response.message
    (model_id,) = json.loads(response.message)["model_ids"]
    with ModelBase.open(rig.database) as base:
        found_id, spec = base.get_point_set("nine")
    assert found_id == model_id and sorted(spec.track_points) == list(IDS) and spec.views == 8


def test_a_bad_store_request_is_refused_with_a_reason(rig: Rig) -> None:
    client = rig.probe.create_client(AddDiagnostics, "/shape_acquisition/store")
    assert client.wait_for_service(timeout_sec=10.0)
    response = call_answered(client, AddDiagnostics.Request(load_namespace='{"version": 1}'))
    assert not response.success and "the request is" in json.loads(response.message)["error"]
    response = call_answered(client, AddDiagnostics.Request(load_namespace='{"version": 1, "label": "early"}'))
    assert not response.success and "no model yet" in json.loads(response.message)["error"]


def test_a_features_cloud_with_nan_is_dropped_and_the_node_goes_on(rig: Rig) -> None:
    views = _views(8)
    table = pointcloud2_to_structured(points_to_pointcloud2(None, IDS, views[0])).copy()
    table["x"][3] = np.nan
    rig.publish("/features", structured_to_pointcloud2(table, header(1)))
    assert rig.wait_reason(NODE, "acquisition.MessageFormatError", "non-finite position")
    _feed(rig, views, start=2)
    rig.wait_messages("/shape_acquisition/shape", 5)


def test_a_features_cloud_giving_an_id_twice_is_dropped(rig: Rig) -> None:
    ids = IDS.copy()
    ids[1] = ids[0]
    rig.publish("/features", points_to_pointcloud2(header(1), ids, _views(1)[0]))
    assert rig.wait_reason(NODE, "acquisition.MessageFormatError", "gives one id twice")


def test_a_features_cloud_without_ids_is_dropped(rig: Rig) -> None:
    table = np.zeros(9, dtype=[("x", np.float32), ("y", np.float32)])
    rig.publish("/features", structured_to_pointcloud2(table, header(1)))
    assert rig.wait_reason(NODE, "acquisition.MessageFormatError", "lacks field(s) id")


def test_images_of_a_turning_object_give_its_shape(ros_env) -> None:
    """input:=image: the node follows the saddle marks of rendered frames and learns the object."""
    cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
    points = np.concatenate([cube, [[0.5, 0.5, 0.0], [0.5, 0.0, 0.5], [0.0, 0.5, 0.5], [0.5, 0.5, 1.0]]])
    views = view_points(points, turntable(20, 2.0, tilt_deg=20), 30.0, focal_px=5000.0)
    overrides = [*fast_diagnostics(), Parameter("warmup_frames", value=5), Parameter("max_features", value=20),
                 Parameter("quality", value=0.1)]
    rig = Rig(lambda ctx: [ShapeAcquisitionNode(context=ctx, parameter_overrides=overrides)])
    try:
        rig.listen("/shape_acquisition/shape", PointCloud2)
        rig.listen("/shape_acquisition/features", PointCloud2)
        rig.wait_subscribed("/shape_acquisition/shape")
        rig.wait_for(lambda: rig.nodes[0]._features_pub.get_subscription_count() > 0, "the features subscription")
        rng = np.random.default_rng(0)
        for k, positions in enumerate(views.tracks):
            _send(rig, "/image", array_to_image(draw_points(positions, noise=1.0, rng=rng), "mono8", header(k + 1)))
        ids, shape = _shape(rig.wait_messages("/shape_acquisition/shape", 10)[-1])
        assert len(ids) >= 8
        # Which object point each id is: the mark nearest the id in the first frame it was published in.
        first_seen: dict[int, np.ndarray] = {}
        for msg in rig.wait_messages("/shape_acquisition/features", 10):
            frame = msg.header.stamp.nanosec - 1
            for i, x, y in zip(*(pointcloud2_to_structured(msg)[f] for f in ("id", "x", "y"))):
                first_seen.setdefault(int(i), np.array([x, y, frame]))
        marks = []
        for i in ids:
            x, y, frame = first_seen[int(i)]
            marks.append(int(np.linalg.norm(views.tracks[int(frame)] - (x, y), axis=1).argmin()))
        assert aligned_rms(shape, points[marks]) < 0.02
    finally:
        rig.close()


def test_a_reset_after_the_resolution_changed_starts_afresh(ros_env) -> None:
    """The tracker refuses a frame of another size; ~/reset makes the next one a new start."""
    overrides = [*fast_diagnostics(), Parameter("warmup_frames", value=3)]
    rig = Rig(lambda ctx: [ShapeAcquisitionNode(context=ctx, parameter_overrides=overrides)])
    try:
        _send(rig, "/image", array_to_image(draw_points(np.array([[100.0, 100.0]])), "mono8", header(1)))
        small = draw_points(np.array([[50.0, 50.0]]), size=(240, 320))
        _send(rig, "/image", array_to_image(small, "mono8", header(2)))
        assert rig.wait_reason(NODE, "acquisition.InputError", "frame size changed")
        client = rig.probe.create_client(AddDiagnostics, "/shape_acquisition/reset")
        assert client.wait_for_service(timeout_sec=10.0)
        assert call_answered(client, AddDiagnostics.Request(load_namespace='{"version": 1}')).success
        before = rig.wait_counter(NODE, "dropped.acquisition.InputError")["dropped.acquisition.InputError"]
        _send(rig, "/image", array_to_image(small, "mono8", header(3)))
        rig.wait_for(lambda: rig.nodes[0]._tracker.frames == 1, "the frame after the reset to be tracked")
        assert rig.diagnostics(NODE)["dropped.acquisition.InputError"] == before
    finally:
        rig.close()


def test_points_moving_on_their_own_make_the_status_warn(rig: Rig) -> None:
    views = _views(10) + np.random.default_rng(3).normal(scale=6.0, size=(10, len(IDS), 2))  # noise_px is 1
    _feed(rig, views)
    rig.wait_for(lambda: _status(rig).level == DiagnosticStatus.WARN, "WARN on /diagnostics")
    assert _status(rig).message.startswith("not rigid: ")
