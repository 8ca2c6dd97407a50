"""Declared parameters: descriptions with units, ranges, refusal of bad changes."""

from __future__ import annotations

import re
from collections.abc import Iterator

import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter

from invariant_recognition.errors import InputError
from invariant_recognition.nodes.params import Parameters, ParamSpec

SPECS = [
    ParamSpec("slop", 0.005, "largest image/camera_info stamp difference", unit="s", minimum=0.0, maximum=1.0),
    ParamSpec("queue", 10, "frames kept waiting", minimum=1, maximum=100),
    ParamSpec("method", "taubin", "conic fit", choices=("taubin", "direct")),
    ParamSpec("database", "models.sqlite", "model base path", check=lambda v: None if v else "database must not be empty"),
    ParamSpec("frame", "camera", "frame id", read_only=True),
]


@pytest.fixture
def node(ros_env) -> Iterator[Node]:
    context = rclpy.Context()
    rclpy.init(context=context)
    n = Node("params_test", context=context)
    yield n
    n.destroy_node()
    rclpy.shutdown(context=context)


def _make(ros_env, overrides: list[Parameter]) -> None:
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        n = Node("params_bad", context=context, parameter_overrides=overrides)
        try:
            Parameters(n, SPECS)
        finally:
            n.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_declares_with_units_and_ranges(node: Node) -> None:
    params = Parameters(node, SPECS)
    assert params["slop"] == 0.005
    desc = node.describe_parameter("slop")
    assert "[s]" in desc.description
    assert desc.floating_point_range[0].to_value == 1.0
    assert "one of: taubin, direct" in node.describe_parameter("method").description


def test_good_change_is_applied_and_reported(node: Node) -> None:
    params = Parameters(node, SPECS)
    seen = []
    params.on_change(seen.append)
    result = node.set_parameters([Parameter("queue", value=20)])[0]
    assert result.successful
    assert params["queue"] == 20 and seen == [{"queue": 20}]


@pytest.mark.parametrize(
    "param,reason",
    [
        (Parameter("slop", value=2.0), "slop|range|bound"),
        (Parameter("queue", value=0), "queue|range|bound"),
        (Parameter("method", value="hyper"), "not one of"),
        (Parameter("database", value=""), "must not be empty"),
        (Parameter("frame", value="other"), "read-only|read only"),
    ],
    ids=["above-max", "below-min", "bad-choice", "check", "read-only"],
)
def test_bad_change_is_refused_and_old_value_kept(node: Node, param: Parameter, reason: str) -> None:
    params = Parameters(node, SPECS)
    before = params[param.name]
    result = node.set_parameters([param])[0]
    assert not result.successful
    assert result.reason and re.search(reason, result.reason, re.I)
    assert params[param.name] == before
    assert node.get_parameter(param.name).value == before


def test_bad_start_up_value_fails_before_running(ros_env) -> None:
    with pytest.raises(InputError, match="not one of"):
        _make(ros_env, [Parameter("method", value="hyper")])
