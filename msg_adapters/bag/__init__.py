"""rosbag2 bags: write MCAP with :class:`BagWriter` (a bag directory: :class:`BagDirectoryWriter`), read every form with :class:`BagReader`.

The files written follow rosbag2's MCAP storage plugin (Jazzy): profile
``ros2``, ``ros2msg`` schemas, ``cdr`` messages, channel metadata
``offered_qos_profiles`` and ``topic_type_hash``, a Statistics record and the
``rosbag2`` metadata record, so every ROS 2 bag tool opens them.  The reader
takes MCAP and sqlite3 storage, split bags and rosbag2's file and message
compression, from Foxy to Jazzy.
"""

from .metadata import BagDirectory, TopicEntry, parse_bag_metadata, read_bag_directory, serialize_bag_metadata
from .qos import DEFAULT_OFFERED_QOS, OfferedQos, playback_qos, qos_profiles_from_yaml, qos_profiles_to_yaml, recording_qos
from .reader import ON_DAMAGE, BagMessage, BagReader, TopicInfo
from .schema import MessageDefinition, message_class, message_definition, type_description_hash, type_name_of
from .writer import COMPRESSIONS, BagDirectoryWriter, BagWriter

__all__ = [
    "BagWriter",
    "BagDirectoryWriter",
    "BagReader",
    "BagMessage",
    "TopicInfo",
    "ON_DAMAGE",
    "COMPRESSIONS",
    "OfferedQos",
    "DEFAULT_OFFERED_QOS",
    "qos_profiles_to_yaml",
    "qos_profiles_from_yaml",
    "playback_qos",
    "recording_qos",
    "TopicEntry",
    "serialize_bag_metadata",
    "parse_bag_metadata",
    "BagDirectory",
    "read_bag_directory",
    "MessageDefinition",
    "message_definition",
    "type_description_hash",
    "message_class",
    "type_name_of",
]
