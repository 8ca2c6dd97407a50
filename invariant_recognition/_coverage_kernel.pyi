"""Type stub of the compiled ellipse-coverage kernel (``_kernels/ellipse_coverage.cpp``)."""

import numpy as np

def coverage(
    cx: float, cy: float, a: float, b: float, cos_theta: float, sin_theta: float, x0: int, y0: int, w: int, h: int,
    supersampling: int, half_diagonal: float,
) -> np.ndarray: ...
