"""Conics as 3x3 symmetric matrices, and the few operations everything uses.

Convention (docs/architecture.md): a conic is a real symmetric 3x3 matrix ``C`` with
``x^T C x = 0`` for homogeneous points ``x = (u, v, 1)``.  The coefficient
form ``a u^2 + b uv + c v^2 + d u + e v + f = 0`` maps to::

    C = [[a,   b/2, d/2],
         [b/2, c,   e/2],
         [d/2, e/2, f  ]]

Image conics are in pixels with pixel centres at integer coordinates (as in
OpenCV); plane conics are in the model's metric plane units.  A conic seen
through a homography ``H`` (plane -> image, points ``x' = H x``) is
``H^-T C H^-1`` (:func:`transform_conic`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ._checks import finite_array
from .errors import GeometryError, InputError

__all__ = [
    "Ellipse",
    "ellipse_to_matrix",
    "matrix_to_ellipse",
    "matrices_to_ellipses",
    "ellipse_rows",
    "conic_matrices",
    "conic_from_coefficients",
    "conic_to_coefficients",
    "transform_conic",
    "normalise_conic",
    "unit_conic",
    "checked_conic",
    "is_ellipse",
    "conic_centre",
    "sample_ellipse",
    "algebraic_residuals",
]


@dataclass(frozen=True)
class Ellipse:
    """An ellipse by its geometric parameters.

    ``cx, cy``: centre; ``a >= b > 0``: semi-major and semi-minor axes, in the
    same units as the centre; ``theta``: angle of the major axis from the +x
    axis, radians, counter-clockwise in a y-up frame (clockwise on screen
    for image coordinates whose y axis points down).
    """

    cx: float
    cy: float
    a: float
    b: float
    theta: float


def ellipse_to_matrix(ellipse: Ellipse) -> np.ndarray:
    """Conic matrix of ``ellipse``, scaled so that ``det C = 1`` is not assumed.

    The matrix is normalised to unit Frobenius norm with ``C[2, 2] < 0`` (the
    interior of the ellipse then has ``x^T C x < 0``).
    """
    if not (ellipse.a > 0 and ellipse.b > 0):
        raise GeometryError(f"ellipse axes must be positive, got a={ellipse.a}, b={ellipse.b}")
    c, s = math.cos(ellipse.theta), math.sin(ellipse.theta)
    # Points p = centre + R diag(a, b) (cos t, sin t): in the frame of the
    # axes, u^2/a^2 + v^2/b^2 = 1.
    rot = np.array([[c, -s], [s, c]])
    q = rot @ np.diag([1.0 / ellipse.a**2, 1.0 / ellipse.b**2]) @ rot.T
    centre = np.array([ellipse.cx, ellipse.cy])
    mat = np.empty((3, 3))
    mat[:2, :2] = q
    mat[:2, 2] = mat[2, :2] = -q @ centre
    mat[2, 2] = centre @ q @ centre - 1.0
    return mat / np.linalg.norm(mat)


def matrix_to_ellipse(conic: np.ndarray) -> Ellipse:
    """Geometric parameters of a real ellipse given by its conic matrix.

    Raises :class:`GeometryError` when ``conic`` is not a real, non-degenerate
    ellipse (a hyperbola, parabola, imaginary ellipse, or degenerate pair).
    """
    mat = checked_conic(conic)
    if np.trace(mat[:2, :2]) < 0:
        mat = -mat  # the same conic; make its quadratic part positive definite
    q = mat[:2, :2]
    if np.linalg.det(q) <= 0:
        raise GeometryError("conic is not an ellipse (det of its quadratic part is not positive)")
    centre = np.linalg.solve(q, -mat[:2, 2])
    # Value at the centre; the ellipse is u^T q u = -k for offsets u.
    k = mat[2, 2] + mat[:2, 2] @ centre
    evals, evecs = np.linalg.eigh(q)
    if k == 0 or np.any(-k / evals <= 0):
        raise GeometryError("conic is an imaginary or degenerate ellipse")
    axes = np.sqrt(-k / evals)  # ascending eigenvalues -> descending axes
    major = evecs[:, 0]
    return Ellipse(float(centre[0]), float(centre[1]), float(axes[0]), float(axes[1]),
                   _axis_angle(major[0], major[1]))


def _axis_angle(x: float, y: float) -> float:
    """Angle of the axis along ``(x, y)`` in ``(-pi/2, pi/2]``: an ellipse is symmetric under a half turn."""
    theta = math.atan2(y, x)
    if theta <= -math.pi / 2:
        theta += math.pi
    elif theta > math.pi / 2:
        theta -= math.pi
    return theta


def matrices_to_ellipses(conics: np.ndarray) -> list[Ellipse | None]:
    """:func:`matrix_to_ellipse` of each of an ``(n, 3, 3)`` stack of finite conic matrices, None where
    that raises :class:`GeometryError` (not a real, non-degenerate ellipse).

    The same arithmetic on the stack (LAPACK runs matrix by matrix either
    way), so each ellipse is exactly the one :func:`matrix_to_ellipse` gives;
    about 20x faster for a frame's conics.
    """
    index, rows = ellipse_rows(conics)
    out: list[Ellipse | None] = [None] * len(np.asarray(conics).reshape(-1, 9))
    for n, row in zip(index.tolist(), rows.tolist()):
        out[n] = Ellipse(*row)
    return out


def ellipse_rows(conics: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ellipses of :func:`matrices_to_ellipses` as arrays: ``(index, rows)``.

    ``index`` (m,): the conics of the stack that are real, non-degenerate
    ellipses, in order; ``rows`` (m, 5): their ``cx, cy, a, b, theta``, the
    numbers of :func:`matrix_to_ellipse` to the last bit (for callers that
    want the numbers, not :class:`Ellipse` records).
    """
    mats = np.array(conics, dtype=float).reshape(-1, 3, 3)
    if not np.all(np.isfinite(mats)):
        raise GeometryError("conic matrices have NaN or infinite entries")
    empty = (np.zeros(0, dtype=np.intp), np.zeros((0, 5)))
    if not len(mats):
        return empty
    flip = np.trace(mats[:, :2, :2], axis1=1, axis2=2) < 0
    mats[flip] = -mats[flip]
    q = mats[:, :2, :2]
    index = np.flatnonzero(np.linalg.det(q) > 0)
    if not len(index):
        return empty
    mats, q = mats[index], q[index]
    centres = np.linalg.solve(q, -mats[:, :2, 2:3])[:, :, 0]
    # matmul, as the 1-D @ of matrix_to_ellipse (an einsum or explicit sum rounds differently).
    k = mats[:, 2, 2] + np.matmul(mats[:, None, :2, 2], centres[:, :, None])[:, 0, 0]
    evals, evecs = np.linalg.eigh(q)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratios = -k[:, None] / evals
    real = (k != 0) & np.all(ratios > 0, axis=1)
    rows = np.empty((int(real.sum()), 5))
    rows[:, :2] = centres[real]
    rows[:, 2:4] = np.sqrt(ratios[real])  # correctly rounded, as math.sqrt
    # math.atan2 one by one: numpy's vectorised arctan2 may differ from it in the last bit.
    rows[:, 4] = [_axis_angle(x, y) for x, y in evecs[real, :, 0].tolist()]
    return index[real], rows


