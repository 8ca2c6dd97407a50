"""Type stub of the compiled pose kernel (``_kernels/pose_refine.cpp``)."""

import numpy as np

def residuals(
    points: np.ndarray, targets: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray,
    start: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]: ...
def refine(
    points: np.ndarray, targets: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray, iterations: int,
    focal_range: tuple[float, float] | None = None, start: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]: ...
