"""Truncated, garbage and wrong-magic files: clear errors naming the file; the readable part stays readable."""

from __future__ import annotations

import logging

import pytest
from std_msgs.msg import String

from invariant_recognition.errors import BagCorruptError
from msg_adapters.bag import BagReader, BagWriter

N_MESSAGES = 60


@pytest.fixture(scope="module")
def good_bag(tmp_path_factory):
    """60 String messages in chunks of about 256 bytes (so a cut loses only the tail)."""
    path = tmp_path_factory.mktemp("damage") / "good.mcap"
    with BagWriter(path, compression="zstd", chunk_size=256) as bag:
        for i in range(N_MESSAGES):
            bag.write("/chatter", String(data=f"message number {i:03d}"), 1_000_000 + i * 1_000)
    return path


def _chunk_ends(path) -> list[tuple[int, int]]:
    """(byte offset where each chunk record ends, messages in it), read with the mcap library."""
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader, breakup_chunk

    out = []
    with open(path, "rb") as stream:
        for record in StreamReader(stream, emit_chunks=True).records:
            if isinstance(record, Chunk):
                out.append((stream.tell(), sum(type(r).__name__ == "Message" for r in breakup_chunk(record))))
    return out


def test_sample_bag_has_many_chunks(good_bag):
    ends = _chunk_ends(good_bag)
    assert len(ends) >= 5 and sum(n for _, n in ends) == N_MESSAGES


def _cut(good, tmp_path, fraction: float):
    data = good.read_bytes()
    cut = tmp_path / f"cut_{int(fraction * 100)}.mcap"
    cut.write_bytes(data[: int(len(data) * fraction)])
    return cut


@pytest.mark.parametrize("fraction", [0.02, 0.3, 0.5, 0.8, 0.97])
def test_truncated_bag_raises_naming_the_file(good_bag, tmp_path, fraction):
    cut = _cut(good_bag, tmp_path, fraction)
    with pytest.raises(BagCorruptError, match=rf"{cut.name}: .*(truncated|damaged)"):
        BagReader(cut)


@pytest.mark.parametrize("fraction", [0.3, 0.5, 0.8, 0.97])
def test_truncated_bag_yields_its_readable_prefix_then_reports(good_bag, tmp_path, fraction, caplog):
    cut = _cut(good_bag, tmp_path, fraction)
    with caplog.at_level(logging.WARNING):
        reader = BagReader(cut, on_damage="stop")
        got = [m.deserialize().data for m in reader.messages()]
    # Exactly the messages of the chunks that end before the cut, in order.
    expected = sum(n for end, n in _chunk_ends(good_bag) if end <= cut.stat().st_size)
    assert got == [f"message number {i:03d}" for i in range(expected)]
    assert reader.damage is not None and "truncated" in reader.damage
    assert cut.name in caplog.text
    assert reader.message_count == len(got)


def test_truncated_bag_with_raise_policy_fails_after_the_prefix(good_bag, tmp_path):
    cut = _cut(good_bag, tmp_path, 0.5)
    reader = BagReader(cut, on_damage="stop")
    got = []
    with pytest.raises(BagCorruptError, match=rf"{cut.name}: truncated.*messages read before the damage"):
        for msg in reader.messages(on_damage="raise"):
            got.append(msg)
    assert 0 < len(got) < N_MESSAGES


def test_garbage_file_is_not_a_bag(tmp_path):
    path = tmp_path / "garbage.mcap"
    path.write_bytes(bytes(range(256)) * 8)
    with pytest.raises(BagCorruptError, match=r"garbage.mcap: not an MCAP bag \(bad magic"):
        BagReader(path)


def test_wrong_magic_is_not_a_bag(good_bag, tmp_path):
    path = tmp_path / "magic.mcap"
    path.write_bytes(b"\x89MCAP1\r\n" + good_bag.read_bytes()[8:])
    with pytest.raises(BagCorruptError, match=r"magic.mcap: not an MCAP bag \(bad magic b'\\x89MCAP1"):
        BagReader(path)


def test_empty_file_is_not_a_bag(tmp_path):
    path = tmp_path / "empty.mcap"
    path.write_bytes(b"")
    with pytest.raises(BagCorruptError, match="empty.mcap: empty file"):
        BagReader(path)


def test_magic_only_is_truncated(tmp_path):
    path = tmp_path / "magic_only.mcap"
    path.write_bytes(b"\x89MCAP0\r\n")
    with pytest.raises(BagCorruptError, match="magic_only.mcap: truncated or damaged header record"):
        BagReader(path)


def test_corrupted_chunk_fails_its_crc(good_bag, tmp_path):
    """A flipped byte inside a chunk of an otherwise intact file: the summary opens, reading stops there."""
    data = bytearray(good_bag.read_bytes())
    middle = len(data) // 3
    data[middle] ^= 0xFF
    path = tmp_path / "flipped.mcap"
    path.write_bytes(bytes(data))
    reader = BagReader(path)
    got = []
    with pytest.raises(BagCorruptError, match=r"flipped.mcap: damaged near byte \d+"):
        for msg in reader.messages():
            got.append(msg.deserialize().data)
    assert got == [f"message number {i:03d}" for i in range(len(got))]
    assert len(got) < N_MESSAGES
