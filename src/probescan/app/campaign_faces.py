"""Which faces of a tracking-campaign render the detector could have found, and why it
missed one: the truth of each face in each image, read from the render and its truth.

A face is **findable** in an image when at least :data:`MIN_VISIBLE_CORNERS` of its
corners are visible (the share the grid check asks) and the camera sees it within
:data:`MAX_FINDABLE_DEG` of square on (modules of 1.2 px and more along the foreshortened
axis on the virtual paper rig). A findable face the detector did not accept is a miss,
given the first cause that applies:

- ``steep``: seen beyond :data:`STEEP_DEG`;
- ``occluded``: a finder marker or the numbering bar does not show its print (the thumb,
  the shaft, a glint): through the true corners' homography, a marker's light ring is
  not clearly lighter than its centre and outer ring, or a bar cell reads the other
  colour;
- ``dim``: the face's squares differ by less than :data:`DIM_LEVELS` grey levels;
- ``other``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from probescan.flag.codes import face_code
from probescan.flag.corners import bilinear
from probescan.flag.homography import apply_homography, fit_homography
from probescan.flag.model import FlagModel
from probescan.geometry.transform import RigidTransform

MIN_VISIBLE_CORNERS = 12
"""Visible corners a findable face has (40 % of 30, the grid check's share)."""

MAX_FINDABLE_DEG = 75.0
"""Beyond this the print's 1 mm modules are below 1.2 px along the foreshortened axis."""

STEEP_DEG = 65.0
"""A miss seen beyond this is put down to the angle."""

DIM_LEVELS = 60.0
"""A miss whose squares differ by less than this (8-bit grey levels) is put down to light."""

CAUSES = ("steep", "occluded", "dim", "other")

_CLEAR = 0.25
"""Share of the face's contrast by which a marker's light ring must stand out."""


@dataclass(frozen=True)
class FaceTruth:
    """One face in one image, as the render shows it.

    Attributes
    ----------
    face_id : int
    angle_deg : float
        Between the face's outward normal and the line of sight to its centre.
    visible_corners : int
    contrast : float
        Median white square minus median black square, grey levels (NaN: too few
        squares visible).
    print_seen : bool
        Every finder and every bar cell shows its print.
    """

    face_id: int
    angle_deg: float
    visible_corners: int
    contrast: float
    print_seen: bool

    @property
    def findable(self) -> bool:
        return self.visible_corners >= MIN_VISIBLE_CORNERS and self.angle_deg <= MAX_FINDABLE_DEG

    def miss_cause(self) -> str:
        """Why a findable face was not found (:data:`CAUSES`)."""
        if self.angle_deg > STEEP_DEG:
            return "steep"
        if not self.print_seen:
            return "occluded"
        if not self.contrast >= DIM_LEVELS:
            return "dim"
        return "other"


def camera_centre(T_right_left: RigidTransform | None) -> np.ndarray:
    """The camera's centre in the world (the left camera's frame): the origin for the
    left camera (None), ``-R^T t`` for the right."""
    if T_right_left is None:
        return np.zeros(3)
    return -T_right_left.R.T @ T_right_left.t


def face_truths(
    image: np.ndarray,
    flag: FlagModel,
    T_world_flag: RigidTransform,
    centre_world: np.ndarray,
    face_ids: tuple[int, ...],
    q_true_px: np.ndarray,
    visible: np.ndarray,
) -> list[FaceTruth]:
    """Every face's truth in one image.

    Parameters
    ----------
    image : ndarray of shape (H, W), uint8
    flag : FlagModel
    T_world_flag : RigidTransform
        The true pose.
    centre_world : ndarray of shape (3,), mm
        The camera's centre (:func:`camera_centre`).
    face_ids : tuple of int
        The faces in the order of ``q_true_px`` and ``visible``.
    q_true_px : ndarray of shape (F, M, 2), pixels
        True image points of each face's corners (in the face model's ``grid_ij`` order).
    visible : ndarray of shape (F, M), bool

    Returns
    -------
    list of FaceTruth
    """
    layout = flag.layout
    out = []
    for k, face_id in enumerate(face_ids):
        face = flag.face(face_id)
        c = T_world_flag.apply(face.p_flag.mean(axis=0))
        n = T_world_flag.rotate(face.normal_flag)
        view = centre_world - c
        cos = float(n @ view / np.linalg.norm(view))
        angle = float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
        n_vis = int(np.count_nonzero(visible[k]))
        contrast, seen = float("nan"), False
        q = q_true_px[k]
        ok = np.all(np.isfinite(q), axis=1)
        H = fit_homography(layout.corners_mm(face.grid_ij)[ok], q[ok]) if ok.sum() >= 4 else None
        if H is not None and cos > 0:
            contrast, seen = _print_seen(image, H, face_id, flag, face.grid_ij, visible[k])
        out.append(FaceTruth(face_id, angle, n_vis, contrast, seen))
    return out


def _print_seen(
    image: np.ndarray,
    H: np.ndarray,
    face_id: int,
    flag: FlagModel,
    grid_ij: np.ndarray,
    visible: np.ndarray,
) -> tuple[float, bool]:
    """(contrast, whether the finders and the bar show their print) through the true
    homography ``H`` (face mm -> px)."""
    layout = flag.layout
    s = layout.square_mm
    x0, y0 = layout.board_origin_mm
    # squares whose four corners are visible: (i, j) of their top-left corner
    vis = {(int(i), int(j)) for (i, j), v in zip(grid_ij, visible, strict=True) if v}
    black, white = [], []
    for i, j in vis:
        if {(i + 1, j), (i, j + 1), (i + 1, j + 1)} <= vis:
            # the square between corners (i, j) and (i + 1, j + 1) is square (i + 1, j + 1)
            centre = np.array([[x0 + (i + 1.5) * s, y0 + (j + 1.5) * s]])
            v = float(bilinear(image, apply_homography(H, centre))[0])
            (black if (i + j) % 2 == 0 else white).append(v)
    if not black or not white:
        return float("nan"), False
    lo, hi = float(np.median(black)), float(np.median(white))
    contrast = hi - lo
    if not contrast > 0:
        return contrast, False
    m = layout.module_mm
    unit = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    for f in layout.finder_centres_mm():
        centre = bilinear(image, apply_homography(H, f + 0.8 * m * np.vstack([unit, [0, 0]])))
        ring = bilinear(image, apply_homography(H, f + 2.0 * m * unit))
        outer = bilinear(image, apply_homography(H, f + 3.0 * m * unit))
        if np.isnan(np.r_[centre, ring, outer]).any():
            return contrast, False
        dark = max(centre.max(), outer.max())
        if not ring.min() - dark > _CLEAR * contrast:
            return contrast, False
    cells = layout.bar_cells_mm()
    mid = 0.5 * (cells[:, :2] + cells[:, 2:])
    v = bilinear(image, apply_homography(H, mid))
    if np.isnan(v).any():
        return contrast, False
    dark = v < 0.5 * (lo + hi)
    return contrast, bool(np.array_equal(dark, face_code(face_id)))
