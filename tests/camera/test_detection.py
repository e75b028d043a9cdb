"""Board detection: accuracy against rendered boards, corner order, ChArUco, inputs.

The renderer here is deliberately simple and exact: every sub-pixel sample's ray is
unprojected through the camera's own distortion and intersected with the board plane,
the chessboard colour is looked up analytically, and the pixel is the box mean of its
samples (then a little Gaussian blur and noise). The true corners are the projections
of the board's corners by the same camera, so any bias of the detector, including a
half-pixel convention error, shows as an error against them.
test_calibration.py imports these helpers.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from probescan.camera.boards import CharucoSpec, ChessboardSpec
from probescan.camera.detection import BoardDetection, charuco_board, detect_board
from probescan.camera.model import Camera
from probescan.errors import InputError
from probescan.geometry.transform import RigidTransform

SUPERSAMPLE = 3  # samples per pixel side everywhere
SUPERSAMPLE_EDGES = 16  # and where the board's colour changes within reach of a pixel
BLACK, WHITE, BACKGROUND = 25.0, 215.0, 120.0
_SUBPIX = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
_LEVELS = np.array([BACKGROUND, WHITE, BLACK])
_UNDISTORT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)


def make_camera(w: int = 640, h: int = 480, f: float = 600.0) -> Camera:
    K = [[f, 0, w / 2 - 0.5 + 3.2], [0, f * 1.002, h / 2 - 0.5 - 2.7], [0, 0, 1]]
    return Camera(K, [-0.12, 0.08, 0.0007, -0.0004, 0.0], (w, h))


def _rays(camera: Camera, q_px: np.ndarray) -> np.ndarray:
    x = cv2.undistortPoints(
        q_px.reshape(-1, 1, 2), camera.K, camera.dist, None, None, None, _UNDISTORT
    ).reshape(-1, 2)
    return np.concatenate([x, np.ones((x.shape[0], 1))], axis=1)


def _sample_grid(w: int, h: int, s: int) -> np.ndarray:
    xs = (np.arange(w * s) + 0.5) / s - 0.5
    ys = (np.arange(h * s) + 0.5) / s - 0.5
    gx, gy = np.meshgrid(xs, ys)
    return np.stack([gx, gy], axis=-1).reshape(-1, 2)


@functools.lru_cache(maxsize=4)
def _base_rays(camera: Camera) -> np.ndarray:
    w, h = camera.image_size
    return _rays(camera, _sample_grid(w, h, SUPERSAMPLE))


def _labels(rays: np.ndarray, T_cam_board: RigidTransform, spec: ChessboardSpec) -> np.ndarray:
    """0 background, 1 white, 2 black for each ray (N, 3) against the board plane."""
    R, t = T_cam_board.R, T_cam_board.t
    n = R[:, 2]
    x, y, z = rays[:, 0], rays[:, 1], rays[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = (n @ t) / (x * n[0] + y * n[1] + z * n[2])
    # Board coordinates R^T (p - t), written out: (N, 3) @ (3, 3) is slow in some BLAS.
    px, py, pz = x * depth - t[0], y * depth - t[1], z * depth - t[2]
    u = (px * R[0, 0] + py * R[1, 0] + pz * R[2, 0]) / spec.square_mm
    v = (px * R[0, 1] + py * R[1, 1] + pz * R[2, 1]) / spec.square_mm
    front = depth > 0
    on_squares = (u >= -1) & (u < spec.cols) & (v >= -1) & (v < spec.rows) & front
    on_border = (u >= -2) & (u < spec.cols + 1) & (v >= -2) & (v < spec.rows + 1) & front
    black = ((np.floor(u) + np.floor(v)) % 2 == 0) & on_squares
    return np.where(black, 2, np.where(on_border, 1, 0))


def board_pose(rx_deg: float, ry_deg: float, rz_deg: float, t_mm) -> RigidTransform:
    """T_cam_board from Euler angles (deg) and the board origin in the camera frame."""
    R = Rotation.from_euler("xyz", [rx_deg, ry_deg, rz_deg], degrees=True).as_matrix()
    return RigidTransform(R, t_mm, "cam", "board")


def render_chessboard(
    camera: Camera,
    T_cam_board: RigidTransform,
    spec: ChessboardSpec,
    *,
    rng: np.random.Generator,
    blur_px: float = 0.6,
    noise: float = 2.0,
) -> tuple[np.ndarray, np.ndarray]:
    """A chessboard with a one-square white border, (h, w) uint8, and its true corners (N, 2).

    Each pixel is the mean of its sub-pixel samples: 3x3 everywhere, 16x16 where the
    colour changes near it (a regular 3x3 grid alone would put an axis-aligned edge up
    to 1/6 px off).
    """
    w, h = camera.image_size
    s = SUPERSAMPLE
    lab = _labels(_base_rays(camera), T_cam_board, spec).reshape(h * s, w * s)
    mark = np.zeros(lab.shape, bool)
    dx = lab[:, 1:] != lab[:, :-1]
    dy = lab[1:] != lab[:-1]
    mark[:, 1:] |= dx
    mark[:, :-1] |= dx
    mark[1:] |= dy
    mark[:-1] |= dy
    img = _LEVELS[lab].reshape(h, s, w, s).mean(axis=(1, 3))
    edge = mark.reshape(h, s, w, s).any(axis=(1, 3))
    rows, cols = np.nonzero(edge)
    k = SUPERSAMPLE_EDGES
    sub = (np.arange(k) + 0.5) / k - 0.5
    ox, oy = np.meshgrid(sub, sub)
    q = np.stack([cols[:, None] + ox.ravel(), rows[:, None] + oy.ravel()], axis=-1)
    lab_fine = _labels(_rays(camera, q.reshape(-1, 2)), T_cam_board, spec)
    img[rows, cols] = _LEVELS[lab_fine].reshape(-1, k * k).mean(axis=1)
    if blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_px)
    img = img + rng.normal(0.0, noise, img.shape)
    q_true = camera.project(T_cam_board.apply(spec.object_points()))
    return np.clip(np.round(img), 0, 255).astype(np.uint8), q_true


def render_charuco(
    spec: CharucoSpec,
    H_img_tex: np.ndarray,
    size: tuple[int, int],
    px_per_square: int,
    *,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """A ChArUco board from board.generateImage warped by a homography (texture -> image).

    Returns the image (h, w) uint8 and the true inner corners (n, 2) in ChArUco id order.
    """
    board = charuco_board(spec)
    s = SUPERSAMPLE
    tex_size = (spec.cols * px_per_square, spec.rows * px_per_square)
    tex = board.generateImage(tex_size, marginSize=0, borderBits=1)
    # Texture pixel centres at integers; image super-samples at ((i + 0.5) / s - 0.5).
    to_ss = np.array([[s, 0, 0.5 * (s - 1)], [0, s, 0.5 * (s - 1)], [0, 0, 1.0]])
    big = cv2.warpPerspective(
        tex,
        to_ss @ H_img_tex,
        (size[0] * s, size[1] * s),
        flags=cv2.INTER_LINEAR,
        borderValue=255,
    ).astype(np.float64)
    img = cv2.resize(big, size, interpolation=cv2.INTER_AREA)
    img = cv2.GaussianBlur(img, (0, 0), 0.6) + rng.normal(0.0, 2.0, img.shape)
    i = np.arange(spec.n_corners)
    corners_tex = np.stack(
        [
            (i % spec.inner_cols + 1) * px_per_square - 0.5,
            (i // spec.inner_cols + 1) * px_per_square - 0.5,
        ],
        axis=1,
    )
    q = cv2.perspectiveTransform(corners_tex.reshape(-1, 1, 2), H_img_tex).reshape(-1, 2)
    return np.clip(np.round(img), 0, 255).astype(np.uint8), q


SPEC = ChessboardSpec(9, 6, 20.0)
VIEWS = [
    board_pose(10, -15, 3, [-80, -50, 420]),
    board_pose(-25, 10, -8, [-70, -60, 380]),
    board_pose(5, 30, 95, [40, -90, 450]),
    board_pose(20, 20, 180, [90, 50, 400]),
]


@pytest.fixture(scope="module")
def camera() -> Camera:
    return make_camera()


@pytest.mark.parametrize("view", range(len(VIEWS)))
def test_chessboard_corners_match_the_truth(camera, view):
    rng = np.random.default_rng(view)
    img, q_true = render_chessboard(camera, VIEWS[view], SPEC, rng=rng)
    det = detect_board(img, SPEC)
    assert det is not None
    assert det.image_size == camera.image_size
    np.testing.assert_array_equal(det.corner_ids, np.arange(SPEC.n_corners))
    err = np.linalg.norm(det.q_px - q_true, axis=1)
    # A half-pixel convention error or a mis-ordered grid would be >= 0.5 px.
    assert np.abs((det.q_px - q_true).mean(axis=0)).max() < 0.01
    assert np.sqrt(np.mean(err**2)) < 0.025
    assert err.max() < 0.06


def test_model_fit_beats_cornersubpix_on_rendered_boards(camera):
    rng = np.random.default_rng(7)
    ours, subpix = [], []
    for T in VIEWS:
        img, q_true = render_chessboard(camera, T, SPEC, rng=rng, blur_px=1.0)
        det = detect_board(img, SPEC)
        ours.append(det.q_px - q_true)
        found, c = cv2.findChessboardCorners(img, (SPEC.cols, SPEC.rows), flags=3)
        c = cv2.cornerSubPix(
            img,
            c,
            (11, 11),
            (-1, -1),
            (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3),
        ).reshape(-1, 2)
        if np.linalg.norm(c[0] - q_true[0]) > np.linalg.norm(c[-1] - q_true[0]):
            c = c[::-1]
        subpix.append(c - q_true)
    rms_ours = np.sqrt(np.mean(np.concatenate(ours) ** 2) * 2)
    rms_subpix = np.sqrt(np.mean(np.concatenate(subpix) ** 2) * 2)
    assert rms_ours < 0.5 * rms_subpix


@pytest.mark.parametrize("view", [2, 3])
def test_order_is_physical_under_image_rotation(camera, view):
    """Rotating the image by a half turn moves the corners, not the ids."""
    rng = np.random.default_rng(11)
    img, q_true = render_chessboard(camera, VIEWS[view], SPEC, rng=rng)
    w, h = camera.image_size
    det = detect_board(img, SPEC)
    det_rot = detect_board(np.ascontiguousarray(img[::-1, ::-1]), SPEC)
    back = np.array([w - 1, h - 1]) - det_rot.q_px
    np.testing.assert_allclose(back, det.q_px, atol=0.05)


def test_mirrored_image_keeps_the_right_handed_order(camera):
    """A mirror (board seen through its back) must still give a right-handed grid."""
    rng = np.random.default_rng(12)
    img, _ = render_chessboard(camera, VIEWS[0], SPEC, rng=rng)
    det = detect_board(np.ascontiguousarray(img[:, ::-1]), SPEC)
    g = det.q_px.reshape(SPEC.rows, SPEC.cols, 2)
    ex, ey = g[0, 1] - g[0, 0], g[1, 0] - g[0, 0]
    assert ex[0] * ey[1] - ex[1] * ey[0] > 0


def test_symmetric_board_starts_nearest_the_top_left(camera):
    spec = ChessboardSpec(7, 5, 20.0)  # cols + rows even: a half turn keeps the colours
    rng = np.random.default_rng(13)
    for T in (VIEWS[0], VIEWS[3]):
        img, q_true = render_chessboard(camera, T, spec, rng=rng)
        det = detect_board(img, spec)
        d0 = np.linalg.norm(det.q_px[0])
        assert d0 <= np.linalg.norm(det.q_px[-1])
        ref = q_true if np.linalg.norm(q_true[0]) <= np.linalg.norm(q_true[-1]) else q_true[::-1]
        np.testing.assert_allclose(det.q_px, ref, atol=0.15)


def test_colour_and_uint16_inputs_give_the_same_corners(camera):
    rng = np.random.default_rng(3)
    img, _ = render_chessboard(camera, VIEWS[1], SPEC, rng=rng)
    img_before = img.copy()
    det = detect_board(img, SPEC)
    det_bgr = detect_board(np.dstack([img, img, img]), SPEC)
    det_16 = detect_board(img.astype(np.uint16) * 257, SPEC)
    np.testing.assert_array_equal(img, img_before)
    np.testing.assert_allclose(det_bgr.q_px, det.q_px, atol=1e-9)
    np.testing.assert_allclose(det_16.q_px, det.q_px, atol=0.02)


def test_no_board_gives_none(camera):
    rng = np.random.default_rng(4)
    img = np.clip(rng.normal(120, 20, (480, 640)), 0, 255).astype(np.uint8)
    assert detect_board(img, SPEC) is None


def test_bad_inputs_raise_input_error():
    with pytest.raises(InputError, match="uint8 or uint16"):
        detect_board(np.zeros((10, 10), np.float32), SPEC)
    with pytest.raises(InputError, match="2 channels"):
        detect_board(np.zeros((10, 10, 2), np.uint8), SPEC)
    with pytest.raises(InputError, match="shape"):
        detect_board(np.zeros((10, 10, 3, 1), np.uint8), SPEC)


def test_detection_record_is_read_only():
    det = BoardDetection(np.zeros((2, 2)), [0, 1], (10, 10))
    with pytest.raises(ValueError):
        det.q_px[0, 0] = 1.0


def _charuco_view(spec: CharucoSpec, seed: int) -> tuple[np.ndarray, np.ndarray]:
    px = 40
    w, h = spec.cols * px, spec.rows * px
    src = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float32) - 0.5
    dst = np.array([[70, 60], [560, 85], [590, 420], [45, 400]], np.float32)
    H = cv2.getPerspectiveTransform(src, dst)
    return render_charuco(spec, H, (640, 480), px, rng=np.random.default_rng(seed))


@pytest.mark.parametrize("legacy", [False, True])
def test_charuco_ids_and_corners(legacy):
    spec = CharucoSpec(8, 6, 30.0, 22.0, "DICT_5X5_1000", legacy_pattern=legacy)
    img, q_true = _charuco_view(spec, 5)
    img_before = img.copy()
    det = detect_board(img, spec)
    np.testing.assert_array_equal(img, img_before)
    assert det is not None
    assert det.n_corners >= 0.9 * spec.n_corners
    assert np.all(np.diff(det.corner_ids) > 0)
    err = det.q_px - q_true[det.corner_ids]
    # OpenCV's own ChArUco corners are about 0.4 px off on this image; refined: ~0.01.
    assert np.abs(err.mean(axis=0)).max() < 0.01
    assert np.linalg.norm(err, axis=1).max() < 0.05


def test_charuco_with_the_wrong_layout_is_not_found():
    spec = CharucoSpec(8, 6, 30.0, 22.0, "DICT_5X5_1000", legacy_pattern=True)
    img, _ = _charuco_view(spec, 6)
    other = CharucoSpec(8, 6, 30.0, 22.0, "DICT_5X5_1000", legacy_pattern=False)
    assert detect_board(img, other) is None
    assert detect_board(img, spec) is not None


def test_corners_started_far_off_are_brought_back(camera):
    """A coarse corner several pixels off, beyond the reach of cornerSubPix's window (as
    OpenCV's half-size search returns at the corners of small boards), is started again
    from where its grid neighbours put it."""
    from probescan.camera.detection import _refine_grid

    T = board_pose(-10, 30, -30, [-60, -40, 1000])
    img, q_true = render_chessboard(camera, T, SPEC, rng=np.random.default_rng(21))
    cr = np.stack(
        [np.arange(SPEC.n_corners) % SPEC.cols, np.arange(SPEC.n_corners) // SPEC.cols], 1
    )
    start = q_true.copy()
    start[[0, 1, 30, 53]] += [[2.9, 5.5], [-4.0, 3.0], [-3.0, 2.0], [4.0, 4.0]]
    sub = cv2.cornerSubPix(
        img, start.astype(np.float32).reshape(-1, 1, 2), (4, 4), (-1, -1), _SUBPIX
    ).reshape(-1, 2)
    assert np.linalg.norm(sub - q_true, axis=1).max() > 2  # the window alone fails
    q, keep = _refine_grid(img, img, start, cr, (SPEC.rows, SPEC.cols))
    assert keep.all()
    assert np.linalg.norm(q - q_true, axis=1).max() < 0.06


def test_neighbour_prediction_is_exact_on_a_homography():
    from probescan.camera.detection import _predict_from_neighbours

    cr = np.stack([np.arange(54) % 9, np.arange(54) // 9], 1)
    H = np.array([[31.0, 4.0, 100.0], [-3.0, 28.0, 80.0], [0.002, -0.003, 1.0]])
    p = np.c_[cr, np.ones(54)] @ H.T
    q = p[:, :2] / p[:, 2:]
    valid = np.ones(54, bool)
    valid[[0, 20]] = False  # set-aside corners are predicted, not used
    q_bad = q.copy()
    q_bad[[0, 20]] += 50.0
    pred = _predict_from_neighbours(cr, q_bad, valid)
    np.testing.assert_allclose(pred, q, atol=1e-6)
