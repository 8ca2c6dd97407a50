"""StampPairer: pairing by stamp within a slop, bounded buffers, drops with reasons."""

from __future__ import annotations

import random

import pytest

from invariant_recognition.nodes.sync import StampPairer


def test_pairs_in_either_order() -> None:
    p: StampPairer[str, str] = StampPairer(capacity=4)
    pairs, dropped, _ = p.add_primary(100, "img100")
    assert pairs == [] and dropped == []
    pairs, _, _ = p.add_secondary(100, "info100")
    assert [(x.stamp_ns, x.primary, x.secondary) for x in pairs] == [(100, "img100", "info100")]
    pairs, _, _ = p.add_secondary(200, "info200")
    pairs, _, _ = p.add_primary(200, "img200")
    assert [(x.primary, x.secondary) for x in pairs] == [("img200", "info200")]
    assert p.depths == (0, 0)


def test_slop_accepts_close_stamps_and_picks_the_closest() -> None:
    p: StampPairer[str, str] = StampPairer(capacity=4, slop_ns=10)
    p.add_secondary(95, "a")
    p.add_secondary(103, "b")
    pairs, dropped, _ = p.add_primary(100, "img")
    assert pairs[0].secondary == "b"
    assert dropped == [] and p.depths == (0, 1)  # 95 may still pair with a primary up to 105
    p.add_primary(120, "img2")
    _, dropped, _ = p.add_secondary(120, "c")
    assert [(d.side, d.stamp_ns) for d in dropped] == [("secondary", 95)]


def test_exact_mode_refuses_near_stamps() -> None:
    p: StampPairer[str, str] = StampPairer(capacity=4, slop_ns=0)
    p.add_secondary(99, "a")
    pairs, _, _ = p.add_primary(100, "img")
    assert pairs == []


def test_full_buffer_drops_oldest_with_reason() -> None:
    p: StampPairer[str, str] = StampPairer(capacity=2)
    p.add_primary(1, "a")
    p.add_primary(2, "b")
    _, dropped, _ = p.add_primary(3, "c")
    assert [(d.side, d.stamp_ns) for d in dropped] == [("primary", 1)]
    assert "buffer of 2" in dropped[0].reason
    assert p.depths == (2, 0)


def test_late_item_is_dropped() -> None:
    p: StampPairer[str, str] = StampPairer(capacity=4, jump_tolerance_ns=100)
    p.add_primary(10, "a")
    p.add_secondary(10, "x")
    _, dropped, _ = p.add_primary(5, "old")
    assert dropped and "after a newer pair" in dropped[0].reason


def test_rejects_bad_capacity() -> None:
    with pytest.raises(ValueError, match="capacity"):
        StampPairer(capacity=0)


def test_rejects_negative_slop() -> None:
    with pytest.raises(ValueError, match="slop"):
        StampPairer(slop_ns=-1)


S = 1_000_000_000


def _pair(p: StampPairer, stamp: int) -> list:
    p.add_primary(stamp, f"img{stamp}")
    return p.add_secondary(stamp, f"info{stamp}").pairs


