"""Type stub of the compiled edge-probe kernel (``_kernels/edge_support.cpp``)."""

import numpy as np

def edge_offsets(
    points: np.ndarray, normals: np.ndarray, padded: np.ndarray, pad: int, positions: np.ndarray,
    edgel_normals: np.ndarray, offsets: np.ndarray, radius: float, min_cosine: float,
) -> tuple[np.ndarray, np.ndarray]: ...
