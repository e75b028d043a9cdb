"""Flag faces in one image: finder triplets, the face frame, the chessboard grid, the bar.

The paper's steps (§3.1), each made safe against a wrong answer:

1. **Finders** (:mod:`probescan.flag.finder`): 1:1:3:1:1 markers on local-mean
   binarisations at two window sizes (the "several thresholds"), merged.
2. **Triplets**: every ordered triple (O, X, Y) of markers whose sides O-X and O-Y are in
   the layout's ratio (``finder_dy_mm / finder_dx_mm``, with room for perspective), turn
   the right way (a face is never seen mirrored), make a plausible angle and match the
   markers' module size; each gives the face frame.
3. **Grid**, grown from the origin: the affine map of the three finders predicts the
   corner (0, 0) nearest O; ``cornerSubPix`` pulls it in and its saddle's polarity must be
   the one the index requires. Then ring by ring (corners with max(i, j) = k), a
   homography fitted to the finders and every corner found so far predicts the next
   corners, which are pulled in and checked the same way (coarse-fine, as the paper's
   Fig. 6b). Corners that do not land near their prediction with the right polarity are
   left out, never re-indexed.
4. **Sub-pixel**: all corners refined at once by the blurred saddle-model fit
   (:mod:`probescan.flag.corners`).
5. **Numbering bar**: its 8 cells sampled through the corners' homography, each cell
   compared with the black and white squares of the same face; a cell that is neither
   clearly black nor clearly white, or a bar that is not exactly a code word, gives no
   face at all.
6. **Safety**: the corners' homography must put the three finders where they were seen
   (a grid shifted by a square would miss them by a square); otherwise no face.
7. **Quality** (the paper's grid-quality check): homography RMS, straightness of rows
   and columns, equidistance of the rectified grid and the share of corners found give
   a score in [0, 1] and pass/fail with the reason.
8. **O and X alone** (a thumb over the Y marker): pairs of the markers left over,
   spaced as O-X, each way round; the corner (0, 0), searched for where the markers'
   shapes put the y axis, fixes the frame, and steps 3-7 follow with the two markers
   as the safety check. A pair gives a face only when exactly one of its hypotheses
   gives an accepted face with 80 % of its corners and a clearly read bar.
9. **Merging**: the same id found twice at one place keeps the better; the same id at two
   places is contradictory, so both are rejected.
"""

from __future__ import annotations

import functools
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np

from probescan.errors import InputError
from probescan.flag.codes import CODE_LENGTH, decode_face_code
from probescan.flag.corners import (
    bilinear,
    coarse_corners,
    fine_corners,
    saddle_polarity,
)
from probescan.flag.finder import Finders, as_grey, binarise, find_finders, noise_sigma
from probescan.flag.layout import FaceLayout
from probescan.flag.model import FlagModel
from probescan.flag.records import FaceDetection

# Perspective shortens one face axis against the other: by 3.5 at 73 degrees (the virtual
# rig's tracking campaign: faces at 65-70 degrees, 7 px squares, whose finders are found,
# made the difference between one common face and none; 2.2 stopped at 63 degrees).
_RATIO_SLACK = 3.5
_MIN_SIN_ANGLE = np.sin(np.deg2rad(25.0))
_MODULE_SLACK = 2.5
_MIN_SADDLE_CONTRAST = 1.5
# Triplets kept for the screen, most plausible first. The screen is vectorised and cheap;
# 200 (session 2) cut real faces in cluttered rooms once the ratio slack was 3.5 (300-450
# triplets pass the geometric checks there).
_MAX_TRIPLETS = 2000
# Faces from O and X alone: their spacing in module units within this factor of the
# layout's (the module is the mean over four directions, the spacing foreshortened along
# one), module sizes within this factor of each other, and a cap on the grids grown per
# image.
_PAIR_SPACING_SLACK = 1.6
_PAIR_MODULE_SLACK = 1.6
_MAX_PAIR_GROWTHS = 12
_PAIR_SEEDS = 6
_PAIR_TURN_SCALE = tuple(
    (f(np.deg2rad(np.arange(-35.0, 35.1, 10.0)))[:, None] * np.geomspace(0.3, 3.0, 17)).ravel()
    for f in (np.cos, np.sin)
)
# The finders' cross-check lines (finder.py): horizontal, vertical, the two diagonals.
_DIRECTION_STEPS_PX = np.array([1.0, 1.0, np.sqrt(2.0), np.sqrt(2.0)])
_UNIT_DIRECTIONS = (
    np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, -1.0]]) / _DIRECTION_STEPS_PX[:, None]
)


@dataclass(frozen=True)
class QualityLimits:
    """Pass limits of the grid-quality check.

    Attributes
    ----------
    homography_rms_px : float
        RMS of the corners about their best homography.
    line_rms_px : float
        Worst RMS distance of a row's or column's corners to their straight line.
    spacing_rel : float
        Worst relative error of a rectified grid step (equidistance).
    min_corner_fraction : float
        Share of the face's corners that must be found. 0.5 (0.6 before session 4):
        on the virtual rig's tracking campaign the faces rejected by 0.6 were partly
        under the thumb with all their found corners right; 0.5 made 3 more of its 10
        unusable acquisitions (seed 0, 400 poses) usable and, on a fresh campaign
        (seed 7, 40 poses), 40 of 40 instead of 39, with no wrong id or index and the
        same corner RMS.
    min_corner_fraction_pair : float
        The same for a face found from two finders (the third hidden): its frame is a
        guess until the grid confirms it, so more of the grid must confirm it.
    """

    homography_rms_px: float = 0.25
    line_rms_px: float = 0.3
    spacing_rel: float = 0.03
    min_corner_fraction: float = 0.5
    min_corner_fraction_pair: float = 0.8


