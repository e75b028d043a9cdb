"""Flag faces from two finders when the third is hidden (a thumb over the Y marker):
:mod:`probescan.flag.detect` step 8."""

from __future__ import annotations

import numpy as np

from probescan.flag.corners import bilinear, coarse_corners, saddle_polarity
from probescan.flag.finder import Finders
from probescan.flag.grid import MIN_SADDLE_CONTRAST, QualityLimits, face_from_frame, same_place
from probescan.flag.layout import FaceLayout
from probescan.flag.model import FlagModel
from probescan.flag.records import FaceDetection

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


def _pair_hypotheses(
    grey: np.ndarray, finders: Finders, used: set[int], layout: FaceLayout, sigma: float
) -> list[tuple[int, int, np.ndarray]]:
    """(O, X, y-axis seeds (S, 2) px per mm) for marker pairs not in a face yet that
    could be a face's O and X, most plausible first: their spacing in module units (the
    markers' widths along the cross-check line nearest O-X) fits O-X; the white quiet
    zone between them is clearly lighter than both markers' dark centres; and the
    chessboard's first row of squares alternates black and white where the best seed
    puts it. The seeds are the y axes perspective allows (turned up to 35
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
    # The module along O-X: the markers' widths (7 modules) along the cross-check line
    # nearest the O-X direction (a steep view shortens the other axis by 3, so the mean
    # module over the four lines is no measure of the spacing along x).
    along = (
        np.abs((q[b] - q[a]) @ _UNIT_DIRECTIONS.T)
        / np.maximum(np.linalg.norm(q[b] - q[a], axis=1), 1e-9)[:, None]
    )
    line = np.argmax(along, axis=1)
    w_a = finders.width_px[a, line] * _DIRECTION_STEPS_PX[line]
    w_b = finders.width_px[b, line] * _DIRECTION_STEPS_PX[line]
    module_x = np.where(np.isfinite(w_a + w_b), (w_a + w_b) / 14.0, 0.5 * (m[a] + m[b]))
    spacing = np.linalg.norm(q[b] - q[a], axis=1) / module_x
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
    squares about it (as :func:`probescan.flag.detect._screen`) fixes the y axis."""
    f_mm = layout.finder_centres_mm()
    c_mm = layout.corners_mm(np.zeros((1, 2), np.int64))[0] - f_mm[0]
    perp = np.array([-axis_px[1], axis_px[0]])
    # The window within the shorter square side the seeds allow (a steep view squeezes
    # the y axis by 3: a window of the x axis' square would reach the next corners).
    short = min(float(np.linalg.norm(axis_px)), float(np.linalg.norm(seeds, axis=1).min()))
    half = int(np.clip(np.round(0.4 * layout.square_mm * short), 2, 12))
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
    ok &= (contrast >= MIN_SADDLE_CONTRAST) & (-polarity > 0.5 * squares)
    return frames[ok]


def faces_from_pairs(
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
                det, _ = face_from_frame(
                    grey, flag, limits, f_mm[:2], np.stack([q_o, q_x]), f_mm, anchor_px,
                    min_found=min_found, need_clear_bar=True,
                )  # fmt: skip
                good = det is not None and (det.accepted or bool(det.candidates))
                if good and len(det.q_px) >= min_found:
                    faces.append(det)
        distinct = [d for k, d in enumerate(faces) if not any(
            e.face_id == d.face_id and same_place(e, d) for e in faces[:k])]  # fmt: skip
        if len(distinct) == 1:
            out.append(distinct[0])
            taken.update(pair)
    return out
