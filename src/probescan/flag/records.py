"""What the flag detector and the stereo tracker return.

Detection (one image) gives :class:`FaceDetection` records; tracking (a stereo pair) gives a
:class:`FlagPose`. These records are the contract between the detector, the tracker, the
probe's tip calibration and measurement, and the virtual rig's scoring.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from probescan.geometry.transform import RigidTransform


@dataclass(frozen=True)
class FaceDetection:
    """One face found in one image.

    Attributes
    ----------
    face_id : int
        The id read from the numbering bar (1 to 7).
    q_px : ndarray of shape (M, 2), float64, pixels
        Sub-pixel chessboard corners (pixel-centre origin).
    grid_ij : ndarray of shape (M, 2), int
        Grid index of each corner, as in :class:`~probescan.flag.model.FaceModel`.
    quality : float
        Grid-quality score in [0, 1], 1 a perfect grid.
    accepted : bool
        Whether the grid passed the quality check (only accepted faces may be measured).
    reason : str
        Why a face was rejected ("" when accepted), with the figure that failed.
    homography_rms_px : float
        RMS of the corners about the best homography from the face's grid.
    finder_px : ndarray of shape (3, 2), float64
        Centres of the O, X and Y finder markers.
    candidates : tuple of int
        For a grid whose numbering bar could not be read (a thumb over its end):
        ``face_id`` is 0, ``accepted`` False, and these are the ids whose code words
        agree with the cells that read clearly; the stereo tracker names it only where
        the flag's pose from the other faces puts one of them
        (:func:`probescan.flag.tracking.name_hidden_faces`). Empty otherwise.
    """

    face_id: int
    q_px: np.ndarray
    grid_ij: np.ndarray
    quality: float
    accepted: bool
    reason: str
    homography_rms_px: float
    finder_px: np.ndarray
    candidates: tuple[int, ...] = ()


@dataclass(frozen=True)
class FlagPose:
    """The flag's pose from one stereo pair.

    Attributes
    ----------
    T_world_flag : RigidTransform
        dst ``world`` (the left camera unless said), src ``flag``.
    face_ids : tuple of int
        Faces accepted in both images and used in the fit.
    p_world : ndarray of shape (N, 3), float64, mm
        Triangulated corners used in the fit, all faces stacked in ``face_ids`` order.
    p_flag : ndarray of shape (N, 3), float64, mm
        The same corners in the flag model.
    residuals_mm : ndarray of shape (N,), float64
        Distance of each triangulated corner to its registered model corner.
    fit_rms_mm : float
        RMS of ``residuals_mm``.
    reprojection_rms_px : float
        RMS reprojection residual of the triangulated corners in both images.
    """

    T_world_flag: RigidTransform
    face_ids: tuple[int, ...]
    p_world: np.ndarray
    p_flag: np.ndarray
    residuals_mm: np.ndarray
    fit_rms_mm: float
    reprojection_rms_px: float
