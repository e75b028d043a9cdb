"""Geometric elements fitted to points: plane, line, circle, sphere, cylinder, cone.

One module per kind holds its start and its local linearisation (:mod:`.shape` says how
the local frames work); :mod:`.solve` holds the least-squares and minimax solvers and the
covariance propagation; :mod:`.fit` the public entry point :func:`fit_shape`.
"""

from probescan.geometry.features.fit import (
    ALLOWED_METHODS,
    METHODS,
    ShapeFit,
    fit_circle_2d,
    fit_shape,
)
from probescan.geometry.features.shape import KINDS, MIN_POINTS, Shape

__all__ = [
    "ALLOWED_METHODS", "KINDS", "METHODS", "MIN_POINTS", "Shape", "ShapeFit",
    "fit_circle_2d", "fit_shape",
]  # fmt: skip
