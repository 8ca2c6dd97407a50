"""Per-set moments of point sets: the one pass over the points that every fit and covariance needs.

:func:`set_moments` computes per-set means of ``x^p y^q`` (p + q <= 6) of
the normalised points (``np.add.reduceat``).  Every carrier product the fits
need -- the scatter matrix, Taubin's normalisation, hyper LS's second-order
terms, the covariances' ``mean(w xi xi^T)`` -- is a fixed combination of
those moments, so fits and covariances are per-set algebra on stacked 6x6
matrices (one ``eigh`` of the scatter matrix shared by all of them).  The
:class:`SetMoments` of a round come back with its fits
(``ConicFits.moments``): invariant fits (``fit_invariants(...,
moments=...)``) and covariances (:func:`~.covariance.moment_covariances`)
of the same sets need no second pass.

Point sets come as ``points`` (n, 2) px and ``offsets`` (k + 1,): set ``i``
is ``points[offsets[i]:offsets[i+1]]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from ...errors import GeometryError, InputError
from . import kernel
from .memo import Derived

__all__ = [
    "MOMENT_POWERS",
    "DERIVED",
    "EYE6",
    "V0_COEF",
    "V0_BY_S",
    "V0_A_SC",
    "SetMoments",
    "set_moments",
    "moments_of",
    "eigen_ratios",
    "scatter_eigen_ratio",
    "set_points",
    "check_points",
    "check_batch",
    "raise_degenerate",
]


def set_moments(points: np.ndarray, offsets: np.ndarray) -> SetMoments:
    """:class:`SetMoments` of the point sets ``points[offsets[i]:offsets[i+1]]`` (px, >= 5 points each)."""
    pts, off = check_batch(points, offsets)
    return moments_of(pts, off)


# --------------------------------------------------------------------------
# Per-set moments: every per-set quantity is an array over the k sets.


# Carrier vectors as monomials: entry i of a vector is coef * x^p y^q.
# xi = (x^2, 2xy, y^2, 2x, 2y, 1); the Jacobian columns j1 = d xi / dx and
# j2 = d xi / dy.  Products of two or four entries are fixed multiples of
# the moments mean(x^p y^q) (p + q <= 6), so no fit needs a second pass over
# the points.
_XI = ((1, 2, 0), (2, 1, 1), (1, 0, 2), (2, 1, 0), (2, 0, 1), (1, 0, 0))
_J1 = ((2, 1, 0), (2, 0, 1), (0, 0, 0), (2, 0, 0), (0, 0, 0), (0, 0, 0))
_J2 = ((0, 0, 0), (2, 1, 0), (2, 0, 1), (0, 0, 0), (2, 0, 0), (0, 0, 0))

#: Exponents ``(p, q)`` of the moments in :attr:`SetMoments.moments`, in order.
MOMENT_POWERS = tuple((p, q) for p in range(7) for q in range(7 - p))
_POWER_INDEX = {pq: i for i, pq in enumerate(MOMENT_POWERS)}


def _product_spec(*specs: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients and moment indices of the outer product of carrier specs (one axis each)."""
    shape = tuple(len(s) for s in specs)
    coef = np.empty(shape)
    index = np.empty(shape, dtype=np.intp)
    for pos in np.ndindex(*shape):
        terms = [s[i] for s, i in zip(specs, pos)]
        coef[pos] = math.prod(c for c, _, _ in terms)
        index[pos] = _POWER_INDEX[(sum(p for _, p, _ in terms), sum(q for _, _, q in terms))]
    return coef, index


# The six monomials of degree <= 2, as carrier specs; V0[xi]_ab = sum_s V0_COEF[a, b, s] x^p_s y^q_s.
_LOW = ((1, 0, 0), (1, 1, 0), (1, 0, 1), (1, 2, 0), (1, 1, 1), (1, 0, 2))
_LOW_INDEX = {(p, q): s for s, (_, p, q) in enumerate(_LOW)}


def _v0_coefficients() -> np.ndarray:
    coef = np.zeros((6, 6, 6))
    for jac in (_J1, _J2):
        for a, (ca, pa, qa) in enumerate(jac):
            for b, (cb, pb, qb) in enumerate(jac):
                if ca * cb:
                    coef[a, b, _LOW_INDEX[(pa + pb, qa + qb)]] += ca * cb
    return coef


