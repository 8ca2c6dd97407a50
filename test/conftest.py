"""Shared pytest fixtures: a private ROS domain for every test that needs ROS.

Every test process that talks DDS gets its own ``ROS_DOMAIN_ID`` (so parallel
runs and leftover processes never cross-talk) and discovery limited to this
machine (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``).  Every test that uses
:func:`ros_env`, directly or through another fixture, is marked ``ros``
(``scripts/test -m "not ros"`` leaves them out).
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

# Fast DDS accepts domain ids 0..232 with its default port mapping; 0 is left to the other software on
# the machine.  A test holds an exclusive lock on its id's file while it runs, so that test runs side
# by side on one machine never share a domain.
_DOMAIN_IDS = range(1, 233)
_LOCKS = Path(tempfile.gettempdir()) / "invariant_recognition_ros_domains"
_next_start = os.getpid()


def claim_domain_id() -> tuple[int, int]:
    """A ROS domain id that no other test on this machine holds, and the open lock file that holds it."""
    global _next_start
    _LOCKS.mkdir(exist_ok=True)
    for k in range(len(_DOMAIN_IDS)):
        domain = _DOMAIN_IDS[(_next_start + k) % len(_DOMAIN_IDS)]
        fd = os.open(_LOCKS / f"{domain}.lock", os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            continue
        _next_start += k + 1
        return domain, fd
    raise RuntimeError(f"every ROS domain id {_DOMAIN_IDS.start}..{_DOMAIN_IDS.stop - 1} is held by another test")


@pytest.fixture
def ros_env(monkeypatch: pytest.MonkeyPatch) -> Iterator[dict[str, str]]:
    """Environment for ROS processes of one test: its own domain, localhost only.

    Applied to this process (for in-process rclpy) and returned as a full
    environment dict for subprocesses.
    """
    domain, lock = claim_domain_id()
    try:
        monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
        yield dict(os.environ)
    finally:
        os.close(lock)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark ``ros`` every test that gets a ROS domain of its own (:func:`ros_env`)."""
    for item in items:
        if "ros_env" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.ros)
