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

import numpy as np

from probescan.errors import InputError
from probescan.flag.corners import bilinear
from probescan.flag.finder import Finders, as_grey, binarise, find_finders, noise_sigma
from probescan.flag.grid import QualityLimits, face_from_frame, same_place
from probescan.flag.layout import FaceLayout
from probescan.flag.model import FlagModel
from probescan.flag.pairs import faces_from_pairs
from probescan.flag.records import FaceDetection

# Perspective shortens one face axis against the other: by 3.5 at 73 degrees (the virtual
# rig's tracking campaign: faces at 65-70 degrees, 7 px squares, whose finders are found,
# made the difference between one common face and none; 2.2 stopped at 63 degrees).
_RATIO_SLACK = 3.5
_MIN_SIN_ANGLE = np.sin(np.deg2rad(25.0))
_MODULE_SLACK = 2.5
# Triplets kept for the screen, most plausible first. The screen is vectorised and cheap;
# in cluttered rooms 300-450 triplets pass the geometric checks with the ratio slack of
# 3.5, so a cap of a few hundred would cut real faces.
_MAX_TRIPLETS = 2000
# Of the 3 x 3 squares nearest O, how many must show the chessboard's colour for a
# triplet to be grown: 8, so that a thumb or the probe's shaft over one of them does not
# cost the face (the grid, the bar and the finders' check decide after).
_SCREEN_MIN_RIGHT = 8


def detector_grey(image: np.ndarray, source: str = "image") -> np.ndarray:
    """The image as :func:`detect_faces` works on it (:func:`~probescan.flag.finder.
    as_grey`), checked: ``InputError(source, ...)`` when it is not a 2-D grey or
    3-channel array of numbers, or too small to hold a face."""
    try:
        grey = as_grey(image)
    except ValueError as exc:
        raise InputError(source, str(exc)) from None
    if min(grey.shape) < 16:
        raise InputError(source, f"too small to hold a flag face: {grey.shape}")
    return grey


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
        Grids whose bar was not read first (``face_id`` 0, ``candidates``), then the
        faces in id order; rejected faces too (``accepted`` False, with the reason). An
        image without a flag gives an empty list.

    Raises
    ------
    InputError
        When ``image`` is not a 2-D grey or 3-channel array of numbers.
    """
    limits = limits or QualityLimits()
    grey = detector_grey(image)
    layout = flag.layout
    sigma = noise_sigma(grey)
    masks = binarise(grey, windows_px=windows_px, sigma=sigma)
    finders = find_finders(grey, masks=masks, row_step=row_step, sigma=sigma)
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
    found.extend(faces_from_pairs(grey, finders, used, refused_ox, flag, limits, sigma))
    return _merge(found)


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
    affine guess is good enough), black and white each side of their mean (at least
    :data:`_SCREEN_MIN_RIGHT` of the 9, with contrast between those). Cheap, and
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
    right = np.where(black, v < mid[:, None], v > mid[:, None])  # (T, 9); NaN: False
    ok = right.sum(axis=1) >= _SCREEN_MIN_RIGHT
    # over the squares of the right colour (8 right leave both colours some)
    contrast = np.min(np.where(~black & right, v, np.inf), 1) - np.max(
        np.where(black & right, v, -np.inf), 1
    )
    ok &= contrast > 4.0 * sigma
    return [triplets[k] for k in np.flatnonzero(ok)]


def _face_from_triplet(
    grey: np.ndarray,
    finders: Finders,
    triplet: tuple[int, int, int],
    flag: FlagModel,
    limits: QualityLimits,
) -> tuple[FaceDetection | None, bool]:
    finder_mm = flag.layout.finder_centres_mm()
    finder_px = finders.q_px[list(triplet)]
    return face_from_frame(grey, flag, limits, finder_mm, finder_px, finder_mm, finder_px)


def _merge(found: list[FaceDetection]) -> list[FaceDetection]:
    """One detection per id: duplicates at one place keep the better; an id seen at two
    places (a copy of the flag, or a misread) rejects both."""
    by_id: dict[int, list[FaceDetection]] = {}
    for det in found:
        by_id.setdefault(det.face_id, []).append(det)
    out = by_id.pop(0, [])  # grids whose bar was not read: each on its own
    for face_id in sorted(by_id):
        dets = sorted(by_id[face_id], key=lambda d: (d.accepted, len(d.q_px), d.quality))[::-1]
        best = dets[0]
        others = [d for d in dets[1:] if not same_place(best, d)]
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
