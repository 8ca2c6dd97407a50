"""A bag directory's metadata.yaml: every malformed value is refused naming the file, the key and the value.

Each case starts from the metadata.yaml rosbags writes for a good MCAP bag
and changes one thing.
"""

from __future__ import annotations

import pytest
import yaml

from invariant_recognition.errors import BagError
from msg_adapters.bag import BagReader, read_bag_directory

from rosbag2_forms import rows, write_form


@pytest.fixture
def bag(tmp_path):
    return write_form(tmp_path / "bag", "mcap", "none", rows(6))


def _edit(bag, change) -> None:
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())
    change(meta["rosbag2_bagfile_information"])
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta))


def test_the_good_file_reads(bag):
    info = read_bag_directory(bag)
    assert (info.version, info.storage_identifier, info.files) == (9, "mcap", (bag / "bag.mcap",))
    assert [(t.name, t.message_count) for t in info.topics] == [("/chatter", 6), ("/other", 2)]
    assert (info.message_count, info.start_ns) == (8, rows(6)[0].stamp_ns)


def test_not_utf8_is_refused(bag):
    (bag / "metadata.yaml").write_bytes(b"rosbag2_bagfile_information:\n  version: 9\n  name: \xff\xfe\n")
    with pytest.raises(BagError, match=r"metadata.yaml: not UTF-8 text \(byte 0xff at offset 50\)"):
        BagReader(bag)


def test_not_yaml_is_refused(bag):
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    with pytest.raises(BagError, match=r"metadata.yaml: malformed YAML at line 2"):
        BagReader(bag)


def test_no_root_mapping_is_refused(bag):
    (bag / "metadata.yaml").write_text("- just\n- a list\n")
    with pytest.raises(BagError, match=r"metadata.yaml: .*is not a mapping but \['just', 'a list'\]"):
        BagReader(bag)


@pytest.mark.parametrize("key,value,message", [
    ("version", "nine", r"rosbag2_bagfile_information.version must be an integer, got 'nine'"),
    ("version", 10, r"metadata version 10 is not one of 1..9"),
    ("storage_identifier", 3, r"storage_identifier must be a string, got 3"),
    ("storage_identifier", "rosbag_v1", r"storage 'rosbag_v1' is not supported"),
    ("relative_file_paths", "bag.mcap", r"relative_file_paths must be a list of file names, got 'bag.mcap'"),
    ("relative_file_paths", [7], r"relative_file_paths must hold file names, got 7"),
    ("relative_file_paths", [], r"relative_file_paths lists no storage file"),
    ("message_count", "8", r"message_count must be an integer, got '8'"),
    ("duration", 5, r"duration must be a mapping, got 5"),
    ("starting_time", {"nanoseconds_since_epoch": "soon"},
     r"starting_time.nanoseconds_since_epoch must be an integer number of nanoseconds, got 'soon'"),
    ("topics_with_message_count", {"a": 1}, r"topics_with_message_count must be a list, got \{'a': 1\}"),
    ("topics_with_message_count", ["topic"], r"topics_with_message_count\[0\]. is not a mapping but 'topic'"),
    ("compression_mode", "chunk", r"compression mode 'chunk' is not one of file, message or none"),
    ("compression_mode", True, r"compression_mode must be a string, got True"),
])
def test_a_value_of_the_wrong_type_is_refused(bag, key, value, message):
    _edit(bag, lambda info: info.__setitem__(key, value))
    with pytest.raises(BagError, match=rf"{bag}/metadata.yaml: .*{message}"):
        BagReader(bag)


def test_a_topic_count_of_the_wrong_type_is_refused(bag):
    _edit(bag, lambda info: info["topics_with_message_count"][1].__setitem__("message_count", [2]))
    with pytest.raises(BagError, match=r"topics_with_message_count\[1\].message_count must be an integer, got \[2\]"):
        BagReader(bag)


def test_a_compression_format_not_zstd_is_refused(bag):
    _edit(bag, lambda info: info.update(compression_mode="file", compression_format="lz4"))
    with pytest.raises(BagError, match=r"compression format 'lz4' is not supported \(supported: zstd\)"):
        BagReader(bag)


@pytest.mark.parametrize("name", ["../outside.mcap", "sub/../../outside.mcap"])
def test_a_path_up_out_of_the_bag_is_not_followed(bag, tmp_path, name):
    outside = write_form(tmp_path / "other", "mcap", "none", rows(3))
    (outside / "other.mcap").rename(tmp_path / "outside.mcap")
    _edit(bag, lambda info: info.update(relative_file_paths=[name]))
    with pytest.raises(BagError, match=rf"storage file '{name}' lies outside the bag directory; not following it"):
        BagReader(bag)


def test_an_absolute_path_is_not_followed(bag):
    _edit(bag, lambda info: info.update(relative_file_paths=[str(bag / "bag.mcap")]))
    with pytest.raises(BagError, match=r"lies outside the bag directory; not following it"):
        BagReader(bag)


def test_a_missing_storage_file_is_refused(bag):
    _edit(bag, lambda info: info.update(relative_file_paths=["bag.mcap", "bag_1.mcap"]))
    with pytest.raises(BagError, match=rf"storage file 'bag_1.mcap' is not in {bag}"):
        BagReader(bag)


def test_a_foxy_path_relative_to_the_parent_is_found_by_its_name(bag):
    """Metadata versions before 4 named the files as ``<bag>/<file>``."""
    _edit(bag, lambda info: info.update(version=3, relative_file_paths=["bag/bag.mcap"]))
    assert read_bag_directory(bag).files == (bag / "bag.mcap",)
    assert BagReader(bag).message_count == 8
