"""invariant_descriptor node: the core's descriptors of published conics; bad conics dropped with a reason."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String

from _node_rig import INTRINSICS, Rig, fast_diagnostics, frames, header
from invariant_recognition.detection.detector import detect_conics
from invariant_recognition.frame import FrameParams, describe
from invariant_recognition.nodes.invariant_descriptor import InvariantDescriptorNode
from msg_adapters.conics import conics_to_pointcloud2
from msg_adapters.descriptors import pointcloud2_to_descriptors
from msg_adapters.pointcloud import pointcloud2_to_structured, structured_to_pointcloud2
from msg_adapters.stamps import header_ns

NODE = "/invariant_descriptor"


@pytest.fixture(scope="module")
def conics():
    return detect_conics(frames(1)[0].image, INTRINSICS).conics


@pytest.fixture
def rig(ros_env) -> Iterator[Rig]:
    rig = Rig(lambda ctx: [InvariantDescriptorNode(context=ctx, parameter_overrides=fast_diagnostics())])
    rig.listen("/descriptors", PointCloud2)
    rig.wait_subscribed("/descriptors")
    yield rig
    rig.close()


def test_descriptors_are_the_core_descriptors_under_the_same_header(rig: Rig, conics) -> None:
    rig.publish("/conics", conics_to_pointcloud2(header(777, "cam"), conics))
    (msg,) = rig.wait_messages("/descriptors")
    assert (header_ns(msg.header), msg.header.frame_id) == (777, "cam")
    got = pointcloud2_to_descriptors(msg)
    expected = describe(conics)
    assert len(got) == len(expected) > 0
    assert [d.features for d in got] == [d.features for d in expected]
    assert [d.values for d in got] == [d.values for d in expected]  # float64 end to end: exact
    np.testing.assert_array_equal([d.sigmas for d in got], [d.sigmas for d in expected])


def test_nan_in_conics_is_dropped_with_a_reason_and_the_node_keeps_running(rig: Rig, conics) -> None:
    table = pointcloud2_to_structured(conics_to_pointcloud2(None, conics)).copy()
    table["e"][2] = math.nan
    rig.publish("/conics", structured_to_pointcloud2(table, header(1)))
    rig.wait_counter(NODE, "dropped.descriptor.MessageFormatError")
    assert rig.wait_reason(NODE, "descriptor.MessageFormatError", "conics row 2 has non-finite coefficients")
    assert rig.messages("/descriptors") == []
    rig.publish("/conics", conics_to_pointcloud2(header(2), conics))
    (msg,) = rig.wait_messages("/descriptors")
    assert header_ns(msg.header) == 2


def test_a_conics_cloud_over_max_cloud_bytes_is_refused_unread(rig: Rig, conics) -> None:
    cloud = conics_to_pointcloud2(header(1), list(conics) * 8)  # over the smallest limit allowed, 1024 bytes
    (result,) = rig.nodes[0].set_parameters([Parameter("max_cloud_bytes", value=len(cloud.data) - 1)])
    assert result.successful
    rig.publish("/conics", cloud)
    reason = rig.wait_reason(NODE, "conics.too_large", f"refused conics cloud of {len(cloud.data)} bytes")
    assert f"more than max_cloud_bytes = {len(cloud.data) - 1}" in reason and rig.messages("/descriptors") == []


def test_max_conics_bounds_the_pairs(rig: Rig, conics) -> None:
    node = rig.nodes[0]
    assert node.set_parameters([Parameter("max_conics", value=3), Parameter("pair_reach", value=1e6)])[0].successful
    rig.publish("/conics", conics_to_pointcloud2(header(3), conics))
    (msg,) = rig.wait_messages("/descriptors")
    assert len(pointcloud2_to_descriptors(msg)) == len(describe(conics, max_conics=3, pair_reach=1e6)) == 3


def test_a_max_conics_below_two_is_refused(rig: Rig) -> None:
    node = rig.nodes[0]
    (result,) = node.set_parameters([Parameter("max_conics", value=1)])
    assert not result.successful and "out of range" in result.reason
    assert node.get_parameter("max_conics").value == FrameParams().max_conics


def test_pair_reach_bounds_the_pairs_and_a_bad_reach_is_refused(rig: Rig, conics) -> None:
    node = rig.nodes[0]
    assert node.get_parameter("pair_reach").value == FrameParams().pair_reach
    assert node.set_parameters([Parameter("pair_reach", value=0.8)])[0].successful
    rig.publish("/conics", conics_to_pointcloud2(header(4), conics))
    (msg,) = rig.wait_messages("/descriptors")
    got = [d.features for d in pointcloud2_to_descriptors(msg)]
    assert got == [d.features for d in describe(conics, pair_reach=0.8)]
    assert len(got) < len(describe(conics))
    (result,) = node.set_parameters([Parameter("pair_reach", value=0.0)])
    assert not result.successful and "out of range" in result.reason


def test_a_publisher_whose_qos_cannot_match_is_counted_and_logged_with_the_reason(rig: Rig) -> None:
    # The node reads conics reliable: a best-effort writer never reaches it.
    rig.probe.create_publisher(PointCloud2, "/conics", QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT))
    rig.wait_for(lambda: rig.diagnostics(NODE).get("incompatible./conics") == "1", "incompatible./conics == 1")
    assert rig.diagnostics(NODE)["publishers./conics"] == "0"
    assert rig.wait_reason(NODE, "incompatible_publisher", "/probe offers QoS on /conics that this node's "
                           "subscription cannot match (Best effort publisher and reliable subscription)")


def test_a_publisher_of_another_type_is_counted_and_logged_with_the_reason(rig: Rig) -> None:
    # Another participant: Fast DDS refuses a second type for a topic within one.
    context = rclpy.Context()
    rclpy.init(context=context)
    other = Node("other_writer", context=context)
    try:
        other.create_publisher(String, "/conics", QoSProfile(depth=5))
        rig.wait_for(lambda: rig.diagnostics(NODE).get("incompatible./conics") == "1", "incompatible./conics == 1")
        assert rig.wait_reason(NODE, "incompatible_publisher", "/other_writer publishes /conics as std_msgs/msg/String, "
                               "this node reads sensor_msgs/msg/PointCloud2")
    finally:
        other.destroy_node()
        rclpy.shutdown(context=context)


def test_a_matching_publisher_is_not_counted_incompatible(rig: Rig, conics) -> None:
    rig.publish("/conics", conics_to_pointcloud2(header(5), conics))
    rig.wait_messages("/descriptors")
    rig.wait_for(lambda: rig.diagnostics(NODE).get("publishers./conics") == "1", "publishers./conics == 1")
    assert rig.diagnostics(NODE)["incompatible./conics"] == "0"
    assert "reason.incompatible_publisher" not in rig.diagnostics(NODE)
