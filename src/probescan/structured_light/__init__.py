"""Structured light: pattern sequences, their projector images, per-camera decoding and
the stereo reconstruction.

``sequence`` and ``frames`` describe what each projected image encodes (the versioned
JSON form of docs/sequences.md), ``presets`` builds the known sequences, ``patterns``
renders the projector images, ``decode`` turns one camera's captures into projector
coordinates with their quality and ``reconstruct`` matches two cameras' maps into a
point cloud.

:func:`decode` and :func:`reconstruct` share their names with their modules, so those two
modules (and OpenCV) are imported with the package; the other names on first use.
"""

from probescan._lazy import attach
from probescan.structured_light.decode import decode as decode
from probescan.structured_light.reconstruct import reconstruct as reconstruct

__getattr__, __dir__, _lazy_all = attach(
    __name__,
    {
        "cloud": ["LocalNoise", "PointCloud", "local_noise"],
        "consistency": ["Plausibility", "plausibility"],
        "decode": ["DecodedMaps"],
        "frames": ["BlackFrame", "GrayFrame", "PhaseFrame", "WhiteFrame"],
        "patterns": ["frame_intensity", "render_patterns"],
        "presets": ["complementary_graycode", "opencv_graycode", "phase_shift_graycode"],
        "reconstruct": [
            "OUTLIER_FILTERS", "CalibrationWarning", "Reconstruction", "ReconstructionWarning",
        ],
        "sequence": ["DirectionCode", "PatternSequence"],
        "smoothing": ["smooth_maps"],
    },
)  # fmt: skip
__all__ = sorted([*_lazy_all, "decode", "reconstruct"])
