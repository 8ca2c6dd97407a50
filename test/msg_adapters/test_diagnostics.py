"""Diagnostics adapter: levels, values, header stamp."""

from __future__ import annotations

import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus

from invariant_recognition.errors import InputError
from msg_adapters.diagnostics import diagnostic_array


def test_status_carries_level_message_and_values() -> None:
    msg = diagnostic_array(Time(sec=3, nanosec=5), "conic_detector", "warn", "2 frames dropped", {"fit.p50_ms": "1.20", "dropped.no_camera_info": "2"})
    assert msg.header.stamp.sec == 3 and msg.header.stamp.nanosec == 5
    (status,) = msg.status
    assert status.level == DiagnosticStatus.WARN
    assert status.name == "conic_detector"
    assert {kv.key: kv.value for kv in status.values} == {"fit.p50_ms": "1.20", "dropped.no_camera_info": "2"}


def test_rejects_unknown_level() -> None:
    with pytest.raises(InputError, match="unknown diagnostic level"):
        diagnostic_array(Time(), "x", "fatal", "", {})
