"""A model-base entry: label, conics, pair invariants with tolerances, provenance.

For every pair ``(i, j)``, ``i < j``, of a model's conics the entry keeps the
projective pair invariants of Forsyth et al. §II (Example 7),
``I1 = Tr(Ci^-1 Cj)`` and ``I2 = Tr(Cj^-1 Ci)`` with ``det C = 1``, their
order-free forms ``S1 = I1 + I2`` and ``S2 = I1 I2`` (Example 10), and a tolerance
(one standard deviation, in invariant units) on ``I1`` and on ``I2``.  A
library entry of §III-A is exactly this: "a pair of projective invariant
values, each with a tolerance and an associated label".

Tolerances are an explicit input (``tolerance`` of :func:`model_from_conics`
and :func:`model_from_spec`):

- ``None``: the documented default of :func:`relative_tolerance` — a
  relative error that grows as the smaller conic of the pair shrinks
  relative to the larger one (small conics are fitted less precisely);
- a float: the same rule with another base relative error;
- an ``(n_pairs, 2)`` array: absolute ``(sigma_I1, sigma_I2)`` per pair, e.g.
  from the propagation of the conic fits' errors
  (:func:`tolerance_from_conic_covariances`, for models acquired from an
  image) or from :func:`tolerance_from_views` (the spread over several
  views of the same object).

Conics are 3x3 symmetric matrices (``x^T C x = 0``, ``x = (X, Y, 1)``) in
the model's ``units``; ``frame == "plane"`` means metric plane coordinates
(pose can be recovered), ``frame == "image"`` pixels of an uncalibrated view
(indexing only).

Concentric homothetic pairs (the two edges of a ring, an elliptical
annulus, nested homothetic ellipses: :mod:`invariant_recognition.invariants.concentric`)
hold only their size ratio; :attr:`Model.concentric_pairs` names them (from
the conics, so every entry has them however it was made or stored), and
recognition takes them as evidence for a label but not as a source of its
homography when the model has other pairs.  Acquisition from images builds a :class:`Model` with
:func:`model_from_conics` (conics from anywhere) and adds it to the base.
"""

from __future__ import annotations

import datetime as _dt
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property, lru_cache

import numpy as np

from .._checks import positive
from ..invariants.concentric import MODEL_TOLERANCE, concentric_pairs
from ..errors import GeometryError, InputError, ModelBaseError
from ..invariants.projective import conic_pair_invariants
from ..model_file import ModelSpec, make_spec
from ..invariants.uncertainty import pair_invariants_covariance

__all__ = [
    "DEFAULT_RELATIVE_TOLERANCE",
    "PairInvariants",
    "Provenance",
    "Model",
    "pair_indices",
    "relative_tolerance",
    "tolerance_from_views",
    "tolerance_from_conic_covariances",
    "model_from_conics",
    "model_from_spec",
    "model_from_views",
    "model_to_spec",
]

#: Base relative error of a pair invariant (one sigma) for two conics of equal
#: size: the one default of every way a model is stored (model files through
#: ``models add``, ``process --models``, the model base's ``add_model``
#: service, and the floor of acquired models).  Table III of Forsyth et al.
#: shows about 0.3 % spread over four views of a large computer tape; small,
#: thin image ellipses at high slant move the invariants by several percent,
#: so the default is 10 % (``bench/bench_recognition.py`` measures recall
#: with it).
DEFAULT_RELATIVE_TOLERANCE = 0.1

#: Below this magnitude an invariant's tolerance stops shrinking (invariant units).
_TOLERANCE_FLOOR_MAGNITUDE = 1.0


@dataclass(frozen=True)
class PairInvariants:
    """Invariants of conics ``i < j`` of a model, with one-sigma tolerances.

    ``i1 = Tr(Ci^-1 Cj)``, ``i2 = Tr(Cj^-1 Ci)`` (``det C = 1``);
    ``sigma1``, ``sigma2`` their standard deviations (same units, > 0).
    """

    i: int
    j: int
    i1: float
    i2: float
    sigma1: float
    sigma2: float

    @property
    def s1(self) -> float:
        """``S1 = I1 + I2`` (unchanged when the conics are swapped)."""
        return self.i1 + self.i2

    @property
    def s2(self) -> float:
        """``S2 = I1 I2`` (unchanged when the conics are swapped)."""
        return self.i1 * self.i2


