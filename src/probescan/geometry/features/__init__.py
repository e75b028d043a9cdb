"""Geometric elements fitted to points: plane, line, circle, sphere, cylinder, cone.

One module per kind holds its start and its local linearisation (:mod:`.shape` says how
the local frames work); :mod:`.solve` holds the least-squares and minimax solvers and the
covariance propagation; :mod:`.fit` the public entry point :func:`fit_shape`. The names
below are imported on first use.
"""

from probescan._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    {
        "fit": ["ALLOWED_METHODS", "METHODS", "ShapeFit", "fit_circle_2d", "fit_shape"],
        "shape": ["KINDS", "MIN_POINTS", "Shape"],
    },
)  # fmt: skip
