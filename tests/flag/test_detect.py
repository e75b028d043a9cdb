"""Flag faces in one image: ids, corners with their indices, quality, and no wrong answer."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from flag_scenes import apply_h, face_homography, paste_face, scene

from probescan.errors import InputError
from probescan.flag.codes import FACE_IDS, face_code
from probescan.flag.detect import QualityLimits, detect_faces
from probescan.flag.model import nominal_flag

FLAG = nominal_flag()
LAYOUT = FLAG.layout
N = LAYOUT.n_corners


def _check_no_wrong_answer(detections, truth, *, tol_px=0.5):
    """Every detection names a face that is there and gives each corner its true index."""
    for det in detections:
        assert det.face_id in truth, f"face {det.face_id} found but not in the image"
        idx = det.grid_ij[:, 1] * LAYOUT.grid_shape[0] + det.grid_ij[:, 0]
        err = np.linalg.norm(det.q_px - truth[det.face_id][idx], axis=1)
        assert err.max() < tol_px, f"face {det.face_id}: a corner {err.max():.2f} px off"


def _rms_vs_truth(det, truth):
    idx = det.grid_ij[:, 1] * LAYOUT.grid_shape[0] + det.grid_ij[:, 0]
    return float(np.sqrt(np.mean(np.sum((det.q_px - truth[det.face_id][idx]) ** 2, axis=1))))


@pytest.mark.parametrize(
    "face_id,rot_deg,tilt_deg,axis_deg,px_per_mm",
    [
        (1, 0, 0, 0, 5.0),
        (2, 90, 30, 0, 4.0),
        (3, 200, 50, 30, 5.0),
        (4, -45, 60, 90, 6.0),
        (5, 120, 45, 135, 3.5),
        (6, 10, 58, 0, 5.0),
        (7, 180, 40, 60, 7.0),
    ],
)
def test_one_face_in_perspective(face_id, rot_deg, tilt_deg, axis_deg, px_per_mm):
    H = face_homography(
        (700, 520), px_per_mm=px_per_mm, rot_deg=rot_deg, tilt_deg=tilt_deg,
        tilt_axis_deg=axis_deg,
    )  # fmt: skip
    sc = scene([(face_id, H)], size=(1400, 1040), seed=face_id, n_clutter=6)
    dets = detect_faces(sc.image, FLAG)
    _check_no_wrong_answer(dets, sc.truth)
    assert [d.face_id for d in dets] == [face_id]
    det = dets[0]
    assert det.accepted, det.reason
    assert len(det.q_px) == N
    assert sorted(map(tuple, det.grid_ij)) == sorted(map(tuple, LAYOUT.grid_indices()))
    assert _rms_vs_truth(det, sc.truth) <= 0.05
    assert 0.5 < det.quality <= 1.0 and det.homography_rms_px < 0.1
    np.testing.assert_allclose(det.finder_px, sc.finders[face_id], atol=1.0)


def test_three_faces_of_the_prism_in_clutter():
    faces = [
        (2, face_homography((560, 600), rot_deg=5, tilt_deg=50, tilt_axis_deg=90)),
        (3, face_homography((760, 600), rot_deg=5, tilt_deg=5, tilt_axis_deg=90)),
        (4, face_homography((960, 600), rot_deg=5, tilt_deg=-50, tilt_axis_deg=90)),
    ]
    sc = scene(faces, seed=11, n_clutter=12)
    dets = detect_faces(sc.image, FLAG)
    _check_no_wrong_answer(dets, sc.truth)
    assert [d.face_id for d in dets] == [2, 3, 4]
    assert all(d.accepted and len(d.q_px) == N for d in dets)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_no_flag_no_face(seed):
    sc = scene([], seed=seed, n_clutter=15)
    assert detect_faces(sc.image, FLAG) == []
    assert detect_faces(np.zeros((480, 640), np.uint8), FLAG) == []
    assert detect_faces(np.full((480, 640), 65535, np.uint16), FLAG) == []


def test_mirrored_face_is_no_face():
    """A face seen mirrored (a reflection, a print the wrong way) names no face."""
    H = face_homography((500, 400), tilt_deg=20)
    mirror = np.array([[-1.0, 0, 1000 - 1], [0, 1, 0], [0, 0, 1]])
    sc = scene([(3, mirror @ H)], size=(1000, 800), seed=4)
    assert detect_faces(sc.image, FLAG) == []


def test_a_misread_bar_gives_no_face():
    """One bar cell painted over: the bar is no code word, so no face is named (never
    another id); the grid is kept unnamed, with the ids near its word as candidates for
    the stereo tracker to tell by the pose of the other faces."""
    H = face_homography((500, 400), rot_deg=15, tilt_deg=30)
    for face_id in FACE_IDS:
        sc = scene([(face_id, H)], size=(1000, 800), seed=face_id)
        cell = LAYOUT.bar_cells_mm()[3]
        corners = apply_h(H, cell[[0, 1, 2, 1, 2, 3, 0, 3]].reshape(4, 2))
        image = sc.image.copy()
        black = float(np.percentile(image, 1))
        white = float(np.percentile(image, 99))
        code_black = bool(face_code(face_id)[3])
        cv2.fillConvexPoly(image, np.round(corners * 16).astype(np.int32),
                           white if code_black else black, shift=4)  # fmt: skip
        dets = detect_faces(image, FLAG)
        assert not any(d.accepted or d.face_id for d in dets), face_id
        assert len(dets) == 1 and face_id in dets[0].candidates


def test_image_types_give_the_same_corners():
    H = face_homography((400, 300), rot_deg=30, tilt_deg=35)
    sc = scene([(6, H)], size=(800, 600), seed=2, noise=0.005)
    reference = detect_faces(sc.image, FLAG)
    assert [d.face_id for d in reference] == [6]
    variants = [
        np.round(sc.image * 255).astype(np.uint8),
        np.round(sc.image * 65535).astype(np.uint16),
        sc.image.astype(np.float64) * 1000.0,
        np.repeat(np.round(sc.image * 255).astype(np.uint8)[:, :, None], 3, axis=2),
    ]
    for image in variants:
        dets = detect_faces(image, FLAG)
        assert [d.face_id for d in dets] == [6]
        np.testing.assert_allclose(dets[0].q_px, reference[0].q_px, atol=0.02)


def test_bad_arrays_are_input_errors():
    with pytest.raises(InputError, match="image"):
        detect_faces(np.zeros((10, 10, 5)), FLAG)
    with pytest.raises(InputError, match="image"):
        detect_faces(np.zeros(100), FLAG)
    with pytest.raises(InputError, match="too small"):
        detect_faces(np.zeros((8, 8)), FLAG)


def test_bent_grid_is_rejected_with_its_reason():
    """A face whose print is wavy (corners 0.6 px off any homography): found, with the
    right id and indices, but not accepted; the reason names the failed figure."""
    H = face_homography((500, 400), rot_deg=10, tilt_deg=20)
    sc = scene([(5, H)], size=(1000, 800), seed=5)
    yy, xx = np.mgrid[0:800, 0:1000].astype(np.float32)
    dx = 0.8 * np.sin(2 * np.pi * yy / 150.0)
    warped = cv2.remap(sc.image, xx + dx, yy, cv2.INTER_CUBIC)
    dets = detect_faces(warped, FLAG)
    assert [d.face_id for d in dets] == [5]
    assert not dets[0].accepted
    assert "homography RMS" in dets[0].reason or "straightness" in dets[0].reason
    assert dets[0].quality < 0.6


@pytest.mark.parametrize("hidden_from_mm,accepted", [(20.0, True), (16.0, False)])
def test_partly_hidden_face_keeps_only_true_corners(hidden_from_mm, accepted):
    """A finger over half the board: the visible corners keep their indices; 14 of 30
    pass the 40 % share, 9 do not."""
    H = face_homography((500, 400), rot_deg=-20, tilt_deg=25)
    sc = scene([(1, H)], size=(1000, 800), seed=6)
    image = sc.image.copy()
    y0 = hidden_from_mm
    hidden = apply_h(H, np.array([[12.0, y0], [40.0, y0], [40.0, 60.0], [12.0, 60.0]]))
    cv2.fillConvexPoly(image, np.round(hidden).astype(np.int32), 0.35)
    image = cv2.GaussianBlur(image, (0, 0), 0.5)
    dets = detect_faces(image, FLAG)
    _check_no_wrong_answer(dets, sc.truth)
    assert len(dets) == 1 and len(dets[0].q_px) < N
    assert dets[0].accepted == accepted
    if not accepted:
        assert "corners found" in dets[0].reason


def test_strict_limits_reject_and_say_why():
    H = face_homography((500, 400), rot_deg=10, tilt_deg=45)
    sc = scene([(2, H)], size=(1000, 800), seed=8, noise=0.03)
    dets = detect_faces(sc.image, FLAG, limits=QualityLimits(homography_rms_px=0.001))
    assert [d.face_id for d in dets] == [2]
    assert not dets[0].accepted and dets[0].reason.startswith("homography RMS")


def test_two_prints_of_one_face_are_contradictory():
    canvas = np.full((800, 1200), 0.55, np.float32)
    truth = {}
    for cx in (300, 800):
        truth[3], _ = paste_face(canvas, 3, face_homography((cx, 400), rot_deg=10), LAYOUT)
    dets = detect_faces(cv2.GaussianBlur(canvas, (0, 0), 0.7), FLAG)
    assert [d.face_id for d in dets] == [3]
    assert not dets[0].accepted and "2 places" in dets[0].reason


@pytest.mark.slow
def test_random_poses_never_give_a_wrong_answer():
    rng = np.random.default_rng(123)
    found = 0
    for trial in range(60):
        face_id = int(rng.integers(1, 8))
        H = face_homography(
            (rng.uniform(300, 1300), rng.uniform(250, 950)),
            px_per_mm=rng.uniform(3.5, 7.0), rot_deg=rng.uniform(0, 360),
            tilt_deg=rng.uniform(0, 60), tilt_axis_deg=rng.uniform(0, 180),
        )  # fmt: skip
        sc = scene([(face_id, H)], seed=trial, n_clutter=10, blur_px=rng.uniform(0.5, 1.3),
                   noise=rng.uniform(0.005, 0.02))  # fmt: skip
        dets = detect_faces(sc.image, FLAG)
        _check_no_wrong_answer(dets, sc.truth)
        found += any(d.accepted for d in dets)
    assert found >= 57


def test_a_corner_off_its_grid_is_dropped_not_reported():
    """A saddle made by an occluding edge beside a hidden corner lands ~2 px off: the
    homography of the others catches it; a grid bad all over is left to the quality check."""
    from probescan.flag.grid import drop_outliers

    p = LAYOUT.corners_mm()
    H = face_homography((400, 300), rot_deg=20, tilt_deg=40)
    q = apply_h(H, p) + np.random.default_rng(0).normal(0, 0.03, p.shape)
    assert drop_outliers(p, q, LAYOUT.square_mm).all()
    bad = q.copy()
    bad[12] += [1.5, -0.8]
    keep = drop_outliers(p, bad, LAYOUT.square_mm)
    assert not keep[12] and keep.sum() == N - 1
    wavy = q + np.stack([np.sin(q[:, 1] / 7.0), np.cos(q[:, 0] / 5.0)], 1)
    assert drop_outliers(p, wavy, LAYOUT.square_mm).sum() >= N - N // 5


def _thumb_over_y(image, H, *, level=0.62):
    """A skin-coloured blob (shaded like a fingertip) over the face's Y marker, clear of
    the bar and the chessboard's corners."""
    out = image.copy()
    t = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    y_mm = LAYOUT.finder_centres_mm()[2]
    blob = apply_h(H, y_mm + [0.5, 1.6] + np.stack([5.2 * np.cos(t), 4.4 * np.sin(t)], 1))
    mask = np.zeros(image.shape, np.float32)
    cv2.fillConvexPoly(mask, np.round(blob * 16).astype(np.int32), 1.0, shift=4)
    mask = cv2.GaussianBlur(mask, (0, 0), 0.8)
    yy = np.mgrid[0 : image.shape[0], 0 : image.shape[1]][0].astype(np.float32)
    skin = level + 0.06 * np.sin(yy / 9.0)
    return (1 - mask) * out + mask * skin


