"""KernelSwitch: the compiled module when importable, the numpy reference otherwise or when asked."""

from __future__ import annotations

import logging

import pytest

from invariant_recognition._kernel_switch import KernelSwitch


def test_a_built_kernel_is_active_until_switched_off_and_back() -> None:
    switch = KernelSwitch("_conic_kernel", "test", "the reference")
    assert switch.available() and switch.active is switch.module
    with switch.use(False):
        assert switch.active is None
        with switch.use(True):
            assert switch.active is switch.module
        assert switch.active is None
    assert switch.active is switch.module


def test_a_missing_kernel_is_said_once_and_the_reference_runs(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING, logger="test.switch"):
        switch = KernelSwitch("_no_such_kernel", "test.switch", "running the reference")
    assert not switch.available() and switch.active is None
    with switch.use(True):
        assert switch.active is None
    said = [r.getMessage() for r in caplog.records if "kernel not importable" in r.getMessage()]
    assert len(said) == 1
    assert "invariant_recognition._no_such_kernel" in said[0] and "running the reference" in said[0]
