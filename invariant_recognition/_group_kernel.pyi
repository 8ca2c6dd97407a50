"""Type stub of the compiled match-grouping kernel (``_kernels/match_groups.cpp``)."""

import numpy as np

def group_matches(
    model: np.ndarray, model_first: np.ndarray, image_first: np.ndarray, model_second: np.ndarray,
    image_second: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]: ...
