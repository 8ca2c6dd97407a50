"""Shared pytest fixtures: a private ROS domain for every test that needs ROS.

Every test process that talks DDS gets its own ``ROS_DOMAIN_ID`` (so parallel
runs and leftover processes never cross-talk) and discovery limited to this
machine (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``).  Every test that uses
:func:`ros_env`, directly or through another fixture, is marked ``ros``
(``scripts/test -m "not ros"`` leaves them out).
"""

from __future__ import annotations

import itertools
import os

import pytest

# Fast DDS accepts domain ids 0..232 with its default port mapping; 1..100
# keeps clear of 0 (the default that other software on the machine uses).
_DOMAIN_IDS = itertools.cycle(range(1 + os.getpid() % 100, 101))


def next_domain_id() -> int:
    """A ROS domain id no other test of this run is using at the moment."""
    return next(_DOMAIN_IDS)


@pytest.fixture
def ros_env(monkeypatch: pytest.MonkeyPatch) -> dict[str, str]:
    """Environment for ROS processes of one test: its own domain, localhost only.

    Applied to this process (for in-process rclpy) and returned as a full
    environment dict for subprocesses.
    """
    domain = str(next_domain_id())
    monkeypatch.setenv("ROS_DOMAIN_ID", domain)
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    return dict(os.environ)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark ``ros`` every test that gets a ROS domain of its own (:func:`ros_env`)."""
    for item in items:
        if "ros_env" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.ros)
