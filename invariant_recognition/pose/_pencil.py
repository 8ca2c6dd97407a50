"""Homographies that carry one conic pair onto another (private to :mod:`pose`).

For conics ``C1, C2`` (scaled to ``det = 1``) the eigenvectors of
``C1^-1 C2`` are the vertices of the pair's common self-polar triangle, and
the eigenvalues are projective invariants of the pair (their sum is the
``I1`` of :mod:`invariant_recognition.invariants.projective`).  A homography ``H`` with
``c_i ~ H^-T C_i H^-1`` maps the model's vertices ``v_i`` onto the image's
``v'_i``, so ``H = V' S V^-1`` with ``S = diag(s_i)`` and
``s_i^2 ~ (v_i^T C1 v_i) / (v'_i^T c1 v'_i)``.  The signs of the ``s_i``
(up to an overall sign) give the four members of the pair's stabiliser.

When the two conics meet in two real and two complex-conjugate points the
triangle has one real vertex and two complex-conjugate ones.  The complex
vertices and their scales are kept as conjugate pairs, so ``V' S V^-1`` is
real to rounding; only the two sign choices that keep it real are returned.
Four real or four complex intersection points (e.g. one ellipse inside the
other) give a real triangle and four real homographies.
"""

from __future__ import annotations

import numpy as np

from ..conic import normalise_conic
from ..errors import GeometryError

__all__ = ["pencil_eigenvalues", "pencil_homographies"]

# |Im(lambda)| / max|lambda| above this: a complex-conjugate pair of vertices.
_COMPLEX_TOLERANCE = 1e-10


def pencil_eigenvalues(c1: np.ndarray, c2: np.ndarray) -> np.ndarray:
    """Eigenvalues of ``C1^-1 C2`` with ``det C1 = det C2 = 1`` (complex array)."""
    return np.linalg.eigvals(np.linalg.solve(normalise_conic(c1), normalise_conic(c2)))


def pencil_homographies(model: tuple[np.ndarray, np.ndarray], image: tuple[np.ndarray, np.ndarray]) -> list[np.ndarray]:
    """Real homographies ``H`` (model to image, unit Frobenius norm) with ``image_i ~ H^-T model_i H^-1``.

    Four when the self-polar triangle is real, two when it has a complex
    pair.  Raises :class:`GeometryError` when the model and the image pairs
    are of different kinds (a near-tangent pair) or the pencil has a
    repeated vertex.
    """
    m1, m2 = normalise_conic(model[0]), normalise_conic(model[1])
    i1, i2 = normalise_conic(image[0]), normalise_conic(image[1])
    model_vals, model_vecs = _ordered_vertices(m1, m2, "model")
    image_vals, image_vecs = _ordered_vertices(i1, i2, "image")
    model_complex = np.iscomplexobj(model_vecs)
    if model_complex != np.iscomplexobj(image_vecs):
        raise GeometryError(
            f"model pencil eigenvalues {np.round(model_vals, 6).tolist()} and image ones "
            f"{np.round(image_vals, 6).tolist()} are of different kinds (a near-tangent pair)"
        )
    model_d = np.einsum("ij,ik,kj->j", model_vecs, m1, model_vecs)
    image_d = np.einsum("ij,ik,kj->j", image_vecs, i1, image_vecs)
    scales = np.sqrt((model_d / image_d).astype(complex))
    if model_complex:
        scales[2] = np.conj(scales[1])
        signs = [(1, 1, 1), (-1, 1, 1)]
    else:
        signs = [(1, 1, 1), (1, -1, 1), (1, 1, -1), (1, -1, -1)]
    model_inv = np.linalg.inv(model_vecs)
    out = []
    for sign in signs:
        hom = image_vecs @ np.diag(scales * np.array(sign)) @ model_inv
        # Real up to an overall complex phase: divide it out, then check.
        phase = hom.ravel()[np.argmax(np.abs(hom))]
        hom = hom / (phase / abs(phase))
        if np.abs(hom.imag).max() > 1e-6 * np.abs(hom).max():
            raise GeometryError("pencil homography is not real: the pair's vertices do not correspond")
        real = hom.real
        out.append(real / np.linalg.norm(real))
    return out


def _ordered_vertices(c1: np.ndarray, c2: np.ndarray, which: str) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues and eigenvectors of ``c1^-1 c2`` in a canonical order.

    Real: ascending eigenvalues, real eigenvectors.  Complex pair: the real
    one first, then the one with positive imaginary part, then exactly its
    conjugate.
    """
    vals, vecs = np.linalg.eig(np.linalg.solve(c1, c2))
    size = np.abs(vals).max()
    is_complex = np.abs(vals.imag) > _COMPLEX_TOLERANCE * size
    if not is_complex.any():
        vals, vecs = vals.real, vecs.real
        order = np.argsort(vals)
        vals, vecs = vals[order], vecs[:, order]
        gaps = np.diff(vals)
        if gaps.min() < 1e-12 * size:
            raise GeometryError(f"{which} pencil has a repeated vertex (eigenvalues {vals.tolist()})")
        return vals, vecs
    real = int(np.flatnonzero(~is_complex)[0]) if (~is_complex).any() else int(np.argmin(np.abs(vals.imag)))
    upper = int(np.argmax(vals.imag))
    v_real = vecs[:, real].real.astype(complex)
    v_up = vecs[:, upper]
    vals = np.array([vals[real].real, vals[upper], np.conj(vals[upper])])
    return vals, np.column_stack([v_real, v_up, np.conj(v_up)])