def conic_matrices(conics: Sequence[object]) -> list[np.ndarray]:
    """The 3x3 float matrices of ``conics`` (records with a ``matrix``, or bare matrices), checked as one stack.

    Raises :class:`InputError` naming the first that is not a finite 3x3 matrix.
    """
    mats = [np.asarray(c if isinstance(c, np.ndarray) or not hasattr(c, "matrix") else c.matrix, dtype=float)
            for c in conics]
    if all(m.shape == (3, 3) for m in mats) and (not mats or np.isfinite(np.stack(mats)).all()):
        return mats
    for idx, mat in enumerate(mats):
        finite_array(mat, (3, 3), f"conic {idx}", InputError, shown=f"shape {mat.shape}")
    return mats


def conic_from_coefficients(a: float, b: float, c: float, d: float, e: float, f: float) -> np.ndarray:
    """Matrix of ``a u^2 + b uv + c v^2 + d u + e v + f = 0``."""
    return np.array([[a, b / 2, d / 2], [b / 2, c, e / 2], [d / 2, e / 2, f]], dtype=float)


def conic_to_coefficients(conic: np.ndarray) -> np.ndarray:
    """Coefficients ``(a, b, c, d, e, f)`` of a conic matrix (inverse of the above)."""
    mat = checked_conic(conic)
    return np.array([mat[0, 0], 2 * mat[0, 1], mat[1, 1], 2 * mat[0, 2], 2 * mat[1, 2], mat[2, 2]])


