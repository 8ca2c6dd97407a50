"""The frame's conics as the objects stage measures them: refined on the image where they are used.

A fitted conic's edge points are pulled towards its centre of curvature by
the camera's blur, which the detector's own correction does not know: the
axes of a thin ellipse come out short, and the Euclidean invariants of an
object inherit the bias.  :class:`ObjectConics` replaces each conic that an
object measurement uses by its photometric refinement on the image
(:func:`~invariant_recognition.detection.ellipse_refinement.refine_ellipses`:
the ellipse, its grey levels and the blur fitted to the pixels), once per
frame and only for those conics; a conic that cannot be refined (too
small, too near another edge, no contrast) keeps its fitted matrix.  The
frame's other real ellipses keep their pixels out of the bands (except
the same edge fitted twice).

Two conics whose edges run close together or cross (a glass's rim and
its liquid seen over clutter, :func:`.circle_objects.ellipses_near`) are
not the two-level edges that model holds: :meth:`ObjectConics.near_matrices`
refines them with levels that change along the edge instead
(:func:`~invariant_recognition.detection.clutter_refinement.refine_over_clutter`),
once per frame and apart from :meth:`ObjectConics.matrices`.  Each is then
refitted to the blurred steps across the part of its edge that the image
shows apart from every other edge
(:func:`~invariant_recognition.detection.profile_refinement.refine_on_profiles`,
with the blur the band fit found): the liquid's edge runs beside the rim's
line and under it, and what is seen past it changes faster along the edge
than any band model's levels; where too little of it is measured the band
fit (or the fitted conic) stays.

A refined conic carries no bias of the camera blur: an object measured
from refined conics only leaves the blur out of its sigmas
(:attr:`~.acceptance.ObjectParams.blur_bias_sigma_px`).

The refined matrix has unit Frobenius norm and the sign of the fitted one,
so that the fitter's covariance (of the fitted matrix's coefficients) still
describes its scatter.  Without an image every conic is the fitted one.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..camera import Intrinsics
from ..conic import Ellipse, ellipse_to_matrix, matrices_to_ellipses
from ..detection.clutter_refinement import refine_over_clutter
from ..detection.ellipse_refinement import RefineParams, RefinedEllipse, checked_image, refine_ellipses
from ..detection.profile_refinement import ProfileParams, refine_on_profiles

__all__ = ["ObjectConics"]


class ObjectConics:
    """The frame's conic matrices, refined on demand (module docstring).

    ``mats``: the frame's 3x3 conics, undistorted pixels; ``image``: the
    grey image they were found in (None: no refinement); ``intrinsics``:
    its camera (its distortion maps the band pixels); ``params``: the
    refinement's settings (None: no refinement); ``edges``: per conic,
    whether it is an edge of the image (an exact conic, not the invariant
    conic of a general curve; None: all are); ``profiles``: the settings
    of the near conics' refit on their edge profiles (None: the band fit
    alone).  :class:`InputError` for an image that is not a finite grey
    image of the camera's size.
    """

    def __init__(self, mats: Sequence[np.ndarray], image: np.ndarray | None, intrinsics: Intrinsics | None,
                 params: RefineParams | None, edges: Sequence[bool] | None = None,
                 profiles: ProfileParams | None = ProfileParams()) -> None:
        self._mats = [np.asarray(m, dtype=float) for m in mats]
        self._edges = [True] * len(self._mats) if edges is None else [bool(x) for x in edges]
        self._image = checked_image(image, intrinsics) if image is not None and params is not None else None
        self._intrinsics = intrinsics
        self._params = params
        self._profiles = profiles
        self._refined: dict[int, np.ndarray] = {}
        self._near: dict[int, np.ndarray] = {}
        self._ellipses: list[Ellipse | None] | None = None

    @property
    def fitted(self) -> list[np.ndarray]:
        """The conics as fitted."""
        return self._mats

    @property
    def refines(self) -> bool:
        """Whether the conics are refined on an image (False: every conic is measured as fitted)."""
        return self._image is not None

    @property
    def refined_count(self) -> int:
        """Conics refined so far (those that kept their fitted matrix not counted)."""
        return sum(1 for k, m in self._refined.items() if m is not self._mats[k])

    def all_refined(self, indices: Sequence[int]) -> bool:
        """Whether every conic of ``indices`` is measured refined (asked after :meth:`matrices` of them)."""
        return all(int(i) in self._refined and self._refined[int(i)] is not self._mats[int(i)] for i in indices)

    def matrices(self, indices: Sequence[int]) -> list[np.ndarray]:
        """The conics ``indices`` as measured: each refined (once per frame) or, where it cannot be, as fitted."""
        wanted = [int(i) for i in indices]
        if self._image is not None:
            self._refine([i for i in dict.fromkeys(wanted) if i not in self._refined])
        return [self._refined.get(i, self._mats[i]) for i in wanted]

    def near_matrices(self, indices: Sequence[int]) -> tuple[list[np.ndarray], bool]:
        """The conics ``indices``, whose edges run close together, as measured: each refined with levels that
        vary along its edges (module docstring) or, where it cannot be, as fitted; and whether all are refined."""
        wanted = [int(i) for i in indices]
        if self._image is not None:
            self._refine([i for i in dict.fromkeys(wanted) if i not in self._near], near=True)
        mats = [self._near.get(i, self._mats[i]) for i in wanted]
        return mats, all(i in self._near and self._near[i] is not self._mats[i] for i in wanted)

    def _refine(self, todo: list[int], near: bool = False) -> None:
        if not todo:
            return
        if self._ellipses is None:
            self._ellipses = matrices_to_ellipses(np.array(self._mats).reshape(-1, 3, 3)) if self._mats else []
        ellipses = self._ellipses
        assert self._params is not None and self._image is not None
        store = self._near if near else self._refined
        # Every other real ellipse of the frame that is an edge is fitted with them or keeps its pixels out.
        others = [e for k, e in enumerate(ellipses) if e is not None and k not in todo and self._edges[k]]
        for i in todo:
            store[i] = self._mats[i]
        targets = [ellipses[i] for i in todo]
        refine = refine_over_clutter if near else refine_ellipses
        results: list[RefinedEllipse | None] = refine(self._image, targets, self._params, self._intrinsics, others)
        found: list[Ellipse | None] = [None if r is None else r.ellipse for r in results]
        if near and self._profiles is not None:
            found = self._on_profiles(targets, found, results, others)
        for i, ellipse in zip(todo, found):
            if ellipse is not None:
                mat = ellipse_to_matrix(ellipse)  # unit Frobenius norm
                store[i] = -mat if float(np.sum(mat * self._mats[i])) < 0 else mat

    def _on_profiles(self, targets: list[Ellipse | None], found: list[Ellipse | None],
                     results: list[RefinedEllipse | None], others: list[Ellipse]) -> list[Ellipse | None]:
        """Each of ``targets`` refitted on its edge profiles from its band fit (``found``, else as fitted),
        with the blur the band fits found; the others of the set and ``others`` keep their samples out."""
        assert self._image is not None and self._params is not None and self._profiles is not None
        blurs = [r.blur_px for r in results if r is not None]
        blur = float(np.mean(blurs)) if blurs else self._params.initial_blur_px
        starts = [f if f is not None else t for f, t in zip(found, targets)]
        out = list(found)
        for k, start in enumerate(starts):
            if start is None:
                continue
            beside = [e for j, e in enumerate(starts) if j != k and e is not None] + others
            result = refine_on_profiles(self._image, start, blur, self._profiles, self._intrinsics, beside)
            if result is not None:
                out[k] = result.ellipse
        return out
