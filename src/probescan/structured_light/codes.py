"""Matching where both directions are coded by a pure Gray code (integer codes, OpenCV's
sequence): the centroid of each code's pixels in one camera matches the centroid of the
same code in the other.
"""

from __future__ import annotations

import numpy as np

from probescan.structured_light.decode import DecodedMaps
from probescan.structured_light.matches import (
    Matches,
    _check_same_kind,
)


def match_codes(
    left: DecodedMaps, right: DecodedMaps, *, max_spread_px: float = 2.0, min_pixels: int = 1
) -> Matches:
    """Match pure Gray codes: the centroid of each (u, v) code's pixels in both cameras.

    With integer codes a pixel knows only which projector pixel lit it; every camera
    pixel inside that projector pixel's footprint has the same code, so the footprint's
    centroid is the sub-pixel image of one projector pixel. A code whose pixels in either
    camera spread further than ``max_spread_px`` (RMS distance to their centroid) is seen
    in two places (a decoding error) and is dropped.

    Parameters
    ----------
    left, right : DecodedMaps
        Integer ``u`` and ``v`` where valid.
    max_spread_px : float, pixels
    min_pixels : int
        Fewest pixels of a code in each camera.

    Returns
    -------
    Matches
        ``mode="codes"``, one match per projector pixel seen by both cameras;
        ``grid_index`` the projector pixel ``v * width + u`` of a grid wide enough for
        both maps' codes.
    """
    _check_same_kind(left, right)
    sides = [left, right]
    u_max = max(int(np.nanmax(m.u[m.valid], initial=0)) for m in sides)
    v_max = max(int(np.nanmax(m.v[m.valid], initial=0)) for m in sides)
    shape = (v_max + 1, u_max + 1)
    n_codes = shape[0] * shape[1]
    stats = []
    for maps in sides:
        valid = maps.valid & np.isfinite(maps.u) & np.isfinite(maps.v)
        rows, cols = np.nonzero(valid)
        code = maps.v[rows, cols].astype(np.int64) * shape[1] + maps.u[rows, cols].astype(np.int64)
        count = np.bincount(code, minlength=n_codes).astype(np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            cx = np.bincount(code, cols.astype(np.float64), n_codes) / count
            cy = np.bincount(code, rows.astype(np.float64), n_codes) / count
            var = (
                np.bincount(code, cols.astype(np.float64) ** 2, n_codes) / count
                - cx * cx
                + np.bincount(code, rows.astype(np.float64) ** 2, n_codes) / count
                - cy * cy
            )
            mod = np.bincount(code, maps.modulation[rows, cols].astype(np.float64), n_codes) / count
            inten = (
                np.bincount(code, maps.intensity[rows, cols].astype(np.float64), n_codes) / count
            )
        stats.append((count, cx, cy, var, mod, inten))
    (nl, xl, yl, vl, ml, il), (nr, xr, yr, vr, mr, _) = stats
    limit = max_spread_px**2
    both = (nl >= min_pixels) & (nr >= min_pixels) & (vl <= limit) & (vr <= limit)
    code = np.flatnonzero(both)
    return Matches(
        np.stack([xl[code], yl[code]], axis=1),
        np.stack([xr[code], yr[code]], axis=1),
        code,
        shape,
        ml[code].astype(np.float32),
        mr[code].astype(np.float32),
        il[code].astype(np.float32),
        "codes",
        int(np.count_nonzero(nl >= min_pixels)),
    )
