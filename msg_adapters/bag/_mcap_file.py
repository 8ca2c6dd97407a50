"""One MCAP storage file of a bag, read with the ``mcap`` library: summary, channels, damage.

:class:`McapFile` reads the summary section (channels, schemas, Statistics,
chunk indexes) when the file has a valid one and iterates messages in
log-time order through the chunk indexes.  A file without a summary, or a
damaged one opened with ``on_damage="stop"``, is read linearly instead, so
the part of a truncated file before the damage stays readable (a recording
cut short by a crash or a full disk).

Damage (a truncated file, garbage, a failed CRC, a chunk that does not
decompress) raises :class:`~invariant_recognition.errors.BagCorruptError`
naming the file and what is wrong; during iteration it raises
:class:`Damage`, which :class:`~msg_adapters.bag.BagReader` turns into its
report.
"""

from __future__ import annotations

import io
import logging
import os
import struct
from pathlib import Path
from typing import Any, BinaryIO, Iterator, NamedTuple

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import MAGIC_SIZE, StreamReader, breakup_chunk

from invariant_recognition.errors import BagCorruptError, BagError

from .metadata import METADATA_KEY, METADATA_NAME, parse_bag_metadata
from .qos import OfferedQos, qos_profiles_from_yaml
from .schema import MessageDefinition

__all__ = ["MCAP_MAGIC", "DAMAGE_ERRORS", "Damage", "StorageTopic", "RawMessage", "McapFile", "describe"]

_LOG = logging.getLogger(__name__)
#: The first (and last) 8 bytes of an MCAP file.
MCAP_MAGIC = b"\x89MCAP0\r\n"
# Everything the mcap library, zstd, lz4 or struct raise on bytes that are not a valid MCAP.
DAMAGE_ERRORS: tuple[type[BaseException], ...] = (
    McapError, ValueError, struct.error, EOFError, KeyError, IndexError, RuntimeError, MemoryError,
)
try:  # zstandard's error is not a ValueError
    import zstandard

    DAMAGE_ERRORS += (zstandard.ZstdError,)
except ImportError:  # pragma: no cover - zstandard is a runtime dependency
    pass


class Damage(Exception):
    """Damage met while iterating storage file ``path``: ``what`` describes it and where."""

    def __init__(self, path: Path, what: str) -> None:
        super().__init__(f"{path}: {what}")
        self.path = path
        self.what = what


class StorageTopic(NamedTuple):
    """One topic of one storage file: its type, messages, offered QoS, RIHS01 hash and definition."""

    name: str
    type: str
    count: int  # type: ignore[assignment]  # the field shadows tuple.count, as rosbag2's message count
    qos_profiles: tuple[OfferedQos, ...]
    type_hash: str
    definition: MessageDefinition | None


class RawMessage(NamedTuple):
    """One message as stored: topic, type, times (ns since the epoch), bytes, sequence number."""

    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    sequence: int


class _Scan(NamedTuple):
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    counts: dict[int, int]
    start_ns: int | None
    end_ns: int | None
    compressions: set[str]
    metadata: list[Metadata]
    damage: str | None


