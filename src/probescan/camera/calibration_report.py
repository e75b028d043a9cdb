"""The quality records of a calibration: per view, per camera and for the stereo rig.

:mod:`probescan.camera.calibration` computes them; they are kept apart so that the
reports (and what reads them: the CLI, the rig files) do not depend on the solver.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from probescan.camera.board_shape import FLAT, BoardShape
from probescan.camera.detection import BoardDetection
from probescan.camera.model import Camera, StereoRig
from probescan.camera.rig_covariance import RigCovariance

_INTRINSIC_NAMES = (
    "fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6",
    "s1", "s2", "s3", "s4", "tau_x", "tau_y",
)  # fmt: skip
_COVERAGE_GRID_CELLS = 48


@dataclass(frozen=True)
class ViewReport:
    """How one view (image, or stereo pair) took part in a calibration.

    Parameters
    ----------
    name : str
        The name the caller gave the view.
    rms_px : float
        Reprojection RMS of this view's corners, pixels, under the last calibration that
        included it; NaN when the board was not found.
    n_corners : int
        Corners found (0 when not found).
    coverage : float
        Fraction of the image area inside the convex hull of the corners.
    used : bool
        Whether the final calibration used it.
    reason : str or None
        Why it was not used.
    """

    name: str
    rms_px: float
    n_corners: int
    coverage: float
    used: bool
    reason: str | None

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "rms_px": None if np.isnan(self.rms_px) else float(self.rms_px),
            "n_corners": int(self.n_corners),
            "coverage": float(self.coverage),
            "used": bool(self.used),
            "reason": self.reason,
        }


@dataclass(frozen=True)
class CameraReport:
    """Quality of one camera's calibration.

    Parameters
    ----------
    rms_px : float
        Reprojection RMS over the corners of all used views, pixels.
    views : tuple of ViewReport
        One per input view, in input order.
    coverage_total : float
        Fraction of the image area covered by the union of the used views' corner hulls
        (on a grid of cells about 1/48 of the image width).
    intrinsics_std : dict of str to float
        Standard deviations from ``calibrateCameraExtended``: ``fx, fy, cx, cy`` in pixels,
        then the distortion terms by OpenCV's names (``k1, k2, p1, p2, k3, ...``).
    """

    rms_px: float
    views: tuple[ViewReport, ...]
    coverage_total: float
    intrinsics_std: dict[str, float] = field(hash=False)

    def to_dict(self) -> dict:
        return {
            "rms_px": float(self.rms_px),
            "coverage_total": float(self.coverage_total),
            "intrinsics_std": {k: float(v) for k, v in self.intrinsics_std.items()},
            "views": [v.to_dict() for v in self.views],
        }


@dataclass(frozen=True, eq=False)
class StereoCalibration:
    """A calibrated stereo rig with its quality figures.

    Parameters
    ----------
    rig : StereoRig
        Cameras and ``T_right_left`` (mm, since the board's squares are in mm).
    left, right : CameraReport
        The mono calibrations' reports; views are named by pair.
    rms_stereo_px : float
        RMS of the kept stereo solution over both cameras' corners, pixels.
    per_pair_rms_px : dict of str to float
        The same per used pair (both images' corners).
    rejected : tuple of (str, str)
        ``(pair name, reason)`` for every pair not used, in input order.
    n_pairs_used : int
    rms_stereo_fixed_px : float
        Stereo RMS with the mono intrinsics held fixed.
    rms_stereo_joint_px : float
        Stereo RMS of the joint refinement.
    stereo_mode : str
        ``"joint"`` or ``"fixed_intrinsics"``: which solution ``rig`` holds (module doc).
    board_shape : BoardShape
        The board's estimated bow and twist (flat when not estimated).
    board_flatness_pv_mm : float
        Its peak-to-valley deviation over the inner corners, mm.
    rig_covariance : RigCovariance or None
        The covariance of the rig's parameters from the stereo fit
        (:mod:`probescan.camera.rig_covariance`); None where the fit does not give one.
    """

    rig: StereoRig
    left: CameraReport
    right: CameraReport
    rms_stereo_px: float
    per_pair_rms_px: dict[str, float]
    rejected: tuple[tuple[str, str], ...]
    n_pairs_used: int
    rms_stereo_fixed_px: float
    rms_stereo_joint_px: float
    stereo_mode: str
    board_shape: BoardShape = FLAT
    board_flatness_pv_mm: float = 0.0
    rig_covariance: RigCovariance | None = None

    def to_dict(self) -> dict:
        """Figures as plain JSON-ready types (the rig itself is saved by rig_io)."""
        return {
            "rms_left_px": float(self.left.rms_px),
            "rms_right_px": float(self.right.rms_px),
            "rms_stereo_px": float(self.rms_stereo_px),
            "rms_stereo_fixed_intrinsics_px": float(self.rms_stereo_fixed_px),
            "rms_stereo_joint_px": float(self.rms_stereo_joint_px),
            "stereo_mode": self.stereo_mode,
            "board_flatness_pv_mm": float(self.board_flatness_pv_mm),
            "board_shape_mm": {
                name: float(c)
                for name, c in zip(
                    ("bow_x", "bow_y", "twist"), self.board_shape.coefficients_mm, strict=True
                )
            },
            "baseline_mm": self.rig.baseline_mm,
            "n_pairs_used": int(self.n_pairs_used),
            "rejected_pairs": [{"name": n, "reason": r} for n, r in self.rejected],
            "per_pair_rms_px": {k: float(v) for k, v in self.per_pair_rms_px.items()},
            "left": self.left.to_dict(),
            "right": self.right.to_dict(),
        }


# building the camera report ------------------------------------------------
def camera_report(
    camera: Camera,
    std: np.ndarray,
    rms_px: float,
    detections: Sequence[BoardDetection | None],
    used: dict[int, BoardDetection],
    reasons: dict[int, str],
    last_rms: dict[int, float],
    names: Sequence[str],
    image_size: tuple[int, int],
) -> CameraReport:
    """One camera's report from its fit and every view's detection.

    Parameters
    ----------
    camera : Camera
        The calibrated camera (its distortion terms name the standard deviations).
    std : (4 + n_dist + ...,) float ndarray
        ``calibrateCameraExtended``'s intrinsic standard deviations, OpenCV's order.
    rms_px : float
        Reprojection RMS of the fit, pixels.
    detections : sequence of BoardDetection or None
        Every input view's detection (None: board not found).
    used : dict of int to BoardDetection
        The views the final fit used, by input index (their detections as used).
    reasons : dict of int to str
        Why each unused view was left out.
    last_rms : dict of int to float
        Each view's RMS under the last fit that included it, pixels.
    names : sequence of str
        The views' names, in input order.
    image_size : (int, int)
        ``(width, height)``, pixels.
    """
    views = []
    hulls = []
    for i, det in enumerate(detections):
        shown = used.get(i, det)
        if shown is None:
            views.append(ViewReport(names[i], float("nan"), 0, 0.0, False, reasons[i]))
            continue
        hull = cv2.convexHull(shown.q_px.astype(np.float32)).reshape(-1, 2)
        coverage = float(cv2.contourArea(hull)) / (image_size[0] * image_size[1])
        if i in used:
            hulls.append(hull.astype(np.float64))
        views.append(
            ViewReport(
                names[i],
                float(last_rms.get(i, float("nan"))),
                shown.n_corners,
                coverage,
                i in used,
                reasons.get(i),
            )
        )
    dist_names = _INTRINSIC_NAMES[4 : 4 + camera.dist.size]
    std = dict(zip(("fx", "fy", "cx", "cy", *dist_names), std[: 4 + len(dist_names)], strict=True))
    return CameraReport(
        rms_px=float(rms_px),
        views=tuple(views),
        coverage_total=_union_coverage(hulls, image_size),
        intrinsics_std={k: float(v) for k, v in std.items()},
    )


def _union_coverage(hulls: list[np.ndarray], image_size: tuple[int, int]) -> float:
    """Fraction of grid cells whose centre lies in at least one convex hull."""
    w, h = image_size
    gw = _COVERAGE_GRID_CELLS
    gh = max(1, round(gw * h / w))
    cx = (np.arange(gw) + 0.5) * w / gw - 0.5
    cy = (np.arange(gh) + 0.5) * h / gh - 0.5
    gx, gy = np.meshgrid(cx, cy)
    cells = np.stack([gx.ravel(), gy.ravel()], axis=1)
    covered = np.zeros(cells.shape[0], bool)
    for hull in hulls:
        if hull.shape[0] < 3:
            continue
        edge = np.roll(hull, -1, axis=0) - hull
        rel = cells[:, None, :] - hull[None, :, :]
        cross = edge[None, :, 0] * rel[..., 1] - edge[None, :, 1] * rel[..., 0]
        covered |= np.all(cross >= 0, axis=1) | np.all(cross <= 0, axis=1)
    return float(covered.mean())