def detect_faces(
    image: np.ndarray,
    flag: FlagModel,
    *,
    limits: QualityLimits | None = None,
    windows_px: tuple[int, ...] | None = None,
    row_step: int = 1,
) -> list[FaceDetection]:
    """Every flag face in one image, with its corners, id and grid quality.

    Parameters
    ----------
    image : ndarray of shape (H, W) or (H, W, 3), uint8, uint16 or float
        The image (colour is converted to grey; BGR order).
    flag : FlagModel
        The flag; its layout says where finders, corners and bar cells are printed, its
        faces' ``grid_ij`` which corners exist.
    limits : QualityLimits, optional
        Pass limits of the grid-quality check.
    windows_px : tuple of int, optional
        Local-mean window sizes of the binarisations (see :func:`~probescan.flag.finder.
        binarise`).
    row_step : int
        Scan every ``row_step``-th row for finders (the cross-checks look at every
        pixel): 2 saves about a tenth of the time but loses a few steeply seen faces
        on the virtual rig's renders.

    Returns
    -------
    list of FaceDetection
        In face-id order; rejected faces too (``accepted`` False, with the reason). An
        image without a flag gives an empty list.

    Raises
    ------
    InputError
        When ``image`` is not a 2-D grey or 3-channel array of numbers.
    """
    limits = limits or QualityLimits()
    try:
        grey = as_grey(image)
    except ValueError as exc:
        raise InputError("image", str(exc)) from None
    if min(grey.shape) < 16:
        raise InputError("image", f"too small to hold a flag face: {grey.shape}")
    layout = flag.layout
    sigma = noise_sigma(grey)
    masks = binarise(grey, windows_px=windows_px, sigma=sigma)
    finders = find_finders(grey, masks=masks, row_step=row_step)
    found = []
    used: set[int] = set()
    refused_ox: set[tuple[int, int]] = set()  # (O, X) of grids whose bar is no code word
    for triplet in _screen(grey, finders, _triplets(finders, layout), layout, sigma):
        if used.intersection(triplet):  # a marker belongs to one face at most
            continue
        detection, refused = _face_from_triplet(grey, finders, triplet, flag, limits)
        if detection is not None:
            found.append(detection)
            used.update(triplet)
        elif refused:
            refused_ox.add(triplet[:2])
    found.extend(_faces_from_pairs(grey, finders, used, refused_ox, flag, limits, sigma))
    return _merge(found)


def detect_stereo(
    left: np.ndarray,
    right: np.ndarray,
    flag: FlagModel,
    *,
    threads: bool = False,
    limits: QualityLimits | None = None,
) -> tuple[list[FaceDetection], list[FaceDetection]]:
    """:func:`detect_faces` on both images of a stereo pair, optionally in two threads.

    Measured on this 2-core machine (benchmarks/bench_flag_detect.py, 4 pairs of
    1600 x 1200 renders): at a load of 2 the two threads take as long as one image after
    the other (49 vs 48 ms wall, same CPU): the detector holds the GIL nearly all the
    time (its OpenCV and whole-image numpy steps are a small share), so the default is
    one after the other. Under a heavy load (17) the threads took 14 % less wall time.
    The results are identical either way.

    Parameters
    ----------
    left, right : ndarray of shape (H, W) or (H, W, 3)
        The two images (as :func:`detect_faces` takes them).
    flag : FlagModel
    threads : bool
        True: the right image in a second thread.
    limits : QualityLimits, optional

    Returns
    -------
    (list of FaceDetection, list of FaceDetection)
        The left and the right image's faces.
    """
    if not threads:
        return detect_faces(left, flag, limits=limits), detect_faces(right, flag, limits=limits)
    with ThreadPoolExecutor(max_workers=1) as pool:  # ~0.1 ms to start and join
        future = pool.submit(detect_faces, right, flag, limits=limits)
        found_left = detect_faces(left, flag, limits=limits)
        return found_left, future.result()


