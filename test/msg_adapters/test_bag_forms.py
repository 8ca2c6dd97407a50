"""Every rosbag2 form from Humble to Jazzy reads as the messages written into it.

The bags are written by ``rosbags`` (:mod:`rosbag2_forms`): MCAP and sqlite3
storage, no compression, zstd file compression and zstd message
compression, in one file or split into three; a bare ``.db3`` file; and a
Humble bag (sqlite3 schema 3, metadata version 5, QoS as a string).  Each
must give back exactly the topics, counts, times and texts written.
"""

from __future__ import annotations

import itertools

import pytest
from std_msgs.msg import String

from invariant_recognition.errors import BagCorruptError, BagError
from msg_adapters.bag import BagReader
from msg_adapters.bag.qos import OfferedQos

from rosbag2_forms import humble_form, rows, write_form

N = 30
STORAGES = ("mcap", "sqlite3")
COMPRESSIONS = ("none", "file", "message")


def _check(reader: BagReader, data) -> None:
    got = [(m.topic, m.log_time_ns, m.deserialize()) for m in reader.messages()]
    assert got == [(r.topic, r.stamp_ns, String(data=r.text)) for r in data]
    counts = {t: sum(r.topic == t for r in data) for t in ("/chatter", "/other")}
    assert {t.name: (t.type, t.count) for t in reader.topics()} == {
        t: ("std_msgs/msg/String", n) for t, n in counts.items()}
    assert reader.message_count == len(data)
    assert (reader.start_ns, reader.end_ns) == (data[0].stamp_ns, max(r.stamp_ns for r in data))


@pytest.mark.parametrize("storage,compression,files", list(itertools.product(STORAGES, COMPRESSIONS, (1, 3))))
def test_every_storage_compression_and_split_form_reads(tmp_path, storage, compression, files):
    data = rows(N)
    bag = write_form(tmp_path / "bag", storage, compression, data, files=files)
    reader = BagReader(bag)
    assert len(reader.files) == files
    assert reader.storage_identifier == storage
    assert (reader.compression_format, reader.compression_mode) == (
        ("", "") if compression == "none" else ("zstd", compression))
    _check(reader, data)
    assert reader.definition("/chatter").text.strip() == "string data"
    reader.close()


def test_a_bare_db3_file_reads(tmp_path):
    data = rows(N)
    bag = write_form(tmp_path / "bag", "sqlite3", "none", data)
    (db,) = bag.glob("*.db3")
    _check(BagReader(db), data)


def test_a_humble_bag_reads_with_its_qos(tmp_path):
    data = rows(N)
    reader = BagReader(humble_form(tmp_path / "humble", data))
    _check(reader, data)
    (qos,) = reader.topics()[0].qos_profiles
    assert qos == OfferedQos(depth=7, reliability="best_effort", durability="volatile")
    assert reader.definition("/chatter") is None  # Humble stored no definitions


def test_a_split_mcap_bag_with_a_truncated_last_file_reads_up_to_the_cut(tmp_path):
    """The readable part of a damaged MCAP file is kept also inside a split bag."""
    data = rows(N)
    bag = write_form(tmp_path / "bag", "mcap", "none", data, files=3)
    last = sorted(bag.glob("*.mcap"))[-1]
    last.write_bytes(last.read_bytes()[:-40])  # the summary and footer of the last file are gone
    with pytest.raises(BagCorruptError, match=rf"{last.name}: truncated"):
        BagReader(bag)
    reader = BagReader(bag, on_damage="stop")
    got = [(m.topic, m.log_time_ns) for m in reader.messages()]
    assert got == [(r.topic, r.stamp_ns) for r in data]  # 40 bytes are summary: every message is there
    assert reader.damage.startswith(f"{last.name}: truncated")


def test_a_damaged_sqlite3_bag_is_refused_naming_it(tmp_path):
    bag = write_form(tmp_path / "bag", "sqlite3", "none", rows(N))
    (db,) = bag.glob("*.db3")
    db.write_bytes(db.read_bytes()[: db.stat().st_size // 2])
    with pytest.raises(BagCorruptError, match=rf"{bag}: rosbags cannot open it"):
        BagReader(bag)


def test_a_directory_without_metadata_holding_several_files_is_refused(tmp_path):
    bag = write_form(tmp_path / "bag", "mcap", "none", rows(N), files=2)
    (bag / "metadata.yaml").unlink()
    with pytest.raises(BagError, match=r"has no metadata.yaml, so it must hold exactly one .mcap or .db3 file "
                                       r"\(found bag_0.mcap, bag_1.mcap\)"):
        BagReader(bag)


def test_a_compressed_storage_file_alone_is_refused(tmp_path):
    bag = write_form(tmp_path / "bag", "mcap", "file", rows(N))
    (zst,) = bag.glob("*.zstd")
    with pytest.raises(BagError, match="is a compressed storage file; open the bag directory"):
        BagReader(zst)
