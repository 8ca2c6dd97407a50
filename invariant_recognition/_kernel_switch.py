"""A process-wide switch between a compiled kernel and its numpy reference.

Each compiled kernel (``_kernels/*.cpp``, built by setup.py) has a numpy
reference in the module that calls it: the reference is what the kernel is
tested against, and what runs, after one logged warning, where the
extension was not built.  The calling module keeps one :class:`KernelSwitch`
and reads :attr:`KernelSwitch.active` at each call, so tests and benches
can run either path in one process.
"""

from __future__ import annotations

import importlib
import logging
from collections.abc import Iterator
from contextlib import contextmanager
from types import ModuleType

__all__ = ["KernelSwitch"]


class KernelSwitch:
    """The compiled module ``invariant_recognition.<name>``, if importable, and whether it is in use.

    ``logger`` and ``fallback`` name the warning logged once when the
    module cannot be imported: the caller's logger, and what then runs
    (e.g. "fitting on the numpy path").
    """

    def __init__(self, name: str, logger: str, fallback: str) -> None:
        self.module: ModuleType | None
        try:
            self.module = importlib.import_module(f"invariant_recognition.{name}")
        except ImportError as exc:
            self.module = None
            logging.getLogger(logger).warning("compiled kernel not importable: invariant_recognition.%s (%s); %s "
                                              "(slower)", name, exc, fallback)
        #: The module while the callers use it; None while they run on the numpy reference.
        self.active: ModuleType | None = self.module

    def available(self) -> bool:
        """True when the compiled module was built and imported."""
        return self.module is not None

    @contextmanager
    def use(self, enabled: bool) -> Iterator[None]:
        """Within the block, the callers use the compiled module (``enabled``, when available) or the reference.

        The choice is process-wide (for tests and benches that compare the two), not per thread.
        """
        previous = self.active
        self.active = self.module if enabled else None
        try:
            yield
        finally:
            self.active = previous
