"""Inspection: measures of scans and probed points against known geometry.

``acceptance`` holds the VDI/VDE 2634-2 measures of a scanner's acceptance test
(probing errors form and size, sphere-spacing error, flatness error) computed from the
points of the test bodies; ``features`` fits features to probed points with the tip's
compensation, ``alignment`` aligns a part to its nominal features, ``characteristics``
and ``plan`` evaluate an inspection plan, ``probed`` compares probed points with a scan
(``cloud_deviation``) or a nominal mesh (``mesh_distance``, ``mesh_alignment``),
``report`` and ``plan_report`` render them. The names below are imported on first use
(trimesh and matplotlib only with the modules that need them).
"""

from probescan._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    {
        "acceptance": [
            "OUTLIER_FRACTION", "FlatnessError", "ProbingError", "SpacingError",
            "flatness_error", "probing_error", "sphere_spacing_error",
        ],
        "alignment": [
            "align_321", "align_to_nominals", "feature_direction", "feature_location",
            "material_normal",
        ],
        "characteristics": ["CharacteristicSpec", "measure", "spec_from_dict"],
        "features": [
            "FEATURE_KINDS", "MATERIAL_SIDES", "Feature", "fit_feature", "fit_point", "fit_slot",
        ],
        "plan": [
            "CharacteristicResult", "FeatureSpec", "Plan", "PlanResult", "evaluate_plan",
            "plan_from_dict",
        ],
        "plan_report": ["render_plan_pdf", "render_plan_report"],
        "cloud_deviation": ["CloudDeviation", "deviations_from_cloud"],
        "mesh_alignment": ["MeshAlignment", "align_mesh"],
        "mesh_distance": ["MeshDeviation", "MeshIndex", "deviations_from_mesh"],
        "probed": [
            "DeviationSummary", "Inspection", "ProbedPoint", "inspect_measurements",
            "inspect_points", "summarize",
        ],
        "report": ["render_report"],
    },
)  # fmt: skip
