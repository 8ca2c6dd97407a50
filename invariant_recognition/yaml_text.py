"""Parsing YAML that may be hostile: every way the parser fails becomes one error of the caller's kind.

``yaml.safe_load`` raises more than ``YAMLError``: ``RecursionError`` for
deeply nested collections and ``ValueError`` for an integer beyond
Python's digit limit for conversions.  Model files, camera calibration
files and rosbag2 metadata all come from users, so each of these is a
reason, not a traceback.
"""

from __future__ import annotations

from collections.abc import Callable
import os
from typing import IO, Any

import yaml

__all__ = ["load_yaml", "load_model_yaml", "dump_model_yaml"]


def load_yaml(source: str | IO[str], fail: Callable[[str], Exception]) -> Any:
    """``yaml.safe_load(source)``, or ``fail(reason)`` raised for any parse failure.

    The reason names the line and column where the parser gives one.
    ``UnicodeDecodeError`` (a file that is not UTF-8) is not caught: the
    caller names the file.
    """
    try:
        return yaml.safe_load(source)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise fail(f"malformed YAML{at}: {problem}") from None
    except RecursionError:
        raise fail("YAML nested too deeply to read") from None
    except ValueError as exc:  # UnicodeDecodeError is a ValueError too: the caller's to name
        if isinstance(exc, UnicodeDecodeError):
            raise
        raise fail(f"a YAML value cannot be read: {str(exc)[:120]}") from None


def load_model_yaml(path: str | os.PathLike[str], fail: Callable[[str], Exception]) -> Any:
    """The decoded YAML of the file at ``path``; ``fail(reason)`` raised, the reason naming the file, when it cannot
    be read, is not UTF-8 text or is not YAML."""
    name = os.fspath(path)
    try:
        with open(name, encoding="utf-8") as stream:
            return load_yaml(stream, lambda reason: fail(f"{name}: {reason}"))
    except OSError as exc:
        raise fail(f"{name}: cannot read model file: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise fail(f"{name}: not a text file: {exc.reason} at byte {exc.start}") from None


def dump_model_yaml(mapping: Any, path: str | os.PathLike[str], fail: Callable[[str], Exception]) -> None:
    """Write ``mapping`` as YAML (block style, keys in order) to ``path``; ``fail(reason)`` raised when it cannot.

    The text goes to a file beside the destination that is then renamed
    into place, so a reader never sees half a model file.
    """
    name = os.fspath(path)
    text = yaml.safe_dump(mapping, sort_keys=False, default_flow_style=None)
    tmp = f"{name}.tmp{os.getpid()}"
    try:
        with open(tmp, "w", encoding="utf-8") as stream:
            stream.write(text)
        os.replace(tmp, name)
    except OSError as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise fail(f"{name}: cannot write model file: {exc.strerror or exc}") from None
