"""What every rigid tool checks in its arguments: query points (n, 3), positive lengths (mm),
translations (a scalar dz or a 3-vector); and the distance below which a query point counts as
on the surface (its normal is then the surface's own, not (x − closest)/g)."""

from __future__ import annotations

import math

import numpy as np

ON_SURFACE = 1e-12     # mm: below this |g| the surface normal is returned instead of (x − q)/g


def query_points(points):
    """The query points as a contiguous float64 array (n, 3); one point (3,) is (1, 3)."""
    X = np.ascontiguousarray(np.asarray(points, dtype=np.float64))
    if X.ndim == 1 and X.size == 3:
        X = X.reshape(1, 3)
    if X.ndim != 2 or X.shape[1] != 3:
        raise ValueError(f"query points must have shape (n, 3), got {X.shape}")
    return X


def positive_length(name, value):
    """``value`` as a float, checked finite and > 0 (``name`` in the error)."""
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} must be a positive length in mm, got {value!r}")
    return v


def translation_vector(d):
    """A translation (3,): d itself (a 3-vector, copied) or (0, 0, d) for a scalar."""
    a = np.asarray(d, dtype=float)
    if a.ndim == 0:
        return np.array([0.0, 0.0, float(a)])
    if a.shape != (3,):
        raise ValueError(f"a translation is a scalar dz or a 3-vector, got shape {a.shape}")
    return a.copy()