@pytest.mark.parametrize(
    "face_id,rot_deg,tilt_deg,axis_deg,px_per_mm",
    [(6, 10, 20, 0, 4.5), (2, 130, 45, 60, 5.0), (4, -70, 35, 90, 4.0)],
)
def test_a_face_with_its_y_marker_hidden_is_found_from_o_and_x(
    face_id, rot_deg, tilt_deg, axis_deg, px_per_mm
):
    """The thumb over the Y marker: the face is found from O and X alone, with its id,
    every corner at its index and the hidden marker where the grid puts it."""
    H = face_homography(
        (600, 450), px_per_mm=px_per_mm, rot_deg=rot_deg, tilt_deg=tilt_deg,
        tilt_axis_deg=axis_deg,
    )  # fmt: skip
    sc = scene([(face_id, H)], size=(1200, 900), seed=20 + face_id, n_clutter=6)
    image = _thumb_over_y(sc.image, H)
    dets = detect_faces(image, FLAG)
    _check_no_wrong_answer(dets, sc.truth)
    assert [d.face_id for d in dets] == [face_id]
    det = dets[0]
    assert det.accepted and len(det.q_px) == N, det.reason
    assert _rms_vs_truth(det, sc.truth) <= 0.05
    np.testing.assert_allclose(det.finder_px, sc.finders[face_id], atol=1.5)


