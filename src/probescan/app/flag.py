"""Faces of the flag detected in image files, their JSON form and overlays, and the
nominal flag for the commands (the flag's files are :mod:`probescan.io.flag` and
:mod:`probescan.io.flag_pdf`).
"""

from __future__ import annotations

import os
from typing import Any

import cv2
import numpy as np

from probescan.app.images import load_gray
from probescan.errors import InputError
from probescan.flag.detect import detect_faces
from probescan.flag.model import FlagModel, nominal_flag
from probescan.flag.overlay import overlay
from probescan.flag.records import FaceDetection
from probescan.io.files import write_atomic


def detect_in_file(
    path: str | os.PathLike, flag: FlagModel, *, image_size: tuple[int, int] | None = None
) -> tuple[np.ndarray, list[FaceDetection]]:
    """The flag faces in an image file.

    Parameters
    ----------
    path : path
    flag : FlagModel
    image_size : (int, int), optional
        (width, height) the image must have (the camera's); a different size is refused.

    Returns
    -------
    image : ndarray of shape (H, W), uint8 or uint16
    detections : list of FaceDetection
        Empty when the image shows no flag.

    Raises
    ------
    InputError
        Unreadable or undecodable file, or the wrong size (naming the file).
    """
    image = load_gray(path)
    if image_size is not None and (image.shape[1], image.shape[0]) != tuple(image_size):
        raise InputError(
            str(path),
            f"is {image.shape[1]}x{image.shape[0]} px; the camera's images are "
            f"{image_size[0]}x{image_size[1]}",
        )
    try:
        return image, detect_faces(image, flag)
    except InputError as exc:
        raise InputError(str(path), exc.problem) from None


def detection_to_dict(det: FaceDetection) -> dict[str, Any]:
    """A detection as plain JSON-ready values (pixels, pixel-centre origin)."""
    return {
        "id": det.face_id,
        "accepted": det.accepted,
        "quality": round(det.quality, 4),
        "reason": det.reason,
        "homography_rms_px": round(det.homography_rms_px, 4),
        "n_corners": int(det.q_px.shape[0]),
        "grid_ij": det.grid_ij.tolist(),
        "q_px": np.round(det.q_px, 4).tolist(),
        "finder_px": np.round(det.finder_px, 3).tolist(),
    }


def write_overlay(
    path: str | os.PathLike, image: np.ndarray, detections: list[FaceDetection]
) -> None:
    """Write the overlay image (:func:`probescan.flag.overlay.overlay`) as PNG."""
    rgb = overlay(image, detections)
    ok, data = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise InputError(str(path), "cannot encode the overlay as PNG")
    write_atomic(path, lambda file: file.write(data.tobytes()))


def nominal_flag_model(*, name: str = "probescan flag") -> FlagModel:
    """The flag as designed (:func:`probescan.flag.model.nominal_flag`), for the CLI."""
    return nominal_flag(name=name)
