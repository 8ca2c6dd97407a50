"""The ``rosbag2`` metadata record: what rosbag2 Jazzy writes as ``metadata.yaml``.

rosbag2's MCAP storage plugin stores the bag metadata inside the file, in a
Metadata record named ``rosbag2`` whose key ``serialized_metadata`` holds the
YAML of ``rosbag2_storage::BagMetadata`` (version 9 in Jazzy, without the
``rosbag2_bagfile_information`` root that ``metadata.yaml`` has).  Times are
nanoseconds: ``starting_time`` since the epoch (the earliest log time; 2^63-1
for an empty bag, as rosbag2 writes it), ``duration`` from it to the latest.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

from invariant_recognition.errors import BagError
from invariant_recognition.yaml_text import load_yaml

from . import _yaml
from .qos import OfferedQos, qos_profiles_from_yaml

__all__ = [
    "METADATA_NAME",
    "METADATA_KEY",
    "METADATA_VERSION",
    "ROS_DISTRO",
    "TopicEntry",
    "serialize_bag_metadata",
    "parse_bag_metadata",
]

METADATA_NAME = "rosbag2"
METADATA_KEY = "serialized_metadata"
METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
_EMPTY_START = 2**63 - 1


@dataclass(frozen=True)
class TopicEntry:
    """One topic of the bag metadata: ``topics_with_message_count[i]``."""

    name: str
    type: str
    message_count: int
    offered_qos_profiles: Sequence[OfferedQos] = field(default_factory=tuple)
    type_description_hash: str = ""
    serialization_format: str = "cdr"


def serialize_bag_metadata(
    file_name: str,
    topics: Sequence[TopicEntry],
    start_ns: int | None,
    end_ns: int | None,
    ros_distro: str = ROS_DISTRO,
) -> str:
    """The ``serialized_metadata`` YAML of a single-file MCAP bag.

    ``file_name``: the bag file's base name; ``start_ns``/``end_ns``: earliest
    and latest message log time in ns (``None`` for an empty bag).
    """
    message_count = sum(t.message_count for t in topics)
    if start_ns is None or end_ns is None:
        start, duration = _EMPTY_START, 0
    else:
        start, duration = start_ns, end_ns - start_ns
    node: dict[str, Any] = {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": message_count,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.type,
                    "serialization_format": t.serialization_format,
                    "offered_qos_profiles": [p.to_dict() for p in t.offered_qos_profiles],
                    "type_description_hash": t.type_description_hash,
                },
                "message_count": t.message_count,
            }
            for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [
            {
                "path": file_name,
                "starting_time": {"nanoseconds_since_epoch": start},
                "duration": {"nanoseconds": duration},
                "message_count": message_count,
            }
        ],
        "custom_data": None,
        "ros_distro": ros_distro,
    }
    return _yaml.dump(node)


def parse_bag_metadata(text: str) -> dict[str, Any]:
    """Parse ``serialized_metadata`` (any version) into a dict.

    Returns the YAML mapping with ``topics_with_message_count`` turned into a
    list of :class:`TopicEntry` (QoS strings of versions <= 8 parsed too).
    Raises :class:`BagError` if it is not a mapping of the expected shape.
    """
    node = load_yaml(text, lambda reason: BagError(f"rosbag2 metadata is not YAML: {reason}"))
    if isinstance(node, dict) and "rosbag2_bagfile_information" in node:
        node = node["rosbag2_bagfile_information"]
    if not isinstance(node, dict) or "version" not in node:
        raise BagError(f"rosbag2 metadata has no version: {str(text)[:80]!r}")
    entries = []
    for item in node.get("topics_with_message_count") or []:
        try:
            meta = item["topic_metadata"]
            entries.append(
                TopicEntry(
                    name=meta["name"],
                    type=meta["type"],
                    message_count=int(item.get("message_count", 0)),
                    offered_qos_profiles=tuple(qos_profiles_from_yaml(meta.get("offered_qos_profiles"))),
                    type_description_hash=meta.get("type_description_hash") or "",
                    serialization_format=meta.get("serialization_format", "cdr"),
                )
            )
        except (KeyError, TypeError):
            raise BagError(f"rosbag2 metadata topic entry is malformed: {item!r}") from None
    node = dict(node)
    node["topics_with_message_count"] = entries
    return node
