"""A small YAML emitter that lays out block YAML the way yaml-cpp's ``YAML::Dump`` does.

rosbag2 serialises ``offered_qos_profiles`` and its bag metadata with
yaml-cpp; writing the same layout (two-space indents, sequences indented under
their key, ``~`` for null, ``""`` for the empty string, no trailing newline)
keeps our bags byte-for-byte comparable with rosbag2's.  Input: nested dicts,
lists, str, int, bool and None.
"""

from __future__ import annotations

import json
import re
from typing import Any

__all__ = ["dump"]

_PLAIN = re.compile(r"^[A-Za-z0-9_./][A-Za-z0-9_./\-]*$")
_SPECIAL = re.compile(r"^(?:~|null|Null|NULL|true|True|TRUE|false|False|FALSE|yes|Yes|no|No|on|On|off|Off|y|n|Y|N|[-+]?(?:\d[\d_]*)?\.?\d*(?:[eE][-+]?\d+)?|\.inf|\.nan|-\.inf)$")


def _scalar(value: Any) -> str:
    if value is None:
        return "~"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    text = str(value)
    if text and _PLAIN.match(text) and not _SPECIAL.match(text):
        return text
    return json.dumps(text, ensure_ascii=False)


def _is_block(value: Any) -> bool:
    return isinstance(value, (dict, list)) and len(value) > 0


def _lines(value: Any, indent: int) -> list[str]:
    pad = " " * indent
    out: list[str] = []
    if isinstance(value, dict):
        for key, item in value.items():
            if _is_block(item):
                out.append(f"{pad}{_scalar(key)}:")
                out.extend(_lines(item, indent + 2))
            elif isinstance(item, (dict, list)):
                out.append(f"{pad}{_scalar(key)}:")
                out.append(f"{pad}  {'{}' if isinstance(item, dict) else '[]'}")
            else:
                out.append(f"{pad}{_scalar(key)}: {_scalar(item)}")
    elif isinstance(value, list):
        for item in value:
            if _is_block(item):
                inner = _lines(item, indent + 2)
                inner[0] = f"{pad}- {inner[0][indent + 2:]}"
                out.extend(inner)
            elif isinstance(item, (dict, list)):
                out.append(f"{pad}- {'{}' if isinstance(item, dict) else '[]'}")
            else:
                out.append(f"{pad}- {_scalar(item)}")
    else:
        out.append(pad + _scalar(value))
    return out


def dump(value: Any) -> str:
    """``value`` as block YAML in yaml-cpp's layout, without a final newline."""
    if isinstance(value, (dict, list)) and not value:
        return "{}" if isinstance(value, dict) else "[]"
    return "\n".join(_lines(value, 0))
