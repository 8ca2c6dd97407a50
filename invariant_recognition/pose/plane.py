"""Plane parameters of Forsyth et al. §IV-B and Table IV, from a plane pose.

The plane is written in the camera optical frame (REP 103: x right, y down,
z forward, metres) as ``z = p x + q y + r`` (Eq. 4).  Table IV reports it as

- slant ``sigma = arccos((1 + p^2 + q^2)^(-1/2))``: the angle between the
  plane normal and the optical axis, degrees in ``[0, 90]``;
- tilt ``tau = atan2(q, p)``: the image direction in which depth grows
  fastest, degrees in ``(-180, 180]`` measured from the camera x axis towards
  the y axis (the paper writes ``tan^-1(q/p)``, which leaves the half turn
  open; ``atan2`` closes it).  Zero by convention when the slant is zero;
- ``r``: the depth at which the optical axis meets the plane, metres.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import GeometryError

__all__ = ["plane_gradient", "slant_tilt_deg", "optical_axis_depth"]


def plane_gradient(normal: np.ndarray) -> tuple[float, float]:
    """``(p, q)`` of ``z = p x + q y + r`` for a plane with this normal (any sign).

    Raises :class:`GeometryError` for a plane seen edge-on (``normal_z = 0``).
    """
    n = _unit(normal)
    if abs(n[2]) < 1e-15:
        raise GeometryError(f"plane with normal {n.tolist()} contains the optical axis direction (edge-on)")
    return float(-n[0] / n[2]), float(-n[1] / n[2])


def slant_tilt_deg(normal: np.ndarray) -> tuple[float, float]:
    """Slant and tilt in degrees (module docstring) of a plane with this normal."""
    n = _unit(normal)
    slant = math.degrees(math.acos(min(1.0, abs(n[2]))))
    # p = -nx/nz, q = -ny/nz; atan2(q, p) without dividing by nz.
    sign = -1.0 if n[2] >= 0 else 1.0
    qy, px = sign * n[1], sign * n[0]
    tilt = 0.0 if math.hypot(px, qy) < 1e-15 else math.degrees(math.atan2(qy, px))
    return slant, tilt


def optical_axis_depth(normal: np.ndarray, point: np.ndarray) -> float:
    """``r``: depth in metres where the optical axis meets the plane through ``point``.

    ``inf`` when the optical axis is parallel to the plane.
    """
    n = _unit(normal)
    offset = float(n @ np.asarray(point, dtype=float))
    if abs(n[2]) < 1e-15:
        return math.inf
    return offset / float(n[2])


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of two 3-vectors, to the last bit (the same products and differences), without its
    per-call cost (about 15 us; the pose solvers make a few hundred a frame)."""
    (a0, a1, a2), (b0, b1, b2) = np.asarray(a, dtype=float).tolist(), np.asarray(b, dtype=float).tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def vector_norm(v: np.ndarray) -> float:
    """``np.linalg.norm`` of a 1-D float vector (a 3-vector, a quaternion, a raveled matrix), to the last
    bit (its ``sqrt(v . v)``), without its checks."""
    return math.sqrt(v.dot(v))


def _unit(vector: np.ndarray) -> np.ndarray:
    v = np.asarray(vector, dtype=float).reshape(-1)
    norm = vector_norm(v) if v.shape == (3,) else 0.0
    if not (np.isfinite(norm) and norm > 0):
        raise GeometryError(f"plane normal must be a finite non-zero 3-vector, got {vector!r}")
    return v / norm
