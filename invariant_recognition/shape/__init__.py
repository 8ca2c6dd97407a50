"""Invariant shape of 3-D point sets from image sequences (Weinshall, *Model-based invariants for 3D vision*).

- :mod:`.tracks`: track arrays ``(frames, points, 2)`` and the :class:`Basis`
  (origin and three basis points);
- :mod:`.affine`: the affine shape ``b`` of every point (§2.1.1, Eq. 3);
- :mod:`.rigid`: the rigid shape ``B``, the inverse Gramian of the basis,
  incremental, with the rigidity check (§2.1.2, §4.1, Eq. 8, 12-13; the
  orthographic variant of the Appendix);
- :mod:`.depth`: the Cartesian shape ``Q b`` (§2.3.2);
- :mod:`.basis`: changes of basis, the extended ``B~``, symmetries and the
  choice of a basis (§2.3-2.4);
- :mod:`.functions`: the model-based invariant functions ``f_B``, ``f_b`` and
  the composite ``F`` (§3.2, Eq. 9-11);
- :mod:`.alignment`: alignment without transformation (§5.1) and ``b`` from
  one view plus normal flow (§2.2.1);
- :mod:`.index`, :mod:`.recognition`: the affine tables of §5.2 and
  recognition in one frame;
- :mod:`.refine`, :mod:`.factorization`, :mod:`.acquire`, :mod:`.online`,
  :mod:`.tracker`, :mod:`.model_file`: acquisition with every point, the
  Tomasi-Kanade baseline, acquisition from tracks and frame by frame,
  feature tracking, point-set model files.
"""

from .affine import AffineShape, AffineShapeEstimator, affine_shape
from .basis import BasisSymmetry, basis_symmetry, change_basis, choose_basis, extended_inverse_gramian
from .depth import CartesianShape, GramRoot, cartesian_shape, gram_root
from .functions import basis_coordinates, composite, f_B, f_b
from .rigid import PROJECTIONS, SYMMETRIES, RigidShape, RigidShapeEstimator, rigid_shape
from .tracks import Basis, check_tracks

__all__ = [
    "Basis",
    "check_tracks",
    "AffineShape",
    "AffineShapeEstimator",
    "affine_shape",
    "RigidShape",
    "RigidShapeEstimator",
    "rigid_shape",
    "PROJECTIONS",
    "SYMMETRIES",
    "GramRoot",
    "CartesianShape",
    "gram_root",
    "cartesian_shape",
    "BasisSymmetry",
    "basis_symmetry",
    "change_basis",
    "choose_basis",
    "extended_inverse_gramian",
    "basis_coordinates",
    "f_B",
    "f_b",
    "composite",
]
