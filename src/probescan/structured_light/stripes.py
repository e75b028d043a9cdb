"""Sub-pixel stripe edges of binary (Gray-code-only) directions: a coordinate that is not
quantised to the projector's pixels.

A pure Gray code tells a camera pixel only which projector stripe lit it. Where two
neighbouring pixels of a camera line (a row for column codes, a column for row codes)
decode to neighbouring stripes ``m`` and ``m + 1``, the boundary between them, projector
coordinate ``(m + 1) s - 0.5`` for stripes of ``s`` pixels, lies between the two pixels.
In a reflected Gray code exactly one bit changes across each boundary (binary position
``p`` = the number of trailing zeros of ``m + 1``), and the boundary is where that bit's
pattern and its inverse (or its threshold) cross: the zero of ``D = I - I_inverse``,
found by linear interpolation between the two pixels, whose ``D`` have opposite signs.
Every boundary is an edge of some bit, so the edges come one stripe apart.

Each pixel between two edges of its line then gets the coordinate interpolated linearly
between the edges' projector coordinates: a per-pixel sub-stripe coordinate built from
the edges, as smooth as the edges are precise. docs/sequences.md ("Sub-pixel stripe
edges") gives the tests and the figures.
"""

from __future__ import annotations

import numpy as np

from probescan.structured_light.sequence import DirectionCode

MAX_JUMP_STRIPES = 2
"""Largest code step between two neighbouring pixels whose edges are located: with two
stripes between them both boundaries' bits differ (consecutive boundaries change distinct
bits); with three the finest bit changes twice and its edges cannot be told apart."""
MAX_EDGE_GAP_STRIPES = 2
"""Two edges bracket a pixel when their projector coordinates differ by one or two
stripes (one edge missed between them); further apart, a hole or a depth edge lies
between them and the pixel is left undecoded."""