# triplets -------------------------------------------------------------------------------
def _triplets(finders: Finders, layout: FaceLayout) -> list[tuple[int, int, int]]:
    """Ordered (O, X, Y) marker triples that could be one face, most plausible first."""
    n = len(finders)
    if n < 3:
        return []
    q = finders.q_px
    m = finders.module_px
    d = q[None, :, :] - q[:, None, :]  # d[o, k] = q[k] - q[o]
    length = np.linalg.norm(d, axis=2)
    o, x, y = np.meshgrid(np.arange(n), np.arange(n), np.arange(n), indexing="ij")
    distinct = (o != x) & (o != y) & (x != y)
    o, x, y = o[distinct], x[distinct], y[distinct]
    a, b = d[o, x], d[o, y]
    la, lb = length[o, x], length[o, y]
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    ratio0 = layout.finder_dy_mm / layout.finder_dx_mm
    ratio = lb / np.maximum(la, 1e-9)
    mods = np.stack([m[o], m[x], m[y]], 1)
    mod_mean = mods.mean(axis=1)
    dx_mod = layout.finder_dx_mm / layout.module_mm
    dy_mod = layout.finder_dy_mm / layout.module_mm
    ok = (
        (cross > _MIN_SIN_ANGLE * la * lb)
        & (ratio > ratio0 / _RATIO_SLACK)
        & (ratio < ratio0 * _RATIO_SLACK)
        & (mods.max(axis=1) < _MODULE_SLACK * mods.min(axis=1))
        & (la > dx_mod * mod_mean / _MODULE_SLACK / 1.5)
        & (la < dx_mod * mod_mean * _MODULE_SLACK)
        & (lb > dy_mod * mod_mean / _MODULE_SLACK / 1.5)
        & (lb < dy_mod * mod_mean * _MODULE_SLACK)
    )
    o, x, y = o[ok], x[ok], y[ok]
    # Most plausible first: ratio and right angle nearest the design.
    sin_angle = cross[ok] / (la[ok] * lb[ok])
    badness = np.abs(np.log(ratio[ok] / ratio0)) + (1.0 - sin_angle)
    order = np.argsort(badness)[:_MAX_TRIPLETS]
    return [(int(o[k]), int(x[k]), int(y[k])) for k in order]


def _screen(
    grey: np.ndarray,
    finders: Finders,
    triplets: list[tuple[int, int, int]],
    layout: FaceLayout,
    sigma: float,
) -> list[tuple[int, int, int]]:
    """The triplets whose affine frame finds the chessboard's colours where the layout has
    them: the 3 x 3 squares nearest O sampled at their centres (far from any edge, so the
    affine guess is good enough), black and white each side of their mean. Cheap, and
    most clutter triplets fail it. ``sigma`` is the image's noise (:func:`noise_sigma`)."""
    if not triplets:
        return []
    t = np.array(triplets)
    q = finders.q_px
    f_mm = layout.finder_centres_mm()
    J = np.stack(
        [
            (q[t[:, 1]] - q[t[:, 0]]) / layout.finder_dx_mm,
            (q[t[:, 2]] - q[t[:, 0]]) / layout.finder_dy_mm,
        ],
        axis=2,
    )  # (T, 2, 2): face mm -> px
    x0, y0 = layout.board_origin_mm
    jj, ii = np.mgrid[0:3, 0:3]
    centres = np.stack([x0 + (ii.ravel() + 0.5) * layout.square_mm,
                        y0 + (jj.ravel() + 0.5) * layout.square_mm], 1)  # fmt: skip
    black = ((ii + jj).ravel() % 2) == 0
    pts = q[t[:, 0]][:, None, :] + np.einsum("tij,kj->tki", J, centres - f_mm[0])
    v = bilinear(grey, pts)  # (T, 9)
    mid = 0.5 * (np.nanmean(np.where(black, v, np.nan), axis=1)
                 + np.nanmean(np.where(black, np.nan, v), axis=1))  # fmt: skip
    ok = np.all(np.where(black, v < mid[:, None], v > mid[:, None]), axis=1)
    contrast = np.nanmin(np.where(black, np.nan, v), 1) - np.nanmax(np.where(black, v, np.nan), 1)
    ok &= contrast > 4.0 * sigma
    return [triplets[k] for k in np.flatnonzero(ok)]


