"""``bag info``: the numbers it prints are the bag's, and bad bags fail naming the file (exit 2)."""

from __future__ import annotations

import re

import pytest
import yaml
from std_msgs.msg import String

from invariant_recognition.cli import main
from msg_adapters.bag import BagWriter

from rosbag2_forms import rows, write_form

T0 = 1_700_000_000_000_000_000


@pytest.fixture
def bag(tmp_path):
    path = tmp_path / "info.mcap"
    with BagWriter(path, compression="lz4") as writer:
        for i in range(21):  # 21 messages 50 ms apart on /fast: 20 Hz over 1 s
            writer.write("/fast", String(data=str(i)), T0 + i * 50_000_000)
        for i in range(3):  # 3 messages 0.5 s apart on /slow: 2 Hz
            writer.write("/slow", String(data=str(i)), T0 + 10_000 + i * 500_000_000)
    return path


def test_info_prints_topics_counts_frequency_and_times(bag, capsys):
    assert main(["bag", "info", str(bag)]) == 0
    out = capsys.readouterr().out
    assert f"Files:             {bag}" in out
    assert "Compression:       lz4" in out
    assert "Duration:          1.000010000s" in out  # /slow ends 10 us after 1 s
    assert "Messages:          24" in out
    assert "Start:             Nov 14 2023 22:13:20.000000000 UTC (1700000000.000000000)" in out
    assert "End:               Nov 14 2023 22:13:21.000010000 UTC (1700000001.000010000)" in out
    fast = re.search(r"Topic: /fast +\| Type: std_msgs/msg/String \| Count: 21 \| Frequency: ([\d.]+) Hz", out)
    slow = re.search(r"Topic: /slow +\| Type: std_msgs/msg/String \| Count: 3 \| Frequency: ([\d.]+) Hz", out)
    assert float(fast.group(1)) == pytest.approx(20.0, abs=1e-3)
    assert float(slow.group(1)) == pytest.approx(2.0, abs=1e-3)
    size = re.search(r"Bag size: +([\d.]+) KiB", out)
    assert float(size.group(1)) == pytest.approx(bag.stat().st_size / 1024, abs=0.05)


def test_info_of_a_truncated_bag_prints_the_readable_part_and_fails(bag, tmp_path, capsys):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(bag.read_bytes()[:-50])
    assert main(["bag", "info", str(cut)]) == 2
    captured = capsys.readouterr()
    assert "Messages:          24" in captured.out
    assert f"error: {cut}: truncated" in captured.err


def test_info_of_a_garbage_file_fails_naming_it(tmp_path, capsys):
    path = tmp_path / "noise.mcap"
    path.write_bytes(b"this is not a bag at all" * 10)
    assert main(["bag", "info", str(path)]) == 2
    assert f"error: {path}: not an MCAP bag (bad magic" in capsys.readouterr().err


def test_info_of_a_missing_file_fails_naming_it(tmp_path, capsys):
    assert main(["bag", "info", str(tmp_path / "absent.mcap")]) == 2
    assert "cannot open bag" in capsys.readouterr().err


# -- every rosbag2 form, and bad metadata.yaml --------------------------------------------------

@pytest.mark.parametrize("storage,compression,expected", [
    ("mcap", "none", "none (MCAP chunks)"),
    ("mcap", "message", "zstd (rosbag2 message compression); none (MCAP chunks)"),
    ("mcap", "file", "zstd (rosbag2 file compression)"),
    ("sqlite3", "none", "none"),
    ("sqlite3", "message", "zstd (rosbag2 message compression)"),
    ("sqlite3", "file", "zstd (rosbag2 file compression)"),
])
def test_info_names_the_storage_and_its_compression(tmp_path, capsys, storage, compression, expected):
    data = rows(10)
    bag = write_form(tmp_path / "bag", storage, compression, data, files=2)
    assert main(["bag", "info", str(bag)]) == 0
    out = capsys.readouterr().out
    assert f"Storage id:        {storage}\n" in out
    assert f"Compression:       {expected}\n" in out
    assert f"Messages:          {len(data)}\n" in out
    files = sorted(p for p in bag.iterdir() if p.name != "metadata.yaml")
    assert f"Files:             {files[0]}\n                   {files[1]}\n" in out
    assert re.search(r"Topic: /chatter +\| Type: std_msgs/msg/String \| Count: 10 \| Frequency: 100.000 Hz", out)


def test_info_of_a_bag_directory_with_wrong_value_types_fails_naming_the_value(tmp_path, capsys):
    bag = write_form(tmp_path / "bag", "mcap", "none", rows(4))
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())
    meta["rosbag2_bagfile_information"]["message_count"] = "five"
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta))
    assert main(["bag", "info", str(bag)]) == 2
    err = capsys.readouterr().err
    assert f"error: {bag}/metadata.yaml: rosbag2_bagfile_information.message_count must be an integer, got 'five'" in err
    assert "Traceback" not in err


def test_info_of_a_bag_directory_whose_metadata_is_not_utf8_fails_naming_it(tmp_path, capsys):
    bag = write_form(tmp_path / "bag", "mcap", "none", rows(4))
    (bag / "metadata.yaml").write_bytes((bag / "metadata.yaml").read_bytes().replace(b"/chatter", b"/ch\xe9tter"))
    assert main(["bag", "info", str(bag)]) == 2
    assert f"error: {bag}/metadata.yaml: not UTF-8 text (byte 0xe9" in capsys.readouterr().err
