"""Geometric residuals: signed orthogonal distances of points to conics, by iterated foot-point projection.

Every fit reports its geometric RMS residual (orthogonal distance to the
conic, in px) computed here; :func:`geometric_distances` is the one-conic
case of :func:`foot_point_distances`.
"""

from __future__ import annotations

import numpy as np

from . import kernel

__all__ = ["geometric_distances", "foot_point_distances"]


def geometric_distances(conic: np.ndarray, points: np.ndarray, iterations: int = 4) -> np.ndarray:
    """Signed orthogonal distance (px) of each point to ``conic``.

    Foot points by iterated linearised projection: from ``x_hat``, the
    closest point to ``x0`` on the tangent-line approximation of the conic
    at ``x_hat``; this converges to the orthogonal foot point (the error
    after 4 iterations is far below 1e-3 px for points within a few px).
    Positive outside (where ``x^T C x`` has the sign it has far away).
    """
    mat = np.asarray(conic, dtype=float)
    x0 = np.asarray(points, dtype=float)
    compiled = kernel.active()
    if compiled is not None and x0.ndim == 2 and x0.shape[1] == 2 and mat.shape == (3, 3) and iterations >= 1:
        if np.all(np.isfinite(x0)):
            return compiled.distances(mat[None], x0, np.array([0, len(x0)], dtype=np.int64), iterations)
    return foot_point_distances(mat[None], x0, np.array([len(x0)]), iterations)


def foot_point_distances(mats: np.ndarray, x0: np.ndarray, counts: np.ndarray, iterations: int = 4) -> np.ndarray:
    """Signed orthogonal distances of points ``x0`` to their conics (see :func:`geometric_distances`).

    ``mats`` (k, 3, 3); the points come set after set, ``counts[i]`` of them
    belonging to ``mats[i]``.  With ``u = A x + l`` (half the gradient of
    ``q(x) = x^T A x + 2 l^T x + f``) each step moves the foot point to
    ``x0 - u (q + 2 u.(x0 - x)) / (2 |u|^2)``.
    """
    # Per point a, b, b, c, d, e, f: rows 0-1 (a, b) and 2-3 (b, c) multiply x and y in
    # u = (a x + b y + d, b x + c y + e), rows 4-5 are l = (d, e).  Both components of
    # every 2-vector are done in one operation on a (2, n) array, with the same
    # arithmetic, in the same order, as the plain per-component expressions.
    coef = mats.reshape(len(mats), 9)[:, _DIST_ENTRIES].T
    per_point = np.repeat(coef, counts, axis=1)
    ab, bc, de, f = per_point[0:2], per_point[2:4], per_point[4:6], per_point[6]
    p0 = np.ascontiguousarray(np.asarray(x0).T)  # (2, n): x, y
    px, py = p0[0], p0[1]
    u = ab * px
    t2 = bc * py
    u += t2
    u += de  # (a x + b y + d, b x + c y + e)
    np.add(u, de, out=t2)
    t2 *= p0
    q0 = t2[0] + t2[1]
    q0 += f  # x (ux + d) + y (uy + e) + f
    n = len(px)
    den, t = np.empty(n), np.empty(n)
    xy, step = np.empty((2, n)), np.empty(n)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for it in range(iterations):
            if it:
                np.multiply(ab, xy[0], out=u)
                np.multiply(bc, xy[1], out=t2)
                u += t2
                u += de
                # step = (q + 2 (ux (px - x) + uy (py - y))) / (2 |u|^2), q at (x, y)
                np.add(u, de, out=t2)
                t2 *= xy
                np.add(t2[0], t2[1], out=step)
                step += f
                np.subtract(p0, xy, out=t2)
                t2 *= u
                np.add(t2[0], t2[1], out=t)
                t *= 2
                step += t
            else:  # from x0 itself: the step is q / (2 |u|^2)
                step[:] = q0
            np.multiply(u, u, out=t2)
            np.add(t2[0], t2[1], out=den)
            den *= 2
            np.maximum(den, 1e-250, out=den)
            step /= den
            np.multiply(u, step, out=xy)
            np.subtract(p0, xy, out=xy)
    xy -= p0
    dist = np.hypot(xy[0], xy[1], out=den)
    # Positive outside: x^T C x there has the sign of the quadratic part's trace.
    np.negative(dist, out=dist, where=(q0 >= 0) != (ab[0] + bc[1] >= 0))
    return dist


_DIST_ENTRIES = np.array([0, 1, 1, 4, 2, 5, 8])  # flat matrix index of A, B, B, C, D, E, F (see foot_point_distances)
