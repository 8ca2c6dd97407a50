"""Conic fitting to edgel chains (Forsyth et al. §III-A "Conic Fitting", §III-B).

The package, by stage of a fit:

- :mod:`.moments`: the one pass over the points, per-set moments
  (:class:`SetMoments`) from which every fit and covariance is computed;
- :mod:`.methods`: the fit methods (registry :data:`FIT_METHODS`; hyper
  least squares by default, Halir-Flusser as the ellipse fallback, the
  affine-invariant fit of §III-B), with OpenCV's in :mod:`.opencv`;
- :mod:`.residuals`: geometric residuals (orthogonal distances, px);
- :mod:`.covariance`: first-order covariances of the coefficients;
- :mod:`.exactness`: :class:`FitParams` and the exactness test of §III-A
  (:func:`is_exact`, including the thin-ellipse rule);
- :mod:`.results`: the records :class:`ConicFit` and :class:`ConicFits`;
- :mod:`.batch`: the fits of many point sets in one vectorised pass
  (:func:`fit_conics`, :func:`fit_invariants`) and their one-set forms;
- :mod:`.kernel`: the compiled kernel that runs the batch fits, and the
  switch to the numpy reference (:func:`use_compiled_kernel`).

Every fit reports its geometric RMS residual (orthogonal distance to the
conic, by iterated foot-point projection, in px), its support (number of
points) and a first-order 6x6 covariance of ``conic_to_coefficients(C)`` for
``C`` at unit Frobenius norm.  Points are ``(x, y)`` pixels; conics are 3x3
symmetric matrices (see :mod:`~invariant_recognition.conic`) returned at
unit Frobenius norm, with the sign that makes the quadratic part's trace
non-negative (negative inside an ellipse).
"""

from .batch import fit_conic, fit_conics, fit_conics_and_invariants, fit_invariant, fit_invariants
from .covariance import coefficient_covariance, coefficient_covariances, moment_covariances
from .exactness import FitParams, is_exact
from .kernel import kernel_available, use_compiled_kernel
from .methods import FIT_METHODS, fit_matrix
from .moments import MOMENT_POWERS, SetMoments, scatter_eigen_ratio, set_moments
from .residuals import geometric_distances
from .results import ConicFit, ConicFits

__all__ = [
    "FIT_METHODS",
    "MOMENT_POWERS",
    "FitParams",
    "SetMoments",
    "ConicFit",
    "ConicFits",
    "fit_conic",
    "fit_conics",
    "fit_conics_and_invariants",
    "fit_invariant",
    "fit_invariants",
    "fit_matrix",
    "geometric_distances",
    "coefficient_covariance",
    "coefficient_covariances",
    "moment_covariances",
    "set_moments",
    "scatter_eigen_ratio",
    "is_exact",
    "kernel_available",
    "use_compiled_kernel",
]
