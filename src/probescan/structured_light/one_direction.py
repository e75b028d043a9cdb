"""Matching where one direction is coded (SLMaster's vertical fringes).

The rig rectifies the right map (:mod:`~.rectification`); each left pixel's rectified row
is its epipolar line, along which the right phase is interpolated linearly between
neighbouring pixels of monotonic runs, in the two rectified rows around it.
"""

from __future__ import annotations

import numpy as np

from probescan.camera.model import StereoRig
from probescan.errors import EstimationError
from probescan.structured_light.decode import DecodedMaps
from probescan.structured_light.matches import (
    Matches,
    _check_same_kind,
    _matches,
)
from probescan.structured_light.rectification import _rectified, _resample


def match_one_direction(
    left: DecodedMaps,
    right: DecodedMaps,
    rig: StereoRig,
    *,
    direction: str | None = None,
    max_step_px: float = 4.0,
    max_gap_px: int = 3,
) -> Matches:
    """Match along epipolar lines with one coded direction (phase of one fringe direction).

    Both maps are resampled on the rectified grids of :func:`rectify` (bilinear in
    float64, only between four valid neighbours within ``max_step_px`` of each other; not
    OpenCV's remap, whose weights are quantised to 1/32 px). Each valid rectified left
    pixel is matched on the same row of the right: the right values are followed along
    monotonic runs (consecutive samples rising by more than 0 and less than
    ``max_step_px`` per pixel, bridging holes of up to ``max_gap_px - 1`` pixels) and the
    crossing of the left value is interpolated linearly between the two samples around
    it. A left value held by more than one run of the right row (an occlusion fold) or by
    none (the right camera does not see the point) gives no match, and so does one held
    by more than one run of its own left row: with one coded direction, two lit points of
    an epipolar line with the same value cannot be told apart, and a left pixel hidden
    from the right camera would be matched to the other one. Both pixels of a match are
    mapped back to the original images exactly (rectified ray, then the camera's own
    projection with its distortion).

    Parameters
    ----------
    left, right : DecodedMaps
    rig : StereoRig
    direction : {"columns", "rows"}, optional
        The coded direction to match on; default the one present (columns if both).
    max_step_px : float, projector pixels
    max_gap_px : int, rectified pixels

    Returns
    -------
    Matches
        ``mode="one-direction"``; ``grid_index`` the rectified left pixel, on a grid of
        ``rectify(rig).size_left``; pixels of the original images.

    Raises
    ------
    EstimationError
        The coded direction does not change along the epipolar lines (fringes parallel
        to the baseline cannot be matched this way).
    """
    _check_same_kind(left, right)
    if direction is None:
        direction = "columns" if np.isfinite(left.u[left.valid]).any() else "rows"
    if direction not in ("columns", "rows"):
        raise ValueError(f"direction must be 'columns' or 'rows', got {direction!r}")
    rect, sampler_left, sampler_right = _rectified(rig)
    rectified = []
    for maps, sampler in ((left, sampler_left), (right, sampler_right)):
        values = (maps.u if direction == "columns" else maps.v).astype(np.float64)
        rectified.append(_resample(values, maps.valid, sampler, max_step_px))
    L_rect, R_rect = rectified
    with np.errstate(invalid="ignore"):
        along = np.diff(R_rect, axis=1)
        across = np.diff(R_rect, axis=0)
    along, across = along[np.isfinite(along)], across[np.isfinite(across)]
    sign = float(np.sign(np.median(along))) if along.size else 0.0
    # fringes parallel to the rows change along the columns only: no disparity to read
    if sign == 0.0 or (across.size and np.median(np.abs(along)) < 0.2 * np.median(np.abs(across))):
        raise EstimationError(
            f"the decoded {direction} hardly change along the epipolar lines: fringes "
            "parallel to the baseline give no disparity (code the other direction)"
        )
    wl = L_rect.shape[1]
    idx = np.flatnonzero(np.isfinite(L_rect.ravel()))
    n_candidates = int(idx.size)
    row, col = np.divmod(idx, wl)
    value = sign * L_rect.ravel()[idx]
    x_right = _Runs(sign * R_rect, max_step_px, max_gap_px).crossing(row, value)
    # one coded direction cannot tell two lit points of one epipolar line with the same
    # value apart: a left pixel the right camera does not see would match the other one.
    # So the value must also be held once in the left row, by the pixel's own run.
    x_self = _Runs(sign * L_rect, max_step_px, max_gap_px).crossing(row, value)
    ok = np.isfinite(x_right) & (np.abs(x_self - col) <= 1.0)
    idx, row, x_right = idx[ok], row[ok], x_right[ok]
    # rectified left pixel -> its entry in the sampler -> its original pixel
    q_left = sampler_left.original_px(np.searchsorted(sampler_left.index, idx))
    q_right = rig.right.project(rect.rays("right", np.stack([x_right, row.astype(float)], 1)))
    wr, hr = rig.right.image_size
    inside = (
        (q_right[:, 0] >= 0)
        & (q_right[:, 0] <= wr - 1)
        & (q_right[:, 1] >= 0)
        & (q_right[:, 1] <= hr - 1)
    )
    shape = (L_rect.shape[0], wl)
    return _matches(
        left,
        right,
        q_left[inside],
        q_right[inside],
        idx[inside],
        shape,
        "one-direction",
        n_candidates,
    )


