"""conic_detector node: conics of rendered frames as the core finds them, bad input dropped with a reason."""

from __future__ import annotations

import array
import socket
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Image, PointCloud2

from _node_rig import (
    INTRINSICS, Frame, Rig, camera_info_msg, fast_diagnostics, frames, header, image_msg,
)
from invariant_recognition.detection.detector import DetectorParams, detect_conics
from invariant_recognition.errors import InputError
from invariant_recognition.nodes import _memory
from invariant_recognition.detection.edges import detect_edges
from invariant_recognition.nodes.bag_player import BagPlayer, PlayOptions
from invariant_recognition.nodes.conic_detector import ConicDetectorNode
from msg_adapters.bag import BagReader
from msg_adapters.conics import pointcloud2_to_conics, pointcloud2_to_edgels
from msg_adapters.image import array_to_compressed
from msg_adapters.stamps import header_ns

NODE = "/conic_detector"


@pytest.fixture
def rig(ros_env) -> Iterator[Rig]:
    rig = Rig(lambda ctx: [ConicDetectorNode(context=ctx, parameter_overrides=fast_diagnostics())])
    rig.listen("/conics", PointCloud2)
    rig.wait_subscribed("/conics")
    yield rig
    rig.close()


def _send(rig: Rig, image: Image, info: CameraInfo | None = None) -> None:
    rig.publish("/image", image)
    if info is not None:
        rig.publish("/camera_info", info)


def _send_good(rig: Rig, k: int = 0):
    frame = frames(1, seed=11 + k)[0]
    _send(rig, image_msg(frame), camera_info_msg(frame.stamp_ns))
    return frame


def test_conics_are_those_of_the_core_under_the_image_header(rig: Rig) -> None:
    frame = _send_good(rig)
    (msg,) = rig.wait_messages("/conics")
    assert (header_ns(msg.header), msg.header.frame_id) == (frame.stamp_ns, "camera_optical_frame")
    expected = detect_conics(frame.image, INTRINSICS)
    got = pointcloud2_to_conics(msg)
    assert len(got) == len(expected.conics) >= 4
    for a, b in zip(got, expected.conics):
        np.testing.assert_array_equal(a.matrix, b.matrix)
        assert (a.kind, a.support, a.curve_id) == (b.kind, b.support, b.curve_id)


def test_blur_and_curvature_parameters_reach_the_detector(ros_env) -> None:
    """optics_blur_sigma at start-up, then curvature_correction changed at run time: the core's conics each time."""
    overrides = [*fast_diagnostics(), Parameter("optics_blur_sigma", value=0.7)]
    rig = Rig(lambda ctx: [ConicDetectorNode(context=ctx, parameter_overrides=overrides)])
    try:
        rig.listen("/conics", PointCloud2)
        rig.wait_subscribed("/conics")
        node = rig.nodes[0]
        cases = [DetectorParams(optics_blur_sigma=0.7),
                 DetectorParams(optics_blur_sigma=0.7, curvature_correction=False)]
        for k, (params, frame) in enumerate(zip(cases, frames(2, seed=11))):
            if k:
                (result,) = node.set_parameters([Parameter("curvature_correction", value=False)])
                assert result.successful
            _send(rig, image_msg(frame), camera_info_msg(frame.stamp_ns))
            got = pointcloud2_to_conics(rig.wait_messages("/conics", k + 1)[k])
            expected = detect_conics(frame.image, INTRINSICS, params).conics
            default = detect_conics(frame.image, INTRINSICS).conics
            assert len(got) == len(expected) >= 4
            for a, b in zip(got, expected):
                np.testing.assert_array_equal(a.matrix, b.matrix)
            # Each setting changes the exact conics (same curves, other edgels or none corrected).
            assert any(not np.array_equal(a.matrix, b.matrix) for a, b in zip(got, default) if a.kind == "exact")
        (result,) = node.set_parameters([Parameter("optics_blur_sigma", value=-1.5)])
        assert not result.successful and "out of range" in result.reason
        assert node.get_parameter("optics_blur_sigma").value == 0.7
    finally:
        rig.close()