def test_a_bag_replayed_pairs_every_frame_again() -> None:
    p: StampPairer[str, str] = StampPairer(capacity=4, slop_ns=50_000_000)
    stamps = [10 * S + k * S // 30 for k in range(18)]
    assert all(len(_pair(p, s)) == 1 for s in stamps)
    jump = p.add_primary(stamps[0], "again").jump
    assert jump is not None and (jump.from_ns, jump.to_ns) == (stamps[-1], stamps[0])
    offered = p.add_secondary(stamps[0], "info again")
    assert [x.primary for x in offered.pairs] == ["again"] and offered.jump is None
    assert all(len(_pair(p, s)) == 1 for s in stamps[1:])


def test_the_jump_is_reported_once_and_drops_what_waited_with_the_reason() -> None:
    p: StampPairer[str, str] = StampPairer(capacity=4, slop_ns=0)
    p.add_primary(100 * S, "unpaired")
    offered = p.add_primary(5 * S, "after the jump")
    assert offered.jump is not None and offered.jump.back_s == pytest.approx(95.0)
    assert [(d.side, d.stamp_ns) for d in offered.dropped] == [("primary", 100 * S)]
    assert "jumped back 95.000 s" in offered.dropped[0].reason
    assert p.add_secondary(5 * S, "info").jump is None  # the camera_info following it back is no second jump


def test_a_far_future_frame_does_not_poison_later_ones() -> None:
    p: StampPairer[str, str] = StampPairer(capacity=4, slop_ns=0)
    assert len(_pair(p, 20 * S)) == 1
    assert len(_pair(p, 2_150_000_000 * S)) == 1  # stamped in 2038
    assert [len(_pair(p, 20 * S + k * S // 30)) for k in range(1, 6)] == [1] * 5


def test_late_within_the_tolerance_is_late_not_a_jump() -> None:
    p: StampPairer[str, str] = StampPairer(capacity=4, slop_ns=0, jump_tolerance_ns=S)
    _pair(p, 10 * S)
    offered = p.add_primary(10 * S - S // 2, "late")
    assert offered.jump is None and "after a newer pair" in offered.dropped[0].reason


def test_rejects_negative_jump_tolerance() -> None:
    with pytest.raises(ValueError, match="time jump tolerance"):
        StampPairer(jump_tolerance_ns=-1)


def test_the_old_times_last_camera_info_after_the_new_times_first_image_still_pairs() -> None:
    """Two topics reorder at a loop: image 0.5 waits, image 0 jumps, then camera_infos 0.5 and 0 arrive."""
    p: StampPairer[str, str] = StampPairer(capacity=4, slop_ns=0)
    assert len(_pair(p, 0)) == 1
    assert p.add_primary(S // 2, "img old").pairs == []
    assert p.add_primary(0, "img new").jump is not None
    late = p.add_secondary(S // 2, "info old")
    assert [(x.primary, x.secondary) for x in late.pairs] == [("img old", "info old")] and not late.dropped
    new = p.add_secondary(0, "info new")
    assert [(x.primary, x.secondary) for x in new.pairs] == [("img new", "info new")]
    assert new.jump is None and not new.dropped
    assert p.depths == (0, 0)


def test_what_waited_from_the_old_time_is_dropped_once_both_sides_jumped() -> None:
    p: StampPairer[str, str] = StampPairer(capacity=4, slop_ns=0)
    assert len(_pair(p, 0)) == 1
    p.add_primary(S // 2, "img whose camera_info was lost")
    p.add_secondary(S // 3, "info whose image was lost")
    assert p.add_primary(0, "img new").dropped == []  # the camera_info side may still bring its partner
    offered = p.add_secondary(0, "info new")
    assert len(offered.pairs) == 1
    assert sorted((d.side, d.stamp_ns) for d in offered.dropped) == [("primary", S // 2), ("secondary", S // 3)]
    assert all("jumped back 0.500 s" in d.reason for d in offered.dropped)


def test_a_side_with_nothing_to_jump_back_from_brings_what_waits_into_the_new_time() -> None:
    p: StampPairer[str, str] = StampPairer(capacity=4, slop_ns=0)
    p.add_primary(100 * S, "from the future")
    p.add_secondary(5 * S, "info")
    offered = p.add_primary(5 * S, "img")
    assert [x.secondary for x in offered.pairs] == ["info"] and offered.jump is not None
    assert [(d.side, d.stamp_ns) for d in offered.dropped] == [("primary", 100 * S)]


def test_a_restarted_image_stream_pairs_again_once_it_reaches_the_camera_infos_stamps() -> None:
    """The images jump back while the camera_infos carry on: pairs resume when the stamps meet."""
    p: StampPairer[str, str] = StampPairer(capacity=4, slop_ns=0)
    assert len(_pair(p, 10 * S)) == 1
    assert p.add_primary(1 * S, "restarted").jump is not None
    assert p.add_secondary(11 * S, "info 11").pairs == []
    assert p.add_primary(11 * S, "img 11").pairs[0].secondary == "info 11"
    assert len(_pair(p, 12 * S)) == 1


@pytest.mark.parametrize("seed", range(20))
@pytest.mark.parametrize("offset_ns", [0, 1_000_000])
def test_a_bag_looped_pairs_every_frame_whatever_the_order_of_the_two_topics(seed: int, offset_ns: int) -> None:
    """Three loops of 7 frames, the topics merged at random with each at most 3 items ahead of the other.

    With ``offset_ns`` the camera_infos are stamped that much after their images, within the slop.
    """
    rng = random.Random(seed)
    stamps = [k * S // 30 for k in range(7)] * 3
    p: StampPairer[int, int] = StampPairer(capacity=4, slop_ns=2 * offset_ns)
    sent = {"primary": 0, "secondary": 0}
    pairs, dropped = [], []
    while min(sent.values()) < len(stamps):
        side = rng.choice([s for s in sent if sent[s] < len(stamps) and sent[s] - min(sent.values()) < 3])
        k = sent[side]
        sent[side] += 1
        if side == "primary":
            offered = p.add_primary(stamps[k], k)
        else:
            offered = p.add_secondary(stamps[k] + offset_ns, k)
        pairs += offered.pairs
        dropped += offered.dropped
    assert dropped == []
    assert sorted((x.primary, x.secondary) for x in pairs) == [(k, k) for k in range(len(stamps))]