class McapFile:
    """One MCAP file opened for reading.

    ``on_damage``: ``"raise"`` raises :class:`BagCorruptError` for damage
    found at open; ``"stop"`` records it in :attr:`damage` (with a warning)
    and keeps what is readable before it.  Raises :class:`BagError` if the
    file cannot be opened and :class:`BagCorruptError` if it is not MCAP.

    Attributes: ``start_ns``/``end_ns`` (earliest/latest log time, ns since
    the epoch, None for an empty file), ``size_bytes``, ``compressions``
    (chunk compressions found: ``zstd``, ``lz4``, ``none``), ``damage``.
    """

    def __init__(self, path: str | os.PathLike, *, on_damage: str = "raise") -> None:
        self.path = Path(path)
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
        self.start_ns = scan.start_ns
        self.end_ns = scan.end_ns
        self.compressions = frozenset(scan.compressions)
        self._metadata = scan.metadata
        if scan.damage is not None:
            self._report(scan.damage, on_damage)

    # -- opening --------------------------------------------------------------------------

    def _corrupt(self, what: str) -> BagCorruptError:
        return BagCorruptError(f"{self.path}: {what}")

    def _read_header(self, stream: BinaryIO) -> Header:
        magic = stream.read(MAGIC_SIZE)
        if len(magic) == 0:
            raise self._corrupt("empty file, not an MCAP bag")
        if magic != MCAP_MAGIC:
            raise self._corrupt(f"not an MCAP bag (bad magic {magic!r}, expected {MCAP_MAGIC!r})")
        stream.seek(0)
        try:
            header = next(StreamReader(stream, record_size_limit=max(self.size_bytes, 1)).records)
        except (StopIteration, *DAMAGE_ERRORS) as exc:  # type: ignore[misc]  # mypy reads no starred tuple here
            raise self._corrupt(f"truncated or damaged header record ({describe(exc)})") from None
        if not isinstance(header, Header):
            raise self._corrupt(f"first record is a {type(header).__name__}, not a Header")
        return header

    def _read_summary(self, stream: BinaryIO) -> _Scan | None:
        """The summary section, or None if the file must be scanned (recording any damage)."""
        if self.size_bytes < 2 * MAGIC_SIZE + 29:  # smallest file: magics, header, footer
            self.damage = f"truncated: only {self.size_bytes} bytes, no footer"
            return None
        stream.seek(-MAGIC_SIZE, io.SEEK_END)
        if stream.read(MAGIC_SIZE) != MCAP_MAGIC:
            self.damage = f"truncated or damaged: no MCAP magic at the end of the file ({self.size_bytes} bytes)"
            return None
        try:
            stream.seek(0)
            reader = SeekingReader(stream, validate_crcs=True, record_size_limit=max(self.size_bytes, 1))
            summary = reader.get_summary()
            metadata = list(reader.iter_metadata()) if summary is not None else []
        except DAMAGE_ERRORS as exc:
            self.damage = f"damaged footer or summary section ({describe(exc)})"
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
        except DAMAGE_ERRORS as exc:
            damage = self.damage or "damaged"
            return scan._replace(
                start_ns=start, end_ns=end, damage=f"{damage}; unreadable from near byte {stream.tell()} ({describe(exc)})"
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
    def message_count(self) -> int:
        """Number of messages (readable ones, for a damaged file opened with ``on_damage="stop"``)."""
        return sum(self._counts.values())

    def _type_of(self, channel: Channel) -> str:
        schema = self._schemas.get(channel.schema_id)
        return schema.name if schema is not None else ""

    def _definition(self, channel: Channel) -> MessageDefinition | None:
        schema = self._schemas.get(channel.schema_id)
        if schema is None or schema.encoding not in ("ros2msg", "ros2idl") or not schema.data:
            return None
        try:
            return MessageDefinition(schema.name, schema.encoding, bytes(schema.data).decode("utf-8"))
        except UnicodeDecodeError:
            return None

    def topics(self) -> list[StorageTopic]:
        """Every topic, in channel order, with its message count, offered QoS, type hash and definition."""
        merged: dict[str, StorageTopic] = {}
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
            merged[channel.topic] = StorageTopic(channel.topic, self._type_of(channel), count, qos,
                                                 channel.metadata.get("topic_type_hash", ""), self._definition(channel))
        return list(merged.values())

    def metadata(self) -> list[tuple[str, dict[str, str]]]:
        """The Metadata records ``(name, key/value dict)``."""
        return [(m.name, dict(m.metadata)) for m in self._metadata]

    def rosbag2_metadata(self) -> dict[str, Any] | None:
        """The parsed ``rosbag2`` / ``serialized_metadata`` record (the last one), or None."""
        records = [m for n, m in self.metadata() if n == METADATA_NAME and METADATA_KEY in m]
        return parse_bag_metadata(records[-1][METADATA_KEY]) if records else None

    # -- messages -------------------------------------------------------------------------

    def messages(self, topics: set[str] | None, start_ns: int | None, end_ns: int | None) -> Iterator[RawMessage]:
        """The messages of ``topics`` (all if None) with ``start_ns <= log time < end_ns``.

        Log-time order for an indexed file, file order otherwise.  Raises
        :class:`Damage` where the file turns out damaged.
        """
        try:
            stream = open(self.path, "rb")
        except OSError as exc:
            raise BagError(f"cannot open bag {self.path}: {exc.strerror}") from None
        with stream:
            try:
                for channel, message in self._iter_raw(stream, topics, start_ns, end_ns):
                    yield RawMessage(channel.topic, self._type_of(channel), message.log_time, message.publish_time,
                                     message.data, message.sequence)
            except DAMAGE_ERRORS as exc:
                raise Damage(self.path, self.damage or f"damaged near byte {stream.tell()} ({describe(exc)})") from None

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
                known = channels.get(record.channel_id) or self._channels.get(record.channel_id)
                if known is None:
                    raise McapError(f"message on unknown channel {record.channel_id}")
                if topics is not None and known.topic not in topics:
                    continue
                yield known, record

    def __repr__(self) -> str:
        return f"McapFile({str(self.path)!r}, {self.message_count} messages, {len(self._channels)} channels)"


def describe(exc: BaseException) -> str:
    """``Type: message`` of an exception, for a damage description."""
    text = str(exc)
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