@dataclass(frozen=True)
class Provenance:
    """Where a model came from.

    ``file``: model file path, or None; ``image``: image(s) it was acquired
    from, or None; ``created``: ISO 8601 UTC time the entry was made;
    ``tolerance``: how its tolerances were set (``"relative:0.01"``,
    ``"explicit"``, ``"views:5"``, ...).
    """

    file: str | None = None
    image: str | None = None
    created: str = ""
    tolerance: str = ""


@dataclass(frozen=True, eq=False)
class Model:
    """One model-base entry (see the module docstring for the conventions).

    ``model_id`` is None until the entry is stored; the store returns copies
    with their id set.
    """

    label: str
    units: str
    frame: str
    conics: tuple[np.ndarray, ...]
    pairs: tuple[PairInvariants, ...]
    provenance: Provenance = field(default_factory=Provenance)
    model_id: int | None = None

    @property
    def is_metric(self) -> bool:
        """True when the conics are in metric plane coordinates (pose is possible)."""
        return self.frame == "plane"

    @cached_property
    def concentric_pairs(self) -> frozenset[tuple[int, int]]:
        """Conic pairs ``(i, j)``, ``i < j``, that are concentric and homothetic (model tolerance).

        Their invariants are a size ratio only and their homographies a
        one-parameter family (:mod:`invariant_recognition.invariants.concentric`,
        :data:`~invariant_recognition.invariants.concentric.MODEL_TOLERANCE`).
        """
        return _concentric_pairs_of(np.ascontiguousarray(np.stack(self.conics), dtype=float).tobytes())

    @property
    def only_concentric(self) -> bool:
        """True when every conic pair is concentric and homothetic (concentric circles, a ring, nested rings)."""
        return len(self.concentric_pairs) == len(self.pairs)

    @property
    def stored_id(self) -> int:
        """``model_id`` of an entry the store returned; ModelBaseError for one not stored."""
        if self.model_id is None:
            raise ModelBaseError(f"model {self.label!r} is not stored, it has no id")
        return self.model_id

    def with_id(self, model_id: int | None) -> Model:
        """A copy of this entry with ``model_id`` set."""
        return replace(self, model_id=model_id)


def pair_indices(count: int) -> list[tuple[int, int]]:
    """Every pair ``(i, j)``, ``0 <= i < j < count``, in the order entries list them."""
    return [(i, j) for i in range(count) for j in range(i + 1, count)]


def relative_tolerance(conics: Sequence[np.ndarray], base: float = DEFAULT_RELATIVE_TOLERANCE,
                       invariants: np.ndarray | None = None) -> np.ndarray:
    """Default tolerances ``(n_pairs, 2)`` of a model's pair invariants.

    For a pair with invariants ``(I1, I2)`` and conics of mean radii
    ``r_small <= r_large`` (``r = sqrt(a b)``), each invariant gets

        sigma = base * sqrt(r_large / r_small) * max(|I|, 1)

    i.e. an error proportional to the invariant (as §VI-D finds for conic
    pairs), larger when one conic is much smaller than the other, and never
    below ``base`` in absolute terms near ``I = 0``.  It stands in until the
    propagation of error (``invariant_recognition.invariants.uncertainty``) is used.
    ``invariants``: the ``(n_pairs, 2)`` values when already computed.
    """
    positive(base, "relative tolerance")
    radii = [_mean_radius(c) for c in conics]
    indices = pair_indices(len(conics))
    if invariants is None:
        values = [conic_pair_invariants(conics[i], conics[j]) for i, j in indices]
    else:
        values = _pair_array(invariants, len(indices), "invariants").tolist()
    out = []
    for (i, j), (i1, i2) in zip(indices, values):
        size = math.sqrt(max(radii[i], radii[j]) / min(radii[i], radii[j]))
        out.append([base * size * max(abs(v), _TOLERANCE_FLOOR_MAGNITUDE) for v in (i1, i2)])
    return np.array(out, dtype=float).reshape(-1, 2)


