"""Detection: image -> edges -> curves -> conics (Forsyth et al. §III-A/B), in the order of the pipeline.

- :mod:`.edges`: Canny edges with sub-pixel edgels;
- :mod:`.curves`: edgel chains, their corners and straightness;
- :mod:`.fitting`: conic and affine-invariant fits to point sets, the
  exactness test, residuals and covariances;
- :mod:`.detector`: :func:`~.detector.detect_conics`, the stages together
  on one image, and its parameters and results.
"""

from .detector import KINDS, ConicDetections, DetectorParams, FittedConic, detect_conics

__all__ = ["DetectorParams", "FittedConic", "ConicDetections", "detect_conics", "KINDS"]
