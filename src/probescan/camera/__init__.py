"""Camera and stereo-rig models, calibration from boards, and their file formats.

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
        "detection": ["BoardDetection", "charuco_board", "detect_board", "refine_corners"],
        "model": ["Camera", "StereoRig"],
        "opencv_yaml": ["parse_opencv_yaml", "rig_from_opencv"],
        "rig_io": [
            "camera_from_dict", "camera_to_dict", "rig_from_dict", "rig_metadata", "rig_to_dict",
        ],
        "stereo": ["epipolar_distance_px", "triangulate_pixels"],
    },
)  # fmt: skip