def test_arc_coverage_parameter_reaches_the_detector(ros_env) -> None:
    """min_arc_coverage_deg at start-up: the core's conics at that coverage; an angle over 360 is refused."""
    overrides = [*fast_diagnostics(), Parameter("min_arc_coverage_deg", value=330.0)]
    rig = Rig(lambda ctx: [ConicDetectorNode(context=ctx, parameter_overrides=overrides)])
    try:
        rig.listen("/conics", PointCloud2)
        rig.wait_subscribed("/conics")
        (frame,) = frames(1, seed=3)
        _send(rig, image_msg(frame), camera_info_msg(frame.stamp_ns))
        got = pointcloud2_to_conics(rig.wait_messages("/conics", 1)[0])
        expected = detect_conics(frame.image, INTRINSICS, DetectorParams(min_arc_coverage_deg=330.0)).conics
        default = detect_conics(frame.image, INTRINSICS).conics
        assert [(a.kind, a.curve_id) for a in got] == [(b.kind, b.curve_id) for b in expected]
        for a, b in zip(got, expected):
            np.testing.assert_array_equal(a.matrix, b.matrix)
        # An ellipse partly hidden, exact at the default coverage, is a general curve at 330 deg.
        assert sum(a.kind == "exact" for a in got) < sum(b.kind == "exact" for b in default)
        (result,) = rig.nodes[0].set_parameters([Parameter("min_arc_coverage_deg", value=400.0)])
        assert not result.successful and "out of range" in result.reason
    finally:
        rig.close()


def test_group_arcs_parameter_reaches_the_detector(ros_env) -> None:
    """group_arcs false at start-up: the core's conics without the search for grouped arcs.

    The image: an ellipse cut into four arcs by two bands of another grey,
    found only by grouping two of its arcs.
    """
    big = np.full((240 * 8, 320 * 8), 50, dtype=np.uint8)  # drawn 8 times finer, then averaged down
    cv2.ellipse(big, (1286, 969), (480, 320), 17.0, 0, 360, 200, -1)
    img = cv2.resize(big, (320, 240), interpolation=cv2.INTER_AREA)
    img = np.clip(img + np.random.default_rng(1).normal(0.0, 2.0, img.shape), 0, 255).astype(np.uint8)
    img[:, 152:168] = 120
    img[112:128, :] = 120
    frame = Frame(img, (), 1_000_000_000, None)
    grouped = detect_conics(img, INTRINSICS).exact
    expected = detect_conics(img, INTRINSICS, DetectorParams(group_arcs=False)).conics
    assert len(grouped) == 1 and not [c for c in expected if c.kind == "exact"]
    overrides = [*fast_diagnostics(), Parameter("group_arcs", value=False)]
    rig = Rig(lambda ctx: [ConicDetectorNode(context=ctx, parameter_overrides=overrides)])
    try:
        rig.listen("/conics", PointCloud2)
        rig.wait_subscribed("/conics")
        _send(rig, image_msg(frame), camera_info_msg(frame.stamp_ns))
        got = pointcloud2_to_conics(rig.wait_messages("/conics", 1)[0])
        assert [(a.kind, a.curve_id) for a in got] == [(b.kind, b.curve_id) for b in expected]
        for a, b in zip(got, expected):
            np.testing.assert_array_equal(a.matrix, b.matrix)
    finally:
        rig.close()


def test_edges_are_published_only_while_subscribed(rig: Rig) -> None:
    _send_good(rig, 0)
    rig.wait_messages("/conics", 1)
    assert rig.messages("/conic_detector/edges") == []
    rig.listen("/conic_detector/edges", PointCloud2)
    rig.wait_for(lambda: rig.nodes[0].count_subscribers("/conic_detector/edges") >= 1, "edges subscriber")
    frame = _send_good(rig, 1)
    (edges,) = rig.wait_messages("/conic_detector/edges", 1)
    assert header_ns(edges.header) == frame.stamp_ns
    expected = detect_edges(frame.image)
    got = pointcloud2_to_edgels(edges, frame.image.shape)
    np.testing.assert_array_equal(got.positions, expected.positions)
    np.testing.assert_array_equal(got.index_map, expected.index_map)


def test_debug_image_is_published_while_subscribed(rig: Rig) -> None:
    rig.listen("/conic_detector/debug_image", Image)
    rig.wait_for(lambda: rig.nodes[0].count_subscribers("/conic_detector/debug_image") >= 1, "debug subscriber")
    frame = _send_good(rig)
    (debug,) = rig.wait_messages("/conic_detector/debug_image")
    assert (debug.encoding, debug.width, debug.height) == ("bgr8", 320, 240)
    assert header_ns(debug.header) == frame.stamp_ns


