"""Read rosbag2 bags of every form from Foxy to Jazzy: MCAP or sqlite3, split, compressed.

:class:`BagReader` opens an ``.mcap`` file, a ``.db3`` file or a rosbag2 bag
directory (``metadata.yaml`` plus its storage files, or a directory holding
one storage file), and gives the same view of each: topics with their types,
counts and offered QoS, and the messages in log-time order (file after file
for a split bag).  Which code reads which form:

- MCAP storage files (bare, in a directory, split, with zstd message
  compression): :class:`~msg_adapters.bag._mcap_file.McapFile`, on the
  ``mcap`` library, which keeps the readable part of a truncated file;
- sqlite3 storage and zstd file compression:
  :class:`~msg_adapters.bag._rosbags_storage.RosbagsStorage`, on ``rosbags``.

Damage (a truncated file, garbage, a failed CRC, a chunk that does not
decompress) raises :class:`~invariant_recognition.errors.BagCorruptError`
naming the file and what is wrong.  With ``on_damage="stop"`` the reader
opens a truncated file, :meth:`BagReader.messages` yields every message
readable before the damage and then stops, logging the damage and leaving
its description in :attr:`BagReader.damage`.  A ``metadata.yaml`` that is
not what rosbag2 writes raises :class:`~invariant_recognition.errors.BagError`
naming the file and the value (:func:`~msg_adapters.bag.metadata.read_bag_directory`).

A topic whose message type cannot be imported (package not installed) is
skipped by :meth:`BagReader.messages` with one warning (``logging``), unless
``skip_unknown_types=False`` asks for its raw records.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator, NamedTuple, Union

from invariant_recognition.errors import BagCorruptError, BagError, InputError

from ._mcap_file import DAMAGE_ERRORS, Damage, McapFile, StorageTopic, describe
from ._rosbags_storage import RosbagsStorage
from .metadata import METADATA_FILE, METADATA_NAME, read_bag_directory
from .qos import OfferedQos
from .schema import MessageDefinition, message_class

__all__ = ["ON_DAMAGE", "TopicInfo", "BagMessage", "BagReader"]

_LOG = logging.getLogger(__name__)
#: What :meth:`BagReader.messages` does on reaching damage.
ON_DAMAGE = ("raise", "stop")
_Storage = Union[McapFile, RosbagsStorage]


class TopicInfo(NamedTuple):
    """One topic of a bag: name, type (``pkg/msg/Type``), message count, offered QoS profiles."""

    name: str
    type: str
    count: int  # type: ignore[assignment]  # the field shadows tuple.count, as rosbag2's message count
    qos_profiles: tuple[OfferedQos, ...]


@dataclass(frozen=True)
class BagMessage:
    """One recorded message: CDR bytes with its topic, type and times (ns since the epoch)."""

    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    sequence: int = 0

    def deserialize(self) -> Any:
        """The rclpy message object (``rclpy.serialization.deserialize_message``).

        Raises :class:`BagError` if the type cannot be imported and
        :class:`BagCorruptError` if the bytes do not decode as that type.
        """
        from rclpy.serialization import deserialize_message

        cls = message_class(self.type_name)
        try:
            return deserialize_message(self.data, cls)
        except Exception as exc:  # rclpy raises plain exceptions for bad CDR
            raise BagCorruptError(
                f"message on {self.topic} at log time {self.log_time_ns} does not decode as {self.type_name}: {exc}"
            ) from None


class _Layout(NamedTuple):
    """Where a bag's storage lives and how it is compressed."""

    storage_identifier: str
    files: tuple[Path, ...]
    compression_format: str
    compression_mode: str
    through_rosbags: bool


def _layout(path: Path) -> _Layout:
    """The storage files of ``path`` and the reader they need."""
    if path.is_dir():
        if (path / METADATA_FILE).exists():
            info = read_bag_directory(path)
            rosbags = info.storage_identifier != "mcap" or info.compression_mode == "file"
            return _Layout(info.storage_identifier, info.files, info.compression_format, info.compression_mode, rosbags)
        files = sorted(path.glob("*.mcap")) or sorted(path.glob("*.db3"))
        if len(files) != 1:
            found = ", ".join(p.name for p in files) or "none"
            raise BagError(f"bag directory {path} has no {METADATA_FILE}, so it must hold exactly one .mcap or .db3 "
                           f"file (found {found}); `ros2 bag reindex` writes the {METADATA_FILE} of a split bag")
        path = files[0]
    if path.suffix == ".db3":
        return _Layout("sqlite3", (path,), "", "", True)
    if path.suffix == ".zstd":
        raise BagError(f"{path} is a compressed storage file; open the bag directory holding it and its {METADATA_FILE}")
    return _Layout("mcap", (path,), "", "", False)