#: ``V0[xi]_ab = sum_s V0_COEF[a, b, s] m_s`` for the six monomials ``m_s`` of degree <= 2 (1, x, y, x^2, xy, y^2).
V0_COEF = _v0_coefficients()
EYE6 = np.eye(6)  # read-only 6x6 identity
EYE6.flags.writeable = False
_XI_INDEX = np.array([_POWER_INDEX[(p, q)] for _, p, q in _XI])  # mean(xi) = _XI_COEF * moments[:, _XI_INDEX]
_XI_COEF = np.array([float(c) for c, _, _ in _XI])
V0_BY_S = np.ascontiguousarray(V0_COEF.reshape(36, 6).T)  # (s, ab)
V0_A_SC = np.ascontiguousarray(V0_COEF.transpose(0, 2, 1).reshape(6, 36))  # (a, sc)
_LOW_MOMENTS = np.array([_POWER_INDEX[(p, q)] for _, p, q in _LOW])  # moments of the monomials of _LOW
# mean(m_s xi_i xi_j): m_s a monomial of degree <= 2, xi_i, xi_j carrier entries (degree <= 6 in all).
_LOW_XI_XI = _product_spec(_LOW, _XI, _XI)
_M_SPEC = (_LOW_XI_XI[0][0], _LOW_XI_XI[1][0])  # mean(xi_i xi_j): the m_0 = 1 slice


def _from_moments(spec: tuple[np.ndarray, np.ndarray], moments: np.ndarray) -> np.ndarray:
    """(k, ...) per-set means of a carrier product spec, from (k, 28) moments."""
    coef, index = spec
    out = moments.take(index, axis=1)
    out *= coef
    return out


@dataclass(frozen=True)
class SetMoments:
    """Moments of many point sets: all that fits and covariances need besides the points.

    Set ``i`` is centred on its mean ``centre[i]`` (px) and divided by its
    RMS distance from it, ``scale[i]`` (px).  ``moments`` (k, 28): per-set
    means of ``x^p y^q`` of the normalised points, ``(p, q)`` as in
    :data:`MOMENT_POWERS` (p + q <= 6).  ``counts`` (k,): points per set.
    ``valid`` (k,): sets whose points neither coincide nor lie on one line
    (the others carry stand-in matrices and give NaN fits).

    With ``theta = (A, B, C, D, E, F)`` of ``A x^2 + 2B xy + C y^2 + 2D x +
    2E y + F`` and carrier ``xi = (x^2, 2xy, y^2, 2x, 2y, 1)`` (normalised
    coordinates), the derived per-set arrays are ``m`` = mean(xi xi^T),
    ``v0`` = mean(V0[xi]) (``V0[xi] = j1 j1^T + j2 j2^T``, ``j1, j2`` the
    Jacobian columns of ``xi``), ``xbar`` = mean(xi), ``weighted`` (k, 6, 6,
    6) = mean(m_s xi_i xi_j) for the six monomials ``m_s`` of degree <= 2
    (1, x, y, x^2, xy, y^2: every entry of ``V0[xi]`` is a combination of
    them, so this is all the second-order terms of hyper LS and the
    covariances need), and ``t`` / ``t_inv`` (k, 3, 3), pixels to
    normalised coordinates and back.  Derived arrays are computed once and
    carried over by :meth:`take` (all, or the ones named) and :meth:`concat`.
    ``derived``: those computed so far, by name (:data:`DERIVED`), with any
    given at construction (the compiled kernel returns ``eigen_ratio``
    with the moments).
    """

    counts: np.ndarray
    centre: np.ndarray
    scale: np.ndarray
    valid: np.ndarray
    moments: np.ndarray
    derived: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    def __len__(self) -> int:
        return len(self.counts)

    def take(self, which: np.ndarray | Sequence[int], derived: tuple[str, ...] | None = None) -> SetMoments:
        """The moments of the sets ``which`` (indices), in that order.

        The derived arrays already computed are carried over; ``derived``: only these (names of
        :data:`DERIVED`; the others are computed again if asked for, to the same numbers).
        """
        w = np.asarray(which, dtype=np.intp)
        carried: dict[str, Any] = {}
        for name in DERIVED if derived is None else derived:
            if name in self.derived:
                value = self.derived[name]
                carried[name] = tuple(v[w] for v in value) if isinstance(value, tuple) else value[w]
        return SetMoments(self.counts[w], self.centre[w], self.scale[w], self.valid[w], self.moments[w], carried)

    @staticmethod
    def concat(parts: list[SetMoments]) -> SetMoments:
        """The sets of ``parts``, one after another."""
        carried: dict[str, Any] = {}
        for name in DERIVED:
            if all(name in p.derived for p in parts):
                values = [p.derived[name] for p in parts]
                carried[name] = (tuple(np.concatenate(v) for v in zip(*values))
                                 if isinstance(values[0], tuple) else np.concatenate(values))
        return SetMoments(
            np.concatenate([p.counts for p in parts]), np.concatenate([p.centre for p in parts]),
            np.concatenate([p.scale for p in parts]), np.concatenate([p.valid for p in parts]),
            np.concatenate([p.moments for p in parts]), carried,
        )

    @Derived
    def t(self) -> np.ndarray:
        t = np.zeros((len(self), 3, 3))
        t[:, 0, 0] = t[:, 1, 1] = 1 / self.scale
        t[:, :2, 2] = -self.centre / self.scale[:, None]
        t[:, 2, 2] = 1.0
        return t

    @Derived
    def t_inv(self) -> np.ndarray:
        t_inv = np.zeros((len(self), 3, 3))
        t_inv[:, 0, 0] = t_inv[:, 1, 1] = self.scale
        t_inv[:, :2, 2] = self.centre
        t_inv[:, 2, 2] = 1.0
        return t_inv

    @Derived
    def m(self) -> np.ndarray:
        m = _from_moments(_M_SPEC, self.moments)  # = weighted[:, 0] (m_0 = 1), without the other five
        m[~self.valid] = EYE6
        return m

    @Derived
    def v0(self) -> np.ndarray:
        v0 = (self.moments[:, _LOW_MOMENTS] @ V0_BY_S).reshape(len(self), 6, 6)
        v0[~self.valid] = EYE6
        return v0

    @Derived
    def xbar(self) -> np.ndarray:
        return self.moments[:, _XI_INDEX] * _XI_COEF

    @Derived
    def weighted(self) -> np.ndarray:
        return _from_moments(_LOW_XI_XI, self.moments)

    @Derived
    def eigen_ratio(self) -> np.ndarray:
        """(k,) see :func:`scatter_eigen_ratio` (1 for degenerate sets)."""
        return eigen_ratios(self)

    @Derived
    def m_eigh(self) -> tuple[np.ndarray, np.ndarray]:
        """Eigenvalues (ascending) and eigenvectors of ``m`` (one LAPACK pass shared by all users)."""
        return np.linalg.eigh(self.m)

    @Derived
    def whitener(self) -> np.ndarray:
        """(k, 6, 6) ``W`` with ``W^T m W = I`` (on ``m``'s range): the whitening of the generalised eigenproblems of :mod:`.methods`."""
        lam, u = self.m_eigh
        floor = 1e-13 * np.abs(lam).sum(axis=-1, keepdims=True) + 1e-300
        return u / np.sqrt(np.maximum(lam, floor))[:, None, :]


