"""Write rosbag2-compatible MCAP bags.

The file is laid out as rosbag2's MCAP storage plugin (Jazzy) lays it out, so
``ros2 bag``, rosbags, Foxglove and the ``mcap`` tools open it:

- Header profile ``ros2``;
- one Schema per message type: name ``pkg/msg/Type``, encoding ``ros2msg``,
  the complete definition (:func:`~msg_adapters.bag.schema.message_definition`);
- one Channel per topic: message encoding ``cdr``, metadata
  ``offered_qos_profiles`` (YAML, :mod:`~msg_adapters.bag.qos`) and
  ``topic_type_hash`` (RIHS01);
- Messages holding CDR bytes (``rclpy.serialization.serialize_message``),
  ``log_time`` = the stamp given (ns since the epoch, the receive time in a
  recording), ``publish_time`` = the send time (defaults to the log time);
- chunks compressed with zstd, lz4 or not at all, with message indexes;
- a Metadata record ``rosbag2`` / ``serialized_metadata`` (the YAML of
  ``metadata.yaml``, :mod:`~msg_adapters.bag.metadata`), then the summary
  with a Statistics record.

Closing (also when the ``with`` block raises) finishes the file, flushes it
and fsyncs it, so a closed bag is complete on disk.

:class:`BagDirectoryWriter` writes the same file inside a rosbag2 bag
directory, with the ``metadata.yaml`` beside it, as ``ros2 bag record``
lays a bag out.
"""

from __future__ import annotations

import importlib.util
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, Iterable

from mcap.writer import CompressionType, Writer

from invariant_recognition import __version__
from invariant_recognition.errors import BagError, InputError

from .metadata import (
    METADATA_FILE,
    METADATA_KEY,
    METADATA_NAME,
    FileEntry,
    TopicEntry,
    metadata_file_text,
    serialize_bag_metadata,
)
from .qos import DEFAULT_OFFERED_QOS, OfferedQos, offered_qos_from_rclpy, qos_profiles_from_yaml, qos_profiles_to_yaml
from .schema import MessageDefinition, message_definition, type_description_hash, type_name_of

__all__ = ["COMPRESSIONS", "BagWriter", "BagDirectoryWriter"]

#: Chunk compression by name; each entry names the Python module it needs.
COMPRESSIONS: dict[str, tuple[CompressionType, str | None]] = {
    "zstd": (CompressionType.ZSTD, "zstandard"),
    "lz4": (CompressionType.LZ4, "lz4"),
    "none": (CompressionType.NONE, None),
}
_MAX_TIME_NS = 2**64 - 1
#: mcap's own default chunk size (bytes of uncompressed records per chunk).
_DEFAULT_CHUNK_SIZE = 1024 * 1024


@dataclass
class _Topic:
    name: str
    type_name: str
    channel_id: int
    offers: list[OfferedQos]
    type_hash: str
    count: int = 0
    sequence: int = field(default=0)


def _offers(qos: Any) -> list[OfferedQos]:
    """Normalise the ``qos`` argument of :meth:`BagWriter.add_topic`."""
    if qos is None:
        return [DEFAULT_OFFERED_QOS]
    if isinstance(qos, str):
        return qos_profiles_from_yaml(qos)
    if isinstance(qos, OfferedQos):
        return [qos]
    if hasattr(qos, "reliability") and hasattr(qos, "history"):
        return [offered_qos_from_rclpy(qos)]
    if isinstance(qos, Iterable):
        out: list[OfferedQos] = []
        for item in qos:
            out.extend(_offers(item))
        return out
    raise InputError(f"qos must be None, an OfferedQos, an rclpy QoSProfile, a list of them or YAML; got {qos!r}")


