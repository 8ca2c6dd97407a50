"""Invariant descriptors: what the descriptor stage hands to the recognizer.

A descriptor is one set of invariant values computed from a few image
features (conics or points) of one frame, with the features' indices so the
recognizer can go back to them, and the values' standard deviations from the
propagation of error (NaN where unknown).  ``msg_adapters.descriptors`` packs
them one row each into a ``sensor_msgs/PointCloud2``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

from ..errors import InputError

__all__ = ["DescriptorKind", "Descriptor", "MAX_FEATURES", "MAX_VALUES"]

#: Most feature indices and values one descriptor carries (the row layout).
MAX_FEATURES = 5
MAX_VALUES = 4


class DescriptorKind(IntEnum):
    """What a descriptor was computed from, and what its values are.

    - ``CONIC_PAIR``: features (i, j) index two conics; values
      ``(I1, I2, S1, S2)`` of :mod:`invariant_recognition.invariants.projective`.
    - ``FIVE_POINTS``: five coplanar points; values the two invariants of
      Example 6.
    - ``CROSS_RATIO``: four collinear points; one value.
    """

    CONIC_PAIR = 1
    FIVE_POINTS = 2
    CROSS_RATIO = 3


#: Number of features and values of each kind.
_SHAPES = {DescriptorKind.CONIC_PAIR: (2, 4), DescriptorKind.FIVE_POINTS: (5, 2), DescriptorKind.CROSS_RATIO: (4, 1)}


@dataclass(frozen=True)
class Descriptor:
    """One descriptor.

    ``features``: indices into the frame's conics (or points); ``values``:
    the invariants; ``sigmas``: their first-order standard deviations (same
    length, NaN where unknown); ``position``: a pixel position for display
    (e.g. the mean of the features' centres), ``(u, v)`` in pixels.
    """

    kind: DescriptorKind
    features: tuple[int, ...]
    values: tuple[float, ...]
    sigmas: tuple[float, ...] = ()
    position: tuple[float, float] = (math.nan, math.nan)

    def __post_init__(self) -> None:
        kind = DescriptorKind(self.kind)
        n_features, n_values = _SHAPES[kind]
        if len(self.features) != n_features:
            raise InputError(f"{kind.name} takes {n_features} features, got {len(self.features)}")
        if len(self.values) != n_values:
            raise InputError(f"{kind.name} takes {n_values} values, got {len(self.values)}")
        if any(f < 0 for f in self.features):
            raise InputError(f"feature indices must not be negative, got {self.features}")
        sigmas = self.sigmas or (math.nan,) * n_values
        if len(sigmas) != n_values:
            raise InputError(f"{kind.name} takes {n_values} sigmas, got {len(sigmas)}")
        object.__setattr__(self, "kind", kind)
        object.__setattr__(self, "features", tuple(int(f) for f in self.features))
        object.__setattr__(self, "values", tuple(float(v) for v in self.values))
        object.__setattr__(self, "sigmas", tuple(float(s) for s in sigmas))

    @classmethod
    def from_checked(
        cls, kind: DescriptorKind, features: Sequence[tuple[int, ...]], values: Sequence[tuple[float, ...]],
        sigmas: Sequence[tuple[float, ...]], positions: Sequence[tuple[float, float]],
    ) -> list[Descriptor]:
        """Descriptors of fields already in their final form, without :meth:`__post_init__`'s checks.

        For a producer that has checked them all at once (the frame's conic pairs, see
        :func:`invariant_recognition.frame.describe`): ``kind`` a :class:`DescriptorKind`, and per
        descriptor a tuple of ``int`` features, tuples of ``float`` values and sigmas of its kind's
        lengths, and a ``(float, float)`` position.  A fifth of the cost per descriptor.
        """
        if not len(features) == len(values) == len(sigmas) == len(positions):
            raise InputError(f"{len(features)} feature tuples, {len(values)} values, {len(sigmas)} sigmas and "
                             f"{len(positions)} positions: one of each per descriptor")
        n_features, n_values = _SHAPES[kind]
        if not all(len(f) == n_features for f in features) or not all(
            len(v) == n_values and len(s) == n_values for v, s in zip(values, sigmas)
        ):
            raise InputError(f"{kind.name} takes {n_features} features and {n_values} values and sigmas")
        out = []
        new = object.__new__
        for f, v, s, p in zip(features, values, sigmas, positions):
            d = new(cls)
            d.__dict__.update(kind=kind, features=f, values=v, sigmas=s, position=p)
            out.append(d)
        return out