def test_y_marker_hidden_and_a_misread_bar_gives_no_face():
    """O and X alone never name a face whose bar is no code word."""
    H = face_homography((600, 450), rot_deg=15, tilt_deg=30)
    for face_id in (1, 5):
        sc = scene([(face_id, H)], size=(1200, 900), seed=face_id)
        image = _thumb_over_y(sc.image, H)
        assert [d.face_id for d in detect_faces(image, FLAG)] == [face_id]
        cell = LAYOUT.bar_cells_mm()[2]
        corners = apply_h(H, cell[[0, 1, 2, 1, 2, 3, 0, 3]].reshape(4, 2))
        value = float(np.percentile(image, 99 if face_code(face_id)[2] else 1))
        cv2.fillConvexPoly(image, np.round(corners * 16).astype(np.int32), value, shift=4)
        dets = detect_faces(image, FLAG)
        assert not any(d.accepted or d.face_id for d in dets), face_id
        assert len(dets) == 1 and face_id in dets[0].candidates


def test_o_and_x_without_enough_of_their_face_give_nothing():
    """O and X seen but the rest doubtful: a face seen mirrored, a face whose lower
    chessboard is hidden too (15 of 30 corners: below the share asked of a face from two
    markers, though enough with all three) and a print of O, X and the chessboard
    without its bar give no face."""
    H = face_homography((600, 450), rot_deg=10, tilt_deg=20)
    mirror = np.array([[-1.0, 0, 1200 - 1], [0, 1, 0], [0, 0, 1]])
    sc = scene([(4, mirror @ H)], size=(1200, 900), seed=31, n_clutter=6)
    assert detect_faces(_thumb_over_y(sc.image, mirror @ H), FLAG) == []
    sc = scene([(4, H)], size=(1200, 900), seed=32, n_clutter=6)
    image = _thumb_over_y(sc.image, H)
    lower = apply_h(H, np.array([[5.0, 22.5], [31.0, 22.5], [31.0, 46.0], [5.0, 46.0]]))
    half_hidden = image.copy()
    cv2.fillConvexPoly(half_hidden, np.round(lower * 16).astype(np.int32), 0.62, shift=4)
    assert detect_faces(half_hidden, FLAG) == []
    lenient = detect_faces(half_hidden, FLAG, limits=QualityLimits(min_corner_fraction_pair=0.3))
    assert [(d.face_id, len(d.q_px)) for d in lenient] == [(4, 15)]
    bar = LAYOUT.bar_cells_mm()
    x0, y0, x1, y1 = bar[:, 0].min(), bar[:, 1].min(), bar[:, 2].max(), bar[:, 3].max()
    strip = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    no_bar = image.copy()
    white = float(np.percentile(image, 99))
    cv2.fillConvexPoly(no_bar, np.round(apply_h(H, strip) * 16).astype(np.int32), white, shift=4)
    assert detect_faces(no_bar, FLAG) == []


def test_share_of_corners_found():
    """A face with its lower corners under a finger: accepted with half of its corners
    (QualityLimits.min_corner_fraction 0.5), rejected with a stricter share, and each
    corner at its true index either way."""
    H = face_homography((500, 400), rot_deg=-10, tilt_deg=25)
    sc = scene([(3, H)], size=(1000, 800), seed=9)
    image = sc.image.copy()
    # Rows j = 3-5 (y 24.4-32.0 mm) hidden, rows 0-2 seen: 15 of 30 corners; the bar
    # (x < 4.4 mm) and the three markers stay visible.
    hidden = apply_h(H, np.array([[7.0, 22.5], [40.0, 22.5], [40.0, 35.9], [7.0, 35.9]]))
    cv2.fillConvexPoly(image, np.round(hidden * 16).astype(np.int32), 0.62, shift=4)
    dets = detect_faces(image, FLAG)
    _check_no_wrong_answer(dets, sc.truth)
    assert [d.face_id for d in dets] == [3]
    assert len(dets[0].q_px) == 15 and dets[0].accepted, dets[0].reason
    strict = detect_faces(image, FLAG, limits=QualityLimits(min_corner_fraction=0.6))
    assert not strict[0].accepted and "15 of 30 corners found" in strict[0].reason
