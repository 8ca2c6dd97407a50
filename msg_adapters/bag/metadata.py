"""rosbag2 bag metadata: the ``rosbag2`` MCAP record and a bag directory's ``metadata.yaml``.

rosbag2's MCAP storage plugin stores the bag metadata inside the file, in a
Metadata record named ``rosbag2`` whose key ``serialized_metadata`` holds the
YAML of ``rosbag2_storage::BagMetadata`` (version 9 in Jazzy, without the
``rosbag2_bagfile_information`` root that ``metadata.yaml`` has).  Times are
nanoseconds: ``starting_time`` since the epoch (the earliest log time; 2^63-1
for an empty bag, as rosbag2 writes it), ``duration`` from it to the latest.

:func:`read_bag_directory` reads and checks the ``metadata.yaml`` of a bag
directory of any version rosbag2 has written (1 to 9, Foxy to Jazzy):
every value used has its type checked, and a storage file named outside
the bag directory (an absolute path or one with ``..``) is refused rather
than followed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any, Sequence

from invariant_recognition.errors import BagError, shown
from invariant_recognition.yaml_text import load_yaml

from . import _yaml
from .qos import OfferedQos, qos_profiles_from_yaml

__all__ = [
    "METADATA_NAME",
    "METADATA_KEY",
    "METADATA_VERSION",
    "ROS_DISTRO",
    "METADATA_FILE",
    "STORAGE_IDENTIFIERS",
    "COMPRESSION_MODES",
    "TopicEntry",
    "FileEntry",
    "BagDirectory",
    "serialize_bag_metadata",
    "metadata_file_text",
    "parse_bag_metadata",
    "read_bag_directory",
]

METADATA_NAME = "rosbag2"
METADATA_KEY = "serialized_metadata"
METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
_EMPTY_START = 2**63 - 1
#: The metadata file of a rosbag2 bag directory.
METADATA_FILE = "metadata.yaml"
#: Storage plugins whose files this package reads.
STORAGE_IDENTIFIERS = ("mcap", "sqlite3")
#: rosbag2 compression modes: none, each storage file compressed, each message compressed.
COMPRESSION_MODES = ("", "file", "message")
_COMPRESSION_FORMATS = ("", "zstd")
_LATEST_VERSION = 9


@dataclass(frozen=True)
class TopicEntry:
    """One topic of the bag metadata: ``topics_with_message_count[i]``."""

    name: str
    type: str
    message_count: int
    offered_qos_profiles: Sequence[OfferedQos] = field(default_factory=tuple)
    type_description_hash: str = ""
    serialization_format: str = "cdr"


@dataclass(frozen=True)
class FileEntry:
    """One storage file of the bag metadata (``files[i]``): base name, messages, log times in ns."""

    path: str
    message_count: int
    start_ns: int | None
    end_ns: int | None


def _span(start_ns: int | None, end_ns: int | None) -> tuple[int, int]:
    if start_ns is None or end_ns is None:
        return _EMPTY_START, 0
    return start_ns, end_ns - start_ns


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
    files = [FileEntry(file_name, sum(t.message_count for t in topics), start_ns, end_ns)]
    return _yaml.dump(_metadata_node(files, topics, ros_distro))


def metadata_file_text(files: Sequence[FileEntry], topics: Sequence[TopicEntry], ros_distro: str = ROS_DISTRO) -> str:
    """The ``metadata.yaml`` of an MCAP bag directory holding ``files`` (in order), as rosbag2 writes it."""
    return _yaml.dump({"rosbag2_bagfile_information": _metadata_node(files, topics, ros_distro)}) + "\n"


def _metadata_node(files: Sequence[FileEntry], topics: Sequence[TopicEntry], ros_distro: str) -> dict[str, Any]:
    message_count = sum(t.message_count for t in topics)
    starts = [f.start_ns for f in files if f.start_ns is not None]
    ends = [f.end_ns for f in files if f.end_ns is not None]
    start, duration = _span(min(starts) if starts else None, max(ends) if ends else None)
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
        "relative_file_paths": [f.path for f in files],
        "files": [
            {
                "path": f.path,
                "starting_time": {"nanoseconds_since_epoch": _span(f.start_ns, f.end_ns)[0]},
                "duration": {"nanoseconds": _span(f.start_ns, f.end_ns)[1]},
                "message_count": f.message_count,
            }
            for f in files
        ],
        "custom_data": None,
        "ros_distro": ros_distro,
    }
    return node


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
        except (KeyError, TypeError, ValueError, AttributeError):
            raise BagError(f"rosbag2 metadata topic entry is malformed: {shown(item)}") from None
    node = dict(node)
    node["topics_with_message_count"] = entries
    return node


@dataclass(frozen=True)
class BagDirectory:
    """What the ``metadata.yaml`` of a bag directory says, checked.

    ``files``: the storage files in recording order, each inside
    ``directory``; ``compression_format``: ``""`` or ``zstd``;
    ``compression_mode``: one of :data:`COMPRESSION_MODES`; times in ns
    (``start_ns`` since the epoch).
    """

    directory: Path
    version: int
    storage_identifier: str
    files: tuple[Path, ...]
    compression_format: str
    compression_mode: str
    topics: tuple[TopicEntry, ...]
    message_count: int
    start_ns: int
    duration_ns: int
    ros_distro: str


class _Fields:
    """Typed access to a mapping of ``metadata.yaml``; each failure names the file and the key."""

    def __init__(self, file: Path, node: Any, where: str) -> None:
        if not isinstance(node, dict):
            raise BagError(f"{file}: {where} is not a mapping but {shown(node)}")
        self.file, self.node, self.where = file, node, where

    def _fail(self, key: str, what: str) -> BagError:
        return BagError(f"{self.file}: {self.where}{key} must be {what}, got {shown(self.node.get(key))}")

    def get(self, key: str, kind: type | tuple[type, ...], what: str, default: Any = None, required: bool = True) -> Any:
        if key not in self.node or self.node[key] is None:
            if required and default is None:
                raise BagError(f"{self.file}: {self.where}{key} is missing")
            return default
        value = self.node[key]
        if kind is int and (isinstance(value, bool) or not isinstance(value, int)):
            raise self._fail(key, what)
        if not isinstance(value, kind):
            raise self._fail(key, what)
        return value

    def nanoseconds(self, key: str, inner: str) -> int:
        value = _Fields(self.file, self.get(key, dict, "a mapping"), f"{self.where}{key}.").get(
            inner, int, "an integer number of nanoseconds")
        if value < 0:
            raise self._fail(key, "a time >= 0 ns")
        return value


def read_bag_directory(directory: str | Path) -> BagDirectory:
    """Read and check ``directory/metadata.yaml``.

    Raises :class:`BagError` naming the file for a file that cannot be read,
    is not UTF-8 or not YAML, lacks a value or has one of the wrong type, is
    of a newer version than 9, names an unknown storage or compression, or
    names a storage file that is missing or lies outside the directory.
    """
    directory = Path(directory)
    file = directory / METADATA_FILE
    try:
        raw = file.read_bytes()
    except OSError as exc:
        raise BagError(f"cannot read {file}: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise BagError(f"{file}: not UTF-8 text (byte {raw[exc.start]:#04x} at offset {exc.start})") from None
    node = load_yaml(text, lambda reason: BagError(f"{file}: {reason}"))
    root = _Fields(file, node, "")
    info = _Fields(file, root.get("rosbag2_bagfile_information", dict, "a mapping"), "rosbag2_bagfile_information.")
    version = info.get("version", int, "an integer")
    if not 1 <= version <= _LATEST_VERSION:
        raise BagError(f"{file}: metadata version {version} is not one of 1..{_LATEST_VERSION} (Foxy to Jazzy)")
    storage = info.get("storage_identifier", str, "a string")
    if storage not in STORAGE_IDENTIFIERS:
        raise BagError(f"{file}: storage {storage!r} is not supported (supported: {', '.join(STORAGE_IDENTIFIERS)})")
    compression_format = info.get("compression_format", str, "a string", default="").lower()
    compression_mode = info.get("compression_mode", str, "a string", default="").lower()
    compression_mode = "" if compression_mode == "none" else compression_mode
    if compression_mode not in COMPRESSION_MODES:
        raise BagError(f"{file}: compression mode {compression_mode!r} is not one of file, message or none")
    if compression_mode and compression_format not in _COMPRESSION_FORMATS[1:]:
        raise BagError(f"{file}: compression format {compression_format!r} is not supported (supported: zstd)")
    names = info.get("relative_file_paths", list, "a list of file names")
    if not names:
        raise BagError(f"{file}: relative_file_paths lists no storage file")
    files = tuple(_storage_file(file, directory, name, version) for name in names)
    topics = []
    for k, item in enumerate(info.get("topics_with_message_count", list, "a list", default=[])):
        entry = _Fields(file, item, f"topics_with_message_count[{k}].")
        meta = _Fields(file, entry.get("topic_metadata", dict, "a mapping"), f"topics_with_message_count[{k}].topic_metadata.")
        try:
            qos = tuple(qos_profiles_from_yaml(meta.get("offered_qos_profiles", (str, list), "a string or a list",
                                                        default="")))
        except BagError as exc:
            raise BagError(f"{file}: topic {meta.node.get('name')!r}: {exc}") from None
        topics.append(TopicEntry(
            name=meta.get("name", str, "a string"),
            type=meta.get("type", str, "a string"),
            message_count=entry.get("message_count", int, "an integer", default=0),
            offered_qos_profiles=qos,
            type_description_hash=meta.get("type_description_hash", str, "a string", default=""),
            serialization_format=meta.get("serialization_format", str, "a string", default="cdr"),
        ))
    return BagDirectory(
        directory=directory,
        version=version,
        storage_identifier=storage,
        files=files,
        compression_format=compression_format if compression_mode else "",
        compression_mode=compression_mode,
        topics=tuple(topics),
        message_count=info.get("message_count", int, "an integer", default=0),
        start_ns=info.nanoseconds("starting_time", "nanoseconds_since_epoch"),
        duration_ns=info.nanoseconds("duration", "nanoseconds"),
        ros_distro=str(info.get("ros_distro", str, "a string", default="", required=False)),
    )


def _storage_file(file: Path, directory: Path, name: Any, version: int) -> Path:
    """The storage file ``name`` of ``relative_file_paths``, which must lie inside ``directory``.

    Versions before 4 wrote the paths relative to the directory's parent
    (``bag/bag_0.db3``); those are found by their base name.
    """
    if not isinstance(name, str) or not name:
        raise BagError(f"{file}: relative_file_paths must hold file names, got {shown(name)}")
    relative = PurePosixPath(name.replace("\\", "/"))
    if relative.is_absolute() or ".." in relative.parts or ":" in relative.parts[0]:
        raise BagError(f"{file}: storage file {name!r} lies outside the bag directory; not following it")
    path = directory.joinpath(*relative.parts)
    if not path.is_file() and version < 4:
        path = directory / relative.name
    if not path.is_file():
        raise BagError(f"{file}: storage file {name!r} is not in {directory}")
    return path
