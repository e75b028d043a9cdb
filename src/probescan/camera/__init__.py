"""Camera and stereo-rig models and calibration from boards (their files: :mod:`probescan.io`).

The names below are imported on first use (OpenCV loads with the first of them).
"""

from probescan._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    {
        "board_shape": ["BoardShape", "refine_board_shape"],
        "boards": ["BoardSpec", "CharucoSpec", "ChessboardSpec"],
        "calibration": ["DISTORTION_MODELS", "calibrate_camera", "calibrate_stereo"],
        "calibration_report": ["CameraReport", "StereoCalibration", "ViewReport", "camera_report"],
        "grey": ["to_grey"],
        "detection": ["BoardDetection", "charuco_board", "detect_board", "refine_corners"],
        "model": ["Camera", "StereoRig"],
        "rays": ["ideal_coordinates"],
        "stereo": ["epipolar_distance_px", "triangulate_pixels"],
    },
)  # fmt: skip
