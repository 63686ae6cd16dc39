"""Input checks shared by the models: clear errors instead of tracebacks from C++."""

from __future__ import annotations

import math

import numpy as np


def check_vector(value, length: int, name: str) -> np.ndarray:
    """``value`` as a finite float vector of ``length``, or a ValueError naming ``name``.

    What the solvers pass (a float64 array of the right shape) takes a fast path returning the
    array itself, as ``np.asarray`` would: a float sum is finite only if every term is, so NaN and
    infinity never pass it (an overflowing sum just takes the full check).
    """
    if type(value) is np.ndarray and value.dtype == np.float64 and value.shape == (length,):
        if math.isfinite(sum(value.tolist())):
            return value
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected {length} numbers, got {value!r}") from None
    if arr.shape != (length,):
        raise ValueError(f"{name}: expected shape ({length},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: non-finite value in {arr.tolist()}")
    return arr


def check_configuration(eta, q, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Validated vehicle pose ``eta`` (6,) and joint vector ``q`` (n,)."""
    return check_vector(eta, 6, "eta"), check_vector(q, n, "q")
