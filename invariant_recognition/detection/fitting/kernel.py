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

from types import ModuleType

from ..._kernel_switch import KernelSwitch

__all__ = ["active", "kernel_available", "use_compiled_kernel"]

_switch = KernelSwitch("_conic_kernel", __name__, "fitting on the numpy path")
kernel_available = _switch.available
use_compiled_kernel = _switch.use


def active() -> ModuleType | None:
    """The compiled kernel module while the fits use it, None while they run on the numpy reference."""
    return _switch.active
