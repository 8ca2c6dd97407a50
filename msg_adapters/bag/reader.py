"""Read rosbag2 MCAP bags: ours, rosbag2's, rosbags' and any other ``ros2`` MCAP writer's.

:class:`BagReader` reads the summary section (channels, schemas, Statistics,
chunk indexes) when the file has a valid one and iterates messages in log-time
order through the chunk indexes.  A file without a summary, or a damaged one
read with ``on_damage="stop"``, is read linearly instead.

Damage (a truncated file, garbage, a failed CRC, a chunk that does not
decompress) raises :class:`~invariant_recognition.errors.BagCorruptError`
naming the file and what is wrong.  With ``on_damage="stop"`` the reader opens
a truncated file, :meth:`BagReader.messages` yields every message readable
before the damage and then stops, logging the damage and leaving its
description in :attr:`BagReader.damage`.

A topic whose message type cannot be imported (package not installed) is
skipped by :meth:`BagReader.messages` with one warning (``logging``), unless
``skip_unknown_types=False`` asks for its raw records.
"""

from __future__ import annotations

import io
import logging
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, Iterable, Iterator, NamedTuple

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import MAGIC_SIZE, StreamReader, breakup_chunk

from invariant_recognition.errors import BagCorruptError, BagError, InputError

from .metadata import METADATA_KEY, METADATA_NAME, parse_bag_metadata
from .qos import OfferedQos, qos_profiles_from_yaml
from .schema import message_class

__all__ = ["ON_DAMAGE", "TopicInfo", "BagMessage", "BagReader"]

_LOG = logging.getLogger(__name__)
_MAGIC = b"\x89MCAP0\r\n"
#: What :meth:`BagReader.messages` does on reaching damage.
ON_DAMAGE = ("raise", "stop")
# Everything the mcap library, zstd, lz4 or struct raise on bytes that are not a valid MCAP.
_DAMAGE_ERRORS: tuple[type[BaseException], ...] = (
    McapError, ValueError, struct.error, EOFError, KeyError, IndexError, RuntimeError, MemoryError,
)
try:  # zstandard's error is not a ValueError
    import zstandard

    _DAMAGE_ERRORS += (zstandard.ZstdError,)
except ImportError:  # pragma: no cover - zstandard is a runtime dependency
    pass


class TopicInfo(NamedTuple):
    """One topic of a bag: name, type (``pkg/msg/Type``), message count, offered QoS profiles."""

    name: str
    type: str
    count: int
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


class _Scan(NamedTuple):
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    counts: dict[int, int]
    start_ns: int | None
    end_ns: int | None
    compressions: set[str]
    metadata: list[Metadata]
    damage: str | None


