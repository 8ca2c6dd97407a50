"""Projective invariants (Forsyth et al. §II-A, §II-B).

Conic pair invariants (Example 10): with both conics scaled to ``det C = 1``,
``I1 = Tr(C1^-1 C2)`` and ``I2 = Tr(C2^-1 C1)``.  They do not change when both
conics are mapped by the same plane projectivity.  Swapping the conics swaps
``I1`` and ``I2``; the symmetric functions ``S1 = I1 + I2`` and ``S2 = I1 I2``
are invariant under the swap as well, so a pair can be indexed without
knowing which conic is which.
"""

from __future__ import annotations

import numpy as np

from .conic import normalise_conic

__all__ = ["conic_pair_invariants", "symmetric_pair_invariants"]


def conic_pair_invariants(c1: np.ndarray, c2: np.ndarray) -> tuple[float, float]:
    """``(I1, I2) = (Tr(C1^-1 C2), Tr(C2^-1 C1))`` with ``det C1 = det C2 = 1``."""
    n1, n2 = normalise_conic(c1), normalise_conic(c2)
    i1 = float(np.trace(np.linalg.solve(n1, n2)))
    i2 = float(np.trace(np.linalg.solve(n2, n1)))
    return i1, i2


def symmetric_pair_invariants(c1: np.ndarray, c2: np.ndarray) -> tuple[float, float]:
    """``(S1, S2) = (I1 + I2, I1 * I2)``: the pair invariants, order-free."""
    i1, i2 = conic_pair_invariants(c1, c2)
    return i1 + i2, i1 * i2
