"""Bags in every rosbag2 form, written by ``rosbags`` (a writer nobody here wrote), for the reader tests.

:func:`write_form` writes String messages on ``/chatter`` (and, every
third one, on ``/other``) in the storage (``mcap``, ``sqlite3``), rosbag2
compression (``none``, ``file``, ``message``) and number of files asked for.
rosbags writes one file per bag, so a split bag is made as rosbag2 makes
one: parts recorded one after the other, their files in one directory and
one ``metadata.yaml`` listing them in order with the summed counts.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import NamedTuple

import yaml
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

__all__ = ["TYPESTORE", "Row", "rows", "write_form", "humble_form"]

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
_STRING = "std_msgs/msg/String"
T0 = 1_700_000_000_000_000_000
STEP_NS = 10_000_000


class Row(NamedTuple):
    """One message written: topic, log time (ns), text."""

    topic: str
    stamp_ns: int
    text: str


def rows(n: int) -> list[Row]:
    """``n`` messages 10 ms apart, every third also on ``/other`` 1 us later."""
    out = []
    for i in range(n):
        out.append(Row("/chatter", T0 + i * STEP_NS, f"chatter {i:03d} " + "x" * 40))
        if i % 3 == 0:
            out.append(Row("/other", T0 + i * STEP_NS + 1_000, f"other {i:03d}"))
    return out


def _write_one(path: Path, storage: str, compression: str, part: list[Row], version: int = 9) -> None:
    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    writer = Writer(path, version=version, storage_plugin=plugin)
    if compression != "none":
        writer.set_compression({"file": CompressionMode.FILE, "message": CompressionMode.MESSAGE}[compression],
                               CompressionFormat.ZSTD)
    cls = TYPESTORE.types[_STRING]
    with writer:
        conns = {t: writer.add_connection(t, _STRING, typestore=TYPESTORE) for t in ("/chatter", "/other")}
        for row in part:
            writer.write(conns[row.topic], row.stamp_ns, TYPESTORE.serialize_cdr(cls(data=row.text), _STRING))


def write_form(path: Path, storage: str, compression: str, data: list[Row], files: int = 1) -> Path:
    """A bag directory at ``path`` holding ``data`` in ``files`` storage files."""
    if files == 1:
        _write_one(path, storage, compression, data)
        return path
    size = -(-len(data) // files)
    parts = [data[k * size:(k + 1) * size] for k in range(files)]
    path.mkdir()
    merged = None
    for k, part in enumerate(parts):
        scratch = path.parent / f".{path.name}.part{k}"
        _write_one(scratch, storage, compression, part)
        meta = yaml.safe_load((scratch / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        (old,) = meta["relative_file_paths"]
        new = f"{path.name}_{k}{old[len(scratch.name):]}"  # keeps .mcap, .db3 or .db3.zstd
        shutil.move(scratch / old, path / new)
        shutil.rmtree(scratch)
        meta["relative_file_paths"] = [new]
        meta["files"][0]["path"] = new
        if merged is None:
            merged = meta
            continue
        end = max(merged["starting_time"]["nanoseconds_since_epoch"] + merged["duration"]["nanoseconds"],
                  meta["starting_time"]["nanoseconds_since_epoch"] + meta["duration"]["nanoseconds"])
        merged["duration"]["nanoseconds"] = end - merged["starting_time"]["nanoseconds_since_epoch"]
        merged["message_count"] += meta["message_count"]
        merged["relative_file_paths"] += meta["relative_file_paths"]
        merged["files"] += meta["files"]
        counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
        for topic in merged["topics_with_message_count"]:
            topic["message_count"] += counts[topic["topic_metadata"]["name"]]
    (path / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": merged}))
    return path


#: The offered QoS a Humble publisher records: a YAML string with the rmw enums as integers.
HUMBLE_QOS = ("- history: 1\n  depth: 7\n  reliability: 2\n  durability: 2\n"
              "  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n"
              "  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n"
              "  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n"
              "  avoid_ros_namespace_conventions: false")


def humble_form(path: Path, data: list[Row]) -> Path:
    """A bag as Humble's ``ros2 bag record`` leaves it: sqlite3 schema 3 without message
    definitions, ``metadata.yaml`` version 5 without type hashes, QoS as a YAML string
    (depth 7, best effort, volatile)."""
    import sqlite3

    _write_one(path, "sqlite3", "none", data, version=8)
    (db,) = path.glob("*.db3")
    with sqlite3.connect(db) as con:
        con.execute("UPDATE schema SET schema_version = 3, ros_distro = 'humble'")
        con.execute("DROP TABLE message_definitions")
        con.execute("UPDATE topics SET offered_qos_profiles = ?, type_description_hash = ''", (HUMBLE_QOS,))
    con.close()
    meta = yaml.safe_load((path / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    info["version"] = 5
    info.pop("ros_distro")
    info.pop("custom_data", None)
    for topic in info["topics_with_message_count"]:
        topic["topic_metadata"].pop("type_description_hash")
        topic["topic_metadata"]["offered_qos_profiles"] = HUMBLE_QOS
    (path / "metadata.yaml").write_text(yaml.safe_dump(meta))
    return path
