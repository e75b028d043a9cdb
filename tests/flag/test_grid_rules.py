"""The grid-quality rules: equidistance in pixels on short steps, one
uneven corner dropped rather than the face, and a triplet screen that one covered
square does not fool."""

from __future__ import annotations

import cv2
import numpy as np
from flag_scenes import apply_h, face_homography, scene

from probescan.flag.detect import detect_faces
from probescan.flag.grid import QualityLimits, _grid_quality, drop_uneven
from probescan.flag.model import nominal_flag

FLAG = nominal_flag()
LAYOUT = FLAG.layout
GRID = LAYOUT.grid_indices()
P_MM = LAYOUT.corners_mm(GRID)
N = LAYOUT.n_corners


def _grid(px_per_mm: float, noise_px: float, seed: int = 0) -> np.ndarray:
    H = face_homography((400, 300), px_per_mm=px_per_mm, rot_deg=15, tilt_deg=35)
    rng = np.random.default_rng(seed)
    return apply_h(H, P_MM) + rng.normal(0.0, noise_px, (N, 2))


def _quality(q, grid=GRID, p=P_MM, limits=None):
    return _grid_quality(q, grid, p, N, LAYOUT.square_mm, limits or QualityLimits())


def test_short_steps_are_held_to_pixels_not_to_a_share_of_them():
    """A far face (1.4 px per mm: 5 px squares) with 0.06 px of corner noise: its steps
    vary by 2-5 %, which the relative limit alone would call uneven."""
    q = _grid(1.4, 0.06)
    relative_only = QualityLimits(spacing_px=0.0)
    assert not _quality(q, limits=relative_only)[1]
    quality, accepted, reason, _ = _quality(q)
    assert accepted, reason
    # a near face with the same relative spread of its steps is as it was
    near = _grid(5.0, 0.06 * 5.0 / 1.4)
    assert not _quality(near)[1] and "spacing error" in _quality(near)[2]


def test_one_uneven_corner_is_dropped_and_the_face_kept():
    q = _grid(4.0, 0.02)
    bad = 17
    q[bad] += [0.45, -0.35]
    quality, accepted, reason, _ = _quality(q)
    assert not accepted and reason.startswith("spacing error"), reason
    keep = drop_uneven(P_MM, q, GRID, LAYOUT.square_mm, QualityLimits(), max_drop=N // 5)
    assert np.flatnonzero(~keep).tolist() == [bad]
    assert _quality(q[keep], GRID[keep], P_MM[keep])[1]


def test_an_uneven_grid_is_not_made_even_by_dropping():
    """Steps uneven all over (a bent print, a wrong model): the budget runs out and the
    face stays rejected."""
    q = _grid(4.0, 0.02)
    q += 0.5 * np.stack([np.sin(q[:, 1] / 9.0), np.cos(q[:, 0] / 7.0)], 1)
    keep = drop_uneven(P_MM, q, GRID, LAYOUT.square_mm, QualityLimits(), max_drop=N // 5)
    assert np.count_nonzero(~keep) <= N // 5
    quality, accepted, reason, _ = _quality(q[keep], GRID[keep], P_MM[keep])
    assert not accepted, reason


def test_a_square_near_the_origin_under_a_finger_does_not_hide_the_face():
    H = face_homography((500, 400), rot_deg=-10, tilt_deg=20)
    sc = scene([(3, H)], size=(1000, 800), seed=4)
    image = sc.image.copy()
    # the square (2, 2) of the chessboard, of the 3 x 3 nearest the O marker, covered
    x0, y0 = LAYOUT.board_origin_mm
    s = LAYOUT.square_mm
    square = np.array([[2.1, 2.1], [2.9, 2.1], [2.9, 2.9], [2.1, 2.9]])
    blob = apply_h(H, np.array([x0, y0]) + s * square)
    cv2.fillConvexPoly(image, np.round(blob).astype(np.int32), 0.85)  # a bright fingertip
    dets = detect_faces(image, FLAG)
    assert [d.face_id for d in dets] == [3] and dets[0].accepted
    idx = dets[0].grid_ij[:, 1] * LAYOUT.grid_shape[0] + dets[0].grid_ij[:, 0]
    assert np.max(np.linalg.norm(dets[0].q_px - sc.truth[3][idx], axis=1)) < 0.3
