"""The touch probe: tip calibration, one model for the whole flag, tip measurement.

``pose`` fits the flag's pose to corners seen in both cameras, with its covariance;
``tip_calibration`` finds the tip per face (three scanned planes, or pivoting);
``flag_bundle`` measures the real layout of the flag's faces from free-hand views;
``measure`` turns one acquisition into a tip in the world with its covariance;
``synthetic`` makes exact synthetic observations for tests and benchmarks.
The names below are imported on first use.
"""

from probescan._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    {
        "flag_bundle": ["FacePoseEstimate", "FlagBundle", "measure_flag"],
        "measure": [
            "MeasureLimits", "TipMeasurement", "ball_contact_point", "check_calibration",
            "measure_tip", "measure_tip_from_detections",
        ],
        "pose": [
            "FaceObservation", "ModelUncertainty", "PoseEstimate", "RigUncertainty",
            "estimate_flag_pose", "estimate_static_pose", "fit_pose", "match_detections",
        ],
        "synthetic": [
            "observe_flag", "perturbed_flag", "plane_cloud", "pose_with_tip_at",
            "random_flag_pose", "visible_faces",
        ],
        "tip_calibration": [
            "FaceTipCalibration", "PlaneReport", "ProbeCalibration", "TipSpec",
            "calibrate_face_pivot", "calibrate_face_three_planes", "calibrate_probe",
        ],
    },
)  # fmt: skip
