"""Checks and read-only outputs the inspection's measures share."""

from __future__ import annotations

import numpy as np

from probescan.errors import InputError


def checked_points(p: np.ndarray, name: str) -> np.ndarray:
    p = np.asarray(p, dtype=np.float64)
    if p.ndim == 1 and p.shape == (3,):
        p = p[None]
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(name, f"expected points of shape (N, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError(name, "contains non-finite points")
    return p


def frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a
