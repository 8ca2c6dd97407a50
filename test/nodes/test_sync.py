"""StampPairer: pairing by stamp within a slop, bounded buffers, drops with reasons."""

from __future__ import annotations

import pytest

from invariant_recognition.nodes.sync import StampPairer


def test_pairs_in_either_order() -> None:
    p: StampPairer[str, str] = StampPairer(capacity=4)
    pairs, dropped = p.add_primary(100, "img100")
    assert pairs == [] and dropped == []
    pairs, _ = p.add_secondary(100, "info100")
    assert [(x.stamp_ns, x.primary, x.secondary) for x in pairs] == [(100, "img100", "info100")]
    pairs, _ = p.add_secondary(200, "info200")
    pairs, _ = p.add_primary(200, "img200")
    assert [(x.primary, x.secondary) for x in pairs] == [("img200", "info200")]
    assert p.depths == (0, 0)


def test_slop_accepts_close_stamps_and_picks_the_closest() -> None:
    p: StampPairer[str, str] = StampPairer(capacity=4, slop_ns=10)
    p.add_secondary(95, "a")
    p.add_secondary(103, "b")
    pairs, dropped = p.add_primary(100, "img")
    assert pairs[0].secondary == "b"
    assert dropped == [] and p.depths == (0, 1)  # 95 may still pair with a primary up to 105
    p.add_primary(120, "img2")
    _, dropped = p.add_secondary(120, "c")
    assert [(d.side, d.stamp_ns) for d in dropped] == [("secondary", 95)]


def test_exact_mode_refuses_near_stamps() -> None:
    p: StampPairer[str, str] = StampPairer(capacity=4, slop_ns=0)
    p.add_secondary(99, "a")
    pairs, _ = p.add_primary(100, "img")
    assert pairs == []


def test_full_buffer_drops_oldest_with_reason() -> None:
    p: StampPairer[str, str] = StampPairer(capacity=2)
    p.add_primary(1, "a")
    p.add_primary(2, "b")
    _, dropped = p.add_primary(3, "c")
    assert [(d.side, d.stamp_ns) for d in dropped] == [("primary", 1)]
    assert "buffer of 2" in dropped[0].reason
    assert p.depths == (2, 0)


def test_late_item_is_dropped() -> None:
    p: StampPairer[str, str] = StampPairer(capacity=4)
    p.add_primary(10, "a")
    p.add_secondary(10, "x")
    _, dropped = p.add_primary(5, "old")
    assert dropped and "after a newer pair" in dropped[0].reason


def test_rejects_bad_capacity() -> None:
    with pytest.raises(ValueError, match="capacity"):
        StampPairer(capacity=0)


def test_rejects_negative_slop() -> None:
    with pytest.raises(ValueError, match="slop"):
        StampPairer(slop_ns=-1)
