"""Ellipse parameter rows of stacks of conics, and which of them are the same ellipse."""

from __future__ import annotations

import numpy as np

__all__ = ["MERGE_SLACK", "ellipse_rows", "same_ellipse", "same_ellipses", "similar_pairs"]


def ellipse_rows(mats: np.ndarray) -> np.ndarray:
    """(k, 5) ellipse parameters ``cx, cy, a, b, theta`` of a stack of conics (NaN rows: not a real ellipse).

    Vectorised form of :func:`.conic.matrix_to_ellipse` (same conventions:
    ``a >= b > 0``, ``theta`` of the major axis in (-pi/2, pi/2]).
    """
    a, b, c = mats[:, 0, 0], mats[:, 0, 1], mats[:, 1, 1]
    d, e, f = mats[:, 0, 2], mats[:, 1, 2], mats[:, 2, 2]
    det = a * c - b * b
    out = np.empty((len(mats), 5))
    with np.errstate(invalid="ignore", divide="ignore"):
        out[:, 0] = cx = (b * e - c * d) / det
        out[:, 1] = cy = (b * d - a * e) / det
        k = f + d * cx + e * cy  # value at the centre: offsets u satisfy u^T Q u = -k
        half_tr, root = (a + c) / 2, np.sqrt(((a - c) / 2) ** 2 + b * b)
        out[:, 2] = major = np.sqrt(-k / (half_tr - root))
        out[:, 3] = minor = np.sqrt(-k / (half_tr + root))
        # Major axis: eigenvector of the smaller eigenvalue of Q.
        theta = 0.5 * np.arctan2(2 * b, a - c) + np.pi / 2
    ok = (det > 0) & np.isfinite(major) & np.isfinite(minor) & (minor > 0)
    out[:, 4] = np.where(theta > np.pi / 2, theta - np.pi, theta)
    out[~ok] = np.nan
    return out


def same_ellipse(e: np.ndarray, f: np.ndarray) -> bool:
    """Whether ellipse rows ``e`` and ``f`` (``cx, cy, a, b, theta``) outline the same object.

    Centres within half the smaller minor axis, semi-axes within 30 %.
    """
    if np.hypot(e[0] - f[0], e[1] - f[1]) > 0.5 * min(e[3], f[3]):
        return False
    return bool(abs(e[2] - f[2]) <= 0.3 * max(e[2], f[2]) and abs(e[3] - f[3]) <= 0.3 * max(e[3], f[3]))


def same_ellipses(e: np.ndarray, f: np.ndarray) -> np.ndarray:
    """(len(e), len(f)) :func:`same_ellipse` of every row of ``e`` (m, 5) with every row of ``f`` (k, 5)."""
    ea, fa = e[:, None, :], f[None, :, :]
    near = np.hypot(ea[..., 0] - fa[..., 0], ea[..., 1] - fa[..., 1]) <= 0.5 * np.minimum(ea[..., 3], fa[..., 3])
    for axis in (2, 3):
        near &= np.abs(ea[..., axis] - fa[..., axis]) <= 0.3 * np.maximum(ea[..., axis], fa[..., axis])
    return near


def similar_pairs(ellipses: np.ndarray, slack: float = 0.0) -> list[tuple[int, int]]:
    """Pairs ``(i, j)``, ``i < j`` in row order, of ellipses that are the same to 15 % of the minor axis.

    ``ellipses``: (m, 5) rows of :func:`ellipse_rows`.  Same: centres, major
    and minor semi-axes each within ``max(0.15 min(b_i, b_j), 1) + slack`` px
    (two arcs of one real outline, fitted apart, differ by more than their
    residuals suggest).
    NaN rows (not ellipses) pair with nothing.
    """
    real = np.nonzero(ellipses[:, 3] > 0)[0]
    if len(real) < 2:
        return []
    cx, cy, a, b = ellipses[real, :4].T
    # A pair's limit is at most either one's own (that of its minor axis): only the ellipses whose centres
    # lie within its own limit in x (a hair more, for rounding) are tested with it.
    own = np.maximum(_MERGE_FRACTION * b, 1.0) + slack
    order = np.argsort(cx, kind="stable")
    xs = cx[order]
    margin = 1e-9 * (1.0 + np.abs(cx))
    lo = np.searchsorted(xs, cx - own - margin, side="left")
    hi = np.searchsorted(xs, cx + own + margin, side="right")
    span = hi - lo
    i = np.repeat(np.arange(len(real)), span)
    j = order[np.arange(int(span.sum())) + np.repeat(lo - (np.cumsum(span) - span), span)]
    keep = j > i
    i, j = i[keep], j[keep]
    lim = np.maximum(_MERGE_FRACTION * np.minimum(b[i], b[j]), 1.0) + slack
    same = (np.hypot(cx[i] - cx[j], cy[i] - cy[j]) <= lim) & (np.abs(a[i] - a[j]) <= lim) & (np.abs(b[i] - b[j]) <= lim)
    i, j = i[same], j[same]
    first = np.lexsort((j, i))  # in row order, as the pairs of the upper triangle
    return list(zip(real[i[first]].tolist(), real[j[first]].tolist()))


# Centres and semi-axes of likely duplicates differ by at most this fraction of the minor axis (see similar_pairs).
_MERGE_FRACTION = 0.15

# Extra tolerance (px) when picking likely duplicates from the first fits, whose
# axes the curvature correction still moves by tenths of a pixel.
MERGE_SLACK = 0.5