def test_diagnostics_report_stage_timings_and_counts(rig: Rig) -> None:
    _send_good(rig)
    rig.wait_messages("/conics")
    values = rig.wait_counter(NODE, "published.conics")
    assert int(values["detect.total.count"]) == 1
    assert float(values["detect.total.p50_ms"]) > 0
    assert values["received.image"] == "1" and values["received.camera_info"] == "1"
    assert "queue.detector" in values and "queue.pairing" in values


def test_diagnostics_report_resident_memory_and_heap_trims(rig: Rig) -> None:
    # The rig runs the node in this process: its resident set is ours.
    values = rig.wait_counter(NODE, "trim_heap.count")
    assert float(values["rss_mib"]) == pytest.approx(_memory.resident_mib(), rel=0.2)
    assert float(values["trim_heap.p50_ms"]) >= 0


def test_diagnostics_report_subscriptions_matched_to_each_output(rig: Rig) -> None:
    rig.wait_for(lambda: rig.diagnostics(NODE).get("matched./conics") == "1", "matched./conics == 1")
    assert rig.diagnostics(NODE)["matched./conic_detector/edges"] == "0"  # nobody reads the edges
    rig.listen("/conics", PointCloud2)  # a second reader
    rig.wait_for(lambda: rig.diagnostics(NODE).get("matched./conics") == "2", "matched./conics == 2")
    values = rig.diagnostics(NODE)
    assert not any(key.startswith(("matched./diagnostics", "matched./rosout")) or key.endswith("transition_event")
                   for key in values)


def test_diagnostics_report_publishers_matched_to_each_input(rig: Rig) -> None:
    rig.wait_for(lambda: rig.diagnostics(NODE).get("publishers./image") == "0", "publishers./image == 0")
    rig.publisher("/image", Image)
    rig.wait_for(lambda: rig.diagnostics(NODE).get("publishers./image") == "1", "publishers./image == 1")
    assert rig.diagnostics(NODE)["publishers./camera_info"] == "0"
    assert not any(key.startswith("publishers./parameter_events") for key in rig.diagnostics(NODE))


def _still_running(rig: Rig, before: int) -> None:
    _send_good(rig, 5)
    rig.wait_messages("/conics", before + 1)


def test_unknown_encoding_is_dropped_with_a_reason(rig: Rig) -> None:
    frame = frames(1)[0]
    bad = image_msg(frame)
    bad.encoding = "yuv-mystery"
    _send(rig, bad, camera_info_msg(frame.stamp_ns))
    rig.wait_counter(NODE, "dropped.detector.MessageFormatError")
    assert rig.wait_reason(NODE, "detector.MessageFormatError", "yuv-mystery")
    _still_running(rig, 0)


def test_image_data_shorter_than_step_times_height_is_dropped(rig: Rig) -> None:
    frame = frames(1)[0]
    bad = image_msg(frame)
    bad.data = array.array("B", bytes(bad.step * bad.height - 7))
    _send(rig, bad, camera_info_msg(frame.stamp_ns))
    rig.wait_counter(NODE, "dropped.detector.MessageFormatError")
    assert rig.wait_reason(NODE, "detector.MessageFormatError", str(bad.step * bad.height - 7))
    _still_running(rig, 0)


def test_an_image_without_matching_camera_info_is_dropped(rig: Rig) -> None:
    frame = frames(1)[0]
    queue = 5
    for k in range(queue + 1):
        img = image_msg(frame)
        img.header = header(frame.stamp_ns + k * 1_000_000_000)
        _send(rig, img)
        rig.wait_counter(NODE, "received.image", k + 1)
    rig.wait_counter(NODE, "dropped.unpaired_image")
    assert rig.wait_reason(NODE, "unpaired_image", f"stamped {frame.stamp_ns} ns: no partner")
    assert rig.messages("/conics") == []


def test_an_uncalibrated_camera_info_gives_conics_in_raw_pixels_and_a_reason(rig: Rig) -> None:
    frame = frames(1)[0]
    info = camera_info_msg(frame.stamp_ns)
    info.k = [0.0] * 9
    _send(rig, image_msg(frame), info)
    (msg,) = rig.wait_messages("/conics")
    assert len(pointcloud2_to_conics(msg)) == len(detect_conics(frame.image).conics)
    assert rig.wait_reason(NODE, "uncalibrated", "uncalibrated")
    rig.wait_counter(NODE, "uncalibrated")


