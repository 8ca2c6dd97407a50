"""Checks of decoded model-file fields shared by every model kind's parser.

Each raises :class:`~invariant_recognition.errors.ModelFileError` whose
message starts with ``where`` (the file and the field), so a user reads
which value of which file is wrong.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from typing import Any

from .errors import ModelFileError, shown

__all__ = ["required", "number", "kind_header"]


def required(mapping: Mapping[str, Any], key: str, where: str) -> Any:
    """``mapping[key]``; an error naming the field when it is missing."""
    if key not in mapping:
        raise ModelFileError(f"{where}: {key}: missing required field")
    return mapping[key]


def number(value: Any, where: str) -> float:
    """``value`` as a finite float; booleans, strings, NaN, infinities and integers beyond float64 are refused."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ModelFileError(f"{where}: must be a number, got {shown(value)}")
    try:
        out = float(value)
    except OverflowError:  # an integer beyond float64
        out = math.inf
    if not math.isfinite(out):
        raise ModelFileError(f"{where}: must be finite, got {shown(value)}")
    return out


def kind_header(mapping: Any, where: str, keys: Collection[str], kind: str, version: int, what: str,
                kind_optional: bool = False) -> str:
    """The label of a model file of ``kind`` after checking its top level; returns the label.

    ``mapping`` must be a mapping with only ``keys``, ``version`` (optional)
    equal to ``version``, ``kind`` equal to ``kind`` (or absent, when
    ``kind_optional``) and a non-empty string ``label``.  ``what`` names
    the kind in the messages (e.g. ``"object model"``).
    """
    if not isinstance(mapping, Mapping):
        raise ModelFileError(f"{where}: a model file must be a mapping, got {type(mapping).__name__}")
    unknown = sorted(str(k) for k in mapping if k not in keys)
    if unknown:
        raise ModelFileError(f"{where}: unknown field(s) {', '.join(unknown)}")
    found = mapping.get("version", version)
    if isinstance(found, bool) or found != version:
        raise ModelFileError(f"{where}: version: unsupported {what} version {shown(found)} (this reads {version})")
    if mapping.get("kind", kind if kind_optional else None) != kind:
        raise ModelFileError(f"{where}: kind: must be {kind!r}{' (or none)' if kind_optional else ''}, "
                             f"got {shown(mapping.get('kind'))}")
    label = required(mapping, "label", where)
    if not isinstance(label, str) or not label.strip():
        raise ModelFileError(f"{where}: label: must be a non-empty string, got {shown(label)}")
    return label
