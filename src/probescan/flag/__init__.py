"""The flag on the probe: its model, printable artwork, detection in one image, tracking.

The names below are imported on first use (OpenCV loads with the detection). The drawing
of detections is :func:`probescan.flag.overlay.overlay` (its module has the same name).
"""

from probescan._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    {
        "artwork": ["Artwork", "face_artwork", "rasterize"],
        "codes": ["FACE_IDS", "decode_face_code", "face_code"],
        "detect": ["detect_faces"],
        "grid": ["QualityLimits"],
        "homography": ["apply_homography", "fit_homography"],
        "layout": ["FaceLayout"],
        "model": [
            "TOP_FACE_ID", "FaceModel", "FlagModel", "flag_from_dict", "flag_to_dict",
            "nominal_flag",
        ],
        "records": ["FaceDetection", "FlagPose"],
        "stereo": ["StereoDetector"],
        "tracking": ["FacePair", "Tracking", "pair_faces", "track_flag", "track_flag_details"],
    },
)  # fmt: skip