# pairs ------------------------------------------------------------------------------------
def _pair_hypotheses(
    grey: np.ndarray, finders: Finders, used: set[int], layout: FaceLayout, sigma: float
) -> list[tuple[int, int, np.ndarray]]:
    """(O, X, y-axis seeds (S, 2) px per mm) for marker pairs not in a face yet that
    could be a face's O and X, most plausible first: their spacing in module units fits
    O-X; the white quiet zone between them is clearly lighter than both markers' dark
    centres; and the chessboard's first row of squares alternates black and white where
    the best seed puts it. The seeds are the y axes perspective allows (turned up to 35
    degrees from the x axis' normal, 0.3-3 times as long; a face is never seen
    mirrored) that best explain the two markers' widths along the finders' four
    cross-check lines (a marker is a square: its width along an image direction d is its
    side over |A^-1 d|_inf, A the face frame)."""
    free = np.array([k for k in range(len(finders)) if k not in used], dtype=np.int64)
    if free.size < 2:
        return []
    a, b = np.meshgrid(free, free, indexing="ij")
    a, b = a[a != b], b[a != b]
    m = finders.module_px
    q = finders.q_px
    spacing = np.linalg.norm(q[b] - q[a], axis=1) / (0.5 * (m[a] + m[b]))
    off = np.abs(np.log(spacing * layout.module_mm / layout.finder_dx_mm))
    ok = (off < np.log(_PAIR_SPACING_SLACK)) & (
        np.maximum(m[a], m[b]) < _PAIR_MODULE_SLACK * np.minimum(m[a], m[b])
    )
    # Between the markers' outer edges, one module clear of them, on their centre line.
    half = 0.5 * layout.marker_mm + layout.module_mm
    t = np.linspace(half, layout.finder_dx_mm - half, 7) / layout.finder_dx_mm
    a, b, off = a[ok], b[ok], off[ok]
    light = bilinear(grey, q[a][:, None, :] + t[None, :, None] * (q[b] - q[a])[:, None, :])
    dark = np.maximum(bilinear(grey, q[a]), bilinear(grey, q[b]))
    ok = light.min(axis=1) - dark > 4.0 * sigma  # False where a sample is outside (NaN)
    a, b, off = a[ok], b[ok], off[ok]
    if a.size == 0:
        return []
    axis = (q[b] - q[a]) / layout.finder_dx_mm  # (P, 2) px per mm
    perp = np.stack([-axis[:, 1], axis[:, 0]], 1)
    c, s = _PAIR_TURN_SCALE
    u = (
        c[None, :, None] * perp[:, None, :]
        + s[None, :, None] * np.stack([-perp[:, 1], perp[:, 0]], 1)[:, None, :]
    )  # (P, U, 2)
    det = axis[:, None, 0] * u[..., 1] - axis[:, None, 1] * u[..., 0]
    d0, d1 = _UNIT_DIRECTIONS[:, 0], _UNIT_DIRECTIONS[:, 1]
    m0 = (u[..., 1, None] * d0 - u[..., 0, None] * d1) / det[..., None]  # A^-1 d: (P, U, 4)
    m1 = (axis[:, None, None, 1] * -d0 + axis[:, None, None, 0] * d1) / det[..., None]
    pred = layout.marker_mm / np.maximum(np.abs(m0), np.abs(m1))
    widths = np.stack([finders.width_px[a], finders.width_px[b]], 1) * _DIRECTION_STEPS_PX
    seen = np.isfinite(widths)
    misfit = (pred[:, :, None, :] / np.where(seen, widths, 1.0)[:, None, :, :] - 1.0) ** 2
    cost = np.einsum("puwk,pwk->pu", misfit, seen.astype(np.float64))  # (P, U)
    seeds = np.take_along_axis(u, np.argsort(cost, axis=1)[:, :_PAIR_SEEDS, None], axis=1)
    # The first row of squares (j = 0) at the best seed: along x it is where O-X puts
    # it; along y half a square of slack.
    f0 = layout.finder_centres_mm()[0]
    x0, y0 = layout.board_origin_mm
    i = np.arange(layout.squares_x)
    row_x = x0 + (i + 0.5) * layout.square_mm - f0[0]
    row_y = y0 + 0.5 * layout.square_mm - f0[1]
    pts = q[a][:, None, :] + row_x[None, :, None] * axis[:, None, :] + row_y * seeds[:, :1, :]
    v = bilinear(grey, pts)  # (P, squares_x)
    black = i % 2 == 0
    gap = np.min(np.where(black, np.inf, v), axis=1) - np.max(np.where(black, v, -np.inf), axis=1)
    ok = gap > 4.0 * sigma  # NaN (outside) fails
    order = np.flatnonzero(ok)[np.argsort(off[ok], kind="stable")]
    return [(int(a[k]), int(b[k]), seeds[k]) for k in order]


def _origin_corner_frames(
    grey: np.ndarray,
    o_px: np.ndarray,
    axis_px: np.ndarray,
    seeds: np.ndarray,
    layout: FaceLayout,
    sigma: float,
) -> np.ndarray:
    """Candidate face frames (F, 2, 2) px per mm (columns: face x and y axes) from the x
    axis (``axis_px``, px per mm: O to X) and the corner (0, 0) searched for where the
    y-axis ``seeds`` (S, 2) put it: each distinct saddle found with the polarity of
    (0, 0), a y axis as perspective allows, and the chessboard's colours in the 3 x 3
    squares about it (as :func:`_screen`) fixes the y axis."""
    f_mm = layout.finder_centres_mm()
    c_mm = layout.corners_mm(np.zeros((1, 2), np.int64))[0] - f_mm[0]
    perp = np.array([-axis_px[1], axis_px[0]])
    square_px = layout.square_mm * float(np.linalg.norm(axis_px))
    half = int(np.clip(np.round(0.4 * square_px), 2, 12))
    got = coarse_corners(grey, o_px + c_mm[0] * axis_px + c_mm[1] * seeds, half)
    got = got[np.all(np.isfinite(got), axis=1)]
    if got.shape[0] == 0:
        return np.zeros((0, 2, 2))
    # Distinct saddles only (seeds converge on the same few), pulled in once more: a
    # seed far from its saddle can stop short of it within the iterations allowed.
    got = got[np.unique(np.round(got / 1.5), axis=0, return_index=True)[1]]
    again = coarse_corners(grey, got, half)
    got = again[np.all(np.isfinite(again), axis=1) & (np.linalg.norm(again - got, axis=1) < 1.0)]
    u = (got - o_px - c_mm[0] * axis_px) / c_mm[1]
    norm_u = np.linalg.norm(u, axis=1)
    ratio = norm_u / np.linalg.norm(axis_px)
    cos_off = (u @ perp) / (np.linalg.norm(perp) * norm_u + 1e-12)
    ok = (ratio > 0.25) & (ratio < 3.5) & (cos_off > np.cos(np.deg2rad(40.0)))
    got, u = got[ok], u[ok]
    if got.shape[0] == 0:
        return np.zeros((0, 2, 2))
    frames = np.stack([np.broadcast_to(axis_px, u.shape), u], 2)  # (F, 2, 2)
    e_x, e_y = frames[:, :, 0] * layout.square_mm, frames[:, :, 1] * layout.square_mm
    # The squares (i, j) = 0-2 about (0, 0) (the corner (0, 0) at the far corner of the
    # square (0, 0)): black where i + j is even, clearly apart from white.
    jj, ii = np.mgrid[0:3, 0:3]
    a, b = ii.ravel() - 0.5, jj.ravel() - 0.5
    black = ((ii + jj).ravel() % 2) == 0
    pts = got[:, None, :] + a[None, :, None] * e_x[:, None, :] + b[None, :, None] * e_y[:, None, :]
    v = bilinear(grey, pts.reshape(-1, 2)).reshape(-1, 9)
    dark_max = np.max(np.where(black, v, -np.inf), axis=1)
    light_min = np.min(np.where(black, np.inf, v), axis=1)
    ok = light_min - dark_max > 4.0 * sigma
    # The saddle itself: (0, 0)'s polarity (dark main diagonal), clear, and as strong as
    # the squares' contrast (a point stuck on an edge beside the corner is weak).
    polarity, contrast = saddle_polarity(grey, got, e_x, e_y)
    squares = np.nanmean(np.where(black, np.nan, v), 1) - np.nanmean(np.where(black, v, np.nan), 1)
    ok &= (contrast >= _MIN_SADDLE_CONTRAST) & (-polarity > 0.5 * squares)
    return frames[ok]