def tolerance_from_views(views: Sequence[Sequence[np.ndarray]], floor: float = 0.002) -> np.ndarray:
    """Tolerances ``(n_pairs, 2)`` from the spread of the invariants over views.

    ``views``: two or more views of the same object, each the list of its
    conics in the same order (any frame: invariants do not depend on it).
    Returns the sample standard deviation (``ddof = 1``) of ``I1`` and
    ``I2`` per pair, raised to at least ``floor * max(|mean I|, 1)`` so a few
    nearly identical views do not give a zero tolerance.
    """
    values = _view_invariants(views)
    spread = values.std(axis=0, ddof=1)
    least = floor * np.maximum(np.abs(values.mean(axis=0)), _TOLERANCE_FLOOR_MAGNITUDE)
    return np.maximum(spread, least)


def tolerance_from_conic_covariances(conics: Sequence[np.ndarray], covariances: Sequence[np.ndarray],
                                     floor: float = 1e-9) -> np.ndarray:
    """Tolerances ``(n_pairs, 2)`` by first-order propagation of the conics' fit errors (§VI-B).

    ``covariances[k]``: 6x6 covariance of ``conic_to_coefficients(C_k /
    ||C_k||_F)`` (what the conic fitter reports), conics independent; see
    :mod:`invariant_recognition.invariants.uncertainty`.  Returns the standard
    deviations of ``I1`` and ``I2`` per pair, at least ``floor * max(|I|, 1)``
    (an exactly known conic pair would otherwise get a zero tolerance).
    """
    if len(covariances) != len(conics):
        raise InputError(f"need one 6x6 covariance per conic: {len(conics)} conics, {len(covariances)} covariances")
    out = []
    for i, j in pair_indices(len(conics)):
        try:
            values, cov = pair_invariants_covariance(conics[i], covariances[i], conics[j], covariances[j])
        except GeometryError as exc:
            raise InputError(f"conic pair ({i}, {j}): {exc}") from None
        sigma = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        out.append(np.maximum(sigma, floor * np.maximum(np.abs(values), _TOLERANCE_FLOOR_MAGNITUDE)))
    return np.array(out, dtype=float).reshape(-1, 2)


def model_from_conics(
    label: str,
    conics: Sequence[np.ndarray],
    *,
    units: str,
    frame: str = "plane",
    tolerance: float | np.ndarray | None = None,
    invariants: np.ndarray | None = None,
    provenance: Provenance | None = None,
) -> Model:
    """Build a :class:`Model` from conics that may come from anywhere.

    ``conics`` are validated as in a model file (two or more distinct real
    ellipses).  ``tolerance`` is described in the module docstring.
    ``invariants``: optional ``(n_pairs, 2)`` values of ``(I1, I2)`` to store
    instead of those computed from ``conics`` (e.g. a mean over views).
    ``provenance.created`` and ``.tolerance`` are filled in when empty.
    """
    spec = make_spec(label, units, conics, frame=frame, source=provenance.file if provenance else None)
    mats = tuple(spec.conics)
    indices = pair_indices(len(mats))
    if invariants is None:
        values = np.array([conic_pair_invariants(mats[i], mats[j]) for i, j in indices], dtype=float)
    else:
        values = _pair_array(invariants, len(indices), "invariants")
    sigmas, how = _resolve_tolerance(tolerance, mats, values)
    pairs = tuple(
        PairInvariants(i, j, float(v[0]), float(v[1]), float(s[0]), float(s[1]))
        for (i, j), v, s in zip(indices, values, sigmas)
    )
    prov = provenance or Provenance()
    prov = replace(prov, created=prov.created or _now(), tolerance=prov.tolerance or how)
    return Model(label=spec.label, units=spec.units, frame=spec.frame, conics=mats, pairs=pairs, provenance=prov)


def model_from_spec(spec: ModelSpec, *, tolerance: float | np.ndarray | None = None, image: str | None = None) -> Model:
    """The model-base entry of a model file's :class:`ModelSpec`."""
    prov = Provenance(file=spec.source, image=image)
    return model_from_conics(spec.label, spec.conics, units=spec.units, frame=spec.frame,
                             tolerance=tolerance, provenance=prov)


