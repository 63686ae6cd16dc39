"""Shared helpers of the env tests."""

from __future__ import annotations

import numpy as np


def assert_same(a, b, path: str = "") -> None:
    """Exact equality of nested dicts / arrays / scalars (seeded determinism means bit-identical)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), f"{path}: keys {set(a) ^ set(b)}"
        for k in a:
            assert_same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape, path
        assert np.array_equal(a, b), f"{path}: {a} != {b}"
    else:
        assert type(a) is type(b) and a == b, f"{path}: {a!r} != {b!r}"


def assert_finite_info(info: dict) -> None:
    for k, v in info.items():
        if isinstance(v, (float, np.ndarray)):
            assert np.all(np.isfinite(v)), f"info[{k!r}] not finite: {v}"
