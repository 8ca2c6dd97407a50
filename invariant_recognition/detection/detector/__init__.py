"""Conic detector: image -> edges -> curves -> conics (Forsyth et al. §III-A/B).

:func:`detect_conics` runs the signal flow of §III-A on one grey image:

1. Canny edges with sub-pixel edgels (:mod:`.edges`);
2. edgel chains with drop-outs repaired (:mod:`.curves`);
3. edgels undistorted with the camera's lens model when ``intrinsics`` has
   distortion, so conics are in *undistorted* pixels;
4. per chain, straight and short chains are dropped; a conic is fitted
   (:func:`.fitting.fit_conics`, all chains at once); if the chain is not an exact conic it is
   broken at sharp corners and each long, non-straight piece is tried as
   an exact conic; curves that are not exact conics are represented by the
   affine-invariant fit of §III-B (``kind="invariant_fit"``) when
   ``params.invariant_fits`` (a rectangle's outline breaks into four
   straight sides and gives nothing);
   with ``params.trim_straight_ends``, a general curve with a straight run
   at an end (an outline that runs on, at an obtuse angle, into the
   straight edge of a card in front of it) is cut to what lies between the
   runs, which replaces it when it is an exact conic;
5. exact conics are refitted to their edgels corrected for the smoothing's
   bias (see ``DetectorParams.curvature_correction``): the pull toward the
   centre of curvature, and on thin ellipses the push apart of the two
   opposite edges (a band ``2h`` px wide blurred by variance ``s_n^2``
   across it moves each edge out by ``delta = (2h + delta) exp(-2h(h +
   delta) / s_n^2)``, tenths of a px at b = 2 px); with
   ``params.needle_model``, ellipses thinner than ``fit.thin_minor_axis``
   whose blunt, receding tips and pushed-apart sides these first-order
   corrections do not undo have their edgels corrected by a model of the
   blurred image instead, and are exact (where the first fit was not)
   only on their refit;
6. exact conics that are the same curve seen in several chains (an ellipse
   cut by a crossing edge) are merged when their union is still exact;
7. each exact ellipse must show on its own edgels the evidence that makes
   the claim hold on real edges (arc coverage, gradients along its normal,
   both ends of an elongated one; see :class:`DetectorParams`), else it is
   a general curve;
8. with ``params.group_arcs``, the general curves are cut into elliptic
   arcs, and pairs of arcs whose union is an exact ellipse with that
   evidence (and one gradient polarity) add it: an outline cut by an
   occluder or joined to other edges at junctions, none of whose curves
   is exact alone.

Measured (``bench/bench_detection.py --scenes --frames 200``, 640x480,
optics blur 0.7 px not told to the detector): shape error median 0.021 px
(0.040 px with the Gaussian-only correction); ellipses with a true
semi-minor axis of 2-3 px found as exact 97 % (0 % with the old 3 px
limit); for the 1.5-2 px ones see the bench's own output.

Cost (``bench/bench_detection.py --speed``): two fitting rounds per frame
(chains and their corner pieces; refits after the curvature correction,
with the unions of likely duplicates), each vectorised over its sets, and
with ``group_arcs`` two more (the arcs of the general curves, and their
pairs); the invariant fits and all covariances come from the stored
per-set moments.

The package, by stage: :mod:`.detect` (the driver), :mod:`.chains` (the
fitting rounds over the chains), :mod:`.curvature` (step 5's correction),
:mod:`.straight_ends` (step 4's straight ends),
:mod:`.builder` (the frame's curves and conics, duplicates merged, step 7's
check), :mod:`.evidence` (the arc evidence), :mod:`.arcs` (step 8),
:mod:`.ellipses` (ellipse rows and their comparison); :mod:`.params` and
:mod:`.records` hold the parameters and the results.

All coordinates are pixels with pixel centres at integer coordinates, x
right, y down.  Conic matrices are 3x3 symmetric at unit Frobenius norm.
"""

from .detect import detect_conics
from .params import DetectorParams
from .records import KINDS, ConicDetections, FittedConic

__all__ = ["DetectorParams", "FittedConic", "ConicDetections", "detect_conics", "KINDS"]
