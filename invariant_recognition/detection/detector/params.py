"""Parameters of the conic detector (:class:`DetectorParams`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..curves import CurveParams
from ..edges import EdgeParams
from ...errors import InputError
from ..fitting import FitParams

__all__ = ["DetectorParams"]


@dataclass(frozen=True)
class DetectorParams:
    """Parameters of :func:`detect_conics`.

    ``edges``, ``curves``, ``fit``: parameters of the stages (see
    :class:`~.edges.EdgeParams`, :class:`~.curves.CurveParams`,
    :class:`~.fitting.FitParams`; units there).  ``min_side``: images with a
    side shorter than this many px give an empty result.  ``max_pixels``:
    images with more pixels raise :class:`InputError` (default 4096 x 4096).
    ``invariant_fits``: pass curves that are not exact conics on as
    affine-invariant fits (``kind="invariant_fit"``).  ``merge_duplicates``:
    merge exact conics found in several chains of the same curve.
    ``curvature_correction``: refit exact conics to edgels corrected for the
    smoothing's pull toward the centre of curvature (``s_t^2 kappa / 2`` px,
    which shortens the major axis of a slanted ellipse by tenths of a px),
    with ``s_t^2`` the variance along the edge of all the smoothing an edgel
    has seen: the detector's Gaussian blur, 1/12 (pixel area),
    ``optics_blur_sigma^2`` (the camera's own blur, px, if known; default 0;
    None: estimated in each frame from its strong edges, see
    :func:`~..optics_blur.estimate_optics_blur`, 0 where it finds too few),
    and the detector's own Sobel and sub-pixel interpolation (about 0.55
    px^2, depending on the edge direction; see :mod:`.curvature`).
    With ``optics_blur_sigma`` 0 the camera's blur (``sigma_o^2 kappa / 2``)
    is left uncorrected, but a linear motion blur the frame's strong edges
    show (:func:`~..optics_blur.estimate_optics_blur`: one direction blurred
    more than the others) is: its variance along each edge pulls it as a
    blur would, where the edge stays near its tangent over the path.  The refit leaves out the edgels that face another
    conic's edge across a narrow band of the other polarity (two dark
    ellipses a few px apart): blur pushes such edges apart by an amount
    that depends on the camera's blur (:func:`.curvature.near_facing_edges`).
    ``narrow_band_correction``: instead, a conic that faces another across
    such a band on most of its points (a thin ring's two edges, the two
    edges of a drawn outline) has those points moved back by the push of
    the band's two edges (:func:`.curvature.undo_curvature_bias`), computed
    with the camera's blur as ``optics_blur_sigma`` gives it or, when that
    is 0, as estimated from the frame's strong edges (the push grows
    steeply with the blur; see :func:`~..optics_blur.estimate_optics_blur`).
    With it, a fit that is exact but for a semi-minor axis up to
    ``THIN_BAND_SLACK_PX`` below ``fit.min_minor_axis`` (a thin ring's inner
    edge, pushed toward its centre) is taken on probation: it stays only if
    it faces another conic so on most of its points and its refit, to the
    corrected edgels, is exact.

    ``needle_model``: a closed chain (or one whose ends are a missing pixel
    apart: a faint tip) whose first fit is an ellipse thinner
    than ``fit.thin_minor_axis`` has its edgels corrected by a model of the
    blurred image instead (see :mod:`.needles`: the filled ellipse blurred
    by the camera's blur and any linear motion blur, as estimated from the
    frame's strong edges when ``optics_blur_sigma`` is 0, seen by the
    detector's own edge operator; a motion across an ellipse's long sides
    makes wider ones thin for the model, see :func:`.needles.needle_minor_limits`),
    and is exact only if its refit, to the corrected edgels, is: under the
    blur the two long sides of a needle-thin ellipse push each other apart
    and its sharp tips recede, beyond what the corrections above model.
    Where the lens distorts, the model is applied in the image's own
    pixels and the corrected edgels are undistorted before the refit.

    Evidence an exact ellipse must also show on its own edgels (checked on
    the final ellipses, after duplicates are merged; one that fails is a
    general curve, an invariant fit when ``invariant_fits``):
    ``min_arc_coverage_deg``: its edgels cover at least this much of the
    ellipse's parametric angle (degrees, counted in 10-degree bins): a
    short arc of any smooth curve fits some ellipse closely, and the
    ellipse it fits says little beyond the arc.  ``max_normal_error_deg``,
    ``min_normal_agreement``: at least that fraction of its edgels have an
    image gradient (as measured, in distorted pixels when the lens
    distorts) within ``max_normal_error_deg`` of the ellipse's normal
    (the edge runs along the ellipse, not merely through points near it),
    widened at each edgel by the angle 0.5 px subtends at the ellipse's
    radius of curvature there; edgels whose opposite edge along the normal
    is nearer than 8 px (or ``2 fit.thin_minor_axis`` if more) are not
    counted (blur, the camera's or a few px of motion, mixes the two
    edges' gradients there), and ellipses thinner than
    ``fit.thin_minor_axis``, whose gradients the opposite edge bends all
    round, are held to the thin-ellipse rule of :class:`~.fitting.FitParams`
    instead; an ellipse with fewer than a third of its edgels counted has
    no normal test (its normals tell nothing).  An ellipse at least 5 times as
    long as wide (the limit of grouped ellipses below) must reach both ends
    of its major axis, to ``fit.thin_end_reach`` of the semi-major axis
    (an end outside the image excepted: the frame cut it off): short of
    one end, its edgels may be a bar's two nearly straight edges and its
    rounded end, which fit such an ellipse closely.

    ``group_arcs``: look for exact ellipses made of two arcs of the general
    curves (an outline cut by an occluder or merged with other edges at
    junctions, so that no single curve is exact; see
    :func:`.arcs.group_arcs`), or of such arcs and exact ellipses whose edgels
    cover less than 240 degrees of them (which the union replaces).
    The pair's union must be an exact
    ellipse that bulges away from its centre on both arcs, shows the arc
    evidence above, has one gradient polarity (at least 90 % of its
    edgels bright inside, or dark inside) and is at most 5 times as long
    as wide; each arc is used once, and a union that repeats an exact
    ellipse already found (other than its own arcs) is left out.

    ``trim_straight_ends``: cut the straight runs off the ends of general
    curves and take what is left when it is an exact conic (an outline that
    runs on, at an obtuse angle, into the straight edge of a card in front
    of it), or a piece of what is left between the turns where the chain
    leaves the arc the other way, when that piece lies near another exact
    ellipse (see :func:`.straight_ends.trim_straight_ends`).

    ``drop_chords``: refit curves whose fit leaves tenths of a px of RMS
    without the edgels that lie off the conic of the rest, when those are
    a shallow chord inside it (the edge of a nearer card cutting an outline
    near its rim, which the chain follows without a corner), and take the
    refit when it is exact (see :func:`.chords.drop_chords`).
    """

    edges: EdgeParams = field(default_factory=EdgeParams)
    curves: CurveParams = field(default_factory=CurveParams)
    fit: FitParams = field(default_factory=FitParams)
    min_side: int = 16
    max_pixels: int = 4096 * 4096
    invariant_fits: bool = True
    merge_duplicates: bool = True
    curvature_correction: bool = True
    optics_blur_sigma: float | None = 0.0
    narrow_band_correction: bool = True
    needle_model: bool = True
    min_arc_coverage_deg: float = 120.0
    max_normal_error_deg: float = 10.0
    min_normal_agreement: float = 0.85
    group_arcs: bool = True
    trim_straight_ends: bool = True
    drop_chords: bool = True

    def __post_init__(self) -> None:
        if self.min_side < 3:
            raise InputError(f"min_side must be >= 3 px, got {self.min_side}")
        if self.max_pixels < self.min_side**2:
            raise InputError(f"max_pixels must be >= min_side^2, got {self.max_pixels}")
        if self.optics_blur_sigma is not None and not (self.optics_blur_sigma >= 0
                                                       and math.isfinite(self.optics_blur_sigma)):
            raise InputError(f"optics_blur_sigma must be >= 0 px, got {self.optics_blur_sigma}")
        if not (0 <= self.min_arc_coverage_deg <= 360):
            raise InputError(f"min_arc_coverage_deg must be in [0, 360], got {self.min_arc_coverage_deg}")
        if not (0 < self.max_normal_error_deg <= 90):
            raise InputError(f"max_normal_error_deg must be in (0, 90], got {self.max_normal_error_deg}")
        if not (0 <= self.min_normal_agreement <= 1):
            raise InputError(f"min_normal_agreement must be in [0, 1], got {self.min_normal_agreement}")
