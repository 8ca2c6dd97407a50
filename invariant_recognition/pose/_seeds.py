"""Weak-perspective starting poses for a conic pair (private to :mod:`pose`).

The pencil homographies of :mod:`._pencil` are exact for exact conics but,
for a pair with a nearly circular or a very thin member, noise in the image
conics can throw them tens of degrees off, beyond the reach of the local
refinement.  These seeds do not depend on the pencil at all.

Near the centre ``X0`` of model conic 0 the camera acts on the plane as an
affine map of normalised image coordinates: ``x ~ x0 + J (X - X0)`` with
``z0 J = [I | -x0] [r1 r2]`` (``z0`` the depth of ``X0``, ``x0`` its image).
``J`` maps ellipse 0 onto its image, so ``J = L0' Q L0^-1`` with ``L`` the
ellipse's ``rotation * diag(a, b)`` and ``Q`` orthogonal; ``Q`` is fixed by
sending the direction to conic 1's centre onto its image direction, as a
rotation or as a reflection.  For each ``J``, write ``r_i = z0 q_i + alpha_i
n`` with ``q_i = [I | -x0]^+ J_i`` and ``n`` the unit null vector of ``[I |
-x0]``: orthonormality gives ``1 / z0^2`` as the larger eigenvalue of the
Gram matrix of ``(q1, q2)`` and ``alpha`` up to a common sign, the classic
two-fold (Necker) ambiguity of weak perspective.  Four seeds in all.
"""

from __future__ import annotations

import math

import numpy as np

from ..conic import Ellipse, matrix_to_ellipse
from .plane import cross3

__all__ = ["weak_perspective_seeds"]


def weak_perspective_seeds(
    model: tuple[np.ndarray, np.ndarray], image_n: tuple[np.ndarray, np.ndarray]
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Up to four ``(R, t)``: model conics in metres, image conics in normalised camera coordinates.

    Empty when the two model centres coincide (the direction between them
    fixes ``Q``) or the construction degenerates.
    """
    m0, m1 = (matrix_to_ellipse(c) for c in model)
    i0, i1 = (matrix_to_ellipse(c) for c in image_n)
    w = np.linalg.solve(_frame(m0), [m1.cx - m0.cx, m1.cy - m0.cy])
    z = np.linalg.solve(_frame(i0), [i1.cx - i0.cx, i1.cy - i0.cy])
    if np.linalg.norm(w) < 1e-9 or np.linalg.norm(z) < 1e-12:
        return []
    phi_w, phi_z = math.atan2(w[1], w[0]), math.atan2(z[1], z[0])
    turns = [_rotation(phi_z - phi_w), _rotation(phi_z) @ np.diag([1.0, -1.0]) @ _rotation(-phi_w)]
    x0 = np.array([i0.cx, i0.cy])
    b = np.hstack([np.eye(2), -x0[:, None]])  # [I | -x0]
    null = np.array([x0[0], x0[1], 1.0]) / math.hypot(math.hypot(x0[0], x0[1]), 1.0)
    pinv = np.linalg.pinv(b)
    out = []
    for turn in turns:
        jac = _frame(i0) @ turn @ np.linalg.inv(_frame(m0))
        q = pinv @ jac  # (3, 2): columns q1, q2
        gram = q.T @ q
        largest = float(np.linalg.eigvalsh(gram)[-1])
        if not largest > 0:
            continue
        depth2 = 1.0 / largest
        a1 = math.sqrt(max(0.0, 1.0 - depth2 * gram[0, 0]))
        a2 = math.sqrt(max(0.0, 1.0 - depth2 * gram[1, 1]))
        if -depth2 * gram[0, 1] < 0:  # alpha1 alpha2 = -z0^2 q1 . q2
            a2 = -a2
        depth = math.sqrt(depth2)
        for sign in (1.0, -1.0):
            r1 = depth * q[:, 0] + sign * a1 * null
            r2 = depth * q[:, 1] + sign * a2 * null
            r1 /= np.linalg.norm(r1)
            r2 -= (r2 @ r1) * r1
            r2 /= np.linalg.norm(r2)
            rot = np.column_stack([r1, r2, cross3(r1, r2)])
            trans = depth * np.array([x0[0], x0[1], 1.0]) - rot[:, :2] @ np.array([m0.cx, m0.cy])
            if trans[2] > 0:
                out.append((rot, trans))
    return out


def _frame(e: Ellipse) -> np.ndarray:
    """``L = rotation(theta) diag(a, b)``: the unit circle onto the centred ellipse."""
    return _rotation(e.theta) @ np.diag([e.a, e.b])


def _rotation(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])
