"""What ``probescan rig show`` reports of a rig (the files are :mod:`probescan.io.rig` and
:mod:`probescan.io.opencv_yaml`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from probescan.camera.model import StereoRig


def rig_summary(rig: StereoRig, metadata: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """What ``probescan rig show`` reports: intrinsics, pose, baseline, and the metadata.

    Returns
    -------
    dict
        ``left``/``right``: ``image_size`` [w, h], ``fx_px fy_px cx_px cy_px skew_px``,
        ``dist``; ``T_right_left``: ``R`` 3x3, ``t_mm``, ``rotvec_rad``;
        ``baseline_mm``, ``rotation_deg``; then the stored metadata (``calibration``...).
    """

    def camera(c) -> dict[str, Any]:
        return {
            "image_size": list(c.image_size),
            "fx_px": c.fx,
            "fy_px": c.fy,
            "cx_px": c.cx,
            "cy_px": c.cy,
            "skew_px": float(c.K[0, 1]),
            "dist": c.dist.tolist(),
        }

    T = rig.T_right_left
    return {
        "left": camera(rig.left),
        "right": camera(rig.right),
        "T_right_left": {
            "R": T.R.tolist(),
            "t_mm": T.t.tolist(),
            "rotvec_rad": T.as_rt()[:3].tolist(),
        },
        "baseline_mm": rig.baseline_mm,
        "rotation_deg": float(np.degrees(T.angle_rad)),
        **dict(metadata or {}),
    }
