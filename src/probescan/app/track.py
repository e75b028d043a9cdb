"""Track the flag in one stereo pair of image files: detect, pair, triangulate, register."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from probescan.app.flag import detect_in_file, detection_to_dict, write_overlay
from probescan.errors import EstimationError
from probescan.flag.records import FaceDetection
from probescan.flag.tracking import Tracking, track_flag_details
from probescan.io.flag import load_flag_model
from probescan.io.rig import load_rig

TRACK_FORMAT = "probescan.track"
TRACK_VERSION = 1


@dataclass(frozen=True, eq=False)
class TrackResult:
    """What ``probescan track`` found.

    Attributes
    ----------
    left, right : list of FaceDetection
        Every face found in each image (accepted or not).
    tracking : Tracking or None
        The pose and its account; None when no pose could be fitted.
    error : str
        Why there is no pose ("" when there is one).
    overlays : tuple of Path
        Overlay images written.
    """

    left: list[FaceDetection]
    right: list[FaceDetection]
    tracking: Tracking | None
    error: str
    overlays: tuple[Path, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: faces in each image, common faces, ``R`` and ``t`` of
        ``T_world_flag`` (mm), ``fit_rms_mm``, ``reprojection_rms_px``."""
        out: dict[str, Any] = {
            "format": TRACK_FORMAT,
            "version": TRACK_VERSION,
            "faces_left": [detection_to_dict(d) for d in self.left],
            "faces_right": [detection_to_dict(d) for d in self.right],
        }
        t = self.tracking
        if t is None:
            out.update(
                common_faces=sorted(
                    {d.face_id for d in self.left if d.accepted}
                    & {d.face_id for d in self.right if d.accepted}
                ),
                used_faces=[],
                rejected_faces=[],
                T_world_flag=None,
                fit_rms_mm=None,
                reprojection_rms_px=None,
                error=self.error,
            )
        else:
            pose = t.pose
            out.update(
                common_faces=list(t.common_ids),
                used_faces=list(pose.face_ids),
                rejected_faces=[{"id": f, "reason": why} for f, why in t.rejected],
                T_world_flag={
                    "dst": pose.T_world_flag.dst,
                    "src": pose.T_world_flag.src,
                    "R": np.round(pose.T_world_flag.R, 12).tolist(),
                    "t": np.round(pose.T_world_flag.t, 6).tolist(),
                },
                n_corners=int(len(pose.p_world)),
                fit_rms_mm=round(pose.fit_rms_mm, 6),
                face_rms_mm={str(k): round(v, 6) for k, v in t.face_rms_mm.items()},
                reprojection_rms_px=round(pose.reprojection_rms_px, 6),
                dropped_corners=t.dropped_corners,
                error="",
            )
        out["overlays"] = [str(p) for p in self.overlays]
        return out


def track_files(
    rig_path: str | os.PathLike,
    flag_path: str | os.PathLike,
    left_path: str | os.PathLike,
    right_path: str | os.PathLike,
    *,
    overlay_dir: str | os.PathLike | None = None,
) -> TrackResult:
    """Detect the flag's faces in a stereo pair and fit the flag's pose.

    Parameters
    ----------
    rig_path : path
        ``probescan.stereo_rig`` JSON.
    flag_path : path
        ``probescan.flag`` JSON (nominal or measured model).
    left_path, right_path : path
        The images (each must have its camera's size).
    overlay_dir : path, optional
        Write ``<image stem>_overlay.png`` for each image there (green: accepted grids,
        red: rejected).

    Returns
    -------
    TrackResult
        With ``tracking`` None and ``error`` set when no face is accepted in both images
        (or too few consistent corners remain): that is a result, not a failure to run.

    Raises
    ------
    InputError
        Unreadable rig, flag or image file, or an image of the wrong size (naming it).
    """
    rig = load_rig(rig_path)
    flag = load_flag_model(flag_path)
    image_l, left = detect_in_file(left_path, flag, image_size=rig.left.image_size)
    image_r, right = detect_in_file(right_path, flag, image_size=rig.right.image_size)
    overlays = []
    if overlay_dir is not None:
        folder = Path(overlay_dir)
        folder.mkdir(parents=True, exist_ok=True)
        for src, image, dets in ((left_path, image_l, left), (right_path, image_r, right)):
            path = folder / f"{Path(src).stem}_overlay.png"
            write_overlay(path, image, dets)
            overlays.append(path)
    try:
        tracking = track_flag_details(left, right, rig, flag)
        error = ""
    except EstimationError as exc:
        tracking, error = None, str(exc)
    return TrackResult(left, right, tracking, error, tuple(overlays))
