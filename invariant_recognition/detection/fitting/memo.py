"""Derived arrays of the fitting records, computed on first use and kept with the record.

The records (:class:`~.moments.SetMoments`, :class:`~.results.ConicFits`)
are frozen dataclasses with a ``derived`` mapping: what has been computed
from their fields so far, by name.  A value the producer of a record already
has (the compiled kernel returns the eigenvalue ratios with the moments, the
minor axes with the fits) is handed to the constructor in that mapping
instead of being computed again.
"""

from __future__ import annotations

from typing import Any, Callable, Generic, TypeVar

__all__ = ["Derived"]

T = TypeVar("T")


class Derived(Generic[T]):
    """A read-only attribute computed by ``compute(record)`` once and kept in ``record.derived`` under its name."""

    def __init__(self, compute: Callable[[Any], T]) -> None:
        self.compute = compute
        self.name = compute.__name__
        self.__doc__ = compute.__doc__

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, record: Any, owner: type | None = None) -> T:
        if record is None:
            return self  # type: ignore[return-value]  # the descriptor itself, on the class
        known = record.derived
        if self.name not in known:
            known[self.name] = self.compute(record)
        return known[self.name]
