"""Message definitions, type hashes and message classes looked up by type name.

Type names are ROS 2 resource names ``pkg/msg/Type`` (``pkg/Type`` is read as
``pkg/msg/Type``).  Definitions are read from the ament index share directory
of each package (``<prefix>/share/<pkg>/msg/<Type>.msg``), found with
``ament_index_python`` when ``AMENT_PREFIX_PATH`` is set (a sourced ROS 2
workspace) and otherwise next to the Python package of the message (a venv of
ROS 2 wheels keeps them in ``sys.prefix/share``).

:func:`message_definition` builds the *complete* definition the way
rosbag2 (``rosbag2_cpp::LocalMessageDefinitionSource``) stores it in a bag:
encoding ``ros2msg``, the root ``.msg`` text first, then every dependency,
depth first in sorted order, each after a line of 80 ``=`` and a line
``MSG: pkg/Type``.  When a ``.msg`` file is missing it falls back to
``ros2idl`` (every definition after ``IDL: pkg/msg/Type``) like rosbag2 does.
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import json
import logging
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path

from invariant_recognition.errors import BagError

__all__ = [
    "MessageDefinition",
    "split_type_name",
    "share_directory",
    "message_definition",
    "type_description_hash",
    "message_class",
    "type_name_of",
]

_LOG = logging.getLogger(__name__)

#: The delimiter line before each dependency (80 ``=``).
_DELIMITER = "=" * 80 + "\n"

# A field type at the start of a .msg line ("std_msgs/Header" in
# "std_msgs/Header header"), the same pattern rosbag2 uses.
_MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
# "#include <pkg/msg/Type.idl>" in an .idl file.
_IDL_INCLUDE = re.compile(r'(?:^|\n)#include\s+(?:"|<)([a-zA-Z0-9_/]+)\.idl(?:"|>)')
_PRIMITIVES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 string".split()
)
_ROS_NAME = r"[a-zA-Z][a-zA-Z0-9_]*"
_TYPE_NAME = re.compile(rf"^({_ROS_NAME})/(?:({_ROS_NAME})/)?({_ROS_NAME})$")
_MAX_DEPTH = 50


@dataclass(frozen=True)
class MessageDefinition:
    """A complete message definition as stored in an MCAP Schema record.

    ``encoding``: ``ros2msg``, ``ros2idl`` or ``unknown`` (no definition found,
    ``text`` empty); ``text``: the concatenated definitions.
    """

    type_name: str
    encoding: str
    text: str


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """``(package, namespace, type)`` of ``pkg/msg/Type`` or ``pkg/Type``.

    Raises :class:`BagError` if the name is not a ROS 2 resource name.
    """
    match = _TYPE_NAME.match(type_name)
    if match is None:
        raise BagError(f"not a ROS 2 message type name: {type_name!r} (expected pkg/msg/Type)")
    package, namespace, name = match.groups()
    return package, namespace or "msg", name


@functools.lru_cache(maxsize=None)
def share_directory(package: str) -> Path:
    """The ament share directory of ``package`` (``<prefix>/share/<package>``).

    Raises :class:`BagError` if the package is not installed.
    """
    if os.environ.get("AMENT_PREFIX_PATH"):
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            return Path(get_package_share_directory(package))
        except PackageNotFoundError:
            pass
    candidates = [Path(sys.prefix) / "share" / package]
    spec = importlib.util.find_spec(package) if _is_identifier(package) else None
    if spec is not None and spec.origin:
        # <prefix>/lib/pythonX.Y/site-packages/<package>/__init__.py
        candidates.append(Path(spec.origin).resolve().parents[4] / "share" / package)
    for candidate in candidates:
        if candidate.is_dir():
            return candidate
    raise BagError(f"package {package!r} not found in the ament index or under {sys.prefix}/share")


def _is_identifier(name: str) -> bool:
    return name.isidentifier()


def _definition_file(type_name: str, extension: str) -> Path:
    package, namespace, name = split_type_name(type_name)
    return share_directory(package) / namespace / f"{name}{extension}"


@functools.lru_cache(maxsize=None)
def _read_spec(type_name: str, extension: str) -> tuple[str, tuple[str, ...]]:
    """Text of one definition file and its dependencies (sorted, as named in the text)."""
    path = _definition_file(type_name, extension)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError:
        raise FileNotFoundError(str(path)) from None
    if extension == ".msg":
        package = split_type_name(type_name)[0]
        deps = set()
        for match in _MSG_FIELD_TYPE.finditer(text):
            field_type = match.group(1)
            if field_type in _PRIMITIVES:
                continue
            deps.add(field_type if "/" in field_type else f"{package}/{field_type}")
    else:
        deps = set(_IDL_INCLUDE.findall(text))
    return text, tuple(sorted(deps))


def _full_text(root: str, extension: str, tag: str) -> str:
    seen: set[str] = set()

    def append(type_name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f"message definition of {root!r} nests deeper than {_MAX_DEPTH} levels")
        text, deps = _read_spec(type_name, extension)
        for dep in deps:
            if dep not in seen:
                seen.add(dep)
                text += f"\n{_DELIMITER}{tag}: {dep}\n" + append(dep, depth - 1)
        return text

    return append(root, _MAX_DEPTH)


@functools.lru_cache(maxsize=None)
def message_definition(type_name: str) -> MessageDefinition:
    """The complete definition of ``type_name`` as rosbag2 writes it into a bag.

    A type whose definition files cannot be found gives encoding ``unknown``
    and empty text (with a warning), as rosbag2 does.
    """
    split_type_name(type_name)
    try:
        return MessageDefinition(type_name, "ros2msg", _full_text(type_name, ".msg", "MSG"))
    except (FileNotFoundError, BagError):
        pass
    try:
        text = f"{_DELIMITER}IDL: {type_name}\n" + _full_text(type_name, ".idl", "IDL")
        _LOG.warning("no .msg definition for %s, stored its IDL definition", type_name)
        return MessageDefinition(type_name, "ros2idl", text)
    except (FileNotFoundError, BagError) as exc:
        _LOG.warning("no definition found for message type %s (%s); schema left empty", type_name, exc)
        return MessageDefinition(type_name, "unknown", "")


@functools.lru_cache(maxsize=None)
def type_description_hash(type_name: str) -> str:
    """The RIHS01 type hash of ``type_name`` from ``<share>/<pkg>/msg/<Type>.json``.

    Empty string if the package ships no hash (as rosbag2 records it then).
    """
    package, namespace, name = split_type_name(type_name)
    full_name = f"{package}/{namespace}/{name}"
    try:
        with open(_definition_file(type_name, ".json"), encoding="utf-8") as stream:
            hashes = json.load(stream).get("type_hashes", [])
    except (OSError, ValueError, BagError):
        return ""
    for entry in hashes:
        if entry.get("type_name") == full_name:
            return str(entry.get("hash_string", ""))
    return ""


@functools.lru_cache(maxsize=None)
def message_class(type_name: str) -> type:
    """The generated Python class of ``type_name`` (e.g. ``sensor_msgs.msg.Image``).

    Raises :class:`BagError` if the type cannot be imported.
    """
    package, namespace, name = split_type_name(type_name)
    try:
        module = importlib.import_module(f"{package}.{namespace}")
        cls = getattr(module, name)
    except (ImportError, AttributeError) as exc:
        raise BagError(f"message type {type_name!r} cannot be imported: {exc}") from None
    if not hasattr(cls, "_TYPE_SUPPORT") and not hasattr(type(cls), "__import_type_support__"):
        raise BagError(f"{type_name!r} is not a ROS 2 message class")
    return cls


def type_name_of(msg: object) -> str:
    """``pkg/msg/Type`` of an rclpy message object (or class)."""
    cls = msg if isinstance(msg, type) else type(msg)
    parts = cls.__module__.split(".")
    if len(parts) < 2 or not hasattr(type(cls), "__import_type_support__"):
        raise BagError(f"{cls.__module__}.{cls.__qualname__} is not a ROS 2 message type")
    return f"{parts[0]}/{parts[1]}/{cls.__name__}"
