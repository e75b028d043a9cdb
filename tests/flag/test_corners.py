"""Sub-pixel corners: the saddle-model fit against the truth of rendered faces and against
OpenCV's cornerSubPix on real chessboard photographs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from flag_scenes import apply_h, face_homography, scene

from probescan.camera.detection import refine_corners
from probescan.flag.corners import (
    bilinear,
    coarse_corners,
    fine_corners,
    grid_steps,
    saddle_polarity,
)
from probescan.flag.layout import FaceLayout

LAYOUT = FaceLayout()


def _steps_from_h(H):
    p = LAYOUT.corners_mm()
    h = 0.5 * LAYOUT.square_mm
    e_x = apply_h(H, p + [h, 0]) - apply_h(H, p - [h, 0])
    e_y = apply_h(H, p + [0, h]) - apply_h(H, p - [0, h])
    return e_x, e_y


def _rms(a, b):
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


def test_bilinear_uses_pixel_centre_origin():
    yy, xx = np.mgrid[0:20, 0:30].astype(np.float32)
    q = np.array([[0.0, 0.0], [3.25, 7.5], [28.9, 18.1]])
    np.testing.assert_allclose(bilinear(xx, q), q[:, 0], atol=1e-5)
    np.testing.assert_allclose(bilinear(yy, q), q[:, 1], atol=1e-5)
    assert np.isnan(bilinear(xx, np.array([[-0.6, 3.0], [np.nan, 1.0]]))).all()


@pytest.mark.parametrize(
    "tilt_deg,blur_px,noise",
    [(0, 0.7, 0.01), (35, 0.9, 0.01), (55, 0.6, 0.015), (60, 1.2, 0.01)],
)
def test_model_fit_beats_cornersubpix_on_rendered_faces(tilt_deg, blur_px, noise):
    """Rendered truth: warped artwork + blur + noise; same seeds for both refiners."""
    H = face_homography((800, 600), rot_deg=25, tilt_deg=tilt_deg, tilt_axis_deg=40)
    sc = scene([(2, H)], seed=tilt_deg, blur_px=blur_px, noise=noise, size=(1600, 1200))
    truth = sc.truth[2]
    rng = np.random.default_rng(7)
    seeds = truth + rng.uniform(-1.5, 1.5, truth.shape)
    e_x, e_y = _steps_from_h(H)
    half = int(round(0.35 * np.min(np.linalg.norm(np.c_[e_x, e_y].reshape(-1, 2), axis=1))))
    coarse = coarse_corners(sc.image, seeds, half)
    fine, fitted = fine_corners(sc.image, coarse, e_x, e_y)
    assert fitted.all()
    ours, opencv = _rms(fine, truth), _rms(coarse, truth)
    assert ours <= 0.05
    assert ours < opencv


def test_polarity_follows_the_grid_index():
    H = face_homography((400, 300), rot_deg=-30, tilt_deg=40)
    sc = scene([(4, H)], size=(800, 600), seed=1)
    e_x, e_y = _steps_from_h(H)
    polarity, contrast = saddle_polarity(sc.image, sc.truth[4], e_x, e_y)
    dark_main = LAYOUT.grid_indices().sum(axis=1) % 2 == 0
    assert np.array_equal(polarity < 0, dark_main)
    assert contrast.min() > 3.0
    # Off the corners (half a square along the grid: on an edge) the contrast is gone.
    _, off = saddle_polarity(sc.image, sc.truth[4] + 0.5 * e_x, e_x, e_y)
    assert np.median(off) < 1.0


def test_grid_steps_from_neighbours():
    ij = LAYOUT.grid_indices()
    q = ij * [10.0, 12.0] + [5.0, 3.0]
    e_x, e_y = grid_steps(q, ij)
    np.testing.assert_allclose(e_x, np.tile([10.0, 0.0], (len(q), 1)))
    np.testing.assert_allclose(e_y, np.tile([0.0, 12.0], (len(q), 1)))


def _neighbour_residuals(q, ij):
    """Distance of each corner to where the homography of its grid neighbours (within two
    rows and columns, itself left out) puts it: a truth-free measure of corner noise."""
    out = np.empty(len(q))
    for k, (i, j) in enumerate(ij):
        near = (np.abs(ij - [i, j]).max(axis=1) <= 2) & (np.arange(len(q)) != k)
        H, _ = cv2.findHomography(ij[near].astype(np.float64), q[near], 0)
        out[k] = np.linalg.norm(apply_h(H, np.array([[i, j]], float))[0] - q[k])
    return out


def _subpix(grey8, q, half):
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 1e-3)
    seed = q.astype(np.float32).reshape(-1, 1, 2)
    return cv2.cornerSubPix(grey8, seed, (half, half), (-1, -1), crit).reshape(-1, 2)


def _board_render(H, rng, *, size=(640, 512), ss=4, blur_px=0.6, noise=5.0, jpeg=60):
    """A 9 x 6 chessboard (inner corners at integer board coordinates) seen through H,
    supersampled, blurred, with noise and JPEG as the real 640 x 512 set; and its truth."""
    w, h = size
    x = (np.arange(w * ss) + 0.5) / ss - 0.5
    y = (np.arange(h * ss) + 0.5) / ss - 0.5
    X, Y = np.meshgrid(x, y)
    Hi = np.linalg.inv(H)
    d = Hi[2, 0] * X + Hi[2, 1] * Y + Hi[2, 2]
    u = (Hi[0, 0] * X + Hi[0, 1] * Y + Hi[0, 2]) / d
    v = (Hi[1, 0] * X + Hi[1, 1] * Y + Hi[1, 2]) / d
    inside = (u >= -1) & (u < 9) & (v >= -1) & (v < 6)
    img = np.where(inside & ((np.floor(u) + np.floor(v)) % 2 == 0), 60.0, 170.0)
    img = cv2.GaussianBlur(img.astype(np.float32), (0, 0), blur_px * ss)
    img = img.reshape(h, ss, w, ss).mean(axis=(1, 3)) + rng.normal(0, noise, (h, w))
    _, buf = cv2.imencode(".jpg", np.clip(np.round(img), 0, 255).astype(np.uint8),
                          [cv2.IMWRITE_JPEG_QUALITY, jpeg])  # fmt: skip
    ij = np.stack(np.meshgrid(np.arange(9), np.arange(6)), -1).reshape(-1, 2)
    t = np.c_[ij, np.ones(len(ij))] @ H.T
    return cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE), t[:, :2] / t[:, 2:], ij


def test_cornersubpix_agreement_is_bounded_by_its_own_error():
    """Why "agree with cornerSubPix within 0.05 px" is no accuracy figure:
    on renders made like the real 640 x 512 set (squares of ~21 px, blur 0.6 px, noise
    5 DN, JPEG; with these, ours against cornerSubPix 11 x 11 and cornerSubPix 7 x 7
    against 11 x 11 differ as on the real images, 0.09 px), cornerSubPix is itself
    ~0.1 px from the truth and ours ~0.03, so an accurate refiner cannot agree with it
    to 0.05 px."""
    rng = np.random.default_rng(1)
    ours, sub11, sub7, truth = [], [], [], []
    for _ in range(3):
        a, b, g = np.radians(rng.uniform(-35, 35, 3) * [1, 1, 0.6])
        Rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
        Ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
        Rz = np.array([[np.cos(g), -np.sin(g), 0], [np.sin(g), np.cos(g), 0], [0, 0, 1]])
        R = Rx @ Ry @ Rz
        sq, f = rng.uniform(18, 24), 700.0
        K = np.array([[f, 0, 320], [0, f, 256], [0, 0, 1]])
        t = np.array([0.0, 0.0, f]) - R @ [4 * sq, 2.5 * sq, 0]
        H = K @ np.c_[R[:, 0] * sq, R[:, 1] * sq, t]
        image, q_true, ij = _board_render(H / H[2, 2], rng)
        found, q = cv2.findChessboardCorners(image, (9, 6))
        assert found
        q = q.reshape(-1, 2).astype(np.float64)
        if np.linalg.norm(q[0] - q_true[0]) > np.linalg.norm(q[-1] - q_true[0]):
            q = q[::-1]
        assert np.abs(q - q_true).max() < 2.0
        grey = image.astype(np.float32)
        e_x, e_y = grid_steps(q, ij)
        fine, fitted = fine_corners(grey, coarse_corners(grey, q, 5), e_x, e_y)
        assert fitted.all()
        ours.append(fine)
        sub11.append(_subpix(image, q, 5))
        sub7.append(_subpix(image, q, 3))
        truth.append(q_true)
    ours, sub11, sub7, truth = map(np.concatenate, (ours, sub11, sub7, truth))
    med = lambda a, b: float(np.median(np.linalg.norm(a - b, axis=1)))  # noqa: E731
    assert med(ours, truth) < 0.045
    assert med(sub11, truth) > 2 * med(ours, truth)
    assert med(sub7, sub11) > 0.05  # cornerSubPix against itself: the same level
    assert med(ours, sub11) > 0.05  # ... as the disagreement, made by its error


@pytest.mark.real_data
def test_refined_corners_on_real_chessboards(real_data_dir):
    """Seeded from OpenCV's coarse corners on the real 640x512 stereo set.

    Ours and cornerSubPix (11 x 11, the set's reference) agree without bias (a pixel-
    convention slip would show as ~0.5 px); their median disagreement is 0.096 px (0.085
    with cornerSubPix's window at 15 x 15, nearest our fit's disc), at the level of
    cornerSubPix against itself with another window (7 x 7: 0.078 px), so a
    0.05 px median is not reached; the renders of the test above show why (cornerSubPix's
    own error). Ours is the more self-consistent: it moves 0.017 px with a smaller fit
    disc, and fits the neighbours' homography better."""
    folder = real_data_dir / "stereo-chessboard-640x512"
    names = ["left01", "left07", "left13", "left19", "right04", "right10", "right16", "right25"]
    cols, rows = 9, 6
    ij = np.stack(np.meshgrid(np.arange(cols), np.arange(rows)), -1).reshape(-1, 2)
    diffs, diffs15, moves, ours_res, opencv_res = [], [], [], [], []
    for name in names:
        grey8 = cv2.imread(str(folder / f"{name}.jpg"), cv2.IMREAD_GRAYSCALE)
        assert grey8 is not None, name
        found, q = cv2.findChessboardCorners(grey8, (cols, rows))
        assert found, name
        q = q.reshape(-1, 2).astype(np.float64)
        reference = cv2.cornerSubPix(
            grey8, q.astype(np.float32).reshape(-1, 1, 2), (5, 5), (-1, -1),
            (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 1e-3),
        ).reshape(-1, 2).astype(np.float64)  # fmt: skip
        grey = grey8.astype(np.float32)
        e_x, e_y = grid_steps(q, ij)
        ours, fitted = fine_corners(grey, coarse_corners(grey, q, 5), e_x, e_y)
        assert fitted.all(), name
        diffs.append(ours - reference)
        # the window nearest our fit's disc (0.35 squares of ~21 px: 7 px radius)
        diffs15.append(ours - _subpix(grey8, q, 7))
        # our fit with a smaller disc (0.25 squares) moves far less than cornerSubPix
        # does between its 7 x 7 and 11 x 11 windows
        spacing = np.minimum(np.linalg.norm(e_x, axis=1), np.linalg.norm(e_y, axis=1))
        small, _ = refine_corners(grey, coarse_corners(grey, q, 5), e_x, e_y, 0.25 * spacing)
        moves.append((np.linalg.norm(small - ours, axis=1),
                      np.linalg.norm(_subpix(grey8, q, 3) - reference, axis=1)))  # fmt: skip
        ours_res.append(_neighbour_residuals(ours, ij))
        opencv_res.append(_neighbour_residuals(reference, ij))
    diffs = np.concatenate(diffs)
    assert np.all(np.abs(diffs.mean(axis=0)) <= 0.02)
    assert np.median(np.linalg.norm(diffs, axis=1)) <= 0.12  # 0.096 measured
    assert np.median(np.linalg.norm(np.concatenate(diffs15), axis=1)) <= 0.10  # 0.085
    ours_move = np.median(np.concatenate([m[0] for m in moves]))
    subpix_move = np.median(np.concatenate([m[1] for m in moves]))
    assert ours_move < 0.03 and subpix_move > 2 * ours_move  # 0.017 and 0.078
    rms = lambda r: float(np.sqrt(np.mean(np.concatenate(r) ** 2)))  # noqa: E731
    assert rms(ours_res) < rms(opencv_res)