def test_a_huge_image_is_refused_before_conversion(rig: Rig) -> None:
    huge = Image(header=header(5), height=5000, width=5000, encoding="mono8", step=5000)
    _send(rig, huge, camera_info_msg(5))
    rig.wait_counter(NODE, "dropped.detector.InputError")
    assert rig.wait_reason(NODE, "detector.InputError", "5000x5000 px = 25000000 px is larger than max_image_pixels")
    _still_running(rig, 0)


def test_a_bad_parameter_change_is_refused_and_the_old_value_kept(rig: Rig) -> None:
    node = rig.nodes[0]
    (result,) = node.set_parameters([Parameter("slop", value=-0.5)])
    assert not result.successful and "out of range" in result.reason
    assert node.get_parameter("slop").value == 0.05
    (result,) = node.set_parameters([Parameter("queue_size", value=3)])
    assert result.successful and node.get_parameter("queue_size").value == 3


def test_parameters_are_described_with_units_and_ranges(rig: Rig) -> None:
    node = rig.nodes[0]
    (slop,) = node.describe_parameters(["slop"])
    assert "[s]" in slop.description and slop.type == ParameterType.PARAMETER_DOUBLE
    assert (slop.floating_point_range[0].from_value, slop.floating_point_range[0].to_value) == (0.0, 1.0)
    # Outputs reliable, camera inputs sensor-data, both overridable at start-up.
    assert node.get_parameter("qos_overrides./conics.publisher.reliability").value == "reliable"
    assert node.get_parameter("qos_overrides./image.subscription.reliability").value == "best_effort"


def test_an_encoding_that_does_not_fit_the_step_is_dropped(rig: Rig) -> None:
    frame = frames(1)[0]
    bad = image_msg(frame)
    bad.encoding = "mono16"  # two bytes per pixel, but step is width bytes
    _send(rig, bad, camera_info_msg(frame.stamp_ns))
    rig.wait_counter(NODE, "dropped.detector.MessageFormatError")
    assert rig.wait_reason(NODE, "detector.MessageFormatError", "step")
    _still_running(rig, 0)


def test_repeated_bad_input_is_logged_once_per_period_and_counted_every_time(rig: Rig) -> None:
    frame = frames(1)[0]
    for k in range(3):
        bad = image_msg(frame)
        bad.header = header(frame.stamp_ns + k)
        bad.encoding = "yuv-mystery"
        _send(rig, bad, camera_info_msg(frame.stamp_ns + k))
        rig.wait_counter(NODE, "received.image", k + 1)
    values = rig.wait_counter(NODE, "dropped.detector.MessageFormatError", 3)
    # reason_log_period is 5 s: the second and third are held back and counted.
    assert values["logged.detector.MessageFormatError"] == "1"
    assert "yuv-mystery" in values["reason.detector.MessageFormatError"]


def test_without_autostart_inputs_are_ignored_until_activated(ros_env) -> None:
    rig = Rig(lambda ctx: [ConicDetectorNode(context=ctx, parameter_overrides=[
        *fast_diagnostics(), Parameter("autostart", value=False)])])
    try:
        rig.listen("/conics", PointCloud2)
        rig.wait_subscribed("/conics")
        node = rig.nodes[0]
        frame = frames(1)[0]
        _send(rig, image_msg(frame), camera_info_msg(frame.stamp_ns))
        rig.wait_counter(NODE, "ignored.inactive", 2)
        assert rig.messages("/conics") == []
        node.trigger_configure()
        node.trigger_activate()
        _send_good(rig)
        rig.wait_messages("/conics")
    finally:
        rig.close()


def _send_at(rig: Rig, frame: Frame, stamp: int, count: int) -> None:
    """``frame`` stamped ``stamp``; waits for its conics, the ``count``-th message on /conics."""
    moved = image_msg(frame)
    moved.header = header(stamp)
    _send(rig, moved, camera_info_msg(stamp))
    (last,) = rig.wait_messages("/conics", count)[count - 1:]
    assert header_ns(last.header) == stamp


def test_a_bag_played_again_is_processed_again_and_the_jump_counted(rig: Rig) -> None:
    shown = frames(3, seed=11)
    stamps = [f.stamp_ns for f in shown]
    for k, frame in enumerate(shown + shown):
        _send_at(rig, frame, stamps[k % 3], k + 1)
    values = rig.wait_counter(NODE, "time_jump")
    assert values["time_jump"] == "1" and "jumped back" in values["reason.time_jump"]