def _faces_from_pairs(
    grey: np.ndarray,
    finders: Finders,
    used: set[int],
    refused_ox: set[tuple[int, int]],
    flag: FlagModel,
    limits: QualityLimits,
    sigma: float,
) -> list[FaceDetection]:
    """Faces whose Y marker is hidden (a thumb over the flag's lower edge), from the
    markers no face has taken (``used``): for every pair spaced as O-X and not the O and
    X of a triplet whose grid grew with a bar that is no code word (``refused_ox``: a
    decoy), each end as O (the
    handedness then puts the y axis on one side), the corner (0, 0) fixes the y axis and
    the grid grows from it as from a triplet. A pair gives a face only when exactly one
    of its hypotheses gives an accepted face (its bar a code word, the two finders where
    the grid puts them, the bar read clearly through the grown corners, the quality
    check passed with ``limits.min_corner_fraction_pair`` of the corners); anything else
    gives nothing. At most :data:`_MAX_PAIR_GROWTHS` grids are grown per image."""
    layout = flag.layout
    f_mm = layout.finder_centres_mm()
    min_found = int(np.ceil(limits.min_corner_fraction_pair * layout.n_corners))
    taken = set(used)
    by_pair: dict[frozenset[int], list[tuple[int, int, np.ndarray]]] = {}
    for o, x, seeds in _pair_hypotheses(grey, finders, used, layout, sigma):
        if (o, x) not in refused_ox:
            by_pair.setdefault(frozenset((o, x)), []).append((o, x, seeds))
    out = []
    growths = 0
    for pair, hyps in by_pair.items():
        if taken.intersection(pair) or growths >= _MAX_PAIR_GROWTHS:
            continue
        faces = []
        for o, x, seeds in hyps:
            q_o, q_x = finders.q_px[o], finders.q_px[x]
            axis_px = (q_x - q_o) / layout.finder_dx_mm
            for frame in _origin_corner_frames(grey, q_o, axis_px, seeds, layout, sigma):
                growths += 1
                # The hidden Y where the frame puts it: an affine anchor for the first
                # rings only (the grid's own corners take over from 8 on).
                anchor_px = q_o + (f_mm - f_mm[0]) @ frame.T
                anchor_px[1] = q_x
                det, _ = _face_from_frame(
                    grey, flag, limits, f_mm[:2], np.stack([q_o, q_x]), f_mm, anchor_px,
                    min_found=min_found, need_clear_bar=True,
                )  # fmt: skip
                if det is not None and det.accepted and len(det.q_px) >= min_found:
                    faces.append(det)
        distinct = [d for k, d in enumerate(faces) if not any(
            e.face_id == d.face_id and _same_place(e, d) for e in faces[:k])]  # fmt: skip
        if len(distinct) == 1:
            out.append(distinct[0])
            taken.update(pair)
    return out


# one face ---------------------------------------------------------------------------------
def _homography(src_mm: np.ndarray, dst_px: np.ndarray) -> np.ndarray | None:
    """Least-squares homography face mm -> pixels (affine from exactly 3 points)."""
    if src_mm.shape[0] == 3:
        A = cv2.getAffineTransform(src_mm.astype(np.float32), dst_px.astype(np.float32))
        return np.vstack([A, [0.0, 0.0, 1.0]])
    if src_mm.shape[0] < 4:
        return None
    return _dlt(src_mm, dst_px)


def _normaliser(p: np.ndarray) -> np.ndarray:
    c = p.mean(axis=0)
    d = p - c
    scale = np.sqrt(2.0) / max(float(np.sqrt((d * d).sum(axis=1)).mean()), 1e-12)
    return np.array([[scale, 0, -scale * c[0]], [0, scale, -scale * c[1]], [0, 0, 1.0]])


