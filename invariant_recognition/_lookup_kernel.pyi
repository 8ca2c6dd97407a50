"""Type stub of the compiled index-lookup kernel (``_kernels/index_lookup.cpp``)."""

import numpy as np

def batch_hits(
    grid: np.ndarray, rows: np.ndarray, inv: np.ndarray, levels: np.ndarray, cell_bounds: np.ndarray,
    codes: np.ndarray, starts: np.ndarray, stops: np.ndarray, ties: np.ndarray, limit: float, max_hits: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]: ...
