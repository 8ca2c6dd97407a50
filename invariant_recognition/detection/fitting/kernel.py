"""The compiled conic-fit kernel, and the switch between it and the numpy reference.

The batch fits (:func:`~.batch.fit_conics`, :func:`~.batch.fit_invariants`,
:func:`~.moments.set_moments` and the residuals) run in C++
(``_kernels/conic_fits.cpp``, built by setup.py) when it is importable: a
frame's fits are many small sets, where numpy's cost per call, not the
arithmetic, sets the time.  The numpy code of this package is the reference
it is tested against; without the extension the package runs on it, with one
logged warning (:func:`use_compiled_kernel` switches between them).
"""

from __future__ import annotations

import importlib
import logging
from contextlib import contextmanager
from types import ModuleType
from typing import Iterator

_conic_kernel: ModuleType | None
try:
    _conic_kernel = importlib.import_module("invariant_recognition._conic_kernel")
except ImportError as _exc:  # a build without the extension: the numpy reference does the fits
    _conic_kernel = None
    logging.getLogger(__name__).warning(
        "compiled conic-fit kernel not importable (%s); fitting on the numpy path (slower)", _exc
    )

__all__ = ["active", "kernel_available", "use_compiled_kernel"]

# The kernel module while it is in use (None: the numpy reference).
_active = _conic_kernel


def active() -> ModuleType | None:
    """The compiled kernel module while the fits use it, None while they run on the numpy reference."""
    return _active


def kernel_available() -> bool:
    """True when the compiled kernel was built and imported."""
    return _conic_kernel is not None


@contextmanager
def use_compiled_kernel(enabled: bool) -> Iterator[None]:
    """Within the block, fit with the compiled kernel (``enabled``, when available) or the numpy reference.

    The choice is process-wide (for tests and benches that compare the two), not per thread.
    """
    global _active
    previous = _active
    _active = _conic_kernel if enabled else None
    try:
        yield
    finally:
        _active = previous
