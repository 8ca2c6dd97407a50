"""Fixtures of the node tests."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import rclpy


@pytest.fixture
def ros_context(ros_env) -> Iterator[rclpy.Context]:
    """An initialised rclpy context in the test's own ROS domain (:func:`ros_env`), shut down after the test."""
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        context.try_shutdown()