def test_a_frame_stamped_in_2038_does_not_stop_later_frames(rig: Rig) -> None:
    shown = frames(3, seed=11)
    _send_at(rig, shown[0], 2_147_000_000 * 1_000_000_000, 1)  # January 2038
    for k, frame in enumerate(shown[1:]):
        _send_at(rig, frame, frame.stamp_ns, k + 2)
    assert rig.wait_counter(NODE, "time_jump")["time_jump"] == "1"


@pytest.mark.slow
def test_the_bundled_bag_looped_three_times_gives_conics_for_every_image(rig: Rig) -> None:
    """``bag play --loop --loops 3`` into the running node: 54 images, 54 conics messages, 2 jumps."""
    bag = Path(__file__).resolve().parents[2] / "bags" / "labels_still.mcap"
    player_node = rclpy.create_node("player", context=rig.context)
    try:
        remap = {"/camera/image_raw": "/image", "/camera/camera_info": "/camera_info"}
        # Slowed down so that the detector keeps up on a loaded machine: drops would be the worker's.
        options = PlayOptions(rate=0.25, loop=True, max_loops=3, remap=remap, wait_for_subscribers=1)
        result = BagPlayer(player_node, BagReader(bag), options).play()
        assert result.published == 108
        got = rig.wait_messages("/conics", 54, timeout=30.0)
        assert len(got) == 54
        assert rig.wait_counter(NODE, "time_jump", at_least=2)["time_jump"] == "2"
    finally:
        player_node.destroy_node()


def test_images_without_camera_info_make_the_diagnostics_an_error_that_says_why(rig: Rig) -> None:
    shown = frames(1, seed=11)[0]
    status = None
    for k in range(40):  # 5 wait for a partner, each later one pushes the oldest out
        moved = image_msg(shown)
        moved.header = header(shown.stamp_ns + k * 1000)
        rig.publish("/image", moved)
        time.sleep(0.02)
        errors = [s for a in rig.messages("/diagnostics") for s in a.status
                  if s.name == NODE and s.level == DiagnosticStatus.ERROR]
        if errors:
            status = errors[-1]
            break
    assert status is not None, "no ERROR while every image was dropped"
    assert "every input dropped since the last report" in status.message
    assert "unpaired_image" in status.message and "no partner within" in status.message
    assert status.hardware_id == socket.gethostname()


@pytest.fixture
def compressed_rig(ros_env) -> Iterator[Rig]:
    overrides = [*fast_diagnostics(), Parameter("image_transport", value="compressed")]
    rig = Rig(lambda ctx: [ConicDetectorNode(context=ctx, parameter_overrides=overrides)])
    rig.listen("/conics", PointCloud2)
    rig.wait_subscribed("/conics")
    yield rig
    rig.close()


def test_compressed_images_give_the_conics_of_their_pixels(compressed_rig: Rig) -> None:
    """image_transport:=compressed: PNG (lossless) on image/compressed gives the core's conics of the same pixels."""
    rig = compressed_rig
    frame = frames(1, seed=11)[0]
    rig.publish("/image/compressed", array_to_compressed(frame.image, "png", header(frame.stamp_ns)))
    rig.publish("/camera_info", camera_info_msg(frame.stamp_ns))
    (msg,) = rig.wait_messages("/conics")
    expected = detect_conics(frame.image, INTRINSICS).conics
    got = pointcloud2_to_conics(msg)
    assert len(got) == len(expected) >= 4
    for a, b in zip(got, expected):
        np.testing.assert_array_equal(a.matrix, b.matrix)
    assert rig.nodes[0].count_subscribers("/image") == 0


def test_undecodable_compressed_data_is_dropped_with_a_reason(compressed_rig: Rig) -> None:
    rig = compressed_rig
    frame = frames(1, seed=11)[0]
    bad = array_to_compressed(frame.image, "png", header(frame.stamp_ns))
    bad.data = bytes(bad.data[:40])
    rig.publish("/image/compressed", bad)
    rig.publish("/camera_info", camera_info_msg(frame.stamp_ns))
    assert "cannot decode 40 bytes" in rig.wait_reason(NODE, "detector.MessageFormatError", "cannot decode")


def test_an_unknown_image_transport_is_refused_at_start_up(ros_context) -> None:
    with pytest.raises(InputError, match="image_transport.*not one of"):
        ConicDetectorNode(context=ros_context, parameter_overrides=[Parameter("image_transport", value="theora")])