def _check_stamp(value: Any, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(f"{what} must be an integer number of nanoseconds, got {value!r}")
    if not 0 <= value <= _MAX_TIME_NS:
        raise InputError(f"{what} must be in [0, 2^64) ns, got {value}")
    return value


class BagWriter:
    """A rosbag2-compatible MCAP bag being written to ``path``.

    ``compression``: a key of :data:`COMPRESSIONS`; ``chunk_size``: bytes of
    records per chunk before it is compressed and written.  Use as a context
    manager (or call :meth:`close`); the file is valid only once closed.
    """

    def __init__(self, path: str | os.PathLike, compression: str = "zstd", *, chunk_size: int = _DEFAULT_CHUNK_SIZE) -> None:
        if compression not in COMPRESSIONS:
            raise BagError(f"unknown compression {compression!r} for {path}; choose from {sorted(COMPRESSIONS)}")
        kind, module = COMPRESSIONS[compression]
        if module is not None and importlib.util.find_spec(module) is None:
            raise BagError(f"compression {compression!r} needs the Python package {module!r}, which is not installed")
        if chunk_size <= 0:
            raise InputError(f"chunk_size must be positive, got {chunk_size}")
        self.path = Path(path)
        self.compression = compression
        try:
            self._stream: BinaryIO | None = open(self.path, "wb")
        except OSError as exc:
            raise BagError(f"cannot create bag {self.path}: {exc.strerror}") from None
        self._writer = Writer(self._stream, chunk_size=chunk_size, compression=kind)
        self._writer.start(profile="ros2", library=f"invariant_recognition {__version__} (python mcap)")
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, _Topic] = {}
        self._start_ns: int | None = None
        self._end_ns: int | None = None

    # -- topics ---------------------------------------------------------------------------

    def add_topic(
        self,
        topic: str,
        type_name: str,
        qos: Any = None,
        *,
        definition: MessageDefinition | None = None,
        type_hash: str | None = None,
    ) -> None:
        """Declare ``topic`` of ``type_name`` (``pkg/msg/Type``) with its offered QoS.

        ``qos``: ``None`` (records :data:`~msg_adapters.bag.qos.DEFAULT_OFFERED_QOS`),
        an :class:`~msg_adapters.bag.qos.OfferedQos`, an rclpy ``QoSProfile``,
        a list of those (one per publisher), or an ``offered_qos_profiles``
        YAML string.  ``definition``/``type_hash``: the schema and RIHS01 hash
        to store, for a type copied from another bag that is not installed
        here (default: looked up from the installed type).  Adding a topic
        again with the same type does nothing; with another type raises
        :class:`BagError`.
        """
        self._check_open()
        if not isinstance(topic, str) or not topic:
            raise InputError(f"topic must be a non-empty string, got {topic!r}")
        existing = self._topics.get(topic)
        if existing is not None:
            if existing.type_name != type_name:
                raise BagError(f"topic {topic} is already in {self.path} with type {existing.type_name}, not {type_name}")
            return
        offers = _offers(qos)
        schema_id = self._schemas.get(type_name)
        if schema_id is None:
            if definition is None:
                definition = message_definition(type_name)
            schema_id = self._writer.register_schema(
                name=type_name, encoding=definition.encoding, data=definition.text.encode("utf-8")
            )
            self._schemas[type_name] = schema_id
        if type_hash is None:
            type_hash = type_description_hash(type_name)
        channel_id = self._writer.register_channel(
            topic=topic,
            message_encoding="cdr",
            schema_id=schema_id,
            metadata={"offered_qos_profiles": qos_profiles_to_yaml(offers), "topic_type_hash": type_hash},
        )
        self._topics[topic] = _Topic(topic, type_name, channel_id, offers, type_hash)

    @property
    def topics(self) -> dict[str, str]:
        """Topic name → type name of every topic added so far."""
        return {name: t.type_name for name, t in self._topics.items()}

    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return sum(t.count for t in self._topics.values())

    # -- messages -------------------------------------------------------------------------

    def write(self, topic: str, msg: Any, stamp_ns: int, publish_time_ns: int | None = None) -> None:
        """Serialise the rclpy message ``msg`` to CDR and write it on ``topic``.

        ``stamp_ns``: log time, ns since the epoch; ``publish_time_ns``: send
        time (defaults to ``stamp_ns``).  The topic is added on first use.
        """
        from rclpy.serialization import serialize_message

        type_name = type_name_of(msg)
        try:
            data = serialize_message(msg)
        except Exception as exc:  # rclpy raises plain exceptions for bad field values
            raise InputError(f"cannot serialise {type_name} for {topic}: {exc}") from None
        self.write_serialized(topic, type_name, data, stamp_ns, publish_time_ns)

    def write_serialized(
        self, topic: str, type_name: str, data: bytes, stamp_ns: int, publish_time_ns: int | None = None
    ) -> None:
        """Write already serialised CDR ``data`` of ``type_name`` on ``topic``.

        Times as in :meth:`write`.  The topic is added on first use.
        """
        self._check_open()
        log_time = _check_stamp(stamp_ns, "stamp_ns")
        publish_time = log_time if publish_time_ns is None else _check_stamp(publish_time_ns, "publish_time_ns")
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise InputError(f"data for {topic} must be bytes, got {type(data).__name__}")
        entry = self._topics.get(topic)
        if entry is None:
            self.add_topic(topic, type_name)
            entry = self._topics[topic]
        elif entry.type_name != type_name:
            raise BagError(f"topic {topic} in {self.path} has type {entry.type_name}, cannot write a {type_name}")
        self._writer.add_message(
            channel_id=entry.channel_id,
            log_time=log_time,
            data=bytes(data),
            publish_time=publish_time,
            sequence=entry.sequence,
        )
        entry.count += 1
        entry.sequence = (entry.sequence + 1) & 0xFFFFFFFF
        self._start_ns = log_time if self._start_ns is None else min(self._start_ns, log_time)
        self._end_ns = log_time if self._end_ns is None else max(self._end_ns, log_time)

    # -- closing --------------------------------------------------------------------------

    @property
    def closed(self) -> bool:
        """True once :meth:`close` has run."""
        return self._stream is None

    def _check_open(self) -> None:
        if self._stream is None:
            raise BagError(f"bag {self.path} is already closed")

    def close(self) -> None:
        """Write the rosbag2 metadata and the summary, flush and fsync; idempotent."""
        stream, self._stream = self._stream, None
        if stream is None:
            return
        try:
            self._writer.add_metadata(
                METADATA_NAME,
                {METADATA_KEY: serialize_bag_metadata(self.path.name, self._entries(), self._start_ns, self._end_ns)},
            )
            self._writer.finish()
            stream.flush()
            os.fsync(stream.fileno())
        except OSError as exc:
            raise BagError(f"cannot finish bag {self.path}: {exc.strerror or exc}") from None
        finally:
            stream.close()

    def _entries(self) -> list[TopicEntry]:
        return [TopicEntry(t.name, t.type_name, t.count, tuple(t.offers), t.type_hash) for t in self._topics.values()]

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self.closed else "open"
        return f"BagWriter({str(self.path)!r}, compression={self.compression!r}, {state}, {self.message_count} messages)"


