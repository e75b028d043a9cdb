"""Matching where both directions are coded with sub-pixel values (phase shift).

For every valid left pixel, the right sub-pixel position where the right maps take the
left pixel's (u, v), by inverting the right maps locally: a coarse table of the inverse map
gives a start, then Newton steps on the bilinear patch of the quad the estimate is in (one
evaluation for most pixels). No rectification.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from probescan._workers import in_chunks
from probescan.structured_light.decode import DecodedMaps
from probescan.structured_light.matches import (
    Matches,
    _check_same_kind,
    _empty_matches,
    _matches,
    _valid_queries,
)

# Newton's error after a step of d px is ~ K d^2, K = |d2(u,v)/dx2| / |J| ~ 0.01 / px for
# a noisy map, and a kink between two quads leaves ~ d |delta J| / |J| ~ 0.01 d: a last
# step of 1e-3 px leaves 1e-5 px at most
_NEWTON_CONVERGED_PX = 1e-3
_NEWTON_MAX_STEP_PX = 3.0


def match_two_direction(
    left: DecodedMaps,
    right: DecodedMaps,
    *,
    max_step_px: float = 4.0,
    max_condition: float = 50.0,
    max_residual_px: float = 0.01,
    max_iterations: int = 12,
    workers: int | None = None,
) -> Matches:
    """Match every valid left pixel to the right sub-pixel point with the same (u, v).

    The right maps are taken as bilinear over each quad of four neighbouring valid
    pixels. A quad is usable where its corners differ by less than ``max_step_px`` in u
    and in v (a larger jump is a depth edge or a decoding error, not a surface). A
    coarse table of the inverse map, every other projector pixel's right position and
    Jacobian (:func:`_start_table`), gives each left (u, v) a start a few hundredths of
    a pixel from the solution; Newton steps on the bilinear patch of the quad the
    estimate lies in then solve ``(u_right, v_right)(x, y) = (u_left, v_left)``, all left
    pixels at once. Most pixels need one evaluation of a patch: where a step stays
    inside its quad, the patch's residual after it, and so the next step, is known in
    closed form.

    Parameters
    ----------
    left, right : DecodedMaps
        Both directions decoded (``u`` and ``v`` finite where ``valid``).
    max_step_px : float, projector pixels
        Largest change of u or v between neighbouring right pixels of one surface.
    max_condition : float
        A match is refused where the local Jacobian d(u, v)/d(x, y) of the right maps has a
        condition number above this (the inversion amplifies noise, or the quad is
        degenerate).
    max_residual_px : float, projector pixels
        A match is refused unless the right maps at the found point equal the left (u, v)
        to within this (evaluated before the last Newton step, below 1e-3 px).
    max_iterations : int
        Evaluations of the patches; one or two are usual.
    workers : int, optional
        Threads (:func:`probescan._workers.resolve_workers`).

    Returns
    -------
    Matches
        ``mode="two-direction"``, ``grid_index`` the left pixel (row-major).
    """
    _check_same_kind(left, right)
    h, w = right.u.shape
    maps = tuple(np.where(right.valid, m, np.float32(np.nan)).ravel() for m in (right.u, right.v))
    idx, u_l, v_l = _valid_queries(left)
    n_candidates = int(idx.size)
    table = _start_table(maps[0].reshape(h, w), maps[1].reshape(h, w), max_step_px)
    if idx.size == 0 or table is None:
        return _empty_matches(left, "two-direction", n_candidates)
    x = np.empty(idx.size)
    y = np.empty(idx.size)

    def work(part: slice) -> None:
        x[part], y[part] = _start(table, u_l[part], v_l[part])
        args = (max_step_px, max_condition, max_residual_px, max_iterations)
        _invert_chunk(maps, w, h, x[part], y[part], u_l[part], v_l[part], *args)
        # near a depth edge the nearest node may hold the other surface, and at a limb
        # its model may point off the surface: the failed pixels try the other corners of
        # their cell, then the centre of the nearest node's quad
        failed = np.flatnonzero(np.isnan(x[part])) + part.start
        for corner in range(5):
            if failed.size == 0:
                break
            xf, yf = _start(table, u_l[failed], v_l[failed], corner)
            _invert_chunk(maps, w, h, xf, yf, u_l[failed], v_l[failed], *args)
            x[failed], y[failed] = xf, yf
            failed = failed[np.isnan(xf)]

    in_chunks(idx.size, work, workers)
    accept = np.isfinite(x)
    idx = idx[accept]
    q_left = np.empty((idx.size, 2))
    cols, rows = _pixel_coordinates(left.u.shape)
    q_left[:, 0], q_left[:, 1] = cols.take(idx), rows.take(idx)
    q_right = np.empty((idx.size, 2))
    q_right[:, 0], q_right[:, 1] = x[accept], y[accept]
    return _matches(
        left, right, q_left, q_right, idx, left.u.shape, "two-direction", n_candidates, idx
    )


@functools.lru_cache(maxsize=4)
def _pixel_coordinates(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Column and row (float64) of every flat pixel index of an image of ``shape``.

    Returns
    -------
    (ndarray, ndarray)
        Both of shape (H * W,), read-only (cached).
    """
    h, w = shape
    cols = np.tile(np.arange(w, dtype=np.float64), h)
    rows = np.repeat(np.arange(h, dtype=np.float64), w)
    cols.setflags(write=False)
    rows.setflags(write=False)
    return cols, rows