def edge_coordinates(
    images: list[np.ndarray],
    code: DirectionCode,
    threshold: np.ndarray | None,
    stripe: np.ndarray,
    lit: np.ndarray,
) -> np.ndarray:
    """Sub-pixel coordinate of one binary direction from its stripe edges.

    Parameters
    ----------
    images : list of ndarray (H, W), uint8 or uint16
        All the captures; ``code.gray[k]`` and ``code.gray_inverse[k]`` index bit ``k``.
    code : DirectionCode
        A direction with Gray frames and no phase frames.
    threshold : ndarray (H, W), float32, or None
        The bits' threshold where a bit has no inverse frame, exact (not the integer
        floor that decides the bits): the edge is where ``I`` crosses it.
    stripe : ndarray (H, W), unsigned int
        The decoded stripe index of every pixel (:func:`~.fringes.gray_stripes`), its
        bits decided whatever their contrast.
    lit : ndarray (H, W), bool
        Pixels that may be decoded: lit, with at most one weak bit. A pixel on a stripe
        edge straddles it and that edge's bit is weak there; decided the wrong way, it
        gives the stripe on the edge's other side (flipping Gray bit ``p`` turns stripe
        ``m`` into ``m ^ (2^(p+1) - 1)``, the neighbour across that bit's edge), so the
        edge is still found between this pixel and the next.

    Returns
    -------
    ndarray (H, W), float32, projector pixels
        The coordinate interpolated between the edges around each pixel on its line;
        NaN where the pixel is not lit, where no two consistent edges bracket it (line
        ends, holes, depth edges) or where its own stripe disagrees with them by more
        than one stripe.
    """
    h, w = stripe.shape
    s = float(code.stripe_px)
    offset = (s - 1.0) / 2.0
    known = lit
    stripe = np.where(lit, stripe.astype(np.int64), -1)
    along_rows = code.direction == "columns"
    step = 1 if along_rows else w  # flat offset of the next pixel of a line
    a = stripe[:, :-1] if along_rows else stripe[:-1, :]
    b = stripe[:, 1:] if along_rows else stripe[1:, :]
    jump = b - a
    both = (a >= 0) & (b >= 0) & (jump != 0) & (np.abs(jump) <= MAX_JUMP_STRIPES)
    rr, cc = np.nonzero(both)
    first = rr * w + cc  # flat index of the pair's first pixel
    lo = np.minimum(a[rr, cc], b[rr, cc])
    n_boundaries = np.abs(jump[rr, cc])
    # one crossing per boundary between the pair: boundary j is between stripes lo + j
    # and lo + j + 1 (j = 0, then 1 for two-stripe jumps)
    pair = np.concatenate([np.arange(first.size), np.flatnonzero(n_boundaries == 2)])
    boundary = lo[pair] + (np.arange(pair.size) >= first.size)
    position = _trailing_zeros(boundary + 1)
    bit = code.bits - 1 - position
    pos_a = _positions(first[pair], w, along_rows)
    line = _lines(first[pair], w, along_rows)
    crossing = np.full(pair.size, np.nan)
    for k in np.unique(bit[(bit >= 0) & (bit < code.bits)]):
        sel = np.flatnonzero(bit == k)
        idx = first[pair[sel]]
        d0 = _difference(images, code, threshold, int(k), idx)
        d1 = _difference(images, code, threshold, int(k), idx + step)
        flips = (d0 > 0) != (d1 > 0)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = d0 / (d0 - d1)
        crossing[sel] = np.where(flips & (t >= 0) & (t <= 1), pos_a[sel] + t, np.nan)
    ok = np.isfinite(crossing)
    line, crossing = line[ok], crossing[ok]
    edge_value = (boundary[ok] + 1) * s - 0.5  # projector coordinate of the boundary
    length = w if along_rows else h
    key = line * (length + 1.0) + crossing
    order = np.argsort(key, kind="stable")
    key, line, edge_value, crossing = key[order], line[order], edge_value[order], crossing[order]

    out = np.full((h, w), np.nan, np.float32)
    pixels = np.flatnonzero(known.ravel())
    p_line, p_pos = _lines(pixels, w, along_rows), _positions(pixels, w, along_rows)
    before = np.searchsorted(key, p_line * (length + 1.0) + p_pos, side="right") - 1
    after = before + 1
    inside = (before >= 0) & (after < key.size)
    pixels, p_line, p_pos = pixels[inside], p_line[inside], p_pos[inside]
    before, after = before[inside], after[inside]
    e0, e1 = edge_value[before], edge_value[after]
    x0, x1 = crossing[before], crossing[after]
    gap = np.abs(e1 - e0)
    own = stripe.ravel()[pixels] * s + offset
    lo_e, hi_e = np.minimum(e0, e1), np.maximum(e0, e1)
    good = (
        (line[before] == p_line)
        & (line[after] == p_line)
        & (gap > 0.5 * s)
        & (gap < (MAX_EDGE_GAP_STRIPES + 0.5) * s)
        & (x1 > x0)
        & (own > lo_e - s)
        & (own < hi_e + s)
    )
    t = (p_pos[good] - x0[good]) / (x1[good] - x0[good])
    out.ravel()[pixels[good]] = (e0[good] + t * (e1[good] - e0[good])).astype(np.float32)
    return out


def _difference(
    images: list[np.ndarray],
    code: DirectionCode,
    threshold: np.ndarray | None,
    k: int,
    index: np.ndarray,
) -> np.ndarray:
    """``I - I_inverse`` (or ``I - threshold``) of Gray bit ``k`` at flat pixel indices."""
    value = images[code.gray[k]].ravel().take(index).astype(np.float64)
    inverse = code.gray_inverse[k]
    reference = images[inverse] if inverse is not None else threshold
    return value - reference.ravel().take(index).astype(np.float64)


def _trailing_zeros(n: np.ndarray) -> np.ndarray:
    """Trailing zero bits of positive integers (int64)."""
    n = n.astype(np.int64)
    low = n & -n  # the lowest set bit
    return np.rint(np.log2(low.astype(np.float64))).astype(np.int64)


def _lines(flat: np.ndarray, w: int, along_rows: bool) -> np.ndarray:
    """The line (row for column codes, column for row codes) of flat pixel indices."""
    return flat // w if along_rows else flat % w


def _positions(flat: np.ndarray, w: int, along_rows: bool) -> np.ndarray:
    """The position along its line of each flat pixel index (float64)."""
    return (flat % w if along_rows else flat // w).astype(np.float64)
