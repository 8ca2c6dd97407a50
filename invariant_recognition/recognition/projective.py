"""Plane homographies from one conic-pair correspondence, without calibration.

A pair of conics ``(M1, M2)`` on the model plane and its image ``(C1, C2)``
determine the plane-to-image homography ``H`` (``x_image ~ H x_plane``,
``C_k ~ H^-T M_k H^-1``) up to the finite group of projectivities that fix
both conics (Forsyth et al. §IV-A, method 1, solved here through the pencil
instead of the four intersection points).

Construction: with both conics scaled to ``det = 1`` the pencil matrices
``M1^-1 M2`` and ``C1^-1 C2`` are similar, ``C1^-1 C2 = H M1^-1 M2 H^-1``,
so their eigenvalues (whose sum is the invariant ``I1``) agree and
``H`` maps each eigenvector of the model pencil onto the matching one of the
image pencil: ``H = Vc D Vm^-1`` for a diagonal ``D``.  The eigenvectors
are conjugate for both conics (the common self-polar triangle), so
``Vm^T Mk Vm = diag(a_k)`` and ``Vc^T Ck Vc = diag(b_k)`` and
``D^2 ~ a_1 / b_1 ~ a_2 / b_2``; the geometric mean of the two ratios is
used (so a noisy image pair shares its error between its two conics), with
the scale ``s = +-1`` that makes every entry positive.  The signs of
the three square roots give the (at most) four solutions, which map the two
conics identically and differ only on the rest of the plane.  Complex
eigenvalues (conics crossing in two real points) are handled with complex
arithmetic; solutions that do not come out real are dropped.

When two eigenvalues coincide (e.g. concentric circles, or any concentric
homothetic ellipses) the pair fixes ``H`` only up to a one-parameter family;
one member is returned, and :attr:`PairHomography.degenerate` says so.  The
eigenvectors of the repeated eigenvalue are then any basis of its
eigenspace, and an image pair fitted with noise splits the eigenvalue into
two close ones whose eigenvectors are arbitrary in that plane too; on both
sides the plane is given the basis that diagonalises the first conic
(:func:`_conjugate_basis`), so the member maps the first conic exactly and
the second as nearly as the fit allows.  Units: ``H`` maps model plane
units to the image conics' units (undistorted pixels).
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .._kernel_switch import KernelSwitch
from ..conic import checked_conic
from ..errors import GeometryError

__all__ = ["PairHomography", "pair_homographies", "pair_homographies_many", "conic_mismatch",
           "use_compiled_kernel"]

#: The compiled kernel of :func:`_solved` (``_kernels/pair_homographies.cpp``) and whether it is in use: it solves
#: the pairs one by one in C++, handing back to the numpy code here (its reference) the pairs it cannot follow to
#: rounding (nearly repeated image eigenvalues, among others).
_switch = KernelSwitch("_homography_kernel", __name__, "solving pair homographies on the numpy path")
use_compiled_kernel = _switch.use

# Why a pair with a degenerate conic (det C = 0) has no homography.
_DEGENERATE = "conic is degenerate (det C = 0); it cannot be normalised"
# Relative eigenvalue gap below which the pencil is treated as degenerate.
_DEGENERATE_GAP = 1e-3
# Largest |imag| / |real| accepted when making a complex solution real.
_REAL_TOLERANCE = 1e-6
# Signs (1, s1, s2) of the square roots, in the order of the four solutions.
_SIGNS = np.array([[1.0, 1.0, 1.0], [1.0, 1.0, -1.0], [1.0, -1.0, 1.0], [1.0, -1.0, -1.0]])
# Costs of two orderings of a pair's image eigenvalues against its model's within this much (relative to the
# eigenvalues' magnitudes) tie.
_PERMUTATION_TIE = 1e-9
# The orderings of three eigenvalues, in itertools.permutations order.
_PERMUTATIONS = np.array(list(itertools.permutations(range(3))))
# The 28 pairs (later, earlier) of the eight solutions of a pair, by the later one, and where the run of each
# later one from the second on starts.
_LATER, _EARLIER = (np.array(v, dtype=np.intp) for v in zip(*((k, j) for k in range(8) for j in range(k))))
_LATER_STARTS = np.array([k * (k - 1) // 2 for k in range(1, 8)], dtype=np.intp)


@dataclass(frozen=True)
class PairHomography:
    """One plane-to-image homography consistent with a conic-pair correspondence.

    ``H``: 3x3, ``x_image ~ H x_plane``, scaled to unit Frobenius norm with
    ``H[2, 2] >= 0``.  ``residual``: the larger :func:`conic_mismatch` of
    the two mapped model conics against the image conics, both in
    coordinates centred and scaled to the pair (0 for a perfect
    correspondence).  ``degenerate``: the pencil has a repeated eigenvalue,
    so ``H`` is one member of a continuous family.
    """

    H: np.ndarray
    residual: float
    degenerate: bool


def pair_homographies(
    model_pair: tuple[np.ndarray, np.ndarray], image_pair: tuple[np.ndarray, np.ndarray]
) -> list[PairHomography]:
    """All real homographies mapping ``model_pair[k]`` onto ``image_pair[k]``.

    Returns up to four :class:`PairHomography`, best residual first; an empty
    list when no real projectivity relates the pairs (e.g. their pencils'
    eigenvalues differ in kind).  Raises :class:`GeometryError` for a
    degenerate conic.
    """
    found = _homographies_of([(model_pair, image_pair)], raise_errors=True)[0]
    assert found is not None  # raise_errors: a degenerate pair raised instead
    return found


def pair_homographies_many(
    pairs: Sequence[tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]],
) -> list[list[PairHomography] | None]:
    """:func:`pair_homographies` of every ``(model_pair, image_pair)`` of ``pairs``, solved together.

    The image pairs are conditioned and the pencils of all pairs solved as
    stacks (one call per step for all pairs instead of one per pair: a
    frame's hypotheses have tens of pairs); the same solutions as one call
    per pair, to rounding.  None for a pair on which :func:`pair_homographies`
    raises :class:`GeometryError`.
    """
    return _homographies_of(pairs, raise_errors=False)


def _homographies_of(
    pairs: Sequence[tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]], raise_errors: bool
) -> list[list[PairHomography] | None]:
    """The solutions of each pair; a pair with a degenerate conic raises (``raise_errors``) or gets None."""
    out: list[list[PairHomography] | None] = [None] * len(pairs)
    sides: list[_ModelSide | None] = []
    rows: list[int] = []
    stacked = _image_stack(pairs)
    images: list[np.ndarray] = []  # without a stack (a malformed image conic among them), one pair at a time
    for k, (model_pair, image_pair) in enumerate(pairs):
        try:
            side = _model_side(_model_key(model_pair))
            if stacked is None:
                images.append(np.stack([checked_conic(c) for c in image_pair]))
        except GeometryError:
            if raise_errors:
                raise
            continue
        sides.append(side)
        rows.append(k)
    if not rows:
        return out
    stacked = np.stack(images) if stacked is None else stacked[rows]
    t_image, conditioned, normal = _conditioned(stacked)
    if raise_errors and not normal.all():
        raise GeometryError(_DEGENERATE)
    for n in np.flatnonzero(normal).tolist():
        out[rows[n]] = []
    todo = [n for n in np.flatnonzero(normal).tolist() if sides[n] is not None]
    if todo:
        solved = _solved([sides[n] for n in todo], t_image[todo], conditioned[todo, 0], conditioned[todo, 1])
        for n, solutions in zip(todo, solved):
            out[rows[n]] = solutions
    return out


def _image_stack(pairs: Sequence[tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]]
                 ) -> np.ndarray | None:
    """The image pairs of ``pairs`` as one ``(n, 2, 3, 3)`` float stack, or None when one of them is not a
    finite 3x3 matrix (then :func:`checked_conic` per pair says which)."""
    try:
        stack = np.array([image_pair for _, image_pair in pairs], dtype=float)
    except (ValueError, TypeError):
        return None
    if stack.shape != (len(pairs), 2, 3, 3) or not np.isfinite(stack).all():
        return None
    return stack


def _model_key(model_pair: tuple[np.ndarray, np.ndarray]) -> bytes:
    """The cache key of a model pair for :func:`_model_side`: its (2, 3, 3) float64 matrices' bytes."""
    first, second = (np.asarray(m, dtype=float) for m in model_pair)
    if first.shape != (3, 3) or second.shape != (3, 3):
        return np.ascontiguousarray(np.stack(model_pair), dtype=float).tobytes()  # raises for a bad shape
    return first.tobytes() + second.tobytes()

def _solved(
    models: list["_ModelSide"], t_image: np.ndarray, c1: np.ndarray, c2: np.ndarray
) -> list[list[PairHomography]]:
    """The solutions of each pair, best residual first (see the module docstring).

    ``models``: the pairs' model sides; ``t_image``: ``(n, 3, 3)`` their
    image conditioners; ``c1``, ``c2``: ``(n, 3, 3)`` the conditioned image
    conics at ``det = 1``.  The compiled kernel when in use, the pairs it
    hands back on :func:`_solved_numpy`.
    """
    kernel = _switch.active
    if kernel is None:
        return _solved_numpy(models, t_image, c1, c2)
    counts, matrices, residuals, fallback = kernel.solve_pairs(np.stack([m.packed for m in models]), t_image, c1, c2)
    out: list[list[PairHomography]] = []
    start = 0
    each = list(zip(list(matrices), residuals.tolist()))
    for model, count in zip(models, counts.tolist()):
        stop = start + count
        out.append([PairHomography(h, r, model.degenerate) for h, r in each[start:stop]])
        start = stop
    back = np.flatnonzero(fallback)
    if len(back):
        for n, solutions in zip(back.tolist(), _solved_numpy([models[n] for n in back], t_image[back], c1[back],
                                                             c2[back])):
            out[n] = solutions
    return out


def _solved_numpy(
    models: list["_ModelSide"], t_image: np.ndarray, c1: np.ndarray, c2: np.ndarray
) -> list[list[PairHomography]]:
    """:func:`_solved` in numpy, the pencils of all pairs as stacks: the compiled kernel's reference."""
    n = len(models)
    lam_m = np.stack([m.lam_m for m in models])
    lam_c, vec_c = np.linalg.eig(np.linalg.solve(c1, c2))
    # Each pair's image eigenvalues in the order closest to its model's: of the permutations of the eigenvalues
    # sorted by real then imaginary part, the first whose cost is the least to _PERMUTATION_TIE (costs tie,
    # to rounding, when no order brings the image eigenvalues near the model's: the choice is then the
    # sorted order's, not LAPACK's order's or the rounding's).
    order = np.lexsort((lam_c.imag, lam_c.real), axis=-1)
    lam_c = np.take_along_axis(lam_c, order, axis=1)
    vec_c = np.take_along_axis(vec_c, order[:, None, :], axis=2)
    cost = np.abs(lam_m[:, None, :] - lam_c[:, _PERMUTATIONS]).sum(axis=2)
    tie = _PERMUTATION_TIE * (np.abs(lam_m).sum(axis=1) + np.abs(lam_c).sum(axis=1))
    order = _PERMUTATIONS[np.argmax(cost <= (cost.min(axis=1) + tie)[:, None], axis=1)]
    vec_c = np.take_along_axis(vec_c, order[:, None, :], axis=2)
    for p, model in enumerate(models):
        if model.double is not None:
            cols = list(model.double)
            vec_c[p][:, cols] = _conjugate_basis(vec_c[p][:, cols], c1[p])
    ratios = []
    solvable = np.ones(n, dtype=bool)
    for k, c in enumerate((c1, c2)):
        b = np.einsum("nik,nij,njk->nk", vec_c, c, vec_c)
        solvable &= ~np.any(np.abs(b) < 1e-300, axis=1)
        a = np.stack([m.a[k] for m in models])
        with np.errstate(divide="ignore", invalid="ignore"):
            ratios.append(a / b)
    # D^2 ~ a / b holds for both conics; their geometric mean shares a noisy
    # correspondence's error between the two instead of fitting one exactly.
    product = ratios[0] * ratios[1]
    mean = np.all(np.isreal(product), axis=1) & np.all(product.real > 0, axis=1)
    with np.errstate(invalid="ignore"):
        squares = np.where(mean[:, None], np.sign(ratios[0].real) * np.sqrt(product.real), ratios[0])
    # The eight sign choices at once: D = roots * (1, s1, s2) for the scale
    # +1 and -1, in the order (s1, s2) = (1, 1), (1, -1), (-1, 1), (-1, -1).
    roots = np.sqrt(np.stack([squares, -squares], axis=1).astype(complex))
    d = (roots[:, :, None, :] * _SIGNS[None, None, :, :]).reshape(n, 8, 3)
    vm_inv = np.stack([m.vm_inv for m in models])
    homographies = (vec_c[:, None, :, :] * d[:, :, None, :]) @ vm_inv[:, None]  # (pairs, 8, 3, 3)
    conditioned, usable = _make_real_all(homographies.reshape(-1, 3, 3))
    conditioned, usable = conditioned.reshape(n, 8, 3, 3), usable.reshape(n, 8) & solvable[:, None]
    t_model_inv = np.stack([m.t_model_inv for m in models])
    full = t_image[:, None] @ conditioned @ t_model_inv[:, None]
    full /= np.linalg.norm(full, axis=(2, 3))[:, :, None, None]
    full[full[:, :, 2, 2] < 0] *= -1.0
    # Same solution up to sign: Frobenius distance below 1e-9 to an earlier kept one (each of the 28 pairs of
    # the eight solutions once, the later against the earlier).
    flat = full.reshape(n, 8, 9)
    later, before = flat[:, _LATER], flat[:, _EARLIER]
    apart = np.minimum(np.linalg.norm(later - before, axis=2), np.linalg.norm(later + before, axis=2))
    # A usable solution is kept unless it repeats an earlier usable one.  Repeats are the same matrix to
    # rounding, so repeating any earlier usable solution is repeating an earlier kept one.
    repeats = np.zeros((n, 8), dtype=bool)
    repeats[:, 1:] = np.logical_or.reduceat((apart < 1e-9) & usable[:, _EARLIER], _LATER_STARTS, axis=1)
    keep = usable & ~repeats
    # The residuals of the solutions kept, each row's nearest first (a stable sort: ties in solution order).
    rows, columns = np.nonzero(keep)
    inverse = np.linalg.inv(conditioned[rows, columns])
    m1 = np.stack([m.m1 for m in models])[rows]
    m2 = np.stack([m.m2 for m in models])[rows]
    residual = np.maximum(_mismatches(inverse[:, None], m1, c1[rows]),
                          _mismatches(inverse[:, None], m2, c2[rows]))[:, 0]
    order = np.lexsort((columns, residual, rows))
    counts = np.bincount(rows, minlength=n).tolist()
    matrices = list(full[rows[order], columns[order]])
    values = residual[order].tolist()
    out = []
    start = 0
    for model, count in zip(models, counts):
        stop = start + count
        out.append([PairHomography(H=h, residual=r, degenerate=model.degenerate)
                    for h, r in zip(matrices[start:stop], values[start:stop])])
        start = stop
    return out


@dataclass(frozen=True)
class _ModelSide:
    """What :func:`pair_homographies` computes from the model pair alone (arrays read-only).

    ``m1, m2``: the conditioned model conics (unit norm); ``lam_m``: the
    eigenvalues of their pencil ``m1^-1 m2``, ``vm_inv`` the inverse of its
    eigenvectors; ``a``: ``diag(Vm^T mk Vm)`` for both conics;
    ``t_model_inv``: the inverse of the model's conditioner; ``degenerate``:
    a repeated pencil eigenvalue, whose two eigenvectors are the columns
    ``double`` (None when the eigenvalues are apart); ``packed``: all of it
    as the compiled kernel reads it (:func:`_packed`).
    """

    m1: np.ndarray
    m2: np.ndarray
    lam_m: np.ndarray
    vm_inv: np.ndarray
    a: tuple[np.ndarray, np.ndarray]
    t_model_inv: np.ndarray
    degenerate: bool
    double: tuple[int, int] | None
    packed: np.ndarray


def _packed(lam_m: np.ndarray, vm_inv: np.ndarray, a: tuple[np.ndarray, np.ndarray], t_model_inv: np.ndarray,
            m1: np.ndarray, m2: np.ndarray, double: tuple[int, int] | None) -> np.ndarray:
    """A model side as the 65 floats the compiled kernel reads: the real then imaginary parts of ``lam_m``,
    ``vm_inv``, ``a[0]``, ``a[1]``, then ``t_model_inv``, ``m1``, ``m2`` and the columns ``double`` (-1, -1
    for none)."""
    parts = [np.ravel(x).astype(complex) for x in (lam_m, vm_inv, a[0], a[1])]
    return np.concatenate([v for p in parts for v in (p.real, p.imag)]
                          + [np.ravel(x) for x in (t_model_inv, m1, m2)] + [np.array(double or (-1, -1), float)])


@functools.lru_cache(maxsize=1024)
def _model_side(key: bytes) -> _ModelSide | None:
    """The :class:`_ModelSide` of the model pair whose (2, 3, 3) float64 matrices are ``key``'s bytes.

    A model's pairs come back frame after frame, so this part is computed
    once per pair (``lru_cache``: thread-safe, the 1024 pairs last used).
    None when no homography can come of the pair (a conic's diagonal
    ``Vm^T mk Vm`` has a zero, or the eigenvectors are singular).  Raises
    :class:`GeometryError` for a degenerate conic.
    """
    (t_model,), ((m1, m2),), (normal,) = _conditioned(np.frombuffer(key, dtype=float).reshape(1, 2, 3, 3))
    if not normal:
        raise GeometryError(_DEGENERATE)
    lam_m, vec_m = np.linalg.eig(np.linalg.solve(m1, m2))
    degenerate = _min_gap(lam_m) < _DEGENERATE_GAP
    double = _closest_pair(lam_m) if degenerate else None
    if double is not None:
        vec_m = vec_m.astype(complex)
        vec_m[:, list(double)] = _conjugate_basis(vec_m[:, list(double)], m1)
    a = tuple(np.einsum("ik,ij,jk->k", vec_m, m, vec_m) for m in (m1, m2))
    if any(np.any(np.abs(v) < 1e-300) for v in a):
        return None
    try:
        vm_inv = np.linalg.inv(vec_m)
    except np.linalg.LinAlgError:
        return None
    t_model_inv = np.linalg.inv(t_model)
    side = _ModelSide(m1, m2, lam_m, vm_inv, a, t_model_inv, degenerate, double,
                      _packed(lam_m, vm_inv, a, t_model_inv, m1, m2, double))
    for array in (m1, m2, lam_m, vm_inv, *a, side.t_model_inv, side.packed):
        array.flags.writeable = False
    return side


def conic_mismatch(a: np.ndarray, b: np.ndarray) -> float:
    """Distance between two conics as unit-norm matrices, up to sign: ``min ||a/|a| -+ b/|b| ||_F``.

    0 for the same conic, at most ``sqrt(2)``.
    """
    an = np.asarray(a, dtype=float) / np.linalg.norm(a)
    bn = np.asarray(b, dtype=float) / np.linalg.norm(b)
    return float(min(np.linalg.norm(an - bn), np.linalg.norm(an + bn)))


def _conditioned(pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The conic pairs of the ``(n, 2, 3, 3)`` stack ``pairs`` conditioned and normalised.

    Returns the conditioners ``T`` (:func:`_conditioners`, ``(n, 3, 3)``),
    the conics ``T^T C T`` scaled to ``det = 1`` (as
    :func:`~invariant_recognition.conic.normalise_conic`, ``(n, 2, 3, 3)``)
    and, per pair, whether both could be (``(n,)``; not for a degenerate
    conic, ``det = 0``).
    """
    t = _conditioners(pairs)
    conditioned = t.transpose(0, 2, 1)[:, None] @ pairs @ t[:, None]
    dets = np.linalg.det(conditioned)
    normal = np.isfinite(dets).all(axis=1) & (np.abs(dets) >= 1e-300).all(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return t, conditioned / np.cbrt(dets)[:, :, None, None], normal


def _conditioners(pairs: np.ndarray) -> np.ndarray:
    """Per conic pair of the ``(n, 2, 3, 3)`` stack ``pairs``: the similarity ``T`` (conditioned ->
    original coordinates) centring and scaling it, ``(n, 3, 3)``.

    The conditioned conics ``T^T C T`` have their mean centre at the origin
    and their mean radius ``sqrt(a b)`` at 1; identity when a conic is not
    a real ellipse.  Closed form per conic ``[[A, b], [b^T, c]]`` (``A``
    positive definite, the matrix's sign chosen so): centre ``-A^-1 b``,
    ``k = c + b . centre < 0`` and ``a b = -k / sqrt(det A)``.
    """
    p, r, f = pairs[..., 0, 0], pairs[..., 1, 1], pairs[..., 2, 2]
    q = (pairs[..., 0, 1] + pairs[..., 1, 0]) / 2
    d = (pairs[..., 0, 2] + pairs[..., 2, 0]) / 2
    e = (pairs[..., 1, 2] + pairs[..., 2, 1]) / 2
    sign = np.where(p + r < 0, -1.0, 1.0)
    p, q, r, d, e, f = (v * sign for v in (p, q, r, d, e, f))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        det = p * r - q * q
        cx, cy = (q * e - r * d) / det, (q * d - p * e) / det
        k = f + d * cx + e * cy
        radius = np.sqrt(-k / np.sqrt(det))
    ellipse = ((det > 0) & np.isfinite(det) & (k < 0)).all(axis=1)
    out = np.repeat(np.eye(3)[None], len(pairs), axis=0)
    out[ellipse, 0, 0] = out[ellipse, 1, 1] = ((radius[:, 0] + radius[:, 1]) / 2)[ellipse]
    out[ellipse, 0, 2] = ((cx[:, 0] + cx[:, 1]) / 2)[ellipse]
    out[ellipse, 1, 2] = ((cy[:, 0] + cy[:, 1]) / 2)[ellipse]
    return out


def _min_gap(lam: np.ndarray) -> float:
    """Smallest pairwise eigenvalue distance relative to the largest magnitude."""
    scale = max(float(np.max(np.abs(lam))), 1e-300)
    return min(abs(lam[i] - lam[j]) for i, j in ((0, 1), (0, 2), (1, 2))) / scale


def _closest_pair(lam: np.ndarray) -> tuple[int, int]:
    """The indices of the two closest of three eigenvalues."""
    return min(((0, 1), (0, 2), (1, 2)), key=lambda ij: abs(lam[ij[0]] - lam[ij[1]]))


def _conjugate_basis(vectors: np.ndarray, conic: np.ndarray) -> np.ndarray:
    """A real basis, ``(3, 2)``, of the plane that the two (complex) columns of ``vectors`` span, conjugate
    with respect to ``conic`` (``b_1^T C b_2 = 0``), each column at unit norm.

    Two close eigenvalues of a noisy pencil are two close reals or a complex-conjugate pair; either way
    their eigenvectors' real and imaginary parts span the plane (to the noise), which their SVD gives.
    """
    parts = np.concatenate([vectors.real, vectors.imag], axis=1)
    plane = np.linalg.svd(parts)[0][:, :2]
    _, rotation = np.linalg.eigh(plane.T @ (conic + conic.T) @ plane / 2)
    return plane @ rotation


def _make_real_all(h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(real, usable)`` for a stack ``(n, 3, 3)`` of complex homographies.

    Each divided by the phase of its largest entry; ``usable[k]`` when that
    is real (imaginary parts within ``_REAL_TOLERANCE`` of the real ones),
    finite and not singular, and then ``real[k]`` is its real part at unit
    Frobenius norm (identity where not usable).
    """
    flat = h.reshape(len(h), 9)
    finite = np.all(np.isfinite(flat), axis=1)
    flat = np.where(finite[:, None], flat, 0.0)
    big = flat[np.arange(len(flat)), np.argmax(np.abs(flat), axis=1)]
    size = np.abs(big)
    usable = finite & (size > 0)
    phase = np.where(usable, big / np.where(size > 0, size, 1.0), 1.0)
    flat = flat / phase[:, None]
    usable &= np.max(np.abs(flat.imag), axis=1) <= _REAL_TOLERANCE * np.max(np.abs(flat.real), axis=1)
    real = flat.real
    norms = np.linalg.norm(real, axis=1)
    usable &= norms > 0
    real = (real / np.where(norms > 0, norms, 1.0)[:, None]).reshape(-1, 3, 3)
    usable &= np.abs(np.linalg.det(real)) >= 1e-12
    real[~usable] = np.eye(3)
    return real, usable


def _mismatches(inverse: np.ndarray, model: np.ndarray, image: np.ndarray) -> np.ndarray:
    """:func:`conic_mismatch` of ``H^-T model H^-1`` and ``image`` for stacks ``(n, m, 3, 3)`` of ``H^-1``.

    ``model``, ``image``: ``(n, 3, 3)``, one per row of ``inverse``.
    """
    mapped = inverse.transpose(0, 1, 3, 2) @ model[:, None] @ inverse
    mapped /= np.linalg.norm(mapped, axis=(2, 3))[:, :, None, None]
    target = (image / np.linalg.norm(image, axis=(1, 2))[:, None, None])[:, None]
    return np.minimum(np.linalg.norm(mapped - target, axis=(2, 3)), np.linalg.norm(mapped + target, axis=(2, 3)))