@dataclass(frozen=True, eq=False)
class _StartTable:
    """The right position and its derivatives (x, y, dx/du, dx/dv, dy/du, dy/dv) at the
    nodes ``(u0 + i spacing, v0 + j spacing)``, and the centre (x, y) of the quad whose
    model that is: ``values`` (nv * nu, 8) float32, NaN rows where nothing is known."""

    values: np.ndarray
    u0: float
    v0: float
    nu: int
    nv: int
    spacing: float


_QUADS_PER_NODE_SQRT = 1.6  # the start table's node spacing over its quads' width


def _start_table(
    u: np.ndarray, v: np.ndarray, max_step_px: float, stride: int = 3
) -> _StartTable | None:
    """The inverse of the right maps on a coarse grid of (u, v), for Newton's starts.

    Made from the maps at every ``stride``-th pixel: each usable quad of that grid
    (``stride`` pixels wide) gives its centre's position and inverse Jacobian, moved by
    that linear model to the nearest node of a (u, v) grid whose spacing is 1.6 quad
    widths in projector pixels (from the median Jacobian): about three quads fall on each
    node; nodes without one (a surface seen obliquely, the edges) take a neighbouring
    node's model, moved the same way (two passes). A ninth of the map's pixels and no
    exactness needed: starts within a few hundredths of a pixel of the solution where
    the map is smooth. Maps too small for the coarse grid use every pixel; None where no
    quad is usable.
    """
    n = stride
    corners = []
    for m in (u, v):  # the corners of the coarse grid's quads
        corners += [m[:-n:n, :-n:n], m[:-n:n, n::n], m[n::n, :-n:n], m[n::n, n::n]]
    ok = np.ones(corners[0].shape, bool)
    with np.errstate(invalid="ignore"):
        for m in (corners[:4], corners[4:]):
            for i, j in ((0, 1), (2, 3), (0, 2), (1, 3)):  # the four edges
                ok &= np.abs(m[i] - m[j]) < n * max_step_px  # False where NaN
    hq, wq = ok.shape
    take = np.flatnonzero(ok)
    if take.size == 0:
        return _start_table(u, v, max_step_px, 1) if n > 1 else None
    ua, ub, uc, ud, va, vb, vc, vd = (m.ravel().take(take) for m in corners)
    q = np.float32(0.5 / n)  # derivatives per camera pixel: the quad is n pixels wide
    u_x, u_y = q * ((ub - ua) + (ud - uc)), q * ((uc - ua) + (ud - ub))
    v_x, v_y = q * ((vb - va) + (vd - vc)), q * ((vc - va) + (vd - vb))
    q = np.float32(0.25)
    u_m = q * ((ua + ub) + (uc + ud))
    v_m = q * ((va + vb) + (vc + vd))
    det = u_x * v_y - u_y * v_x
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
    x_u, x_v, y_u, y_v = v_y * inv, -u_y * inv, -v_x * inv, u_x * inv
    # about three quads per node: spacing 1.6 n J for quads n J projector pixels wide
    scale = float(np.nanmedian(np.sqrt(np.abs(det[:: max(1, det.size // 10_000)]))))
    sp = max(1.0, _QUADS_PER_NODE_SQRT * n * scale) if np.isfinite(scale) else 1.0
    node_u, node_v = np.rint(u_m / sp), np.rint(v_m / sp)
    du, dv = node_u * sp - u_m, node_v * sp - v_m
    cols, rows = _pixel_coordinates((hq, wq))
    x_c = n * cols.take(take) + 0.5 * n  # the quad's centre, in pixels
    y_c = n * rows.take(take) + 0.5 * n
    i0, j0 = float(node_u.min()), float(node_v.min())
    nu, nv = int(node_u.max() - i0) + 1, int(node_v.max() - j0) + 1
    cell = (node_v - j0).astype(np.intp) * nu + (node_u - i0).astype(np.intp)
    values = np.full((nv * nu, 8), np.nan, np.float32)
    values[cell] = np.stack(
        [x_c + x_u * du + x_v * dv, y_c + y_u * du + y_v * dv, x_u, x_v, y_u, y_v, x_c, y_c],
        axis=1,
    )
    values = _fill_table(values.reshape(nv, nu, 8), sp).reshape(-1, 8)
    return _StartTable(values, i0 * sp, j0 * sp, nu, nv, sp)


def _fill_table(table: np.ndarray, spacing: float, passes: int = 2) -> np.ndarray:
    """Give empty nodes (NaN) a neighbouring node's linear model, moved to the node."""
    for _ in range(passes):
        empty = np.isnan(table[..., 0])
        if not empty.any():
            break
        filled = table.copy()
        for axis, shift in ((1, 1), (1, -1), (0, 1), (0, -1)):
            # the neighbour on the side ``shift`` along ``axis``, and the node's offset
            # from it in (u, v)
            src = np.roll(table, -shift, axis=axis)
            edge = (slice(None),) * axis + ((-1 if shift > 0 else 0),)
            src[edge] = np.nan
            take = np.isnan(filled[..., 0]) & ~np.isnan(src[..., 0])
            moved = src[take]
            offset = -shift * spacing  # in u where axis == 1, in v where axis == 0
            k = 2 if axis == 1 else 3  # dx/du or dx/dv
            moved[:, 0] += moved[:, k] * offset
            moved[:, 1] += moved[:, k + 2] * offset
            filled[take] = moved
        table = filled
    return table


def _start(table: _StartTable, u_l: np.ndarray, v_l: np.ndarray, corner: int | None = None):
    """Starts (x, y), float64 (N,), for left values: a node's linear model; NaN where
    the node is off the table or empty.

    The node is the nearest one, or with ``corner`` (0-3) that corner of the table's
    cell holding the value (for a second try where the nearest node's model belongs to
    another surface, near a depth edge); NaN then also where that corner is the nearest
    node (already tried). ``corner=4``: the centre of the nearest node's quad, inside
    the surface, where the model's extrapolation left it (at a limb).
    """
    fu = (u_l - np.float32(table.u0)) / np.float32(table.spacing)
    fv = (v_l - np.float32(table.v0)) / np.float32(table.spacing)
    iu, iv = np.rint(fu), np.rint(fv)
    tried = None
    if corner is not None and corner < 4:
        ju, jv = np.floor(fu) + (corner & 1), np.floor(fv) + (corner >> 1)
        tried = (ju == iu) & (jv == iv)
        iu, iv = ju, jv
    inside = (iu >= 0) & (iu < table.nu) & (iv >= 0) & (iv < table.nv)
    node = np.where(inside, iv * table.nu + iu, 0).astype(np.intp)
    t = table.values.take(node, axis=0).T
    du = (fu - iu) * np.float32(table.spacing)
    dv = (fv - iv) * np.float32(table.spacing)
    if corner == 4:
        x, y = t[6].copy(), t[7].copy()
    else:
        x = t[0] + t[2] * du + t[3] * dv
        y = t[1] + t[4] * du + t[5] * dv
    x[~inside if tried is None else ~inside | tried] = np.nan
    return x.astype(np.float64), y.astype(np.float64)


def _invert_chunk(
    maps, w, h, x, y, u_l, v_l, max_step_px, max_condition, max_residual_px, max_iterations
):
    """Newton on the bilinear patches for one chunk of left pixels, from the starts
    ``x``, ``y`` (NaN: none), which it overwrites with the solution or NaN.

    ``maps``: the right u and v, flat float32, NaN where invalid. Each evaluation on the
    quad holding the estimate gives the step; a point is accepted when the step after it
    is below 1e-3 px, with the residual and the Jacobian of the evaluation (the point is
    then within 1e-5 px of the solution, so evaluating again would change nothing).
    Where the step stays inside its quad the patch is exactly bilinear there: the
    residual after it, ``(c3_u, c3_v) dx dy``, and the following step are known without
    another evaluation, and both steps are taken.
    """
    active = np.flatnonzero(np.isfinite(x) & np.isfinite(y))
    xa, ya = x[active], y[active]
    ua, va = u_l[active], v_l[active]
    x[:] = np.nan
    y[:] = np.nan
    for _ in range(max_iterations):
        xi = np.clip(np.floor(xa), 0.0, w - 2.0)  # the last row, column: the quad before
        yi = np.clip(np.floor(ya), 0.0, h - 2.0)
        s64, t64 = xa - xi, ya - yi
        # float32 like the maps: u, v to 6e-5 projector px, the point to ~3e-5 px
        s, t = s64.astype(np.float32), t64.astype(np.float32)
        k = (yi * w + xi).astype(np.intp)
        corners = (k, k + 1, k + w, k + w + 1)
        spread = None
        parts = []
        for M, target in zip(maps, (ua, va), strict=True):
            a, b, c, d = (M.take(i) for i in corners)
            c1, c2 = b - a, c - a
            # the largest jump along the quad's four edges (NaN: False below)
            high = np.maximum(np.maximum(np.abs(c1), np.abs(c2)), np.abs(d - c))
            high = np.maximum(high, np.abs(d - b), out=high)
            spread = high if spread is None else np.maximum(spread, high, out=spread)
            c3 = (d - b) - c2
            g_x = c1 + t * c3
            parts.append((g_x, c2 + s * c3, c3, target - (a + s * g_x + t * c2)))
        (u_x, u_y, u3, du), (v_x, v_y, v3, dv) = parts
        det = u_x * v_y - u_y * v_x
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            dx = (v_y * du - u_y * dv) / det
            dy = (u_x * dv - v_x * du) / det
            norm = np.hypot(dx, dy)
            going = (spread < max_step_px) & (norm < np.inf)  # NaN fails
            going &= (s64 >= 0) & (s64 <= 1) & (t64 >= 0) & (t64 <= 1)  # inside the image
            s1, t1 = s + dx, t + dy
            stays = going & (s1 >= 0) & (s1 <= 1) & (t1 >= 0) & (t1 <= 1)
            # the residual after a step inside the quad, and the step that removes it
            dxdy = dx * dy
            r_u, r_v = u3 * dxdy, v3 * dxdy
            dx2 = (v_y * r_u - u_y * r_v) / det
            dy2 = (u_x * r_v - v_x * r_u) / det
            converged = norm <= _NEWTON_CONVERGED_PX
            converged |= stays & (np.hypot(dx2, dy2) <= _NEWTON_CONVERGED_PX)
            done = going & converged
            residual = np.where(stays, np.hypot(r_u, r_v), np.hypot(du, dv))
            ok = done & (residual <= max_residual_px)
            ok[ok] = _condition((u_x[ok], u_y[ok], v_x[ok], v_y[ok])) <= max_condition
            # a step that leaves the quad is at most _NEWTON_MAX_STEP_PX long; one that
            # stays is shorter than that and takes the following step too
            scale = np.minimum(1.0, _NEWTON_MAX_STEP_PX / norm)
            xa = xa + (dx * scale + dx2 * stays)
            ya = ya + (dy * scale + dy2 * stays)
        x[active[ok]] = xa[ok]
        y[active[ok]] = ya[ok]
        more = np.flatnonzero(going & ~done)
        if more.size == 0:
            break
        active = active[more]
        xa, ya = xa[more], ya[more]
        ua, va = ua[more], va[more]


def _condition(J) -> np.ndarray:
    """Condition number (ratio of singular values) of 2 x 2 matrices given by entries."""
    a, b, c, d = J
    frob = a * a + b * b + c * c + d * d
    det = np.abs(a * d - b * c)
    with np.errstate(divide="ignore", invalid="ignore"):
        # s1^2 + s2^2 = frob, s1 s2 = det; s1 / s2 = r with r + 1/r = frob / det
        q = frob / det
        return np.where(det > 0, 0.5 * (q + np.sqrt(np.maximum(q * q - 4.0, 0.0))), np.inf)