#: Names of the derived arrays of :class:`SetMoments`, over the sets: carried over by take and concat.
DERIVED = ("t", "t_inv", "m", "v0", "xbar", "weighted", "m_eigh", "whitener", "eigen_ratio")


def moments_of(pts: np.ndarray, offsets: np.ndarray) -> SetMoments:
    """Moments of the point sets ``pts[offsets[i]:offsets[i+1]]`` (checked input).

    By the compiled kernel when in use (with the sets' eigenvalue ratios), else :func:`_moments_numpy`.
    """
    compiled = kernel.active()
    if compiled is None:
        return _moments_numpy(pts, offsets)
    centre, scale, valid, moments, ratio = compiled.set_moments(pts, np.asarray(offsets, dtype=np.int64))
    return SetMoments(np.diff(offsets), centre, scale, valid, moments, {"eigen_ratio": ratio})


def _moments_numpy(pts: np.ndarray, offsets: np.ndarray) -> SetMoments:
    """Moments of the point sets ``pts[offsets[i]:offsets[i+1]]`` (checked input), in numpy."""
    starts = offsets[:-1]
    counts = np.diff(offsets)
    centre = np.add.reduceat(pts, starts, axis=0) / counts[:, None]
    rel = pts - np.repeat(centre, counts, axis=0)
    rx, ry = rel[:, 0], rel[:, 1]
    scale = np.sqrt(np.add.reduceat(rx * rx + ry * ry, starts) / counts)
    valid = scale > 1e-9 * (1.0 + np.abs(centre).max(axis=1))
    scale = np.where(valid, scale, 1.0)
    n = len(rel)
    xp, yp = np.empty((7, n)), np.empty((7, n))
    xp[0] = yp[0] = 1.0
    inv = np.repeat(1.0 / scale, counts)
    np.multiply(rx, inv, out=xp[1])  # the normalised points
    np.multiply(ry, inv, out=yp[1])
    for i in range(2, 7):
        np.multiply(xp[i - 1], xp[1], out=xp[i])
        np.multiply(yp[i - 1], yp[1], out=yp[i])
    # Block by block (rows p, q = 0..6-p of MOMENT_POWERS): small temporaries
    # stay in the allocator's cache, one (28, n) array would not.
    sums = np.empty((len(MOMENT_POWERS), len(counts)))
    sums[:7] = np.add.reduceat(yp, starts, axis=1)  # p = 0: the powers of y themselves
    row = 7
    for p in range(1, 7):
        sums[row : row + 7 - p] = np.add.reduceat(yp[: 7 - p] * xp[p], starts, axis=1)
        row += 7 - p
    moments = np.ascontiguousarray((sums / counts).T)
    # Collinear sets: the normalised points' 2x2 covariance (trace 1) is singular.
    sxx, sxy, syy = (moments[:, _POWER_INDEX[pq]] for pq in ((2, 0), (1, 1), (0, 2)))
    lam_min = (sxx + syy) / 2 - np.sqrt(((sxx - syy) / 2) ** 2 + sxy**2)
    valid &= lam_min > 1e-10
    return SetMoments(counts, centre, scale, valid, moments)


