"""The numbering bar of a flag face read through the face's homography: each cell
compared with the face's own black and white squares."""

from __future__ import annotations

import functools

import numpy as np

from probescan.flag.codes import CODE_LENGTH, FACE_IDS, decode_face_code, face_code
from probescan.flag.corners import bilinear
from probescan.flag.homography import apply_homography
from probescan.flag.layout import FaceLayout


@functools.lru_cache(maxsize=8)
def _bar_samples_mm(layout: FaceLayout) -> tuple[np.ndarray, np.ndarray]:
    """Face points sampled to read the bar: 3 x 3 in the middle of every chessboard square
    then of every bar cell, (9 (S + 8), 2) mm, and which squares are black (S,)."""
    s = layout.square_mm
    # Centres of the chessboard squares (i, j): the corner (i, j) less half a square each way.
    x0, y0 = layout.board_origin_mm
    jj, ii = np.mgrid[0 : layout.squares_y, 0 : layout.squares_x]
    centres = np.stack([x0 + (ii.ravel() + 0.5) * s, y0 + (jj.ravel() + 0.5) * s], 1)
    is_black = ((ii + jj).ravel() % 2) == 0
    u = np.linspace(-0.2, 0.2, 3)
    du, dv = np.meshgrid(u, u)
    offsets = np.stack([du.ravel(), dv.ravel()], 1)  # fractions of a cell
    cells = layout.bar_cells_mm()
    size = np.stack([cells[:, 2] - cells[:, 0], cells[:, 3] - cells[:, 1]], 1)
    mid = 0.5 * (cells[:, :2] + cells[:, 2:])
    pts = np.concatenate(
        [
            (centres[:, None, :] + offsets * s).reshape(-1, 2),
            (mid[:, None, :] + offsets[None, :, :] * size[:, None, :]).reshape(-1, 2),
        ]
    )
    pts.flags.writeable = False
    is_black.flags.writeable = False
    return pts, is_black


def _bar_levels(grey: np.ndarray, H: np.ndarray, layout: FaceLayout) -> np.ndarray | None:
    """The numbering bar's samples (8, 9) scaled between the face's black (0) and white
    (1) squares, or None when a sample falls outside the image or the squares show no
    contrast."""
    pts, is_black = _bar_samples_mm(layout)
    n_squares = is_black.size
    v = bilinear(grey, apply_homography(H, pts))
    if np.isnan(v).any():
        return None
    square_vals = v[: 9 * n_squares].reshape(n_squares, -1)
    black = np.median(square_vals[is_black])
    white = np.median(square_vals[~is_black])
    if not white - black > 0:
        return None
    vals = v[9 * n_squares :].reshape(CODE_LENGTH, -1)
    return (vals - black) / (white - black)


def read_bar(grey: np.ndarray, H: np.ndarray, layout: FaceLayout) -> int | None:
    """The face id the numbering bar reads, or None when any cell is unclear."""
    level = _bar_levels(grey, H, layout)
    if level is None:
        return None
    dark = level < 0.35
    light = level > 0.65
    if not np.all(dark.all(axis=1) | light.all(axis=1)):
        return None
    return decode_face_code(dark.all(axis=1))


def read_bar_early(grey: np.ndarray, H: np.ndarray, layout: FaceLayout) -> tuple[bool, int | None]:
    """(clear, face id or None): clear when every bar cell reads a tenth of the
    black-white range inside the thresholds of :func:`read_bar`, so that corners a
    fraction of a pixel away read the same."""
    level = _bar_levels(grey, H, layout)
    if level is None:
        return False, None
    dark = (level < 0.25).all(axis=1)
    if not np.all(dark | (level > 0.75).all(axis=1)):
        return False, None
    return True, decode_face_code(dark)


MIN_CLEAR_CELLS = 3
"""Bar cells that must read clearly for a bar that is not read to name candidates."""


def bar_candidates(grey: np.ndarray, H: np.ndarray, layout: FaceLayout) -> tuple[int, ...]:
    """The face ids whose code words agree with the bar cells that read clearly (as
    :func:`read_bar` reads a cell), at least :data:`MIN_CLEAR_CELLS` of them, but for at
    most :data:`MAX_MISREAD_CELLS` cells at the bar's end under one shade: a thumb over
    the bar's end leaves its cells unclear, or reads them all black or all white (its
    skin against the face's ink and paper), from the first misread cell on. Empty
    otherwise. One image never names such a grid; the stereo tracker may, from the pose
    of the other faces."""
    level = _bar_levels(grey, H, layout)
    if level is None:
        return ()
    dark = (level < 0.35).all(axis=1)
    light = (level > 0.65).all(axis=1)
    clear = dark | light
    out = []
    for k in FACE_IDS:
        wrong = clear & (face_code(k) != dark)
        n_wrong = np.count_nonzero(wrong)
        end = int(np.flatnonzero(wrong)[0]) if n_wrong else clear.size
        if n_wrong > MAX_MISREAD_CELLS or len(set(dark[end:][clear[end:]])) > 1:
            continue  # more misread, or cells of both shades beyond the first misread one
        if np.count_nonzero(clear[:end]) >= MIN_CLEAR_CELLS:
            out.append(k)
    return tuple(out)


MAX_MISREAD_CELLS = 2
"""Cells a clearly read bar may differ from a code word by for that face to be a candidate
(a dark thumb over its end reads black; the code's words differ in 4 cells or more)."""


def misread_candidates(grey: np.ndarray, H: np.ndarray, layout: FaceLayout) -> tuple[int, ...]:
    """For a bar that reads clearly but is no code word (a decoy's misprint, or a dark
    thumb over the bar's end): the face ids whose code words differ from it in at most
    :data:`MAX_MISREAD_CELLS` cells. Empty when the bar does not read clearly."""
    level = _bar_levels(grey, H, layout)
    if level is None:
        return ()
    dark = (level < 0.25).all(axis=1)
    if not np.all(dark | (level > 0.75).all(axis=1)):
        return ()
    return tuple(k for k in FACE_IDS if np.count_nonzero(face_code(k) != dark) <= MAX_MISREAD_CELLS)
