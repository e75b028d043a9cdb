"""Boards in the virtual rig: rendered corners agree with the ground truth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import trimesh

from probescan.camera.boards import CharucoSpec, ChessboardSpec
from probescan.errors import ProbescanError
from probescan.geometry.transform import RigidTransform
from probescan.sim.boards import (
    DEFAULT_WARP,
    PAPER_BOARD,
    BoardWarp,
    board_deviation_mm,
    board_object,
    board_points_world,
    board_poses_handheld,
    board_room,
    chessboard_albedo,
    pattern_extent_mm,
    render_board_view,
)
from probescan.sim.materials import Lighting, Material, SceneObject
from probescan.sim.rig import paper_rig

CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-4)


@pytest.fixture(scope="module")
def rig2():
    return paper_rig(binning=2.0)


@pytest.fixture(scope="module")
def poses(rig2):
    return board_poses_handheld(rig2, PAPER_BOARD, 18, seed=7)


def _detect(image, spec):
    ok, c = cv2.findChessboardCorners(image, (spec.cols, spec.rows))
    assert ok, "chessboard not found in the render"
    return cv2.cornerSubPix(image, c, (11, 11), (-1, -1), CRITERIA).reshape(-1, 2)


def _match_order(found, truth):
    # OpenCV may number the corners from either end; compare in the order that fits
    if np.linalg.norm(found[0] - truth[0]) > np.linalg.norm(found[-1] - truth[0]):
        return found[::-1]
    return found


def test_rendered_corners_match_ground_truth(rig2, poses):
    errors = []
    for k in (0, 5, 10):
        view = render_board_view(rig2, PAPER_BOARD, poses[k], seed=k, noise_scale=0.5)
        assert view.visible_left.all() and view.visible_right.all()
        for image, truth in ((view.left, view.q_left_true_px), (view.right, view.q_right_true_px)):
            errors.append(_match_order(_detect(image, PAPER_BOARD), truth) - truth)
    e = np.concatenate(errors)
    rms = np.sqrt(np.mean(np.sum(e**2, axis=1)))
    assert rms < 0.1, f"corner RMS {rms:.3f} px against the true projection"
    # a pixel-centre convention error would show as a common shift of ~0.5 px
    assert np.all(np.abs(e.mean(axis=0)) < 0.03), f"mean offset {e.mean(axis=0)} px"


def test_charuco_render_detected_at_true_corners(rig2):
    spec = CharucoSpec(cols=9, rows=7, square_mm=20.0, marker_mm=15.0)
    T = RigidTransform.from_rt([0.25, -0.2, 0.05, -75.0, -50.0, 690.0], "world", "board")
    view = render_board_view(rig2, spec, T, seed=1, noise_scale=0.5)
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_5X5_1000)
    board = cv2.aruco.CharucoBoard(
        (spec.cols, spec.rows), spec.square_mm, spec.marker_mm, dictionary
    )
    detector = cv2.aruco.CharucoDetector(board)
    corners, ids, _, marker_ids = detector.detectBoard(view.left)
    assert ids is not None and len(ids) >= 0.9 * spec.n_corners
    assert len(marker_ids) == len(board.getIds())
    ids = ids.ravel()
    e = corners.reshape(-1, 2) - view.q_left_true_px[ids]
    assert np.sqrt(np.mean(np.sum(e**2, axis=1))) < 0.15


def test_handheld_poses_fill_the_working_volume(rig2, poses):
    centre = rig2.rig_centre_world
    w, h = rig2.left.camera.image_size
    obj = PAPER_BOARD.object_points()
    tilts, dists = [], []
    near_corner = np.zeros((2, 4), bool)
    for T in poses:
        c = T.apply(obj.mean(axis=0))
        dists.append(np.linalg.norm(c - centre))
        normal = T.rotate([0.0, 0.0, 1.0])
        tilts.append(np.degrees(np.arccos(normal @ (c - centre) / np.linalg.norm(c - centre))))
        for k, cam in enumerate(rig2.cameras):
            q = cam.camera.project(cam.T_world_cam.inverse().apply(T.apply(obj)))
            assert np.all((q >= 0) & (q <= [w - 1, h - 1])), "a corner fell outside an image"
            for j, (cx, cy) in enumerate([(0, 0), (w, 0), (0, h), (w, h)]):
                near_corner[k, j] |= np.any(np.hypot(q[:, 0] - cx, q[:, 1] - cy) < 0.25 * w)
    assert 550 <= min(dists) and max(dists) <= 850
    assert max(dists) - min(dists) > 150
    assert 25 < max(tilts) < 60
    assert near_corner.all(), f"image corners not reached: {near_corner}"


def test_pose_generator_refuses_an_impossible_board(rig2):
    huge = ChessboardSpec(cols=30, rows=20, square_mm=30.0)
    with pytest.raises(ProbescanError, match="no hand-held pose"):
        board_poses_handheld(rig2, huge, 1, seed=0)


def test_chessboard_albedo_layout():
    spec = ChessboardSpec(cols=3, rows=2, square_mm=10.0)
    xy = np.array([[-5.0, -5.0], [5.0, -5.0], [-5.0, 5.0], [5.0, 5.0], [25.0, 15.0], [35.0, 5.0]])
    # outer top-left square black, alternating; beyond the 4x3 squares: paper
    assert chessboard_albedo(spec, xy, ink=0.0, paper=1.0).tolist() == [0, 1, 1, 0, 1, 1]


def test_occluded_corners_are_not_visible(rig2):
    T = RigidTransform(np.eye(3), [-80.0, -60.0, 700.0], "world", "board")
    blocker = SceneObject(
        trimesh.creation.box(extents=(30.0, 30.0, 5.0)),
        RigidTransform(np.eye(3), [-80.0, -60.0, 600.0], "world", "obj"),
        Material(albedo=0.3),
    )
    view = render_board_view(rig2, PAPER_BOARD, T, seed=0, noise_scale=0.0, extra_objects=[blocker])
    assert not view.visible_left[0]
    assert view.visible_left[-1]
    assert board_object(PAPER_BOARD, T).mesh.is_watertight


def test_warp_is_a_smooth_bow_of_the_given_flatness():
    x0, x1, y0, y1 = pattern_extent_mm(PAPER_BOARD)
    gx, gy = np.meshgrid(np.linspace(x0, x1, 241), np.linspace(y0, y1, 181))
    grid = np.stack([gx.ravel(), gy.ravel()], axis=1)
    for warp in (DEFAULT_WARP, BoardWarp(0.2, seed=3)):
        z = board_deviation_mm(PAPER_BOARD, grid, warp)
        assert z.max() - z.min() == pytest.approx(warp.peak_to_valley_mm, rel=1e-3)
        # the best-fitting plane through the inner corners is the nominal board plane
        corners = PAPER_BOARD.object_points()[:, :2]
        zc = board_deviation_mm(PAPER_BOARD, corners, warp)
        plane, *_ = np.linalg.lstsq(np.c_[np.ones(len(corners)), corners], zc, rcond=None)
        assert np.abs(plane).max() < 1e-12
        # low order: a quadratic surface, its second differences constant along x
        row = board_deviation_mm(PAPER_BOARD, np.c_[np.linspace(0, 150, 7), np.full(7, 40.0)], warp)
        assert np.ptp(np.diff(row, 2)) < 1e-12
    one, two = (board_deviation_mm(PAPER_BOARD, grid, BoardWarp(seed=k)) for k in (0, 1))
    assert not np.allclose(one, two)
    assert np.all(board_deviation_mm(PAPER_BOARD, grid, BoardWarp(0.0)) == 0)
    with pytest.raises(ValueError, match="peak-to-valley"):
        BoardWarp(-0.1)


def test_rendered_geometry_passes_through_the_true_corners(rig2, poses):
    T = poses[0]
    warp = BoardWarp(0.5, seed=2)
    board = board_object(PAPER_BOARD, T, warp=warp)
    assert board.mesh.is_watertight and board.mesh.is_winding_consistent
    p_true = board_points_world(PAPER_BOARD, T, warp)
    v_world = T.apply(board.mesh.vertices)
    gap = np.min(np.linalg.norm(v_world[None] - p_true[:, None], axis=2), axis=1)
    assert gap.max() < 1e-9, "every true corner is a vertex of the rendered surface"
    # and the nominal flat corners are not on it: the warp is in the geometry
    off = board_points_world(PAPER_BOARD, T, None) - p_true
    assert np.linalg.norm(off, axis=1).max() > 0.25 * warp.peak_to_valley_mm
    # the print stays where the (x, y) of the board frame says: only z moves
    assert np.allclose(T.inverse().apply(p_true)[:, :2], PAPER_BOARD.object_points()[:, :2])


def test_view_truth_includes_the_warp(rig2, poses):
    # a strongly warped board (1 mm), seen obliquely: the detected corners follow the
    # warped truth, not the flat board's projection
    warp = BoardWarp(1.0, seed=4)
    T = poses[5]
    view = render_board_view(
        rig2, PAPER_BOARD, T, seed=3, noise_scale=0.5, warp=warp, clutter=False
    )
    assert np.allclose(view.p_world_true, board_points_world(PAPER_BOARD, T, warp))
    cam = rig2.left
    q_flat = cam.camera.project(
        cam.T_world_cam.inverse().apply(T.apply(PAPER_BOARD.object_points()))
    )
    found = _match_order(_detect(view.left, PAPER_BOARD), view.q_left_true_px)
    rms_true = np.sqrt(np.mean(np.sum((found - view.q_left_true_px) ** 2, axis=1)))
    rms_flat = np.sqrt(np.mean(np.sum((found - q_flat) ** 2, axis=1)))
    assert rms_true < 0.1
    assert rms_flat > 2 * rms_true, f"flat {rms_flat:.3f} px, warped truth {rms_true:.3f} px"


def test_board_alone_in_a_void_is_still_available(rig2, poses):
    view = render_board_view(
        rig2,
        PAPER_BOARD,
        poses[3],
        seed=0,
        noise_scale=0.0,
        clutter=False,
        warp=None,
        lighting=Lighting(),
    )
    assert np.allclose(view.p_world_true, poses[3].apply(PAPER_BOARD.object_points()))
    # outside the board the image is the dark room's background level
    assert np.median(view.left[:20, :20]) < 10 or np.median(view.left[-20:, -20:]) < 10


def test_views_in_a_room_rendered_once_are_the_full_renders():
    rig4 = paper_rig(binning=4.0)
    pose = board_poses_handheld(rig4, PAPER_BOARD, 1, seed=3)[0]
    room = board_room(rig4)
    full = render_board_view(rig4, PAPER_BOARD, pose, seed=5, noise_scale=0.0)
    fast = render_board_view(rig4, PAPER_BOARD, pose, seed=5, noise_scale=0.0, room=room)
    for a, b in ((full.left, fast.left), (full.right, fast.right)):
        d = a.astype(float) - b.astype(float)
        # the sub-pixel samples differ where traced again (edges: two estimates of a
        # pixel's integral, of 36 samples each), the scene (board, room, the board's
        # shadow on the wall) does not: no bias, no region that differs
        assert np.median(np.abs(d)) == 0 and abs(d.mean()) < 0.05
        assert np.mean(np.abs(d) > 3) < 0.05
        blur = cv2.blur(d, (15, 15))  # a missing shadow or patch would stand out
        assert np.abs(blur).max() < 2
    assert np.array_equal(full.visible_left, fast.visible_left)
    assert np.array_equal(full.q_right_true_px, fast.q_right_true_px)
    # the same noise streams: a noisy view differs from its noiseless one as the full does
    noisy = render_board_view(rig4, PAPER_BOARD, pose, seed=5, room=room)
    assert 0.5 < np.std(noisy.left.astype(float) - fast.left) < 5