def transform_conic(conic: np.ndarray, homography: np.ndarray) -> np.ndarray:
    """The image ``H^-T C H^-1`` of ``conic`` under points ``x' = H x``.

    The result is symmetrised and scaled to unit Frobenius norm.
    """
    mat = checked_conic(conic)
    hom = np.asarray(homography, dtype=float)
    if hom.shape != (3, 3):
        raise GeometryError(f"homography must be 3x3, got shape {hom.shape}")
    try:
        inv = np.linalg.inv(hom)
    except np.linalg.LinAlgError:
        raise GeometryError("homography is singular") from None
    out = inv.T @ mat @ inv
    out = (out + out.T) / 2
    return out / np.linalg.norm(out)


def normalise_conic(conic: np.ndarray) -> np.ndarray:
    """``conic`` scaled so that ``det C = 1`` (the normalisation of §II-A)."""
    mat = checked_conic(conic)
    det = np.linalg.det(mat)
    if not np.isfinite(det) or abs(det) < 1e-300:
        raise GeometryError("conic is degenerate (det C = 0); it cannot be normalised")
    return mat / np.cbrt(det)


def is_ellipse(conic: np.ndarray) -> bool:
    """True when ``conic`` is a real, non-degenerate ellipse."""
    try:
        matrix_to_ellipse(conic)
    except GeometryError:
        return False
    return True


def conic_centre(conic: np.ndarray) -> np.ndarray:
    """Centre ``(u, v)`` of a central conic (pole of the line at infinity)."""
    mat = checked_conic(conic)
    try:
        return np.linalg.solve(mat[:2, :2], -mat[:2, 2])
    except np.linalg.LinAlgError:
        raise GeometryError("conic has no centre (it is a parabola or degenerate)") from None


def sample_ellipse(ellipse: Ellipse, count: int, start: float = 0.0, stop: float = 2 * math.pi) -> np.ndarray:
    """``count`` points on ``ellipse`` at parameter angles in ``[start, stop)``.

    Returns an array of shape ``(count, 2)``; the parameter is the eccentric
    anomaly, so the spacing is uniform in angle, not in arc length.
    """
    t = np.linspace(start, stop, count, endpoint=False)
    c, s = math.cos(ellipse.theta), math.sin(ellipse.theta)
    x = ellipse.a * np.cos(t)
    y = ellipse.b * np.sin(t)
    return np.column_stack([ellipse.cx + c * x - s * y, ellipse.cy + s * x + c * y])


def algebraic_residuals(conic: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``x^T C x`` for each row of ``points`` (shape ``(n, 2)``)."""
    mat = checked_conic(conic)
    pts = np.asarray(points, dtype=float)
    hom = np.column_stack([pts, np.ones(len(pts))])
    return np.einsum("ij,jk,ik->i", hom, mat, hom)


def checked_conic(conic: np.ndarray, what: str = "conic") -> np.ndarray:
    """``conic`` as a float 3x3 matrix with finite entries, or :class:`GeometryError` naming ``what``."""
    mat = np.asarray(conic, dtype=float)
    if mat.shape != (3, 3):
        raise GeometryError(f"{what}: a conic is a 3x3 matrix, got shape {mat.shape}")
    if not np.all(np.isfinite(mat)):
        raise GeometryError(f"{what}: conic matrix has NaN or infinite entries: {mat.tolist()}")
    return mat


def unit_conic(conic: np.ndarray, what: str = "conic") -> np.ndarray:
    """``conic`` validated (3x3, finite, not zero), symmetrised and scaled to unit Frobenius norm.

    Raises :class:`GeometryError` naming ``what``.
    """
    mat = checked_conic(conic, what)
    mat = (mat + mat.T) / 2
    norm = float(np.linalg.norm(mat))
    if norm == 0:
        raise GeometryError(f"{what}: conic matrix is zero")
    return mat / norm