class BagDirectoryWriter(BagWriter):
    """A rosbag2 bag directory being written: ``path/`` holding ``<name>_0.mcap`` and ``metadata.yaml``.

    The layout of ``ros2 bag record -o <name>``.  ``path`` must not exist
    yet.  The MCAP file is a :class:`BagWriter`'s (arguments as there);
    :meth:`close` finishes it, then writes ``metadata.yaml``
    (:func:`~msg_adapters.bag.metadata.metadata_file_text`) through a
    temporary file, so a bag directory with a ``metadata.yaml`` is complete.
    """

    def __init__(self, path: str | os.PathLike, compression: str = "zstd", *, chunk_size: int = _DEFAULT_CHUNK_SIZE) -> None:
        directory = Path(path)
        if directory.exists():
            raise BagError(f"{directory} exists already; not overwriting it")
        try:
            directory.mkdir(parents=True)
        except OSError as exc:
            raise BagError(f"cannot create bag directory {directory}: {exc.strerror or exc}") from None
        self.directory = directory
        super().__init__(directory / f"{directory.name}_0.mcap", compression, chunk_size=chunk_size)

    def close(self) -> None:
        """Finish the MCAP file, then write ``metadata.yaml``; idempotent."""
        if self.closed:
            return
        super().close()
        text = metadata_file_text([FileEntry(self.path.name, self.message_count, self._start_ns, self._end_ns)],
                                  self._entries())
        final = self.directory / METADATA_FILE
        partial = final.with_name(f".{METADATA_FILE}.partial")
        try:
            with open(partial, "w", encoding="utf-8") as stream:
                stream.write(text)
                stream.flush()
                os.fsync(stream.fileno())
            os.replace(partial, final)
        except OSError as exc:
            raise BagError(f"cannot write {final}: {exc.strerror or exc}") from None

    def __repr__(self) -> str:
        state = "closed" if self.closed else "open"
        return f"BagDirectoryWriter({str(self.directory)!r}, compression={self.compression!r}, {state}, {self.message_count} messages)"