def _dlt(src: np.ndarray, dst: np.ndarray) -> np.ndarray | None:
    """Normalised DLT homography src -> dst (Hartley), 3 x 3; None when degenerate.

    A tenth of ``cv2.findHomography``'s cost here (no iterative refinement; with
    normalised coordinates the algebraic and geometric optima agree to far below the
    corners' noise on grids like these)."""
    Ts, Td = _normaliser(src), _normaliser(dst)
    a = src @ Ts[:2, :2].T + Ts[:2, 2]
    b = dst @ Td[:2, :2].T + Td[:2, 2]
    n = a.shape[0]
    # Rows (a, 1, 0, 0, 0, -b_u a, -b_u) and (0, 0, 0, a, 1, -b_v a, -b_v).
    A = np.zeros((2 * n, 9))
    A[:n, 0:2] = a
    A[:n, 2] = 1.0
    A[n:, 3:5] = a
    A[n:, 5] = 1.0
    A[:n, 6:8] = -b[:, :1] * a
    A[n:, 6:8] = -b[:, 1:] * a
    A[:n, 8] = -b[:, 0]
    A[n:, 8] = -b[:, 1]
    values, vectors = np.linalg.eigh(A.T @ A)
    if values[1] < 1e-12 * values[-1]:  # a second null direction: degenerate points
        return None
    H = np.linalg.inv(Td) @ vectors[:, 0].reshape(3, 3) @ Ts
    if not np.all(np.isfinite(H)) or abs(H[2, 2]) < 1e-15:
        return None
    return H / H[2, 2]


def _apply(H: np.ndarray, p: np.ndarray) -> np.ndarray:
    p = np.asarray(p, dtype=np.float64).reshape(-1, 2)
    r = p @ H[:, :2].T + H[:, 2]
    return r[:, :2] / r[:, 2:]


