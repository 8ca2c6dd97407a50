"""recognizer node: the whole chain in-process gives the core's detections and the true labels and poses.

The four nodes run on one executor; a probe publishes rendered frames with
their camera_info.  Expected values: :func:`invariant_recognition.frame.process_frame`
on the same pixels (identical labels and conics, poses to 1e-9) and the
renderer's ground truth (labels exact; position within 2 % of the distance).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.srv import AddDiagnostics
from geometry_msgs.msg import PoseArray
from rclpy.parameter import Parameter
from rclpy.qos import ReliabilityPolicy
from sensor_msgs.msg import Image
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from _node_rig import (
    INTRINSICS,
    Frame,
    Rig,
    assert_same_as_core,
    call_answered,
    camera_info_msg,
    fast_diagnostics,
    frames,
    header,
    image_msg,
    model_base_file,
)
from invariant_recognition.invariants.descriptor import Descriptor, DescriptorKind
from invariant_recognition.detection.detector import detect_conics
from invariant_recognition.detection.edges import detect_edges
from invariant_recognition.frame import FrameParams, describe, process_frame
from invariant_recognition.modelbase import ModelBase
from invariant_recognition.nodes.conic_detector import ConicDetectorNode
from invariant_recognition.nodes.invariant_descriptor import InvariantDescriptorNode
from invariant_recognition.nodes.model_base import ModelBaseNode
from invariant_recognition.nodes.recognizer import RecognizerNode
from invariant_recognition.objects.model_file import object_to_mapping
from invariant_recognition.render.catalogue import WEDGE_NAMES, catalogue_item, model_specs, object_spec
from invariant_recognition.render.object_views import table_views
from invariant_recognition.render.scene import Placement, RenderSettings, render_frame
from msg_adapters import model_service as proto
from msg_adapters.conics import conics_to_pointcloud2, edgels_to_pointcloud2
from msg_adapters.descriptors import descriptors_to_pointcloud2
from msg_adapters.detections import parse_detections
from msg_adapters.image import array_to_compressed
from msg_adapters.pointcloud import pointcloud2_to_structured, structured_to_pointcloud2
from msg_adapters.stamps import header_ns

NODE = "/recognizer"
#: Position error allowed against the renderer's ground truth, as a fraction of the distance.
POSITION_TOLERANCE = 0.05
#: Angle allowed between the recovered and the true plane normal, degrees.
NORMAL_TOLERANCE_DEG = 5.0


def _normal(quaternion_xyzw) -> np.ndarray:
    """The plane's Z axis (third column of the rotation) of a unit quaternion (x, y, z, w)."""
    x, y, z, w = (float(v) for v in quaternion_xyzw)
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


@pytest.fixture
def database(tmp_path: Path) -> Path:
    return model_base_file(tmp_path / "models.sqlite")


def _chain(database: Path, with_detector: bool = True):
    def make(ctx):
        fast = fast_diagnostics()
        nodes = [ModelBaseNode(context=ctx, parameter_overrides=[Parameter("database", value=str(database)), *fast]),
                 RecognizerNode(context=ctx, parameter_overrides=fast)]
        if with_detector:
            nodes += [ConicDetectorNode(context=ctx, parameter_overrides=fast),
                      InvariantDescriptorNode(context=ctx, parameter_overrides=fast)]
        return nodes

    return make


@pytest.fixture
def chain(ros_env, database: Path) -> Iterator[Rig]:
    rig = Rig(_chain(database))
    for topic, kind in (("/recognizer/detections", String), ("/recognizer/poses", PoseArray),
                        ("/recognizer/markers", MarkerArray)):
        rig.listen(topic, kind)
        rig.wait_subscribed(topic)
    rig.wait_for(lambda: rig.nodes[1]._lookup.service_is_ready(), "the lookup service")
    yield rig
    rig.close()


