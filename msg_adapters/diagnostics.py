"""Node statistics → ``diagnostic_msgs/DiagnosticArray``.

One ``DiagnosticStatus`` per node: ``name`` is the node's name, ``level``
OK / WARN (frames were dropped since the last report) / ERROR (the node
cannot work, e.g. no model base), ``message`` a one-line summary and
``values`` the flat key/value table of
:meth:`invariant_recognition.nodes.stats.NodeStats.summary`.
"""

from __future__ import annotations

from collections.abc import Mapping

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from std_msgs.msg import Header

from invariant_recognition.errors import InputError

__all__ = ["LEVELS", "diagnostic_array", "diagnostic_values"]

#: Level names accepted by :func:`diagnostic_array`.
LEVELS = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN, "error": DiagnosticStatus.ERROR, "stale": DiagnosticStatus.STALE}


def diagnostic_array(stamp: Time, name: str, level: str, message: str, values: Mapping[str, str], hardware_id: str = "") -> DiagnosticArray:
    """A DiagnosticArray with one status; ``level`` is a key of :data:`LEVELS`."""
    if level not in LEVELS:
        raise InputError(f"unknown diagnostic level {level!r}; known: {sorted(LEVELS)}")
    status = DiagnosticStatus(
        level=LEVELS[level],
        name=name,
        message=message,
        hardware_id=hardware_id,
        values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()],
    )
    return DiagnosticArray(header=Header(stamp=stamp), status=[status])


def diagnostic_values(msg: DiagnosticArray) -> dict[str, dict[str, str]]:
    """The ``values`` of every status in ``msg`` as ``{status name: {key: value}}`` (the last of a repeated name)."""
    return {status.name: {kv.key: kv.value for kv in status.values} for status in msg.status}