class _Runs:
    """Monotonic runs of the rows of a rectified map, searchable for a value in a row.

    A run is a maximal chain of finite samples of one row, each the next finite sample
    after the one before it at most ``max_gap`` columns on (so that an isolated invalid
    pixel does not cut a surface in two), whose values rise by more than 0 and less than
    ``max_step`` per column. Runs are numbered in row-major order and their values rise,
    so ``run * span + value`` over all run samples is one sorted array: one binary search
    finds a value in its run. A table from (row, integer value cell) to the runs covering
    that cell gives the candidate runs of a query and tells ambiguous ones (several runs
    of the row hold the value, or one holds it and another nearly does: see
    ``reach_lo``, ``reach_hi``).
    """

    def __init__(self, M: np.ndarray, max_step: float, max_gap: int):
        hr = M.shape[0]
        self.rows = hr
        row, col = np.nonzero(np.isfinite(M))  # row-major
        val = M[row, col]
        gap = np.diff(col)
        rise = np.diff(val)
        link = (np.diff(row) == 0) & (gap <= max_gap) & (rise > 0) & (rise < max_step * gap)
        # sample i starts a run where it links to the next one but the one before does not
        into = np.concatenate([[False], link])
        out = np.concatenate([link, [False]])
        member = into | out
        start = out & ~into
        run_of = np.cumsum(start) - 1
        self.n_runs = int(np.count_nonzero(start))
        self.cols = col[member].astype(np.float64)
        self.vals = val[member]
        run_of = run_of[member]
        self.first = np.searchsorted(run_of, np.arange(self.n_runs))  # first member of run
        self.end = np.concatenate([self.first[1:], [run_of.size]])  # one past its last
        self.row = row[start]
        self.lo = self.vals[self.first] if self.n_runs else np.zeros(0)
        self.hi = self.vals[self.end - 1] if self.n_runs else np.zeros(0)
        # a run "nearly" holds values up to two end steps beyond its ends: the surface's
        # last pixel before an edge is often lost, and a value just past the end there
        # may belong to this run as much as to another one
        self.reach_lo = self.lo - 2.0 * (
            self.vals[np.minimum(self.first + 1, self.end - 1)] - self.lo
        )
        self.reach_hi = self.hi + 2.0 * (self.hi - self.vals[np.maximum(self.end - 2, self.first)])
        self.v0 = float(np.floor(val.min())) if val.size else 0.0
        self.span = float(np.ceil(val.max()) - self.v0) + 2.0 if val.size else 2.0
        self.keys = run_of * self.span + (self.vals - self.v0)
        # (row, cell) -> number of runs covering it, lowest and highest run number
        self.n_cells = int(self.span) + 1
        c_lo = np.maximum(np.floor(self.reach_lo - self.v0), 0).astype(np.int64)
        c_hi = np.minimum(np.floor(self.reach_hi - self.v0), self.span).astype(np.int64)
        n = c_hi - c_lo + 1
        run_rep = np.repeat(np.arange(self.n_runs), n)
        cell = np.arange(run_rep.size) - np.repeat(np.cumsum(n) - n, n) + np.repeat(c_lo, n)
        key = np.repeat(self.row, n) * self.n_cells + cell
        size = hr * self.n_cells
        self.count = np.bincount(key, minlength=size)
        self.run_min = np.full(size, np.iinfo(np.int64).max, np.int64)
        self.run_max = np.full(size, -1, np.int64)
        np.minimum.at(self.run_min, key, run_rep)
        np.maximum.at(self.run_max, key, run_rep)

    def crossing(self, row: np.ndarray, value: np.ndarray) -> np.ndarray:
        """Column (float) where each row reaches its value, by linear interpolation; NaN
        where no run, or more than one, holds it."""
        out = np.full(row.size, np.nan)
        cell = np.floor(value - self.v0)
        ok = (row >= 0) & (row < self.rows) & (cell >= 0) & (cell < self.n_cells)
        i = np.flatnonzero(ok)  # NaN values fail the cell test
        if i.size == 0 or self.n_runs == 0:
            return out
        key = row[i] * self.n_cells + cell[i].astype(np.int64)
        count = self.count[key]
        has = count > 0
        r_a = np.where(has, self.run_min[key], 0)
        r_b = np.where(has, self.run_max[key], 0)
        val = value[i]
        near_a = has & (self.reach_lo[r_a] <= val) & (val <= self.reach_hi[r_a])
        near_b = has & (r_b != r_a) & (self.reach_lo[r_b] <= val) & (val <= self.reach_hi[r_b])
        in_a = near_a & (self.lo[r_a] <= val) & (val <= self.hi[r_a])
        in_b = near_b & (self.lo[r_b] <= val) & (val <= self.hi[r_b])
        # one run holds the value and no other nearly does; with three or more runs over
        # the cell the middle ones are unknown: refuse
        single = (in_a & ~near_b | in_b & ~near_a) & (count <= 2)
        run = np.where(in_a, r_a, r_b)[single]
        i, val = i[single], val[single]
        pos = np.searchsorted(self.keys, run * self.span + (val - self.v0), side="right") - 1
        pos = np.clip(pos, self.first[run], self.end[run] - 2)
        a, b = self.vals[pos], self.vals[pos + 1]
        ca, cb = self.cols[pos], self.cols[pos + 1]
        out[i] = ca + (val - a) / (b - a) * (cb - ca)
        return out
