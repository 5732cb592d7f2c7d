"""Small numpy helpers shared by the front and back ends."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def grown(a: NDArray, index: int, minimum: int, fill: float = 0) -> NDArray:
    """``a`` with row ``index`` in it: extended along its first axis by doubling (to at
    least ``minimum`` rows), the new rows ``fill``; ``a`` itself when it has the row."""
    n = a.shape[0]
    if index < n:
        return a
    m = max(index + 1, 2 * n, minimum)
    return np.concatenate([a, np.full((m - n,) + a.shape[1:], fill, a.dtype)])