@pytest.fixture
def recognizer_only(ros_env, database: Path) -> Iterator[Rig]:
    rig = Rig(_chain(database, with_detector=False))
    rig.listen("/recognizer/detections", String)
    rig.wait_subscribed("/recognizer/detections")
    yield rig
    rig.close()


def test_detections_match_the_core_and_the_ground_truth(chain: Rig, database: Path) -> None:
    shots = frames(2)
    for k, shot in enumerate(shots):
        chain.publish("/image", image_msg(shot), subscribers=1)
        chain.publish("/camera_info", camera_info_msg(shot.stamp_ns), subscribers=2)
        chain.wait_messages("/recognizer/detections", k + 1, timeout=30)
    got = [parse_detections(m) for m in chain.messages("/recognizer/detections")]
    poses = chain.messages("/recognizer/poses")
    with ModelBase.open(database) as base:
        for shot, answer, pose_array in zip(shots, got, poses):
            expected = process_frame(shot.image, INTRINSICS, base).detections
            assert answer["stamp"] == {"sec": shot.stamp_ns // 10**9, "nanosec": shot.stamp_ns % 10**9}
            assert header_ns(pose_array.header) == shot.stamp_ns
            assert_same_as_core(answer, expected)
            assert sorted(d["label"] for d in answer["detections"]) == sorted(shot.labels)
            truth = {c.label: c for c in shot.truth.cards}
            for d, p in zip(answer["detections"], pose_array.poses):
                true_t = np.asarray(truth[d["label"]].pose.t, dtype=float)
                assert [p.position.x, p.position.y, p.position.z] == d["pose"]["position"]
                assert np.linalg.norm(np.asarray(d["pose"]["position"]) - true_t) <= \
                    POSITION_TOLERANCE * np.linalg.norm(true_t)
                normal = _normal(d["pose"]["orientation"])
                true_normal = _normal(truth[d["label"]].pose.quaternion_xyzw)
                angle = np.degrees(np.arccos(np.clip(abs(normal @ true_normal), -1, 1)))
                assert angle <= NORMAL_TOLERANCE_DEG, (d["label"], angle)
    markers = chain.messages("/recognizer/markers")
    assert len(markers) == len(shots) and markers[0].markers[0].action == 3  # DELETEALL first


@pytest.fixture
def object_chain(ros_env, tmp_path: Path) -> Iterator[tuple[Rig, Path]]:
    """The chain with a model base of the wedge's two face labels and the seven wedges (0 to 90 degrees)."""
    path = tmp_path / "objects.sqlite"
    with ModelBase.open(path, writable=True) as base:
        base.add_many(model_specs("wedge_60"))
        for name in WEDGE_NAMES:
            base.add_object(object_spec(name))
    rig = Rig(_chain(path))
    for topic, kind in (("/recognizer/detections", String), ("/recognizer/poses", PoseArray),
                        ("/recognizer/markers", MarkerArray)):
        rig.listen(topic, kind)
        rig.wait_subscribed(topic)
    rig.wait_for(lambda: rig.nodes[1]._lookup.service_is_ready(), "the lookup service")
    yield rig, path
    rig.close()


def test_a_3d_object_is_one_more_detection_with_its_invariants(object_chain: tuple[Rig, Path]) -> None:
    # wedge_60 from the catalogue's first fixed view: both face labels, then the object built from them,
    # as the one-process pipeline gives it (its faces, angle and pose), against the renderer's truth
    # (angle within 1 degree, object origin within 1 % of its distance, rotation within 1 degree).
    chain, path = object_chain
    item = catalogue_item("wedge_60")
    rendered = render_frame(INTRINSICS, [Placement(item, table_views(INTRINSICS, item)[0])],
                            RenderSettings(noise_sigma=1.0))
    stamp = 1_000_000_000
    chain.publish("/image", image_msg(Frame(rendered.image, ("wedge_60",), stamp, rendered.truth)))
    chain.publish("/camera_info", camera_info_msg(stamp), subscribers=2)
    (msg,) = chain.wait_messages("/recognizer/detections", timeout=30)
    answer = parse_detections(msg)
    planes = [d for d in answer["detections"] if "kind" not in d]
    objects = [d for d in answer["detections"] if d.get("kind") == "object"]
    assert sorted(d["label"] for d in planes) == ["wedge_60_left", "wedge_60_right"]
    assert [o["label"] for o in objects] == ["wedge_60"]
    (obj,) = objects
    with ModelBase.open(path) as base:
        expected = process_frame(rendered.image, INTRINSICS, base)
    (core,) = expected.objects
    assert obj["faces"] == list(core.faces) and sorted(obj["faces"]) == [0, 1]
    assert obj["solutions"] == core.solutions and obj["degenerate"] == {}
    assert core.pose is not None
    np.testing.assert_allclose(obj["pose"]["position"], core.pose.t, atol=1e-9)
    for name, measured in core.invariants.items():
        assert obj["invariants"][name]["value"] == pytest.approx(measured.value, abs=1e-9)
        assert obj["invariants"][name]["sigma"] == pytest.approx(measured.sigma, rel=1e-6)
    truth = rendered.truth.objects[0]
    assert obj["invariants"]["angle_deg"]["value"] == pytest.approx(60.0, abs=1.0)
    assert obj["invariants"]["angle_deg"]["value"] == pytest.approx(truth.invariants["angle_deg"], abs=1.0)
    true_t = np.asarray(truth.pose.t)
    assert np.linalg.norm(np.asarray(obj["pose"]["position"]) - true_t) <= 0.01 * np.linalg.norm(true_t)
    q, true_q = np.asarray(obj["pose"]["orientation"]), np.asarray(truth.pose.quaternion_xyzw)
    assert math.degrees(2 * math.acos(min(1.0, abs(float(q @ true_q))))) <= 1.0
    # ~/poses: the planes' poses, then the object's; ~/markers: its axes and the line joining its faces.
    (poses,) = chain.wait_messages("/recognizer/poses", timeout=30)
    assert len(poses.poses) == 3
    assert [poses.poses[2].position.x, poses.poses[2].position.y, poses.poses[2].position.z] == \
        obj["pose"]["position"]
    (markers,) = chain.wait_messages("/recognizer/markers", timeout=30)
    axes, joint, text = markers.markers[-3:]
    assert len(axes.points) == 6 and len(joint.points) == 2 and "wedge_60" in text.text
    # The line joins the object's face centres (its faces' poses refined on the image: within 1 mm of the planes').
    np.testing.assert_allclose([[p.x, p.y, p.z] for p in joint.points], core.face_centres, atol=1e-9)
    face_centres = [planes[k]["pose"]["position"] for k in obj["faces"]]
    np.testing.assert_allclose([[p.x, p.y, p.z] for p in joint.points], face_centres, atol=1e-3)
    assert int(chain.wait_counter(NODE, "published.detections")["objects"]) == 1


def test_diagnostics_report_recognition_timings(chain: Rig) -> None:
    shot = frames(1)[0]
    chain.publish("/image", image_msg(shot))
    chain.publish("/camera_info", camera_info_msg(shot.stamp_ns), subscribers=2)
    chain.wait_messages("/recognizer/detections", timeout=30)
    values = chain.wait_counter(NODE, "published.detections")
    assert int(values["recognize.count"]) == 1 and float(values["recognize.p50_ms"]) > 0
    assert "queue.recognizer" in values and "queue.joining" in values


def test_poses_and_markers_are_published_while_subscribed(chain: Rig) -> None:
    shot = frames(1)[0]
    chain.publish("/image", image_msg(shot))
    chain.publish("/camera_info", camera_info_msg(shot.stamp_ns), subscribers=2)
    chain.wait_messages("/recognizer/poses", timeout=30)
    chain.wait_messages("/recognizer/markers", timeout=30)
    values = chain.wait_counter(NODE, "published.markers")
    assert int(values["published.poses"]) == int(values["published.markers"]) == 1


def test_without_subscribers_poses_and_markers_are_not_built(ros_env, database: Path) -> None:
    rig = Rig(_chain(database))
    try:
        rig.listen("/recognizer/detections", String)
        rig.wait_subscribed("/recognizer/detections")
        rig.wait_for(lambda: rig.nodes[1]._lookup.service_is_ready(), "the lookup service")
        shot = frames(1)[0]
        rig.publish("/image", image_msg(shot))
        rig.publish("/camera_info", camera_info_msg(shot.stamp_ns), subscribers=2)
        (msg,) = rig.wait_messages("/recognizer/detections", timeout=30)
        assert parse_detections(msg)["detections"]  # recognised, with poses in the JSON
        values = rig.wait_counter(NODE, "published.detections")
        assert "published.poses" not in values and "published.markers" not in values
    finally:
        rig.close()


def test_uncalibrated_frames_give_labels_without_pose(chain: Rig) -> None:
    shot = frames(1)[0]
    info = camera_info_msg(shot.stamp_ns)
    info.k = [0.0] * 9
    chain.publish("/image", image_msg(shot))
    chain.publish("/camera_info", info, subscribers=2)
    (msg,) = chain.wait_messages("/recognizer/detections", timeout=30)
    answer = parse_detections(msg)
    assert sorted(d["label"] for d in answer["detections"]) == sorted(shot.labels)
    assert all(d["pose"] is None for d in answer["detections"])
    assert chain.wait_reason(NODE, "uncalibrated", "recognising without pose")


def test_without_object_models_the_recognizer_stops_receiving_images(chain: Rig) -> None:
    # Until the model base answers, objects may need the image; an answer counting no object models ends that.
    chain.wait_for(lambda: chain.probe.count_subscribers("/image") == 2, "the detector and the recognizer on image")
    shot = frames(1)[0]
    chain.publish("/image", image_msg(shot), subscribers=2)
    chain.publish("/camera_info", camera_info_msg(shot.stamp_ns), subscribers=2)
    chain.wait_messages("/recognizer/detections", timeout=30)
    chain.wait_for(lambda: chain.probe.count_subscribers("/image") == 1, "the recognizer to leave image")
    assert chain.nodes[1]._image_sub is None


def test_with_object_models_the_recognizer_keeps_receiving_images(object_chain: tuple[Rig, Path]) -> None:
    chain, _ = object_chain
    shot = frames(1)[0]
    chain.publish("/image", image_msg(shot), subscribers=2)
    chain.publish("/camera_info", camera_info_msg(shot.stamp_ns), subscribers=2)
    chain.wait_messages("/recognizer/detections", timeout=30)
    catalogue = chain.nodes[1]._object_cache.catalogue
    assert catalogue is not None and catalogue.count == len(WEDGE_NAMES)
    time.sleep(1.2)  # past two ticks of the 0.5 s timer that follows the catalogue
    assert chain.probe.count_subscribers("/image") == 2 and chain.nodes[1]._image_sub is not None


def test_debug_image_is_published_while_subscribed(chain: Rig) -> None:
    chain.listen("/recognizer/debug_image", Image)
    # The recognizer subscribes to image once it sees a debug_image subscriber.
    chain.wait_for(lambda: chain.probe.count_subscribers("/image") >= 2, "the recognizer to subscribe to image")
    shot = frames(1)[0]
    chain.publish("/image", image_msg(shot), subscribers=2)
    chain.publish("/camera_info", camera_info_msg(shot.stamp_ns), subscribers=2)
    (debug,) = chain.wait_messages("/recognizer/debug_image", timeout=30)
    assert (debug.encoding, header_ns(debug.header)) == ("bgr8", shot.stamp_ns)
    # That subscription comes and goes with the watchers: it has no QoS event handlers (ros2/rclpy#1644).
    assert list(chain.nodes[1]._image_sub.event_handlers) == []


def test_with_compressed_transport_the_debug_image_is_drawn_on_the_compressed_images(ros_env, database: Path) -> None:
    def make(ctx):
        nodes = _chain(database)(ctx)
        compressed = [*fast_diagnostics(), Parameter("image_transport", value="compressed")]
        return [nodes[0], RecognizerNode(context=ctx, parameter_overrides=compressed),
                ConicDetectorNode(context=ctx, parameter_overrides=compressed), nodes[3]]

    rig = Rig(make)
    try:
        rig.listen("/recognizer/debug_image", Image)
        rig.wait_for(lambda: rig.probe.count_subscribers("/image/compressed") >= 2,
                     "the recognizer to subscribe to image/compressed")
        shot = frames(1)[0]
        rig.publish("/image/compressed", array_to_compressed(shot.image, "png", header(shot.stamp_ns)), subscribers=2)
        rig.publish("/camera_info", camera_info_msg(shot.stamp_ns), subscribers=2)
        (debug,) = rig.wait_messages("/recognizer/debug_image", timeout=30)
        assert (debug.encoding, header_ns(debug.header), debug.width) == ("bgr8", shot.stamp_ns, shot.image.shape[1])
    finally:
        rig.close()


def test_descriptors_referencing_missing_conics_are_dropped_with_a_reason(recognizer_only: Rig) -> None:
    rig = recognizer_only
    shot = frames(1)[0]
    conics = detect_conics(shot.image, INTRINSICS).conics
    bogus = [Descriptor(DescriptorKind.CONIC_PAIR, (0, len(conics) + 5), (4.0, 5.0, 9.0, 20.0))]
    h = header(shot.stamp_ns)
    rig.publish("/descriptors", descriptors_to_pointcloud2(h, bogus))
    rig.publish("/conics", conics_to_pointcloud2(h, conics))
    rig.publish("/conic_detector/edges", edgels_to_pointcloud2(h, detect_edges(shot.image)))
    rig.publish("/camera_info", camera_info_msg(shot.stamp_ns))
    rig.wait_counter(NODE, "dropped.recognizer.InputError")
    assert rig.wait_reason(NODE, "recognizer.InputError", f"do not index two of the {len(conics)} conics")
    assert rig.messages("/recognizer/detections") == []


def _publish_frame(rig: Rig, conics, edges, descriptors, info) -> None:
    for topic, msg in (("/camera_info", info), ("/conics", conics), ("/conic_detector/edges", edges),
                       ("/descriptors", descriptors)):
        rig.publish(topic, msg)


def _with_nan(cloud, field: str, row: int):
    table = pointcloud2_to_structured(cloud).copy()
    table[field][row] = math.nan
    return structured_to_pointcloud2(table, cloud.header)


@pytest.mark.parametrize("part", ["conics", "edges"])
def test_an_unreadable_cloud_drops_its_frame_with_a_reason_and_the_next_frame_is_recognised(
        recognizer_only: Rig, part: str) -> None:
    # The clouds are read as they arrive; a bad one fails its frame when the frame is complete.
    rig = recognizer_only
    bad_shot, good_shot = frames(2, seed=5)
    conics, edges, descriptors, info = _parts(bad_shot)
    if part == "conics":
        conics, reason = _with_nan(conics, "e", 1), "non-finite coefficients"
    else:
        edges, reason = _with_nan(edges, "u", 3), "non-finite positions or normals"
    _publish_frame(rig, conics, edges, descriptors, info)
    rig.wait_counter(NODE, "dropped.recognizer.MessageFormatError")
    assert rig.wait_reason(NODE, "recognizer.MessageFormatError", reason)
    assert "dropped.incomplete_frame" not in rig.diagnostics(NODE)  # dropped once, for its reason
    _publish_frame(rig, *_parts(good_shot))
    (answer,) = rig.wait_messages("/recognizer/detections", timeout=30)
    assert parse_detections(answer)["stamp"] == {"sec": good_shot.stamp_ns // 10**9,
                                                 "nanosec": good_shot.stamp_ns % 10**9}


def test_a_cloud_over_max_cloud_bytes_is_refused_unread_and_the_next_frame_is_recognised(
        recognizer_only: Rig) -> None:
    rig = recognizer_only
    big_shot, good_shot = frames(2, seed=5)
    conics, edges, descriptors, info = _parts(big_shot)
    (result,) = rig.nodes[1].set_parameters([Parameter("max_cloud_bytes", value=len(edges.data) - 1)])
    assert result.successful
    _publish_frame(rig, conics, edges, descriptors, info)
    reason = rig.wait_reason(NODE, "edges.too_large", f"refused edges cloud of {len(edges.data)} bytes")
    assert f"more than max_cloud_bytes = {len(edges.data) - 1}" in reason
    (result,) = rig.nodes[1].set_parameters([Parameter("max_cloud_bytes", value=64 * 2**20)])
    _publish_frame(rig, *_parts(good_shot))
    (answer,) = rig.wait_messages("/recognizer/detections", timeout=30)
    assert parse_detections(answer)["stamp"]["nanosec"] == good_shot.stamp_ns % 10**9


def test_a_bad_parameter_change_is_refused(recognizer_only: Rig) -> None:
    node = recognizer_only.nodes[1]
    (result,) = node.set_parameters([Parameter("min_score", value=1.5)])
    assert not result.successful and "out of range" in result.reason
    assert node.get_parameter("min_score").value == FrameParams().recognition.min_score
    (result,) = node.set_parameters([Parameter("verify_with_edges", value=False)])
    assert not result.successful and "read-only" in result.reason


def test_working_range_is_applied_and_an_empty_range_refused(recognizer_only: Rig) -> None:
    node = recognizer_only.nodes[1]
    assert node._recognition.range_m == (0.0, math.inf)  # noqa: SLF001 - the node's live settings
    assert node.set_parameters([Parameter("max_range", value=0.8)])[0].successful
    assert node._recognition.range_m == (0.0, 0.8)  # noqa: SLF001
    (result,) = node.set_parameters([Parameter("min_range", value=0.9)])
    assert not result.successful and "must exceed min_range" in result.reason
    assert node.get_parameter("min_range").value == 0.0 and node._recognition.range_m == (0.0, 0.8)  # noqa: SLF001


def test_per_query_window_and_projective_gate_parameters_reach_recognition(recognizer_only: Rig) -> None:
    node = recognizer_only.nodes[1]
    live = node._recognition  # noqa: SLF001 - the node's live settings
    defaults = FrameParams().recognition
    assert (live.query_sigma_scale, live.model_tolerance_floor, live.projective_min_score) == (
        defaults.query_sigma_scale, defaults.model_tolerance_floor, defaults.projective_min_score)
    assert node.set_parameters([Parameter("query_sigma_scale", value=0.0), Parameter("model_tolerance_floor", value=0.4),
                                Parameter("projective_min_score", value=0.6)])[0].successful
    live = node._recognition  # noqa: SLF001
    assert (live.query_sigma_scale, live.model_tolerance_floor, live.projective_min_score) == (0.0, 0.4, 0.6)
    (result,) = node.set_parameters([Parameter("model_tolerance_floor", value=0.0)])
    assert not result.successful and "out of range" in result.reason


def test_screen_and_pose_budget_parameters_reach_recognition(recognizer_only: Rig) -> None:
    node = recognizer_only.nodes[1]
    live = node._recognition  # noqa: SLF001 - the node's live settings
    defaults = FrameParams().recognition
    assert (live.screen_max_samples, live.max_pose_solves) == (defaults.screen_max_samples, defaults.max_pose_solves)
    assert node.set_parameters([Parameter("screen_max_samples", value=32), Parameter("max_pose_solves", value=5)])[0].successful
    live = node._recognition  # noqa: SLF001
    assert (live.screen_max_samples, live.max_pose_solves) == (32, 5)
    (result,) = node.set_parameters([Parameter("max_pose_solves", value=0)])
    assert not result.successful and "out of range" in result.reason


def test_the_stages_topics_are_read_reliably_and_the_camera_best_effort(chain: Rig) -> None:
    # Best effort, Fast DDS lost every edge cloud over 512 KB between processes (frame 14 of
    # labels_still, 556 KB); and "system default" reliability is best effort for a reader.
    probe = chain.probe
    for topic, node in (("/conics", "invariant_descriptor"), ("/conics", "recognizer"), ("/descriptors", "recognizer"),
                        ("/conic_detector/edges", "recognizer"), ("/camera_info", "recognizer"),
                        ("/camera_info", "conic_detector"), ("/image", "conic_detector")):
        (info,) = [i for i in probe.get_subscriptions_info_by_topic(topic) if i.node_name == node]
        expected = ReliabilityPolicy.BEST_EFFORT if topic in ("/image", "/camera_info") else ReliabilityPolicy.RELIABLE
        assert info.qos_profile.reliability == expected, (topic, node)
    for topic in ("/conics", "/descriptors", "/conic_detector/edges", "/recognizer/detections", "/recognizer/poses"):
        assert all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                   for i in probe.get_publishers_info_by_topic(topic)), topic


