"""The recognizer's stamp joiner (``invariant_recognition.nodes._joiner``): parts of a frame by exact stamp,
the camera_info nearest within the slop, a bounded buffer that drops the oldest incomplete frame."""

from __future__ import annotations

import pytest

from invariant_recognition.nodes._joiner import StampJoiner

STREAMS = ("descriptors", "conics", "edges")
MS = 1_000_000


def _feed(joiner: StampJoiner, stamp: int, streams=STREAMS):
    done, dropped = [], []
    for stream in streams:
        d, x, _ = joiner.add(stream, stamp, f"{stream}@{stamp}")
        done += d
        dropped += x
    return done, dropped


def test_a_frame_completes_with_all_parts_and_the_nearest_camera_info():
    joiner = StampJoiner(STREAMS, capacity=4, slop_ns=20 * MS)
    joiner.add_camera_info(100 * MS - 15 * MS, "far")
    joiner.add_camera_info(100 * MS + 5 * MS, "near")
    done, dropped = _feed(joiner, 100 * MS)
    assert dropped == [] and len(done) == 1
    (frame,) = done
    assert frame.stamp_ns == 100 * MS and frame.camera_info == "near"
    assert frame.parts == {s: f"{s}@{100 * MS}" for s in STREAMS} and joiner.depth == 0


def test_a_frame_waits_for_a_camera_info_within_the_slop():
    joiner = StampJoiner(STREAMS, capacity=4, slop_ns=10 * MS)
    joiner.add_camera_info(0, "too early")
    assert _feed(joiner, 50 * MS) == ([], []) and joiner.depth == 1
    done, _, _ = joiner.add_camera_info(58 * MS, "in time")
    assert [(f.stamp_ns, f.camera_info) for f in done] == [(50 * MS, "in time")]


def test_parts_arriving_skewed_by_fewer_frames_than_the_capacity_all_complete():
    # Conics of ten frames first (as when the descriptor process lags), then the rest.
    joiner = StampJoiner(STREAMS, capacity=10, slop_ns=0)
    stamps = [k * 33 * MS for k in range(10)]
    for s in stamps:
        joiner.add_camera_info(s, s)
        assert _feed(joiner, s, ("conics",)) == ([], [])
    done = []
    for s in stamps:
        d, dropped = _feed(joiner, s, ("descriptors", "edges"))
        assert dropped == []
        done += d
    assert [f.stamp_ns for f in done] == stamps


def test_beyond_the_capacity_the_oldest_incomplete_frame_is_dropped_with_what_it_missed():
    joiner = StampJoiner(STREAMS, capacity=3, slop_ns=0)
    dropped = []
    for k in range(5):
        dropped += _feed(joiner, k, ("conics",))[1]
    assert [d.stamp_ns for d in dropped] == [0, 1]
    assert dropped[0].reason == "missing descriptors, edges before the buffer of 3 frames filled"
    assert joiner.depth == 3


def test_a_complete_frame_without_camera_info_is_dropped_saying_so():
    joiner = StampJoiner(STREAMS, capacity=1, slop_ns=MS)
    _feed(joiner, 0)
    (dropped,) = _feed(joiner, 10 * MS, ("conics",))[1]
    assert dropped.stamp_ns == 0 and dropped.reason.startswith("no camera_info within 1000000 ns")


@pytest.mark.parametrize(("streams", "capacity", "slop", "message"), [
    ((), 1, 0, "at least one stream"), (STREAMS, 0, 0, "capacity must be at least 1"),
    (STREAMS, 1, -1, "slop must not be negative")])
def test_bad_settings_are_refused(streams, capacity, slop, message):
    with pytest.raises(ValueError, match=message):
        StampJoiner(streams, capacity, slop)


def test_an_unknown_stream_is_refused():
    with pytest.raises(KeyError, match="unknown stream 'images'"):
        StampJoiner(STREAMS).add("images", 0, None)


def test_a_replayed_bag_joins_again_and_the_jump_is_reported() -> None:
    s = 1_000_000_000
    joiner = StampJoiner(("descriptors", "conics"), capacity=30, slop_ns=0)
    stamps = [10 * s + k * s // 30 for k in range(18)]
    jumps = []
    for _ in range(2):
        for stamp in stamps:
            jumps.append(joiner.add_camera_info(stamp, stamp).jump)
            jumps.append(joiner.add("conics", stamp, stamp).jump)
            done, _, jump = joiner.add("descriptors", stamp, stamp)
            jumps.append(jump)
            assert [d.stamp_ns for d in done] == [stamp]
    reported = [j for j in jumps if j is not None]
    assert len(reported) == 1 and (reported[0].from_ns, reported[0].to_ns) == (stamps[-1], stamps[0])