class BagReader:
    """A rosbag2 MCAP bag opened for reading.

    ``path``: an ``.mcap`` file, or a rosbag2 bag directory holding one
    (with or without ``metadata.yaml``).  ``on_damage``: ``"raise"``
    (default) raises :class:`BagCorruptError` as soon as damage is found (at
    open for a truncated file); ``"stop"`` reads what is readable before the
    damage.  Raises :class:`BagError` if the file cannot be opened and
    :class:`BagCorruptError` if it is not an MCAP file.

    Attributes: ``start_ns``/``end_ns`` (earliest/latest log time, ns since
    the epoch, 0 for an empty bag), ``size_bytes``, ``compressions`` (chunk
    compressions found: ``zstd``, ``lz4``, ``none``), ``damage``.
    """

    def __init__(self, path: str | os.PathLike, *, on_damage: str = "raise") -> None:
        if on_damage not in ON_DAMAGE:
            raise InputError(f"on_damage must be one of {ON_DAMAGE}, got {on_damage!r}")
        self.path = _bag_file(Path(path))
        self.on_damage = on_damage
        #: Description of the damage found so far, or None.
        self.damage: str | None = None
        try:
            self.size_bytes = self.path.stat().st_size
            stream = open(self.path, "rb")
        except OSError as exc:
            raise BagError(f"cannot open bag {self.path}: {exc.strerror}") from None
        with stream:
            self._header = self._read_header(stream)
            scan = self._read_summary(stream)
            if scan is None:
                scan = self._scan(stream)
        self._schemas, self._channels = scan.schemas, scan.channels
        self._counts = scan.counts
        self.start_ns = scan.start_ns if scan.start_ns is not None else 0
        self.end_ns = scan.end_ns if scan.end_ns is not None else 0
        self.compressions = frozenset(scan.compressions)
        self._metadata = scan.metadata
        if scan.damage is not None:
            self._report(scan.damage, on_damage)
        self._unknown_warned: set[str] = set()

    # -- opening --------------------------------------------------------------------------

    def _corrupt(self, what: str) -> BagCorruptError:
        return BagCorruptError(f"{self.path}: {what}")

    def _read_header(self, stream: BinaryIO) -> Header:
        magic = stream.read(MAGIC_SIZE)
        if len(magic) == 0:
            raise self._corrupt("empty file, not an MCAP bag")
        if magic != _MAGIC:
            raise self._corrupt(f"not an MCAP bag (bad magic {magic!r}, expected {_MAGIC!r})")
        stream.seek(0)
        try:
            header = next(StreamReader(stream, record_size_limit=max(self.size_bytes, 1)).records)
        except (StopIteration, *_DAMAGE_ERRORS) as exc:
            raise self._corrupt(f"truncated or damaged header record ({_describe(exc)})") from None
        if not isinstance(header, Header):
            raise self._corrupt(f"first record is a {type(header).__name__}, not a Header")
        return header

    def _read_summary(self, stream: BinaryIO) -> _Scan | None:
        """The summary section, or None if the file must be scanned (recording any damage)."""
        if self.size_bytes < 2 * MAGIC_SIZE + 29:  # smallest file: magics, header, footer
            self.damage = f"truncated: only {self.size_bytes} bytes, no footer"
            return None
        stream.seek(-MAGIC_SIZE, io.SEEK_END)
        if stream.read(MAGIC_SIZE) != _MAGIC:
            self.damage = f"truncated or damaged: no MCAP magic at the end of the file ({self.size_bytes} bytes)"
            return None
        try:
            stream.seek(0)
            reader = SeekingReader(stream, validate_crcs=True, record_size_limit=max(self.size_bytes, 1))
            summary = reader.get_summary()
            metadata = list(reader.iter_metadata()) if summary is not None else []
        except _DAMAGE_ERRORS as exc:
            self.damage = f"damaged footer or summary section ({_describe(exc)})"
            return None
        if summary is None or summary.statistics is None:
            return None  # valid file without a summary: scan it
        stats = summary.statistics
        empty = stats.message_count == 0
        return _Scan(
            schemas=dict(summary.schemas),
            channels=dict(summary.channels),
            counts=dict(stats.channel_message_counts),
            start_ns=None if empty else stats.message_start_time,
            end_ns=None if empty else stats.message_end_time,
            compressions={ci.compression or "none" for ci in summary.chunk_indexes},
            metadata=metadata,
            damage=None,
        )

    def _scan(self, stream: BinaryIO) -> _Scan:
        """Read the file front to back, collecting what the summary would hold."""
        scan = _Scan({}, {}, {}, None, None, set(), [], None)
        start = end = None
        stream.seek(0)
        try:
            for record in self._records(stream, scan.compressions):
                if isinstance(record, Schema):
                    scan.schemas[record.id] = record
                elif isinstance(record, Channel):
                    scan.channels[record.id] = record
                elif isinstance(record, Message):
                    scan.counts[record.channel_id] = scan.counts.get(record.channel_id, 0) + 1
                    start = record.log_time if start is None else min(start, record.log_time)
                    end = record.log_time if end is None else max(end, record.log_time)
                elif isinstance(record, Metadata):
                    scan.metadata.append(record)
        except _DAMAGE_ERRORS as exc:
            damage = self.damage or "damaged"
            return scan._replace(
                start_ns=start, end_ns=end, damage=f"{damage}; unreadable from near byte {stream.tell()} ({_describe(exc)})"
            )
        return scan._replace(start_ns=start, end_ns=end, damage=self.damage)

    def _records(self, stream: BinaryIO, compressions: set[str] | None = None) -> Iterator[Any]:
        """Every record of the file in file order, chunks opened (CRCs checked)."""
        reader = StreamReader(stream, emit_chunks=True, validate_crcs=True, record_size_limit=max(self.size_bytes, 1))
        for record in reader.records:
            if isinstance(record, Chunk):
                if compressions is not None:
                    compressions.add(record.compression or "none")
                yield from breakup_chunk(record, validate_crc=True)
            else:
                yield record
            if isinstance(record, Footer):
                return

    def _report(self, damage: str, policy: str) -> None:
        self.damage = damage
        if policy == "raise":
            raise self._corrupt(damage)
        _LOG.warning("%s: %s", self.path, damage)

    # -- summary --------------------------------------------------------------------------

    @property
    def profile(self) -> str:
        """The MCAP profile of the file (``ros2`` for rosbag2 bags)."""
        return self._header.profile

    @property
    def library(self) -> str:
        """The library that wrote the file, as its Header says."""
        return self._header.library

    @property
    def duration_ns(self) -> int:
        """Latest minus earliest message log time, ns (0 for an empty bag)."""
        return self.end_ns - self.start_ns

    @property
    def message_count(self) -> int:
        """Number of messages (readable ones, for a damaged bag read with ``on_damage="stop"``)."""
        return sum(self._counts.values())

    def _type_of(self, channel: Channel) -> str:
        schema = self._schemas.get(channel.schema_id)
        return schema.name if schema is not None else ""

    def topics(self) -> list[TopicInfo]:
        """Every topic, in channel order, with its message count and offered QoS."""
        merged: dict[str, TopicInfo] = {}
        for channel_id in sorted(self._channels):
            channel = self._channels[channel_id]
            count = self._counts.get(channel_id, 0)
            previous = merged.get(channel.topic)
            if previous is not None:
                merged[channel.topic] = previous._replace(count=previous.count + count)
                continue
            try:
                qos = tuple(qos_profiles_from_yaml(channel.metadata.get("offered_qos_profiles", "")))
            except BagError as exc:
                _LOG.warning("%s: topic %s: %s; using default QoS", self.path, channel.topic, exc)
                qos = ()
            merged[channel.topic] = TopicInfo(channel.topic, self._type_of(channel), count, qos)
        return list(merged.values())

    def type_hashes(self) -> dict[str, str]:
        """Topic → ``topic_type_hash`` channel metadata (RIHS01; empty when not recorded)."""
        return {c.topic: c.metadata.get("topic_type_hash", "") for c in self._channels.values()}

    def metadata(self, name: str | None = None) -> list[tuple[str, dict[str, str]]]:
        """The Metadata records ``(name, key/value dict)``, optionally only those named ``name``."""
        return [(m.name, dict(m.metadata)) for m in self._metadata if name is None or m.name == name]

    def rosbag2_metadata(self) -> dict[str, Any] | None:
        """The parsed ``rosbag2`` / ``serialized_metadata`` record (the last one), or None."""
        records = [m for _, m in self.metadata(METADATA_NAME) if METADATA_KEY in m]
        return parse_bag_metadata(records[-1][METADATA_KEY]) if records else None

    # -- messages -------------------------------------------------------------------------

    def _wanted(self, channel: Channel, topics: set[str] | None, skip_unknown_types: bool) -> bool:
        if topics is not None and channel.topic not in topics:
            return False
        if not skip_unknown_types:
            return True
        type_name = self._type_of(channel)
        try:
            message_class(type_name)
        except BagError as exc:
            if channel.topic not in self._unknown_warned:
                self._unknown_warned.add(channel.topic)
                _LOG.warning("%s: skipping topic %s: %s", self.path, channel.topic, exc)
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

        Log-time order for an indexed file, file order otherwise.
        ``on_damage`` overrides the reader's policy for this iteration.
        """
        policy = self.on_damage if on_damage is None else on_damage
        if policy not in ON_DAMAGE:
            raise InputError(f"on_damage must be one of {ON_DAMAGE}, got {policy!r}")
        wanted = None if topics is None else set(topics)
        decided: dict[int, bool] = {}
        try:
            stream = open(self.path, "rb")
        except OSError as exc:
            raise BagError(f"cannot open bag {self.path}: {exc.strerror}") from None
        count = 0
        with stream:
            try:
                for channel, message in self._iter_raw(stream, wanted, start_ns, end_ns):
                    keep = decided.get(channel.id)
                    if keep is None:
                        keep = decided[channel.id] = self._wanted(channel, wanted, skip_unknown_types)
                    if not keep:
                        continue
                    count += 1
                    yield BagMessage(
                        topic=channel.topic,
                        type_name=self._type_of(channel),
                        log_time_ns=message.log_time,
                        publish_time_ns=message.publish_time,
                        data=message.data,
                        sequence=message.sequence,
                    )
            except _DAMAGE_ERRORS as exc:
                found = self.damage or f"damaged near byte {stream.tell()} ({_describe(exc)})"
                self._report(f"{found}; {count} messages read before the damage", policy)

    def _iter_raw(
        self, stream: BinaryIO, topics: set[str] | None, start_ns: int | None, end_ns: int | None
    ) -> Iterator[tuple[Channel, Message]]:
        if self.damage is None and self.compressions:
            stream.seek(0)
            reader = SeekingReader(stream, validate_crcs=True, record_size_limit=max(self.size_bytes, 1))
            for _, channel, message in reader.iter_messages(
                topics=topics, starting_at=start_ns, ending_before=end_ns, log_time_order=True
            ):
                yield channel, message
            return
        channels: dict[int, Channel] = {}
        for record in self._records(stream):
            if isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                if start_ns is not None and record.log_time < start_ns:
                    continue
                if end_ns is not None and record.log_time >= end_ns:
                    continue
                channel = channels.get(record.channel_id) or self._channels.get(record.channel_id)
                if channel is None:
                    raise McapError(f"message on unknown channel {record.channel_id}")
                yield channel, record

    def __repr__(self) -> str:
        return f"BagReader({str(self.path)!r}, {self.message_count} messages, {len(self._channels)} channels)"


def _bag_file(path: Path) -> Path:
    """The MCAP file of ``path``: the file itself, or the one file of a rosbag2 bag directory."""
    if not path.is_dir():
        return path
    files: list[Path] = []
    meta = path / "metadata.yaml"
    if meta.is_file():
        try:
            info = parse_bag_metadata(meta.read_text(encoding="utf-8"))
            files = [path / name for name in info.get("relative_file_paths") or []]
        except (OSError, BagError) as exc:
            _LOG.warning("%s: ignoring unreadable metadata.yaml (%s)", path, exc)
    if not files:
        files = sorted(path.glob("*.mcap"))
    if len(files) != 1:
        found = ", ".join(p.name for p in files) or "none"
        raise BagError(f"bag directory {path} must hold exactly one .mcap file (split bags are not supported); found {found}")
    return files[0]


def _describe(exc: BaseException) -> str:
    text = str(exc)
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