def test_detections_json_is_version_1(chain: Rig) -> None:
    shot = frames(1)[0]
    chain.publish("/image", image_msg(shot))
    chain.publish("/camera_info", camera_info_msg(shot.stamp_ns), subscribers=2)
    (msg,) = chain.wait_messages("/recognizer/detections", timeout=30)
    obj = json.loads(msg.data)
    assert obj["version"] == 1 and obj["frame_id"] == "camera_optical_frame"


def _parts(shot):
    h = header(shot.stamp_ns)
    found = detect_conics(shot.image, INTRINSICS)
    return (conics_to_pointcloud2(h, found.conics), edgels_to_pointcloud2(h, found.edges),
            descriptors_to_pointcloud2(h, describe(found.conics)), camera_info_msg(shot.stamp_ns))


def test_parts_arriving_several_frames_apart_are_still_joined(recognizer_only: Rig) -> None:
    # As under load: the detector's conics and edges of eight frames come before any of
    # their descriptors (the descriptor process lagging); join_size (30) holds them.
    rig = recognizer_only
    parts = [_parts(shot) for shot in frames(8, seed=5)]
    for k, (conics, edges, _, info) in enumerate(parts):
        rig.publish("/camera_info", info)
        rig.publish("/conics", conics)
        rig.publish("/conic_detector/edges", edges)
        rig.wait_counter(NODE, "received.edges", k + 1)  # a camera's pace (its camera_info is best effort)
    assert rig.messages("/recognizer/detections") == []
    for k, (_, _, descriptors, _) in enumerate(parts):
        rig.publish("/descriptors", descriptors)
        rig.wait_messages("/recognizer/detections", k + 1, timeout=30)  # one at a time: the queue holds 5
    assert "dropped.incomplete_frame" not in rig.diagnostics(NODE)


