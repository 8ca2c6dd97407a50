"""Invariants: what the descriptor stage computes from the detected conics and points.

- :mod:`.projective`: plane projective invariants of conic pairs, five
  points, cross ratios (Forsyth et al. §II);
- :mod:`.uncertainty`: their first-order covariances (§VI-B);
- :mod:`.concentric`: concentric homothetic conic pairs, whose invariants
  hold only a scale ratio;
- :mod:`.descriptor`: the :class:`~.descriptor.Descriptor` record handed
  to the recognizer;
- ``_algebra``: the algebra :mod:`.projective` and :mod:`.uncertainty`
  share (private to the package).
"""

from .projective import (
    DEGENERACY_RTOL,
    conic_pair_invariants,
    conic_point_invariant,
    cross_ratio,
    five_point_invariants,
    non_euclidean_distance,
    symmetric_pair_invariants,
)

__all__ = [
    "DEGENERACY_RTOL",
    "conic_pair_invariants",
    "symmetric_pair_invariants",
    "five_point_invariants",
    "cross_ratio",
    "conic_point_invariant",
    "non_euclidean_distance",
]
