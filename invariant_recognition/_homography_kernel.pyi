"""Type stub of the compiled pair-homography kernel (``_kernels/pair_homographies.cpp``)."""

import numpy as np

def solve_pairs(
    models: np.ndarray, t_image: np.ndarray, c1: np.ndarray, c2: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]: ...
