"""The bag forms read through the ``rosbags`` library: sqlite3 storage and file compression.

``rosbags`` (pure Python, Apache-2.0) reads every rosbag2 storage and
compression form from Foxy to Jazzy: sqlite3 ``.db3`` files of every schema
version, bags split into several files, zstd file compression (each storage
file decompressed into a temporary directory while the bag is open) and zstd
message compression.  :class:`RosbagsStorage` wraps its
:class:`rosbags.rosbag2.Reader` in the interface of
:class:`~msg_adapters.bag._mcap_file.McapFile`, so
:class:`~msg_adapters.bag.BagReader` treats both alike; its errors become
:class:`~invariant_recognition.errors.BagCorruptError` (at open) or
:class:`~msg_adapters.bag._mcap_file.Damage` (while reading).
"""

from __future__ import annotations

import sqlite3
import struct
from pathlib import Path
from typing import Any, Iterator

from invariant_recognition.errors import BagCorruptError, BagError

from ._mcap_file import Damage, RawMessage, StorageTopic, describe
from .qos import qos_profiles_from_yaml
from .schema import MessageDefinition

__all__ = ["RosbagsStorage"]

# What rosbags, sqlite (apsw), zstd and the CDR of a damaged file raise.
_ERRORS: tuple[type[BaseException], ...] = (
    OSError, ValueError, KeyError, IndexError, EOFError, struct.error, sqlite3.Error, AssertionError,
)


def _reader_errors() -> tuple[type[BaseException], ...]:
    from rosbags.rosbag2 import ReaderError

    errors = _ERRORS + (ReaderError,)
    try:
        import apsw

        errors += (apsw.Error,)
    except ImportError:  # pragma: no cover - a rosbags dependency
        pass
    try:
        from backports import zstd

        errors += (zstd.ZstdError,)
    except ImportError:  # pragma: no cover - Python >= 3.14 has compression.zstd
        pass
    return errors


def _qos_node(qos: Any) -> dict[str, Any]:
    """A rosbags ``Qos`` as the mapping rosbag2 Jazzy writes (read by :func:`qos_profiles_from_yaml`)."""
    def duration(value: Any) -> dict[str, int]:
        return {"sec": int(value.sec), "nsec": int(value.nsec)}

    return {
        "history": qos.history.name.lower(),
        "depth": int(qos.depth),
        "reliability": qos.reliability.name.lower(),
        "durability": qos.durability.name.lower(),
        "deadline": duration(qos.deadline),
        "lifespan": duration(qos.lifespan),
        "liveliness": qos.liveliness.name.lower(),
        "liveliness_lease_duration": duration(qos.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(qos.avoid_ros_namespace_conventions),
    }


class RosbagsStorage:
    """A rosbag2 bag directory, or a bare ``.db3`` file, opened with ``rosbags``; ``files``: its storage files.

    Raises :class:`BagCorruptError` naming the bag if ``rosbags`` cannot open
    it.  Attributes as :class:`~msg_adapters.bag._mcap_file.McapFile`'s;
    ``compressions`` is empty (sqlite3 has no chunks).
    """

    profile = ""
    library = ""
    compressions: frozenset[str] = frozenset()
    damage: str | None = None

    def __init__(self, path: Path, files: tuple[Path, ...]) -> None:
        from rosbags.rosbag2 import Reader

        self.path = path
        self._errors = _reader_errors()
        try:
            self._reader = Reader(path)
            self._reader.open()
        except FileNotFoundError as exc:
            raise BagError(f"cannot open bag {path}: {exc}") from None
        except self._errors as exc:
            raise BagCorruptError(f"{path}: rosbags cannot open it ({describe(exc)})") from None
        reader = self._reader
        self.message_count = int(reader.message_count)
        self.start_ns = int(reader.start_time) if self.message_count else None
        self.end_ns = int(reader.end_time) - 1 if self.message_count else None  # rosbags' end is exclusive
        self.size_bytes = sum(f.stat().st_size for f in files)
        self._topics = self._read_topics()

    def _read_topics(self) -> list[StorageTopic]:
        from rosbags.interfaces import MessageDefinitionFormat

        encodings = {MessageDefinitionFormat.MSG: "ros2msg", MessageDefinitionFormat.IDL: "ros2idl"}
        topics: dict[str, StorageTopic] = {}
        for conn in self._reader.connections:
            previous = topics.get(conn.topic)
            if previous is not None:
                topics[conn.topic] = previous._replace(count=previous.count + int(conn.msgcount))
                continue
            try:
                qos = tuple(qos_profiles_from_yaml([_qos_node(q) for q in conn.ext.offered_qos_profiles]))  # type: ignore[union-attr]
            except (BagError, AttributeError, ValueError):
                qos = ()
            encoding = encodings.get(conn.msgdef.format)
            definition = MessageDefinition(conn.msgtype, encoding, conn.msgdef.data) if encoding and conn.msgdef.data else None
            topics[conn.topic] = StorageTopic(conn.topic, conn.msgtype, int(conn.msgcount), qos, conn.digest or "",
                                              definition)
        return list(topics.values())

    def topics(self) -> list[StorageTopic]:
        """Every topic with its message count, offered QoS, type hash and definition (if stored)."""
        return list(self._topics)

    def metadata(self) -> list[tuple[str, dict[str, str]]]:
        """No MCAP Metadata records: the bag's metadata is its ``metadata.yaml``."""
        return []

    def rosbag2_metadata(self) -> None:
        """None: the metadata of a directory bag is read from ``metadata.yaml``."""
        return None

    def messages(self, topics: set[str] | None, start_ns: int | None, end_ns: int | None) -> Iterator[RawMessage]:
        """The messages of ``topics`` (all if None) with ``start_ns <= log time < end_ns``, decompressed.

        Raises :class:`Damage` where the bag turns out damaged.
        """
        connections = [c for c in self._reader.connections if topics is None or c.topic in topics]
        if not connections:
            return
        try:
            for conn, stamp, data in self._reader.messages(connections, start=start_ns, stop=end_ns):
                yield RawMessage(conn.topic, conn.msgtype, int(stamp), int(stamp), bytes(data), 0)
        except self._errors as exc:
            raise Damage(self.path, f"unreadable ({describe(exc)})") from None

    def close(self) -> None:
        """Close the bag (and remove the decompressed copies of a file-compressed one)."""
        if self._reader.is_open:
            self._reader.close()

    def __repr__(self) -> str:
        return f"RosbagsStorage({str(self.path)!r}, {self.message_count} messages)"
