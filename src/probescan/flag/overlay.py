"""Overlay images like the paper's Fig. 7-8: the detected grids drawn on the image.

Green dots on the corners of accepted grids, red on rejected ones, the face id written
beside each grid (and the finder triplet as a thin frame O-X, O-Y). Pure: the image in,
a new RGB array out.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from probescan.flag.finder import as_grey_float
from probescan.flag.records import FaceDetection

ACCEPTED_RGB = (0, 200, 0)
REJECTED_RGB = (230, 0, 0)
_SHIFT = 4  # sub-pixel drawing: coordinates in 1/16 px


def overlay(
    image: np.ndarray, detections: Sequence[FaceDetection], *, dot_px: float | None = None
) -> np.ndarray:
    """The image with the detected faces drawn on it.

    Parameters
    ----------
    image : ndarray of shape (H, W) or (H, W, 3), uint8, uint16 or float
        The image the faces were found in (grey or BGR).
    detections : sequence of FaceDetection
    dot_px : float, optional
        Dot radius (default: about 1/400 of the image's short side, at least 2 px).

    Returns
    -------
    ndarray of shape (H, W, 3), uint8
        RGB: the image (grey, stretched to its 0.5-99.5 % range), green dots on accepted
        grids, red on rejected ones, each grid labelled with its face id.
    """
    grey = as_grey_float(image)
    lo, hi = np.percentile(grey, [0.5, 99.5])
    scale = 255.0 / (hi - lo) if hi > lo else 0.0
    grey8 = np.clip((grey - lo) * scale, 0, 255).astype(np.uint8)
    rgb = np.repeat(grey8[:, :, None], 3, axis=2)
    h, w = grey8.shape
    radius = dot_px if dot_px is not None else max(1.5, min(h, w) / 400.0)
    r16 = max(1, int(round(radius * (1 << _SHIFT))))
    thick = max(1, int(round(radius / 2)))
    for det in detections:
        colour = ACCEPTED_RGB if det.accepted else REJECTED_RGB
        o, x, y = np.round(det.finder_px * (1 << _SHIFT)).astype(np.int32)
        cv2.line(rgb, tuple(o), tuple(x), colour, 1, cv2.LINE_AA, _SHIFT)
        cv2.line(rgb, tuple(o), tuple(y), colour, 1, cv2.LINE_AA, _SHIFT)
        for q in np.round(det.q_px * (1 << _SHIFT)).astype(np.int32):
            cv2.circle(rgb, tuple(q), r16, colour, -1, cv2.LINE_AA, _SHIFT)
        # The label beside the grid: past the X marker, away from the corners.
        anchor = det.finder_px[1] + 0.25 * (det.finder_px[1] - det.finder_px[0])
        text = f"{det.face_id}" if det.accepted else f"{det.face_id}?"
        font = 0.6 * max(1.0, radius / 2)
        (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, font, thick + 1)
        px = int(np.clip(anchor[0], 0, max(0, w - tw - 1)))
        py = int(np.clip(anchor[1], th + 1, h - 1))
        cv2.putText(rgb, text, (px, py), cv2.FONT_HERSHEY_SIMPLEX, font, colour, thick + 1,
                    cv2.LINE_AA)  # fmt: skip
    return rgb