def model_from_views(
    label: str,
    views: Sequence[Sequence[np.ndarray]],
    *,
    units: str = "px",
    frame: str = "image",
    image: str | None = None,
    floor: float = 0.002,
) -> Model:
    """An entry from several views of one object (conics in the same order in each).

    The stored conics are those of the first view, the invariants their mean
    over the views and the tolerances their spread
    (:func:`tolerance_from_views`).
    """
    values = _view_invariants(views)
    sigmas = tolerance_from_views(views, floor)
    prov = Provenance(image=image, tolerance=f"views:{len(views)}")
    return model_from_conics(label, views[0], units=units, frame=frame, tolerance=sigmas,
                             invariants=values.mean(axis=0), provenance=prov)


def model_to_spec(model: Model) -> ModelSpec:
    """The :class:`ModelSpec` (model file content) of a stored entry."""
    return ModelSpec(label=model.label, units=model.units, conics=[c.copy() for c in model.conics],
                     source=model.provenance.file, frame=model.frame)


@lru_cache(maxsize=4096)
def _concentric_pairs_of(key: bytes) -> frozenset[tuple[int, int]]:
    """:func:`~invariant_recognition.invariants.concentric.concentric_pairs` of the (n, 3, 3) float64 conics whose bytes are
    ``key`` (a model read again from its store keeps its answer; thread-safe cache)."""
    return concentric_pairs(list(np.frombuffer(key, dtype=float).reshape(-1, 3, 3)), MODEL_TOLERANCE)


def _mean_radius(conic: np.ndarray) -> float:
    """``sqrt(a b)`` of an ellipse: ``|det C|^(1/2) / det(Q)^(3/4)``, ``Q`` its 2x2 part.

    (``det C = k det Q`` with ``k`` the value at the centre, and
    ``a^2 b^2 = k^2 / det Q``.)
    """
    (a, b, d), (_, c, e), (_, _, f) = np.asarray(conic, dtype=float).tolist()  # symmetric
    det_q = a * c - b * b
    det_c = a * (c * f - e * e) - b * (b * f - e * d) + d * (b * e - c * d)
    if not (det_q > 0 and det_c != 0 and math.isfinite(det_c)):
        raise InputError(f"tolerance needs real ellipses, got a conic with det Q = {det_q:g}, det C = {det_c:g}")
    return math.sqrt(abs(det_c)) / det_q**0.75


def _view_invariants(views: Sequence[Sequence[np.ndarray]]) -> np.ndarray:
    """``(n_views, n_pairs, 2)`` pair invariants of every view."""
    if len(views) < 2:
        raise InputError(f"a spread needs at least two views, got {len(views)}")
    counts = {len(v) for v in views}
    if len(counts) != 1 or min(counts) < 2:
        raise InputError(f"every view needs the same number (>= 2) of conics, got {sorted(len(v) for v in views)}")
    try:
        return np.array([[conic_pair_invariants(v[i], v[j]) for i, j in pair_indices(len(v))] for v in views])
    except GeometryError as exc:
        raise InputError(f"a view has a degenerate conic: {exc}") from None


def _pair_array(value: np.ndarray, n_pairs: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n_pairs, 2):
        raise InputError(f"{name} must have shape ({n_pairs}, 2) (one row per conic pair), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def _resolve_tolerance(tolerance: float | np.ndarray | None, conics: Sequence[np.ndarray],
                       values: np.ndarray) -> tuple[np.ndarray, str]:
    if tolerance is None:
        return relative_tolerance(conics, invariants=values), f"relative:{DEFAULT_RELATIVE_TOLERANCE:g}"
    if isinstance(tolerance, (int, float)) and not isinstance(tolerance, bool):
        return relative_tolerance(conics, float(tolerance), values), f"relative:{float(tolerance):g}"
    sigmas = _pair_array(np.asarray(tolerance), len(values), "tolerance")
    if np.any(sigmas <= 0):
        raise InputError(f"tolerance must be positive, got {sigmas.tolist()}")
    return sigmas, "explicit"


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()
