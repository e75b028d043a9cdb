"""The camera calibration workflow: image files in, a calibrated stereo rig out."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import cv2

from probescan.app.images import ImagePairs, describe_files, load_pairs
from probescan.camera.boards import BoardSpec, CharucoSpec, ChessboardSpec
from probescan.camera.calibration import calibrate_stereo
from probescan.camera.calibration_report import StereoCalibration
from probescan.camera.detection import detect_board
from probescan.errors import EstimationError, IllConditionedError, InputError

BOARDS = ("chessboard", "charuco")


def board_spec(
    board: str,
    *,
    cols: int,
    rows: int,
    square_mm: float,
    marker_mm: float | None = None,
    dictionary: str = "DICT_5X5_1000",
    legacy_pattern: bool = False,
) -> BoardSpec:
    """The board to look for, from its kind and sizes as a user gives them.

    Parameters
    ----------
    board : {"chessboard", "charuco"}
    cols, rows : int
        Chessboard: inner corners per row and per column. ChArUco: squares.
    square_mm : float
        Side of one square, mm.
    marker_mm : float, optional
        ChArUco only: side of one marker, mm.
    dictionary : str
        ChArUco only: OpenCV's predefined dictionary name.
    legacy_pattern : bool
        ChArUco only: OpenCV's layout before 4.6 (boards with an even number of rows).

    Raises
    ------
    InputError
        Naming the argument at fault (``board``, ``marker_mm``, ``dictionary``...).
    """
    if board not in BOARDS:
        raise InputError("board", f"unknown board {board!r}; expected one of {', '.join(BOARDS)}")
    if board == "chessboard":
        if marker_mm is not None or legacy_pattern:
            raise InputError("board", "marker size and legacy pattern are for ChArUco boards only")
        try:
            return ChessboardSpec(cols, rows, square_mm)
        except ValueError as exc:
            raise InputError("board", str(exc)) from None
    if marker_mm is None:
        raise InputError("marker_mm", "a ChArUco board needs its marker size")
    if not (dictionary.startswith("DICT_") and hasattr(cv2.aruco, dictionary)):
        raise InputError(
            "dictionary",
            f"{dictionary!r} is not an OpenCV ArUco dictionary (e.g. DICT_5X5_1000, DICT_4X4_50)",
        )
    try:
        return CharucoSpec(cols, rows, square_mm, marker_mm, dictionary, legacy_pattern)
    except ValueError as exc:
        raise InputError("board", str(exc)) from None


def describe_board(spec: BoardSpec) -> str:
    """``9x6 chessboard`` or ``11x8 ChArUco board (DICT_5X5_1000)``, for messages."""
    if isinstance(spec, ChessboardSpec):
        return f"{spec.cols}x{spec.rows} chessboard"
    return f"{spec.cols}x{spec.rows} ChArUco board ({spec.dictionary})"


def calibrate_cameras(
    left_glob: str | Sequence[str],
    right_glob: str | Sequence[str],
    spec: BoardSpec,
    *,
    max_view_rms_px: float | None = None,
    distortion_model: str = "standard",
    progress: Callable[..., None] | None = None,
) -> StereoCalibration:
    """Calibrate both cameras and their relative pose from stereo images of a board.

    Parameters
    ----------
    left_glob, right_glob : str or sequence of str
        The left and right images (see :func:`~probescan.app.images.load_pairs`).
    spec : ChessboardSpec or CharucoSpec
    max_view_rms_px : float, optional
        Reject pairs whose reprojection RMS exceeds this, then recalibrate.
    distortion_model : {"standard", "rational"}
        5 distortion terms, or 8 (OpenCV's rational model) for wide-angle lenses.
    progress : callable, optional
        Passed on to :func:`~probescan.camera.calibration.calibrate_stereo`.

    Returns
    -------
    StereoCalibration
        The rig, per-camera results, per-pair RMS and the rejected pairs with reasons.

    Raises
    ------
    InputError
        Images that cannot be paired or read (see ``load_pairs``).
    EstimationError
        The board found in no image (naming the files), or too few usable pairs.
    """
    pairs = load_pairs(left_glob, right_glob)
    try:
        return calibrate_stereo(
            list(pairs.left),
            list(pairs.right),
            spec,
            names=pairs.names,
            max_view_rms_px=max_view_rms_px,
            distortion_model=distortion_model,
            progress=progress,
        )
    except EstimationError as exc:
        files = f"{describe_files(pairs.left_paths)} and {describe_files(pairs.right_paths)}"
        if not isinstance(exc, IllConditionedError):
            _raise_if_no_board(pairs, spec)
        raise EstimationError(f"{files}: {exc}") from exc


def _raise_if_no_board(pairs: ImagePairs, spec: BoardSpec) -> None:
    """The short message for the commonest failure: the board is in no image of a side.

    Runs only after a failed calibration (detection again, stopping at the first find),
    so a success costs nothing.
    """
    board = describe_board(spec)
    sides = {
        "left": (pairs.left_paths, pairs.left),
        "right": (pairs.right_paths, pairs.right),
    }
    empty = [
        side
        for side, (_, images) in sides.items()
        if not any(detect_board(image, spec) is not None for image in images)
    ]
    if len(empty) == 2:
        files = f"{describe_files(pairs.left_paths)} and {describe_files(pairs.right_paths)}"
        raise EstimationError(f"{files}: no {board} found in any image")
    if empty:
        paths = sides[empty[0]][0]
        raise EstimationError(
            f"{describe_files(paths)}: no {board} found in any {empty[0]} image, "
            "although the other camera sees it"
        )