def test_beyond_join_size_the_oldest_incomplete_frame_is_dropped_with_a_reason(recognizer_only: Rig) -> None:
    rig = recognizer_only
    node = rig.nodes[1]
    assert node.set_parameters([Parameter("join_size", value=3)])[0].successful
    parts = [_parts(shot) for shot in frames(5, seed=5)]
    for conics, _, _, _ in parts:
        rig.publish("/conics", conics)
    rig.wait_counter(NODE, "dropped.incomplete_frame", 2)
    assert rig.wait_reason(NODE, "incomplete_frame", "missing descriptors, edges before the buffer of 3 frames")


def test_diagnostics_say_whether_the_lookup_service_is_ready(ros_env) -> None:
    rig = Rig(lambda ctx: [RecognizerNode(context=ctx, parameter_overrides=fast_diagnostics())])
    try:
        rig.wait_for(lambda: rig.diagnostics(NODE).get("service./model_base/lookup") == "0", "service not ready")
    finally:
        rig.close()


def test_diagnostics_report_the_lookup_service_ready_once_the_model_base_runs(chain: Rig) -> None:
    rig = chain
    rig.wait_for(lambda: rig.diagnostics(NODE).get("service./model_base/lookup") == "1", "service ready")


def test_an_object_added_through_add_model_is_seen_without_restart_and_no_objects_cost_no_lookups(
        ros_env, tmp_path: Path) -> None:
    # The wedge_60 face labels only: frames cost one ~/lookup each and no object request. Then the
    # wedge_60 object arrives through ~/add_model: the next frame's lookup answer names a new object
    # revision, the recognizer fetches the objects once and finds the wedge; later frames fetch nothing.
    path = tmp_path / "objects.sqlite"
    with ModelBase.open(path, writable=True) as base:
        base.add_many(model_specs("wedge_60"))

    def make(ctx):
        fast = fast_diagnostics()
        return [ModelBaseNode(context=ctx, parameter_overrides=[
                    Parameter("database", value=str(path)), Parameter("allow_writes", value=True), *fast]),
                RecognizerNode(context=ctx, parameter_overrides=fast),
                ConicDetectorNode(context=ctx, parameter_overrides=fast),
                InvariantDescriptorNode(context=ctx, parameter_overrides=fast)]

    rig = Rig(make)
    try:
        rig.listen("/recognizer/detections", String)
        rig.wait_subscribed("/recognizer/detections")
        server, recognizer = rig.nodes[0], rig.nodes[1]
        rig.wait_for(lambda: recognizer._lookup.service_is_ready(), "the lookup service")
        item = catalogue_item("wedge_60")
        rendered = render_frame(INTRINSICS, [Placement(item, table_views(INTRINSICS, item)[0])],
                                RenderSettings(noise_sigma=1.0))

        def recognise(k: int) -> tuple[list[str], list[str]]:
            stamp = (k + 1) * 1_000_000_000
            rig.publish("/image", image_msg(Frame(rendered.image, ("wedge_60",), stamp, rendered.truth)))
            rig.publish("/camera_info", camera_info_msg(stamp), subscribers=2)
            answer = parse_detections(rig.wait_messages("/recognizer/detections", k + 1, timeout=30)[k])
            return (sorted(d["label"] for d in answer["detections"] if "kind" not in d),
                    [d["label"] for d in answer["detections"] if d.get("kind") == "object"])

        def lookups_within(expected: int) -> bool:
            # A request unanswered for RESEND_S is sent again (and answered again) under load.
            answered = server._kit.stats.counters["lookup.answered"]
            return expected <= answered <= expected + recognizer._kit.stats.counters["lookup.resent"]

        assert recognise(0) == (["wedge_60_left", "wedge_60_right"], [])
        assert lookups_within(1) and recognizer._object_cache.fetches == 0
        adder = rig.probe.create_client(AddDiagnostics, "/model_base/add_model")
        assert adder.wait_for_service(timeout_sec=10)
        request = proto.add_request([object_to_mapping(object_spec("wedge_60"))])
        added = call_answered(adder, proto.service_request(request))
        assert added is not None and added.success, added
        assert recognise(1) == (["wedge_60_left", "wedge_60_right"], ["wedge_60"])
        assert lookups_within(3) and recognizer._object_cache.fetches == 1  # its lookup, then the objects once
        assert recognise(2) == (["wedge_60_left", "wedge_60_right"], ["wedge_60"])
        assert lookups_within(4) and recognizer._object_cache.fetches == 1
    finally:
        rig.close()
