"""Pure math: rigid transforms, fitting, triangulation, registration (imports only errors).

``features`` fits the geometric elements (plane, line, circle, sphere, cylinder, cone) by
least squares or minimax. The names below are imported on first use (SciPy loads with
the first of them).
"""

from probescan._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    {
        "features": ["Shape", "ShapeFit", "fit_circle_2d", "fit_shape"],
        "fitting": [
            "Plane", "PointEstimate", "Sphere", "fit_plane", "fit_plane_robust", "fit_sphere",
            "intersect_planes",
        ],
        "pivot": ["PivotCalibration", "pivot_calibration"],
        "registration": ["Registration", "register_rigid"],
        "transform": ["RigidTransform"],
        "triangulation": ["Triangulation", "triangulate"],
    },
    submodules=["features"],
)  # fmt: skip
