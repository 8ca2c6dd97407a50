"""Declared, described and validated node parameters.

Each node lists its parameters as :class:`ParamSpec` records: name, default,
description with its unit, and its range or choices.  :class:`Parameters`
declares them with ``ParameterDescriptor`` (so ``ros2 param describe`` shows
ranges and units) and validates every change: a bad value is refused with a
reason and the old one kept.  A bad value given at start-up (``--ros-args -p``)
raises :class:`~invariant_recognition.errors.InputError` before the node runs.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..errors import InputError

__all__ = ["ParamSpec", "Parameters"]

Value = bool | int | float | str | list


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: ``default`` fixes its type; ``unit`` is appended to the description.

    ``minimum``/``maximum`` bound numbers (inclusive); ``choices`` lists the
    allowed strings; ``check`` returns a reason string for a bad value, or
    None; ``read_only`` parameters can only be set at start-up.
    """

    name: str
    default: Value
    description: str
    unit: str = ""
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] | None = None
    check: Callable[[Any], str | None] | None = None
    read_only: bool = False

    def descriptor(self) -> ParameterDescriptor:
        text = self.description + (f" [{self.unit}]" if self.unit else "")
        if self.choices:
            text += f" (one of: {', '.join(self.choices)})"
        desc = ParameterDescriptor(name=self.name, description=text, read_only=self.read_only)
        if isinstance(self.default, bool):
            return desc
        if isinstance(self.default, int) and (self.minimum is not None or self.maximum is not None):
            desc.integer_range = [IntegerRange(
                from_value=int(self.minimum if self.minimum is not None else -(2**62)),
                to_value=int(self.maximum if self.maximum is not None else 2**62), step=0)]
        elif isinstance(self.default, float) and (self.minimum is not None or self.maximum is not None):
            desc.floating_point_range = [FloatingPointRange(
                from_value=float(self.minimum if self.minimum is not None else -1e300),
                to_value=float(self.maximum if self.maximum is not None else 1e300), step=0.0)]
        return desc

    def problem(self, value: Any) -> str | None:
        """Why ``value`` is not acceptable, or None when it is."""
        kind = type(self.default)
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            return f"{self.name} must be a {kind.__name__}, got {value!r}"
        if isinstance(value, float) and value != value:
            return f"{self.name} must not be NaN"
        if self.minimum is not None and isinstance(value, (int, float)) and value < self.minimum:
            return f"{self.name}={value} is below the minimum {self.minimum}{self.unit and ' ' + self.unit}"
        if self.maximum is not None and isinstance(value, (int, float)) and value > self.maximum:
            return f"{self.name}={value} is above the maximum {self.maximum}{self.unit and ' ' + self.unit}"
        if self.choices is not None and value not in self.choices:
            return f"{self.name}={value!r} is not one of {list(self.choices)}"
        return self.check(value) if self.check else None


class Parameters:
    """The declared parameters of one node, with validation on every change.

    ``values[name]`` is always a value that passed validation.  Callbacks
    added with :meth:`on_change` run after a change is accepted.
    """

    def __init__(self, node: Node, specs: Iterable[ParamSpec]) -> None:
        self._node = node
        self._specs = {s.name: s for s in specs}
        self._listeners: list[Callable[[dict[str, Value]], None]] = []
        self.values: dict[str, Value] = {}
        for spec in self._specs.values():
            declared = node.declare_parameter(spec.name, spec.default, spec.descriptor(), ignore_override=False)
            value = declared.value
            if isinstance(spec.default, float) and isinstance(value, int):
                value = float(value)
            reason = spec.problem(value)
            if reason:
                raise InputError(f"parameter {reason}")
            self.values[spec.name] = value
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._apply)

    def __getitem__(self, name: str) -> Any:
        """The current value of ``name``, of the type its spec's default has.

        Typed ``Any``: the type is chosen per parameter by its spec at run
        time, so a caller states it (``int(params["queue_size"])``).
        """
        return self.values[name]

    def on_change(self, callback: Callable[[dict[str, Value]], None]) -> None:
        """Call ``callback(changed)`` with the accepted new values after each change."""
        self._listeners.append(callback)

    def _validate(self, params: list[Parameter]) -> SetParametersResult:
        for param in params:
            spec = self._specs.get(param.name)
            if spec is None:
                continue  # e.g. use_sim_time, qos overrides
            if spec.read_only:
                return SetParametersResult(successful=False, reason=f"{param.name} is read-only")
            reason = spec.problem(param.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _apply(self, params: list[Parameter]) -> None:
        changed = {}
        for param in params:
            if param.name in self._specs:
                value = float(param.value) if isinstance(self._specs[param.name].default, float) else param.value
                self.values[param.name] = value
                changed[param.name] = value
        if changed:
            for listener in self._listeners:
                listener(changed)
