"""Euclidean invariants of two planes and the circles on them (Forsyth et al. §V).

Two planes with unit normals ``n1``, ``n2`` and points ``c1``, ``c2`` on
them (the centres of the circles or labels they carry) have, whatever
their pose:

- ``angle_deg``: the angle between the planes, the acute angle between
  their normals in [0, 90] degrees (§V-A; 0 for parallel planes);
- ``d_c``: the distance ``|c2 - c1|`` between the centres (in the units of
  the centres);
- ``theta_n1_deg``, ``theta_n2_deg``: the acute angle between the centre
  vector ``u = c2 - c1`` and each normal, in [0, 90] degrees;
- ``theta_u_deg``: the acute angle between ``u`` and ``n1 x n2`` (it needs
  two planes that cross, so parallel planes make it degenerate);
- with circles of radius ``r1`` on the first plane: ``radius_ratio = r1 /
  d_c`` (§V-B; free of the object's scale);
- for parallel planes: ``separation``, the distance between the planes
  along their common normal, and ``separation_ratio = separation / r1``
  (§V-B 2, the height of a liquid in a glass).

Angles are folded to [0, 90] degrees because a plane's normal has no sign
that a view could fix for a line angle.  A value that the configuration
does not define is absent from :attr:`FacePairInvariants.values` and named,
with the reason, in :attr:`FacePairInvariants.degenerate`: it is never
reported as a number.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError

__all__ = [
    "PARALLEL_TOLERANCE_DEG",
    "COINCIDENT_TOLERANCE",
    "INVARIANT_NAMES",
    "FacePairInvariants",
    "line_angle_deg",
    "face_pair_invariants",
]

#: Planes whose normals are within this angle (degrees) are parallel: ``n1 x n2`` has no direction.
PARALLEL_TOLERANCE_DEG = 0.5

#: Centres closer than this fraction of the larger of ``|c1|``, ``|c2|`` and the radius coincide.
COINCIDENT_TOLERANCE = 1e-9

#: Every invariant name :func:`face_pair_invariants` can give, in a fixed order.
INVARIANT_NAMES: tuple[str, ...] = (
    "angle_deg", "d_c", "theta_n1_deg", "theta_n2_deg", "theta_u_deg", "radius_ratio",
    "separation", "separation_ratio",
)


@dataclass(frozen=True)
class FacePairInvariants:
    """The Euclidean invariants of two planes.

    ``values``: invariant name (one of :data:`INVARIANT_NAMES`) to value,
    degrees for ``*_deg``, the centres' units for ``d_c`` and
    ``separation``, dimensionless for the ratios.  ``degenerate``: name to
    the reason it has no value (parallel planes, coincident centres).
    ``parallel``: whether the planes are parallel within
    :data:`PARALLEL_TOLERANCE_DEG`.
    """

    values: Mapping[str, float]
    degenerate: Mapping[str, str] = field(default_factory=dict)
    parallel: bool = False

    def get(self, name: str) -> float | None:
        """The value of ``name``, or None when it is degenerate or not defined for these planes."""
        return self.values.get(name)


def line_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Acute angle between the lines along ``a`` and ``b`` (non-zero 3-vectors), degrees in [0, 90]."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    if not (na > 0 and nb > 0 and math.isfinite(na) and math.isfinite(nb)):
        raise InputError(f"line_angle_deg needs two finite non-zero vectors, got norms {na}, {nb}")
    # atan2 of |a x b| and |a . b| keeps full precision near 0 and 90 degrees (acos does not).
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, b))), abs(float(a @ b))))


def face_pair_invariants(
    n1: np.ndarray,
    c1: np.ndarray,
    n2: np.ndarray,
    c2: np.ndarray,
    radius: float | None = None,
    parallel: bool | None = None,
) -> FacePairInvariants:
    """Euclidean invariants of planes ``(n1, c1)`` and ``(n2, c2)`` (see the module docstring).

    ``n1``, ``n2``: plane normals (3-vectors, any non-zero length); ``c1``,
    ``c2``: the centres on each plane (3-vectors, any one unit of length);
    ``radius``: the radius of the circle centred at ``c1`` (same unit), or
    None when the planes carry no circle (then no ``radius_ratio`` nor
    ``separation_ratio``).  ``parallel``: whether to take the planes as
    parallel (a model that makes them so, seen with measured normals a
    little apart); None: when their angle is below
    :data:`PARALLEL_TOLERANCE_DEG`.  Any frame will do, as long as all four vectors
    are in it: the invariants are the same in the object frame and in the
    camera frame.  :class:`InputError` for non-finite or zero normals or a
    radius that is not positive.
    """
    n1, n2 = _unit(n1, "n1"), _unit(n2, "n2")
    c1, c2 = _point(c1, "c1"), _point(c2, "c2")
    if radius is not None and not (math.isfinite(radius) and radius > 0):
        raise InputError(f"radius must be positive and finite, got {radius!r}")
    values: dict[str, float] = {"angle_deg": line_angle_deg(n1, n2)}
    degenerate: dict[str, str] = {}
    if parallel is None:
        parallel = values["angle_deg"] < PARALLEL_TOLERANCE_DEG
    u = c2 - c1
    d_c = float(np.linalg.norm(u))
    scale = max(float(np.linalg.norm(c1)), float(np.linalg.norm(c2)), radius or 0.0, 1e-300)
    if d_c <= COINCIDENT_TOLERANCE * scale:
        reason = "coincident centres: the centre vector has no direction"
        degenerate.update({name: reason for name in ("theta_n1_deg", "theta_n2_deg", "theta_u_deg", "radius_ratio")})
        values["d_c"] = 0.0
    else:
        values["d_c"] = d_c
        values["theta_n1_deg"] = line_angle_deg(u, n1)
        values["theta_n2_deg"] = line_angle_deg(u, n2)
        if radius is not None:
            values["radius_ratio"] = radius / d_c
        if parallel:
            degenerate["theta_u_deg"] = "parallel planes: n1 x n2 has no direction"
        else:
            values["theta_u_deg"] = line_angle_deg(u, np.cross(n1, n2))
    if parallel:
        # The common normal is the mean of the two, signs aligned.
        normal = n1 + (n2 if float(n1 @ n2) >= 0 else -n2)
        separation = abs(float(u @ normal)) / float(np.linalg.norm(normal))
        values["separation"] = separation
        if radius is not None:
            values["separation_ratio"] = separation / radius
    return FacePairInvariants(values, degenerate, parallel)


def _unit(v: np.ndarray, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=float).reshape(-1)
    norm = float(np.linalg.norm(v)) if v.shape == (3,) else float("nan")
    if not (math.isfinite(norm) and norm > 0):
        raise InputError(f"{name} must be a finite non-zero 3-vector, got {v!r}")
    return v / norm


def _point(v: np.ndarray, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise InputError(f"{name} must be a finite 3-vector, got {v!r}")
    return v