def _steps(H: np.ndarray, p_mm: np.ndarray, square_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """One-square image steps along i and j at face points: (N, 2) each, pixels."""
    h = 0.5 * square_mm
    n = p_mm.shape[0]
    shifts = np.array([[h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]])
    ends = _apply(H, (p_mm[None] + shifts[:, None]).reshape(-1, 2))
    return ends[:n] - ends[n : 2 * n], ends[2 * n : 3 * n] - ends[3 * n :]


def _predict(
    H: np.ndarray, p_mm: np.ndarray, square_mm: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Image points (N, 2) of face points and the one-square steps there (as
    :func:`_steps`), all by one mapping."""
    h = 0.5 * square_mm
    n = p_mm.shape[0]
    shifts = np.array([[0.0, 0.0], [h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]])
    q = _apply(H, (p_mm[None] + shifts[:, None]).reshape(-1, 2)).reshape(5, n, 2)
    return q[0], q[1] - q[2], q[3] - q[4]


def _face_from_triplet(
    grey: np.ndarray,
    finders: Finders,
    triplet: tuple[int, int, int],
    flag: FlagModel,
    limits: QualityLimits,
) -> tuple[FaceDetection | None, bool]:
    finder_mm = flag.layout.finder_centres_mm()
    finder_px = finders.q_px[list(triplet)]
    return _face_from_frame(grey, flag, limits, finder_mm, finder_px, finder_mm, finder_px)


def _face_from_frame(
    grey: np.ndarray,
    flag: FlagModel,
    limits: QualityLimits,
    finder_mm: np.ndarray,
    finder_px: np.ndarray,
    anchor_mm: np.ndarray,
    anchor_px: np.ndarray,
    *,
    min_found: int = 0,
    need_clear_bar: bool = False,
) -> tuple[FaceDetection | None, bool]:
    """The face whose grid grows from the anchors (face mm -> pixels, 3 or more: the
    finders, or two finders and where a frame puts the third); the finders seen
    (``finder_mm``, ``finder_px``, 2 or 3) must lie where the grid's homography puts
    them. ``min_found`` corners grown and, with ``need_clear_bar``, a bar that reads
    clearly through the grown corners are asked before the costly sub-pixel fit. Returns
    the detection or None, and whether the grid grew but its bar is clearly no code word
    (a decoy face: a face of another flag, a print)."""
    layout = flag.layout
    grid_ij = layout.grid_indices()
    p_mm = layout.corners_mm(grid_ij)
    q = _grow_grid(grey, layout, anchor_mm, anchor_px, grid_ij, p_mm)
    if q is None:
        return None, False
    found = np.all(np.isfinite(q), axis=1)
    H = _homography(p_mm[found], q[found])
    if H is None or found.sum() < min_found:
        return None, False
    # A bar that reads clearly through the coarse corners reads the same through the
    # refined ones (its samples lie far inside the cells): decided now, a bar that is no
    # code word (decoy faces, faces of other flags) skips the costly fit.
    clear, early_id = _read_bar_early(grey, H, layout)
    if clear and early_id is None:
        return None, True
    if need_clear_bar and not clear:
        return None, False
    e_x, e_y = _steps(H, p_mm[found], layout.square_mm)
    q_fine, fitted = fine_corners(grey, q[found], e_x, e_y)
    idx = np.flatnonzero(found)[fitted]
    if idx.size < 4:
        return None, False
    q_out = q_fine[fitted]
    keep = _drop_outliers(p_mm[idx], q_out, layout.square_mm)
    idx, q_out = idx[keep], q_out[keep]
    H = _homography(p_mm[idx], q_out)
    if H is None:
        return None, False
    # A grid grown one square off would put the finders a square away from where they are
    # (along the shorter, more foreshortened, grid step at least).
    step_i, step_j = _steps(H, p_mm[idx], layout.square_mm)
    square_px = float(
        np.median(np.minimum(np.linalg.norm(step_i, axis=1), np.linalg.norm(step_j, axis=1)))
    )
    finder_err = np.linalg.norm(_apply(H, finder_mm) - finder_px, axis=1)
    if finder_err.max() > 0.3 * square_px:
        return None, False
    face_id = early_id if clear else _read_bar(grey, H, layout)
    if face_id is None:
        return None, False
    face = flag.face(face_id)
    known = face.corner_index(grid_ij[idx]) >= 0
    idx, q_out = idx[known], q_out[known]
    quality, accepted, reason, h_rms = _grid_quality(
        q_out, grid_ij[idx], p_mm[idx], len(face.grid_ij), layout.square_mm, limits
    )
    detection = FaceDetection(
        face_id=face_id,
        q_px=q_out,
        grid_ij=grid_ij[idx].astype(np.int64),
        quality=quality,
        accepted=accepted,
        reason=reason,
        homography_rms_px=h_rms,
        # All three finders: where the grid puts a hidden one.
        finder_px=_apply(H, layout.finder_centres_mm()) if len(finder_px) < 3 else finder_px.copy(),
    )
    return detection, False


def _drop_outliers(p_mm: np.ndarray, q: np.ndarray, square_mm: float) -> np.ndarray:
    """Corners (N,) bool to keep: a corner further than max(0.5 px, 0.04 squares) from
    where the homography of all the others puts it (a saddle made by an occluding edge
    next to a hidden corner, say) is dropped, worst first, at most a fifth of them; a
    grid bad all over is left for the quality check to reject."""
    keep = np.ones(q.shape[0], bool)
    for _ in range(q.shape[0] // 5):
        if keep.sum() < 8:
            break
        H = _homography(p_mm[keep], q[keep])
        if H is None:
            break
        res = np.linalg.norm(_apply(H, p_mm) - q, axis=1)
        worst = int(np.argmax(np.where(keep, res, -1.0)))
        others = keep.copy()
        others[worst] = False
        H_others = _homography(p_mm[others], q[others])
        if H_others is None:
            break
        loo = float(np.linalg.norm(_apply(H_others, p_mm[worst : worst + 1])[0] - q[worst]))
        step = np.linalg.norm(_apply(H_others, p_mm[worst : worst + 1] + [square_mm, 0.0])[0]
                              - _apply(H_others, p_mm[worst : worst + 1])[0])  # fmt: skip
        if loo <= max(0.5, 0.04 * step):
            break
        keep[worst] = False
    return keep


def _grow_grid(
    grey: np.ndarray,
    layout: FaceLayout,
    finder_mm: np.ndarray,
    finder_px: np.ndarray,
    grid_ij: np.ndarray,
    p_mm: np.ndarray,
) -> np.ndarray | None:
    """Corners grown ring by ring from (0, 0): (M, 2) pixels, NaN where not found; None
    when the corner at the origin is not there (the triplet is no face)."""
    m = grid_ij.shape[0]
    q = np.full((m, 2), np.nan)
    tried = np.zeros(m, bool)
    # Rings max(i, j) = k, taken as waves {0}, {1}, {2, 3}, {4, ...}: each wave's
    # homography is good enough to reach twice as far as it has grown.
    ring = grid_ij.max(axis=1)
    wave_of = np.minimum(np.ceil(np.log2(ring + 1)), 3).astype(int)
    square_mm = layout.square_mm
    # Black squares: (i + j) even; the corner (i, j) has square (i, j) up-left of it.
    dark_main = (grid_ij.sum(axis=1) % 2) == 0
    for k in range(int(wave_of.max()) + 1):
        found = np.all(np.isfinite(q), axis=1)
        src = np.concatenate([finder_mm, p_mm[found]])
        dst = np.concatenate([finder_px, q[found]])
        if found.sum() >= 8:  # enough corners: the finders only guide the first rings
            src, dst = p_mm[found], q[found]
        H = _homography(src, dst)
        if H is None:
            return None
        wave = np.flatnonzero((wave_of == k) & ~tried)
        tried[wave] = True
        pred, e_x, e_y = _predict(H, p_mm[wave], square_mm)
        step = np.minimum(np.linalg.norm(e_x, axis=1), np.linalg.norm(e_y, axis=1))
        if not np.all(np.isfinite(step)) or step.min() < 3.0:
            return None if k == 0 else q
        half = int(np.clip(np.round(0.35 * step.min()), 2, 12))
        got = coarse_corners(grey, pred, half)
        off = np.linalg.norm(got - pred, axis=1)
        tol = (0.3 if found.sum() < 4 else 0.2) * step
        polarity, contrast = saddle_polarity(grey, got, e_x, e_y)
        ok = (
            np.isfinite(off)
            & (off <= tol)
            & (contrast >= _MIN_SADDLE_CONTRAST)
            & ((polarity < 0) == dark_main[wave])
        )
        if k == 0 and not ok.all():
            return None
        q[wave[ok]] = got[ok]
    return q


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
    v = bilinear(grey, _apply(H, pts))
    if np.isnan(v).any():
        return None
    square_vals = v[: 9 * n_squares].reshape(n_squares, -1)
    black = np.median(square_vals[is_black])
    white = np.median(square_vals[~is_black])
    if not white - black > 0:
        return None
    vals = v[9 * n_squares :].reshape(CODE_LENGTH, -1)
    return (vals - black) / (white - black)


def _read_bar(grey: np.ndarray, H: np.ndarray, layout: FaceLayout) -> int | None:
    """The face id the numbering bar reads, or None when any cell is unclear."""
    level = _bar_levels(grey, H, layout)
    if level is None:
        return None
    dark = level < 0.35
    light = level > 0.65
    if not np.all(dark.all(axis=1) | light.all(axis=1)):
        return None
    return decode_face_code(dark.all(axis=1))


def _read_bar_early(grey: np.ndarray, H: np.ndarray, layout: FaceLayout) -> tuple[bool, int | None]:
    """(clear, face id or None): clear when every bar cell reads a tenth of the
    black-white range inside the thresholds of :func:`_read_bar`, so that corners a
    fraction of a pixel away read the same."""
    level = _bar_levels(grey, H, layout)
    if level is None:
        return False, None
    dark = (level < 0.25).all(axis=1)
    if not np.all(dark | (level > 0.75).all(axis=1)):
        return False, None
    return True, decode_face_code(dark)


# quality ----------------------------------------------------------------------------------
def _line_rms(q: np.ndarray, key: np.ndarray) -> float:
    """Worst RMS distance of the points sharing each key value (3 or more) to their
    total-least-squares line: the square root of the smaller eigenvalue of their 2 x 2
    scatter per point."""
    key = np.asarray(key, dtype=np.int64) - int(np.min(key))
    n = np.bincount(key).astype(np.float64)
    mean_x = np.bincount(key, q[:, 0]) / np.maximum(n, 1)
    mean_y = np.bincount(key, q[:, 1]) / np.maximum(n, 1)
    dx, dy = q[:, 0] - mean_x[key], q[:, 1] - mean_y[key]
    sxx = np.bincount(key, dx * dx) / np.maximum(n, 1)
    syy = np.bincount(key, dy * dy) / np.maximum(n, 1)
    sxy = np.bincount(key, dx * dy) / np.maximum(n, 1)
    smallest = 0.5 * (sxx + syy) - np.sqrt(0.25 * (sxx - syy) ** 2 + sxy**2)
    smallest = np.where(n >= 3, np.maximum(smallest, 0.0), 0.0)
    return float(np.sqrt(smallest.max())) if smallest.size else 0.0


def _grid_quality(
    q: np.ndarray,
    grid_ij: np.ndarray,
    p_mm: np.ndarray,
    n_total: int,
    square_mm: float,
    limits: QualityLimits,
) -> tuple[float, bool, str, float]:
    """(quality score, accepted, reason, homography RMS px) of a grid."""
    n = q.shape[0]
    fraction = n / n_total
    H = _homography(p_mm, q) if n >= 4 else None
    if H is None:
        return 0.0, False, f"only {n} corners", float("nan")
    h_rms = float(np.sqrt(np.mean(np.sum((_apply(H, p_mm) - q) ** 2, axis=1))))
    line = max(_line_rms(q, grid_ij[:, 0]), _line_rms(q, grid_ij[:, 1]))
    # Equidistance: the grid rectified by its homography, steps against the square.
    Hinv = np.linalg.inv(H)
    r = _apply(Hinv, q)
    grid = np.full((int(grid_ij[:, 1].max()) + 2, int(grid_ij[:, 0].max()) + 2, 2), np.nan)
    grid[grid_ij[:, 1], grid_ij[:, 0]] = r
    steps = np.concatenate(
        [
            np.linalg.norm(np.diff(grid, axis=0), axis=2).ravel(),
            np.linalg.norm(np.diff(grid, axis=1), axis=2).ravel(),
        ]
    )
    steps = steps[np.isfinite(steps)]
    spacing = float(np.max(np.abs(steps / square_mm - 1.0))) if steps.size else 0.0
    terms = {
        "homography RMS": (h_rms, limits.homography_rms_px, "px"),
        "row/column straightness RMS": (line, limits.line_rms_px, "px"),
        "spacing error": (spacing, limits.spacing_rel, ""),
    }
    score = fraction
    reasons = []
    if fraction < limits.min_corner_fraction:
        reasons.append(f"{n} of {n_total} corners found")
    for name, (value, limit, unit) in terms.items():
        score *= max(0.0, 1.0 - 0.5 * value / limit)
        if not value <= limit:
            reasons.append(f"{name} {value:.3g}{unit} > {limit:.3g}{unit}")
    return float(np.clip(score, 0.0, 1.0)), not reasons, "; ".join(reasons), h_rms


# merging ----------------------------------------------------------------------------------
def _merge(found: list[FaceDetection]) -> list[FaceDetection]:
    """One detection per id: duplicates at one place keep the better; an id seen at two
    places (a copy of the flag, or a misread) rejects both."""
    by_id: dict[int, list[FaceDetection]] = {}
    for det in found:
        by_id.setdefault(det.face_id, []).append(det)
    out = []
    for face_id in sorted(by_id):
        dets = sorted(by_id[face_id], key=lambda d: (d.accepted, len(d.q_px), d.quality))[::-1]
        best = dets[0]
        others = [d for d in dets[1:] if not _same_place(best, d)]
        if others:
            out.append(
                FaceDetection(
                    face_id,
                    best.q_px,
                    best.grid_ij,
                    best.quality,
                    False,
                    f"face {face_id} seen at {len(others) + 1} places in one image",
                    best.homography_rms_px,
                    best.finder_px,
                )  # fmt: skip
            )
        else:
            out.append(best)
    return out


def _same_place(a: FaceDetection, b: FaceDetection) -> bool:
    return bool(np.max(np.linalg.norm(a.finder_px - b.finder_px, axis=1)) < 0.1 * np.ptp(a.q_px))
