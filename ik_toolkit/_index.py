"""Index sets as slices where they allow it."""

from __future__ import annotations

import numpy as np


def as_slice(index) -> slice | np.ndarray:
    """A slice when `index` is a contiguous increasing run (indexing with it is a view, no copy),
    else `index` as an integer array."""
    index = np.asarray(index, dtype=int)
    if index.size and index[-1] - index[0] + 1 == index.size and np.all(np.diff(index) == 1):
        return slice(int(index[0]), int(index[-1]) + 1)
    return index