class BagReader:
    """A rosbag2 bag opened for reading.

    ``path``: an ``.mcap`` or ``.db3`` file, or a rosbag2 bag directory
    (with ``metadata.yaml``, or holding one storage file).  ``on_damage``:
    ``"raise"`` (default) raises :class:`BagCorruptError` as soon as damage
    is found (at open for a truncated file); ``"stop"`` reads what is
    readable before the damage.  Raises :class:`BagError` if the bag cannot
    be opened or its ``metadata.yaml`` is malformed, and
    :class:`BagCorruptError` if a storage file is not what it should be.

    Attributes: ``files`` (the storage files, in order), ``storage_identifier``
    (``mcap`` or ``sqlite3``), ``start_ns``/``end_ns`` (earliest/latest log
    time, ns since the epoch, 0 for an empty bag), ``size_bytes``,
    ``compressions`` (MCAP chunk compressions found: ``zstd``, ``lz4``,
    ``none``), ``compression_format``/``compression_mode`` (rosbag2's own
    compression: ``zstd`` and ``file`` or ``message``, empty strings when
    none), ``damage``.
    """

    def __init__(self, path: str | os.PathLike, *, on_damage: str = "raise") -> None:
        if on_damage not in ON_DAMAGE:
            raise InputError(f"on_damage must be one of {ON_DAMAGE}, got {on_damage!r}")
        self.path = Path(path)
        self.on_damage = on_damage
        #: Description of the damage found so far, or None.
        self.damage: str | None = None
        if not self.path.exists():
            raise BagError(f"cannot open bag {self.path}: No such file or directory")
        layout = _layout(self.path)
        self.files = layout.files
        self.storage_identifier = layout.storage_identifier
        self.compression_format = layout.compression_format
        self.compression_mode = layout.compression_mode
        self._storages: list[_Storage] = []
        if layout.through_rosbags:
            self._storages.append(RosbagsStorage(self.path if self.path.is_dir() else layout.files[0], layout.files))
        else:
            for k, file in enumerate(layout.files):
                storage = McapFile(file, on_damage=on_damage)
                self._storages.append(storage)
                if storage.damage is not None:
                    left = len(layout.files) - k - 1
                    self.damage = self._where(file, storage.damage) + (f"; {left} later files not read" if left else "")
                    break
            if len(layout.files) == 1 and not self.compression_mode:
                self.compression_format, self.compression_mode = self._recorded_compression()
        self.size_bytes = sum(s.size_bytes for s in self._storages)
        starts = [s.start_ns for s in self._storages if s.start_ns is not None]
        ends = [s.end_ns for s in self._storages if s.end_ns is not None]
        self.start_ns = min(starts) if starts else 0
        self.end_ns = max(ends) if ends else 0
        self.compressions = frozenset().union(*(s.compressions for s in self._storages))
        self._unknown_warned: set[str] = set()

    def _where(self, file: Path, what: str) -> str:
        """A damage description, naming the file when the bag has several."""
        return f"{file.name}: {what}" if len(self.files) > 1 else what

    def _recorded_compression(self) -> tuple[str, str]:
        """rosbag2's compression as the file's own ``rosbag2`` metadata record gives it."""
        try:
            meta = self._storages[0].rosbag2_metadata() or {}
        except BagError:
            return "", ""
        mode = str(meta.get("compression_mode") or "").lower()
        mode = "" if mode == "none" else mode
        return (str(meta.get("compression_format") or "").lower(), mode) if mode == "message" else ("", "")

    # -- summary --------------------------------------------------------------------------

    @property
    def profile(self) -> str:
        """The MCAP profile of the (first) storage file (``ros2`` for rosbag2 bags, empty for sqlite3)."""
        return self._storages[0].profile

    @property
    def library(self) -> str:
        """The library that wrote the (first) MCAP storage file, as its Header says (empty for sqlite3)."""
        return self._storages[0].library

    @property
    def duration_ns(self) -> int:
        """Latest minus earliest message log time, ns (0 for an empty bag)."""
        return self.end_ns - self.start_ns

    @property
    def message_count(self) -> int:
        """Number of messages (readable ones, for a damaged bag read with ``on_damage="stop"``)."""
        return sum(s.message_count for s in self._storages)

    def _storage_topics(self) -> dict[str, StorageTopic]:
        merged: dict[str, StorageTopic] = {}
        for storage in self._storages:
            for topic in storage.topics():
                previous = merged.get(topic.name)
                merged[topic.name] = topic if previous is None else previous._replace(count=previous.count + topic.count)
        return merged

    def topics(self) -> list[TopicInfo]:
        """Every topic, in the order the bag first has it, with its message count and offered QoS."""
        return [TopicInfo(t.name, t.type, t.count, t.qos_profiles) for t in self._storage_topics().values()]

    def type_hashes(self) -> dict[str, str]:
        """Topic → ``topic_type_hash`` (RIHS01; empty when not recorded)."""
        return {t.name: t.type_hash for t in self._storage_topics().values()}

    def definition(self, topic: str) -> MessageDefinition | None:
        """The message definition the bag stores for ``topic`` (``ros2msg`` or ``ros2idl``), or None."""
        found = self._storage_topics().get(topic)
        return found.definition if found is not None else None

    def metadata(self, name: str | None = None) -> list[tuple[str, dict[str, str]]]:
        """The MCAP Metadata records ``(name, key/value dict)``, optionally only those named ``name``."""
        return [(n, m) for s in self._storages for n, m in s.metadata() if name is None or n == name]

    def rosbag2_metadata(self) -> dict[str, Any] | None:
        """The parsed ``rosbag2`` / ``serialized_metadata`` record of the last MCAP file that has one, or None."""
        for storage in reversed(self._storages):
            if any(n == METADATA_NAME for n, _ in storage.metadata()):
                return storage.rosbag2_metadata()
        return None

    # -- messages -------------------------------------------------------------------------

    def _wanted(self, topic: str, type_name: str, skip_unknown_types: bool) -> bool:
        if not skip_unknown_types:
            return True
        try:
            message_class(type_name)
        except BagError as exc:
            if topic not in self._unknown_warned:
                self._unknown_warned.add(topic)
                _LOG.warning("%s: skipping topic %s: %s", self.path, topic, exc)
            return False
        return True

    def messages(
        self,
        topics: Iterable[str] | None = None,
        *,
        start_ns: int | None = None,
        end_ns: int | None = None,
        on_damage: str | None = None,
        skip_unknown_types: bool = True,
    ) -> Iterator[BagMessage]:
        """Yield the messages of ``topics`` (all if None) with ``start_ns <= log time < end_ns``.

        Log-time order within each storage file, the files in recording
        order.  Messages of a message-compressed bag are decompressed.
        ``on_damage`` overrides the reader's policy for this iteration.
        """
        policy = self.on_damage if on_damage is None else on_damage
        if policy not in ON_DAMAGE:
            raise InputError(f"on_damage must be one of {ON_DAMAGE}, got {policy!r}")
        wanted = None if topics is None else set(topics)
        decided: dict[str, bool] = {}
        inflate = _Inflater(self.compression_mode == "message")
        count = 0
        for storage in self._storages:
            try:
                for raw in storage.messages(wanted, start_ns, end_ns):
                    keep = decided.get(raw.topic)
                    if keep is None:
                        keep = decided[raw.topic] = self._wanted(raw.topic, raw.type_name, skip_unknown_types)
                    if not keep:
                        continue
                    data = raw.data if isinstance(storage, RosbagsStorage) else inflate(storage.path, raw)
                    count += 1
                    yield BagMessage(raw.topic, raw.type_name, raw.log_time_ns, raw.publish_time_ns, data, raw.sequence)
            except Damage as damage:
                self._report(damage.path, f"{damage.what}; {count} messages read before the damage", policy)
                return

    def _report(self, file: Path, what: str, policy: str) -> None:
        self.damage = self._where(file, what)
        if policy == "raise":
            raise BagCorruptError(f"{file}: {what}")
        _LOG.warning("%s: %s", file, what)

    def close(self) -> None:
        """Release the storage (a file-compressed bag's decompressed copies are removed); idempotent."""
        for storage in self._storages:
            if isinstance(storage, RosbagsStorage):
                storage.close()

    def __enter__(self) -> "BagReader":
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"BagReader({str(self.path)!r}, {self.message_count} messages, {len(self.topics())} topics)"


class _Inflater:
    """Undoes rosbag2's zstd message compression (or passes the bytes through)."""

    def __init__(self, active: bool) -> None:
        self._active = active

    def __call__(self, file: Path, raw: Any) -> bytes:
        if not self._active:
            return raw.data
        import zstandard

        try:
            return zstandard.ZstdDecompressor().decompressobj().decompress(raw.data)
        except DAMAGE_ERRORS as exc:
            raise Damage(file, f"message on {raw.topic} at log time {raw.log_time_ns} does not decompress "
                               f"({describe(exc)})") from None