def eigen_ratios(batch: SetMoments) -> np.ndarray:
    """(k,) the eigenvalue ratios of :func:`scatter_eigen_ratio` of the sets (1 for degenerate sets)."""
    compiled = kernel.active()
    if compiled is not None:
        return compiled.eigen_ratios(
            np.asarray(batch.centre, dtype=np.float64), np.asarray(batch.scale, dtype=np.float64),
            np.asarray(batch.valid, dtype=bool), np.asarray(batch.moments, dtype=np.float64),
        )
    return _ratios_of(np.linalg.eigvalsh(_whitened_v0(batch)), batch.valid)  # values only: 40 % cheaper than eigh


def _whitened_v0(batch: SetMoments) -> np.ndarray:
    """``W^T V0 W``: its eigenvalues are the ``mu`` of ``V0 theta = mu M theta`` (1/lambda of the scatter)."""
    w = batch.whitener
    return w.transpose(0, 2, 1) @ batch.v0 @ w


def _ratios_of(mu: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Eigenvalue ratios from the (k, 6) eigenvalues of :func:`_whitened_v0`."""
    mu = np.sort(np.abs(mu), axis=1)[:, ::-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(mu[:, 0] > 0, mu[:, 1] / mu[:, 0], 1.0)  # 1/lambda, descending
    return np.where(valid, np.minimum(ratio, 1.0), 1.0)


def scatter_eigen_ratio(points: np.ndarray) -> float:
    """Ratio of the two smallest generalised eigenvalues of the scatter matrix.

    ``M theta = lambda N theta`` with ``M`` the scatter matrix of the
    normalised points' carrier vectors and ``N`` Taubin's normalisation;
    each eigenvalue is about the mean squared (normalised) Sampson distance
    of its conic, so a small ratio means one conic explains the points far
    better than any other (§III-A's check on the eigenvalues).
    """
    pts = check_points(points)
    batch = moments_of(pts, np.array([0, len(pts)]))
    if not batch.valid[0]:
        raise_degenerate(pts)
    return float(eigen_ratios(batch)[0])


def set_points(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Indices of the points of the sets starting at ``starts`` with ``counts`` points, set after set."""
    firsts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    return np.arange(int(counts.sum())) + np.repeat(starts - firsts, counts)


def raise_degenerate(pts: np.ndarray) -> None:
    if np.allclose(pts, pts.mean(axis=0)):
        raise GeometryError("all points coincide; no conic can be fitted")
    raise GeometryError("points are collinear; no conic can be fitted")




def check_points(points: np.ndarray) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise InputError(f"points must have shape (n, 2), got {pts.shape}")
    if len(pts) < 5:
        raise InputError(f"a conic needs at least 5 points, got {len(pts)}")
    if not np.all(np.isfinite(pts)):
        raise InputError("points have NaN or infinite coordinates")
    return pts


def check_batch(points: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise InputError(f"points must have shape (n, 2), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise InputError("points have NaN or infinite coordinates")
    off = np.asarray(offsets, dtype=np.int64)
    if off.ndim != 1 or len(off) < 2 or off[0] != 0 or off[-1] != len(pts):
        raise InputError(f"offsets must run from 0 to {len(pts)} (one more entry than point sets), got {off[:3]}...")
    counts = np.diff(off)
    if np.any(counts < 5):
        raise InputError(f"each point set needs at least 5 points, got {int(counts.min())}")
    return pts, off
