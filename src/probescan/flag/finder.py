"""QR-style finder markers in one image: run-length scanning for 1:1:3:1:1.

The image is binarised (dark = 1) at a few thresholds: local means over two window sizes
(uneven light, faces at different brightness) and one global Otsu level. Every binary
image is run-length encoded row by row at once (numpy, one ``np.diff`` over the whole
image with a separator column between rows); five consecutive runs dark-light-dark-light-
dark whose lengths are in the proportion 1:1:3:1:1 (within a tolerance) are row hits.
Hits in neighbouring rows at the same place are clustered, and every cluster is cross-
checked, as ZXing and quirc do, along the vertical and both diagonals (and the horizontal
again) through its centre: each line must also cross the marker as 1:1:3:1:1. The centre
is then the least-squares point of the four lines' pattern midpoints (sub-pixel: each
midpoint averages the centre run's and the two symmetric pairs of run boundaries'), and
the module size the mean run scale. Duplicates (the same marker from several thresholds)
are merged.

Speed: the scan of one 1600 x 1200 binary image costs a few milliseconds; scanning every
second row (``row_step=2``) halves it and still crosses the 3-module centre of any marker
with modules of 1.5 px or more several times.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from probescan.camera.grey import to_grey

# Allowed deviation of the inner runs (light, dark centre, light) from 1, 3 and 1 modules,
# the module taken from those three runs; of an outer dark run from 1 module. One outer run
# may be longer (a marker's outer ring merges with the face's black edge when the quiet
# zone between them is blurred away at a steep view) or thinner, down to 0.35 modules (the
# local threshold thins a blurred ring between bright areas: 1 px of a 2.4 px module on
# the virtual rig's renders).
_TOL_INNER = np.array([0.65, 1.3, 0.65])
# The centre run against the light runs beside it: 3 as printed, 1 on a chessboard.
_CENTRE_RATIO = (1.7, 6.0)
_TOL_OUTER = 0.7
_MIN_OUTER = 0.35
_MIN_TOTAL_PX = 7
_SEPARATOR = 2
# How far (in horizontal pattern widths) a cross-check line may reach each way from the
# centre: the centre, a light run and a whole outer run (3.5 modules) at up to 3 times the
# horizontal module (perspective stretches a marker along one direction).
_REACH_WIDTHS = 1.6
_DIRECTIONS = np.array([[1, 0], [0, 1], [1, 1], [1, -1]])
_MAX_ASPECT = 4.0
# Horizontal against vertical width from which no diagonal is asked (_cross_check).
_SQUEEZED = 2.0
# Line samples up to which one vectorised call beats calls grouped by reach.
_ONE_CALL_SAMPLES = 200_000
# Pixels per band of rows scanned at once.
_BAND_PIXELS = 1 << 19


@dataclass(frozen=True)
class Finders:
    """Finder markers found in one image.

    Attributes
    ----------
    q_px : ndarray of shape (N, 2), float64, pixels
        Marker centres (pixel-centre origin).
    module_px : ndarray of shape (N,), float64, pixels
        Module size (mean over the four cross-check directions, steps of one pixel).
    width_px : ndarray of shape (N, 4), float64, pixels
        Pattern width (7 modules) along the horizontal, vertical and the two diagonals
        (diagonal widths in pixel steps of sqrt(2) px); NaN along a diagonal that did not
        cross the marker as 1:1:3:1:1 (in any of the merged candidates).
    support : ndarray of shape (N,), int
        Row hits (over all thresholds) behind each marker.
    """

    q_px: np.ndarray
    module_px: np.ndarray
    width_px: np.ndarray
    support: np.ndarray

    def __len__(self) -> int:
        return int(self.q_px.shape[0])


def as_grey_float(image: np.ndarray) -> np.ndarray:
    """The image grey (:func:`~probescan.camera.grey.to_grey`) as contiguous float32, (H, W)."""
    return np.ascontiguousarray(to_grey(image), dtype=np.float32)


def as_grey(image: np.ndarray) -> np.ndarray:
    """The image as the detector works on it: a 2-D uint8 image as it is (no copy: the
    8-bit path skips the float conversion), anything else as :func:`as_grey_float`."""
    image = np.asarray(image)
    if image.ndim == 2 and image.dtype == np.uint8:
        return image
    return as_grey_float(image)


def noise_sigma(grey: np.ndarray) -> float:
    """Robust estimate of the pixel noise's standard deviation, grey levels.

    The median of the steps between horizontal neighbours (``/ 0.954``: the median of
    ``|N(0, 2 sigma^2)|``), over a subsample of the rows, leaving out the steps inside
    exactly flat stretches (three equal steps of 0 in a row: a saturated or uniform area,
    which says nothing of the noise and would make the median 0) and steps between two
    pixels at the image's extreme values (clipped). The result is at least the rounding's
    own noise on integer images (``1 / sqrt(12)`` of a level; 0 for float images), and
    that floor where the steps left are edges, not noise (their median over a quarter of
    the grey range: a clean binary print).
    """
    h, w = grey.shape
    sub = grey[:: max(1, h // 64), :: max(1, w // 1024)].astype(np.float32)
    lo, hi = float(sub.min()), float(sub.max())
    d = np.diff(sub, axis=1)
    flat = d == 0
    run = flat.copy()
    run[:, 1:-1] &= flat[:, :-2] & flat[:, 2:]  # a zero step between two zero steps
    at_lo, at_hi = sub <= lo, sub >= hi
    clipped = (at_lo[:, :-1] & at_lo[:, 1:]) | (at_hi[:, :-1] & at_hi[:, 1:])
    steps = np.abs(d[~run & ~clipped])
    floor = 1.0 / np.sqrt(12.0) if np.issubdtype(grey.dtype, np.integer) else 0.0
    if steps.size == 0:
        return floor
    median = float(np.median(steps))
    if median > 0.25 * (hi - lo):  # the steps left are edges (a clean binary print)
        return floor
    return max(median / 0.954, floor)


def binarise(
    grey: np.ndarray, *, windows_px: Sequence[int] | None = None, sigma: float | None = None
) -> np.ndarray:
    """Dark masks of a grey image at several thresholds.

    Parameters
    ----------
    grey : ndarray of shape (H, W), uint8 or float32
    windows_px : sequence of int, optional
        Box sizes of the local-mean thresholds (default: 1/65 and 1/20 of the image's
        short side). The small window keeps a dim face's markers apart next to a bright
        one (a large window's mean there is the bright face's); the large one holds
        whole markers of close, large faces.
    sigma : float, optional
        The image's noise (default: :func:`noise_sigma`; pass it when already known).

    Returns
    -------
    ndarray of shape (M + 1, H, W), uint8
        One mask per window (M of them): 1 where darker than the local mean by more than
        four noise sigmas (and at least 2 % of the image's grey range); the margin keeps
        flat, noisy areas out of the masks (they would fill them with random runs). Then
        one more, the dim-face mask: the same margin under the smallest window's local
        mean after a minimum filter of the same size, i.e. the darkest local mean nearby.
        A face lit only by ambient light beside a brightly lit one (40 grey levels of
        contrast beside 200) has its markers' light rings below the local mean wherever
        the window reaches over the bright face; the darkest mean nearby is the dim
        face's own.
    """
    h, w = grey.shape
    if windows_px is None:
        short = min(h, w)
        windows_px = (max(11, short // 65), max(31, short // 20))
    lo, hi = np.percentile(grey[:: max(1, h // 200), :: max(1, w // 200)], [0.5, 99.5])
    sigma = noise_sigma(grey) if sigma is None else sigma
    offset = max(4.0 * sigma, 0.02 * float(hi - lo), 1e-12)
    # The local means are smooth: compute them at a quarter size (several times cheaper).
    f = 4 if min(h, w) >= 16 * 4 else 1
    small = cv2.resize(grey, (w // f, h // f), interpolation=cv2.INTER_AREA) if f > 1 else grey
    small = small.astype(np.float32)
    eight_bit = grey.dtype == np.uint8
    masks = np.empty((len(windows_px) + 1, h, w), np.uint8)
    sizes = [max(3, int(size) // f) | 1 for size in windows_px]
    means = [cv2.blur(small, (size, size), borderType=cv2.BORDER_REPLICATE) for size in sizes]
    smallest = int(np.argmin(sizes))
    kernel = np.ones((sizes[smallest], sizes[smallest]), np.uint8)
    means.append(cv2.erode(means[smallest], kernel, borderType=cv2.BORDER_REPLICATE))
    for k, mean in enumerate(means):
        level = mean - offset
        if eight_bit:  # integer grey < level  <=>  grey < ceil(level): compare in 8 bits
            level = np.clip(np.ceil(level), 0, 255).astype(np.uint8)
        if f > 1:
            level = cv2.resize(level, (w, h), interpolation=cv2.INTER_LINEAR)
        np.less(grey, level, out=masks[k].view(bool))
    return masks


def _ratio_ok(
    lengths: np.ndarray, complete: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Which (N, 5) run-length rows fit 1:1:3:1:1, and their widths (7 modules).

    ``complete`` (N, 2) says whether each outer run ended (rather than reaching the end
    of the line looked at); an outer run that did not end counts only as long.
    """
    module = lengths[:, 1:4].sum(axis=1) / 5.0
    dev = np.abs(lengths[:, 1:4] - module[:, None] * np.array([1.0, 3.0, 1.0]))
    ok = np.all(dev <= module[:, None] * _TOL_INNER, axis=1)
    ratio = lengths[:, 2] / np.maximum(0.5 * (lengths[:, 1] + lengths[:, 3]), 1e-9)
    ok &= (ratio >= _CENTRE_RATIO[0]) & (ratio <= _CENTRE_RATIO[1])
    outer = lengths[:, [0, 4]]
    done = np.ones(outer.shape, bool) if complete is None else complete
    tight = done & (np.abs(outer - module[:, None]) <= _TOL_OUTER * module[:, None])
    ok &= np.all(outer >= _MIN_OUTER * module[:, None], axis=1) & tight.any(axis=1)
    width = 7.0 * module
    return ok & (width >= _MIN_TOTAL_PX), width


def row_hits(dark: np.ndarray, *, row_step: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Row-scan hits of 1:1:3:1:1 in a dark mask.

    Parameters
    ----------
    dark : ndarray of shape (H, W), uint8
        1 where dark.
    row_step : int
        Scan every ``row_step``-th row.

    Returns
    -------
    q_px : ndarray of shape (N, 2), float64
        Pattern centres (x sub-pixel from the run boundaries, y the row).
    total_px : ndarray of shape (N,), float64
        Pattern widths.
    """
    b = dark[::row_step]
    h, w = b.shape
    # In bands of rows (runs never cross a row): the temporaries stay in the cache.
    band = max(1, _BAND_PIXELS // (w + 1))
    parts = [_band_hits(b[r0 : r0 + band], r0) for r0 in range(0, h, band)]
    q = np.concatenate([p[0] for p in parts]) if parts else np.zeros((0, 2))
    total = np.concatenate([p[1] for p in parts]) if parts else np.zeros(0)
    q[:, 1] *= row_step
    return q, total


def _band_hits(b: np.ndarray, row0: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`row_hits` in rows ``row0`` on of a mask, given as ``b``; rows counted in
    scanned rows."""
    h, w = b.shape
    padded = np.full((h, w + 1), _SEPARATOR, np.int8)
    padded[:, :w] = b
    flat = padded.ravel()
    starts = np.concatenate([[0], np.flatnonzero(flat[1:] != flat[:-1]) + 1])
    lengths = np.diff(np.append(starts, flat.size))
    values = flat[starts]
    n = starts.size
    if n < 5:
        return np.zeros((0, 2)), np.zeros(0)
    k = np.flatnonzero(values[2 : n - 2] == 1) + 2
    k = k[(values[k - 1] == 0) & (values[k + 1] == 0) & (values[k - 2] == 1) & (values[k + 2] == 1)]
    # A cheap integer screen first, a little looser than the test that follows (which
    # decides): the centre run at least 1.6 times the light runs beside it (most dark
    # runs fail), 5 px inside, each inner and outer run near its share of the inner three.
    light = lengths[k - 1] + lengths[k + 1]
    k = k[(10 * lengths[k] >= 8 * light) & (lengths[k] + light >= 5)]
    a, b, c, d, e = (lengths[k + i] for i in (-2, -1, 0, 1, 2))
    inner = b + c + d
    k = k[
        (100 * np.minimum(b, d) >= 6 * inner)
        & (100 * np.maximum(b, d) <= 34 * inner)
        & (50 * c >= 16 * inner)
        & (50 * c <= 44 * inner)
        & (100 * np.minimum(a, e) >= 6 * inner)
    ]
    runs = np.stack([lengths[k - 2], lengths[k - 1], lengths[k], lengths[k + 1], lengths[k + 2]], 1)
    ok, total = _ratio_ok(runs.astype(np.float64))
    k, runs, total = k[ok], runs[ok], total[ok]
    s = starts[k].astype(np.float64)  # first pixel of the centre run
    # Two symmetric midpoints (centre run, inner boundaries), averaged; the outer
    # boundaries are left out (an outer run may have merged with the face's edge).
    mid_centre = s + 0.5 * (runs[:, 2] - 1)
    mid_inner = 0.5 * ((s - runs[:, 1]) + (s + runs[:, 2] + runs[:, 3] - 1))
    mid = 0.5 * (mid_centre + mid_inner)
    row = np.floor(mid / (w + 1))
    x = mid - row * (w + 1)
    return np.stack([x, row + row0], axis=1), total


def _cluster(
    q: np.ndarray, total: np.ndarray, row_step: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row hits grouped by place and size: centres (K, 2), widths (K,), hit counts (K,).

    Hits are chained only between scanned rows at most two apart, at nearly the same x
    and width, so that a marker's hits do not run into those of a structure beside it
    across the white gap between them (the numbering bar below the O marker, say).
    """
    if q.shape[0] == 0:
        return np.zeros((0, 2)), np.zeros(0), np.zeros(0, int)
    tree = cKDTree(q)
    dy_max = 2 * row_step + 0.5
    pairs = tree.query_pairs(r=max(dy_max, 0.2 * float(total.max())), output_type="ndarray")
    if pairs.size:
        a, b = pairs[:, 0], pairs[:, 1]
        small = np.minimum(total[a], total[b])
        near = (np.abs(q[a, 0] - q[b, 0]) <= np.maximum(1.0, 0.12 * small)) & (
            np.abs(q[a, 1] - q[b, 1]) <= dy_max
        )
        similar = np.abs(total[a] - total[b]) <= 0.3 * small
        a, b = a[near & similar], b[near & similar]
    else:
        a = b = np.zeros(0, int)
    n = q.shape[0]
    graph = coo_matrix((np.ones(a.size), (a, b)), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    count = np.bincount(label)
    centre = (
        np.stack([np.bincount(label, q[:, 0]), np.bincount(label, q[:, 1])], 1) / count[:, None]
    )
    width = np.bincount(label, total) / count
    return centre, width, count


def _line_check(
    masks: np.ndarray,
    which: np.ndarray,
    centre: np.ndarray,
    direction: np.ndarray,
    reach: np.ndarray,
    min_range: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """1:1:3:1:1 along one line through each centre.

    ``masks`` (M, H, W) holds the dark masks, ``which`` (K,) the mask of each line,
    ``direction`` (K, 2) its pixel step and ``reach`` (K,) how many steps it goes each way.
    With ``min_range``, ``masks`` is the grey image (1, H, W) instead, and each line is
    binarised at the middle of its own grey range (dark below), lines whose range is
    below ``min_range`` failing: the line-local threshold of a steeply seen marker
    (below). Returns ok (K,), the pattern midpoint's offset from the centre along the
    direction (K,) in steps, and the pattern width (K,) in steps.
    """
    m, h, w = masks.shape
    flat = masks.reshape(-1)
    k = centre.shape[0]
    t = np.arange(int(reach.max()) + 1)
    c = np.rint(centre).astype(np.int64)
    cx, cy = c[:, 0], c[:, 1]
    start_in = (cx >= 0) & (cx < w) & (cy >= 0) & (cy < h)
    base = (which * h + np.clip(cy, 0, h - 1)) * w + np.clip(cx, 0, w - 1)
    big = np.iinfo(np.int64).max
    raw = []
    for sign in (1, -1):
        dx, dy = sign * direction[:, 0], sign * direction[:, 1]
        # The line's last step inside the image and the reach; it is a prefix of the line
        # (the image is convex), so run lengths are differences of prefix counts.
        last = np.minimum.reduce([
            reach,
            np.where(dx > 0, w - 1 - cx, np.where(dx < 0, cx, big)),
            np.where(dy > 0, h - 1 - cy, np.where(dy < 0, cy, big)),
        ])  # fmt: skip
        last = np.where(start_in, last, -1)
        real = t <= last[:, None]
        idx = base[:, None] + (dy * w + dx)[:, None] * np.minimum(t, np.maximum(last, 0)[:, None])
        raw.append((real, flat[idx], last))
    bright = None
    if min_range is not None:
        # The middle of each line's own range, over both halves' samples inside the image.
        # (within 0.4 of the reach, 0.64 pattern widths: the marker, not its surroundings)
        near = t[None, :] <= 0.4 * reach[:, None]
        g = [np.where(real & near, v.astype(np.float32), np.nan) for real, v, _ in raw]
        both = np.concatenate(g, axis=1)
        low, high = np.nanmin(both, axis=1), np.nanmax(both, axis=1)
        mid = 0.5 * (low + high)
        bright = ~(high - low >= min_range)  # a line without the contrast fails below
    halves = []
    for real, v, last in raw:
        if min_range is not None:
            v = (v.astype(np.float32) < mid[:, None]).astype(np.uint8)
        v = np.where(real, v, np.uint8(_SEPARATOR))
        change = np.zeros(v.shape, np.int16)
        np.cumsum(v[:, 1:] != v[:, :-1], axis=1, dtype=np.int16, out=change[:, 1:])
        n_real = last + 1
        upto = [np.minimum((change <= r).sum(axis=1), n_real) for r in range(3)]
        runs = np.stack([upto[0], upto[1] - upto[0], upto[2] - upto[1]], axis=1)
        # Runs 0 and 1 must end inside the line and run 2 (outer, dark) begin there; run
        # 2 is complete when a light pixel (not the line's end) follows it.
        n2 = (change <= 2).sum(axis=1)
        after = v[np.arange(k), np.minimum(n2, v.shape[1] - 1)]
        ended = (n2 < v.shape[1]) & (after == 0)
        begun = (change <= 1).sum(axis=1) <= last
        halves.append((runs, begun & (v[:, 0] == 1), ended))
    (fwd, ok_f, end_f), (bwd, ok_b, end_b) = halves
    centre_run = fwd[:, 0] + bwd[:, 0] - 1
    lengths = np.stack([bwd[:, 2], bwd[:, 1], centre_run, fwd[:, 1], fwd[:, 2]], 1)
    ok, total = _ratio_ok(lengths.astype(np.float64), np.stack([end_b, end_f], axis=1))
    # Midpoints in steps from the centre pixel: centre run and inner boundaries.
    mid_c = 0.5 * ((fwd[:, 0] - 1) - (bwd[:, 0] - 1))
    mid_i = 0.5 * ((fwd[:, 0] + fwd[:, 1] - 1) - (bwd[:, 0] + bwd[:, 1] - 1))
    offset = 0.5 * (mid_c + mid_i)
    ok = ok & ok_f & ok_b
    if bright is not None:
        ok &= ~bright
    return ok, offset, total


def _line_check_chunked(
    masks: np.ndarray,
    which: np.ndarray,
    centre: np.ndarray,
    direction: np.ndarray,
    reach: np.ndarray,
    min_range: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_line_check` over lines grouped by reach (so small markers do not pay for
    the largest one's line length)."""
    k = centre.shape[0]
    ok, offset, total = np.zeros(k, bool), np.zeros(k), np.zeros(k)
    if k == 0:
        return ok, offset, total
    if k * int(reach.max()) <= _ONE_CALL_SAMPLES:
        return _line_check(masks, which, centre, direction, reach, min_range)
    group = np.floor(np.log2(np.maximum(reach, 1))).astype(int)
    for g in np.unique(group):
        sel = np.flatnonzero(group == g)
        ok[sel], offset[sel], total[sel] = _line_check(
            masks, which[sel], centre[sel], direction[sel], reach[sel], min_range
        )
    return ok, offset, total


def _line_check_both(
    masks: np.ndarray,
    grey: np.ndarray | None,
    min_range: float,
    which: np.ndarray,
    centre: np.ndarray,
    direction: np.ndarray,
    reach: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_line_check_chunked` on the masks, and the lines that fail there once more
    on the grey image (``grey``, when given) at each line's own mid-range threshold.

    At a steep view (65-75 degrees) a marker's modules along the foreshortened direction
    are 1.2-1.7 px and the blur leaves its one-module light and dark rings a fraction of
    the contrast: a local-mean threshold with a noise margin merges them, the line's
    own mid-range does not (its samples within 0.64 pattern widths: the marker's
    levels, not a bright neighbour's)."""
    ok, offset, total = _line_check_chunked(masks, which, centre, direction, reach)
    if grey is None:
        return ok, offset, total
    again = np.flatnonzero(~ok)
    if again.size:
        ok_g, off_g, tot_g = _line_check_chunked(
            grey[None], np.zeros(again.size, np.int64), centre[again], direction[again],
            reach[again], min_range,
        )  # fmt: skip
        ok[again], offset[again], total[again] = ok_g, off_g, tot_g
    return ok, offset, total


def _cross_check(
    masks: np.ndarray,
    which: np.ndarray,
    centre: np.ndarray,
    width: np.ndarray,
    grey: np.ndarray | None = None,
    min_range: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cross-check clusters along four directions: ok (K,), centres (K, 2), widths (K, 4).

    ``which`` (K,) names each cluster's mask in ``masks`` (M, H, W). The vertical and the
    horizontal must cross the marker as 1:1:3:1:1, and one diagonal at least (along a
    diagonal a steeply viewed marker's modules can shrink below a pixel step). The
    vertical goes first, the other three only where it passed (most clutter fails it),
    all lines of all masks in one vectorised call each; with ``grey``, a line that fails
    on its mask is checked again on the grey image at its own mid-range threshold
    (:func:`_line_check_both`; ``min_range``: the grey range a line needs). The centre is
    the least-squares point of the passing lines' midpoints.
    """
    k = centre.shape[0]
    reach = np.ceil(_REACH_WIDTHS * width).astype(np.int64)
    passed = np.zeros((k, 4), bool)
    offsets = np.zeros((k, 4))
    widths = np.zeros((k, 4))
    rows = np.arange(k)
    dirs = np.ones(k, np.int64)
    for stage in range(2):
        ok_d, off, tot = _line_check_both(
            masks, grey, min_range, which[rows], centre[rows], _DIRECTIONS[dirs], reach[rows]
        )
        passed[rows, dirs] = ok_d
        offsets[rows, dirs] = off
        widths[rows, dirs] = tot
        if stage == 0:
            alive = rows[ok_d]
            rows = np.repeat(alive, 3)
            dirs = np.tile(np.array([0, 2, 3]), alive.size)
    # Each passing direction d fixes the centre's component along d: (c - c0) . d = s |d|^2.
    D = _DIRECTIONS.astype(np.float64)
    # A diagonal is not asked of a marker foreshortened by 2 or more along the horizontal
    # or the vertical (past 60 degrees): a diagonal's step of sqrt(2) px then crosses more
    # than half a module of the short axis and cannot resolve one-module runs.
    hv = widths[:, :2]
    squeezed = np.max(hv, axis=1) >= _SQUEEZED * np.maximum(np.min(hv, axis=1), 1e-9)
    ok = passed[:, 0] & passed[:, 1] & (passed[:, 2] | passed[:, 3] | squeezed)
    wgt = passed.astype(np.float64)
    normal = np.einsum("kn,ni,nj->kij", wgt, D, D) + 1e-9 * np.eye(2)
    rhs = np.einsum("kn,ni->ki", wgt * offsets * np.sum(D * D, axis=1), D)
    shift = np.linalg.solve(normal, rhs[:, :, None])[:, :, 0]
    lengths_px = widths * np.linalg.norm(D, axis=1)[None, :]
    longest = np.where(passed, lengths_px, 0.0).max(axis=1)
    shortest = np.where(passed, lengths_px, np.inf).min(axis=1)
    aspect = longest / shortest
    ok &= aspect <= _MAX_ASPECT
    ok &= np.all(np.abs(shift) <= 0.25 * width[:, None] + 1.0, axis=1)
    widths = np.where(passed, widths, np.nan)
    return ok, np.rint(centre) + shift, widths


def find_finders(
    grey: np.ndarray,
    *,
    masks: Sequence[np.ndarray] | None = None,
    row_step: int = 1,
    min_hits: int = 2,
    sigma: float | None = None,
) -> Finders:
    """Finder markers (7 x 7 modules, runs 1:1:3:1:1 through the centre) in one image.

    Parameters
    ----------
    grey : ndarray of shape (H, W), uint8 or float32
        The image (see :func:`as_grey`).
    masks : ndarray of shape (M, H, W) or sequence of (H, W), uint8, optional
        Dark masks to scan (default: :func:`binarise`).
    row_step : int
        Scan every ``row_step``-th row.
    min_hits : int
        Row hits a marker needs (per threshold) before it is cross-checked; at least a
        fifth of the rows its centre run should span (3 modules, the module taken as the
        hits' width / 7), which keeps one- or two-row coincidences in clutter out.
    sigma : float, optional
        The image's noise (default: :func:`noise_sigma`): a cross-check line that fails
        on its mask is tried on the grey image at its own mid-range threshold when its
        range is at least 8 sigmas (steep views, :func:`_line_check_both`).

    Returns
    -------
    Finders
        Markers that pass the cross-checks, duplicates over thresholds merged.
    """
    masks = binarise(grey) if masks is None else masks
    stack = masks if isinstance(masks, np.ndarray) and masks.ndim == 3 else np.stack(masks)
    centres, widths, support, which = [], [], [], []
    for m, dark in enumerate(stack):
        # The masks after the first (larger local-mean windows) matter for markers too
        # large for the first's window, whose 3-module centre spans many rows: every
        # second row is enough there.
        step = row_step if m == 0 else 2 * row_step
        q, total = row_hits(dark, row_step=step)
        centre, width, count = _cluster(q, total, step)
        keep = count >= np.maximum(min_hits, 0.2 * 3.0 * (width / 7.0) / step)
        centres.append(centre[keep])
        widths.append(width[keep])
        support.append(count[keep])
        which.append(np.full(int(keep.sum()), m, np.int64))
    centre, width = np.concatenate(centres), np.concatenate(widths)
    count, which = np.concatenate(support), np.concatenate(which)
    min_range = 8.0 * (noise_sigma(grey) if sigma is None else sigma)
    ok, centre, w4 = _cross_check(stack, which, centre, width, grey, min_range)
    # Once more from the refined centre: the first pass started from the row mean.
    ok2, centre2, w4b = _cross_check(stack, which[ok], centre[ok], w4[ok, 0], grey, min_range)
    q, w4, hits = centre2[ok2], w4b[ok2], count[ok][ok2]
    if q.shape[0] == 0:
        return Finders(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 4)), np.zeros(0, int))
    step = np.linalg.norm(_DIRECTIONS, axis=1)
    module = np.nanmean(w4 * step[None, :], axis=1) / 7.0
    return _merge(q, module, w4, hits)


def _merge(q: np.ndarray, module: np.ndarray, width: np.ndarray, hits: np.ndarray) -> Finders:
    """One marker per place: candidates within 1.5 modules merged (support-weighted)."""
    if q.shape[0] == 0:
        return Finders(q, module, width, hits)
    pairs = cKDTree(q).query_pairs(r=1.5 * float(module.max()), output_type="ndarray")
    n = q.shape[0]
    if pairs.size:
        a, b = pairs[:, 0], pairs[:, 1]
        near = np.linalg.norm(q[a] - q[b], axis=1) <= 1.5 * np.minimum(module[a], module[b])
        a, b = a[near], b[near]
    else:
        a = b = np.zeros(0, int)
    _, label = connected_components(
        coo_matrix((np.ones(a.size), (a, b)), shape=(n, n)), directed=False
    )
    wgt = hits.astype(np.float64)
    total = np.bincount(label, wgt)
    merged_q = np.stack([np.bincount(label, wgt * q[:, 0]), np.bincount(label, wgt * q[:, 1])], 1)
    merged_q /= total[:, None]
    merged_m = np.bincount(label, wgt * module) / total
    merged_w = np.stack([np.bincount(label, wgt * width[:, k]) for k in range(4)], 1)
    merged_w /= total[:, None]
    return Finders(merged_q, merged_m, merged_w, np.bincount(label, hits).astype(int))
