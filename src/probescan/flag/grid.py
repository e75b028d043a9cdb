"""One flag face from its frame: the chessboard grown from the origin corner, refined to
sub-pixel, checked against the finders seen, its bar read, its quality scored
(:mod:`probescan.flag.detect` steps 3-7)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from probescan.flag.bar import bar_candidates, misread_candidates, read_bar, read_bar_early
from probescan.flag.corners import coarse_corners, fine_corners, saddle_polarity
from probescan.flag.homography import (
    apply_homography,
    fit_homography,
    predict_with_steps,
    square_steps,
)
from probescan.flag.layout import FaceLayout
from probescan.flag.model import FlagModel
from probescan.flag.records import FaceDetection

MIN_SADDLE_CONTRAST = 1.5
"""Least contrast (grey levels over the image's noise, :func:`~probescan.flag.corners.
saddle_polarity`) of a corner's saddle for it to count as a chessboard corner."""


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
        Worst relative error of a rectified grid step (equidistance) ...
    spacing_px : float
        ... unless that step's error in the image is within this many pixels (the
        looser of the two holds): on a far or steep face's short steps (5 px) 3 % is
        0.15 px, corner noise rather than a misplaced corner. 0.3 px, as
        ``line_rms_px``. A step that fails both first costs the corner at
        its end that is worst (:func:`drop_uneven`), not the face.
    min_corner_fraction : float
        Share of the face's corners that must be found: 0.4. On the virtual rig's 1000-pose
        tracking campaign the faces that higher shares (0.5, 0.6) reject are partly under
        the thumb with all their found corners right; at 0.4 (12 of 30 corners) the
        acquisitions whose only shared face is half hidden are usable, with no wrong id or
        index (docs/flag.md).
    min_corner_fraction_pair : float
        The same for a face found from two finders (the third hidden): its frame is a
        guess until the grid confirms it, so more of the grid must confirm it.
    """

    homography_rms_px: float = 0.25
    line_rms_px: float = 0.3
    spacing_rel: float = 0.03
    spacing_px: float = 0.3
    min_corner_fraction: float = 0.4
    min_corner_fraction_pair: float = 0.8


def face_from_frame(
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
    them. ``min_found`` corners grown are asked before the costly sub-pixel fit; with
    ``need_clear_bar`` a bar that does not read clearly through the grown corners names
    no face. A good grid whose bar is not read but whose clear cells fit some code words
    is returned unnamed (``face_id`` 0, ``candidates``: the stereo tracker may name it).
    Returns the detection or None, and whether the grid grew but its bar is clearly no
    code word (a decoy face: a face of another flag, a print)."""
    layout = flag.layout
    grid_ij = layout.grid_indices()
    p_mm = layout.corners_mm(grid_ij)
    q = _grow_grid(grey, layout, anchor_mm, anchor_px, grid_ij, p_mm)
    if q is None:
        return None, False
    found = np.all(np.isfinite(q), axis=1)
    H = fit_homography(p_mm[found], q[found])
    if H is None or found.sum() < min_found:
        return None, False
    # A bar that reads clearly through the coarse corners reads the same through the
    # refined ones (its samples lie far inside the cells): decided now, a bar that is no
    # code word (decoy faces, faces of other flags) skips the costly fit.
    clear, early_id = read_bar_early(grey, H, layout)
    misread: tuple[int, ...] = ()
    if clear and early_id is None:
        # a decoy, or a dark thumb over the bar's end: kept unnamed when the bar is near
        # code words (only the pose of the other faces can tell which it is)
        misread = misread_candidates(grey, H, layout)
        if not misread:
            return None, True
    e_x, e_y = square_steps(H, p_mm[found], layout.square_mm)
    q_fine, fitted = fine_corners(grey, q[found], e_x, e_y)
    idx = np.flatnonzero(found)[fitted]
    if idx.size < 4:
        return None, False
    q_out = q_fine[fitted]
    keep = drop_outliers(p_mm[idx], q_out, layout.square_mm)
    idx, q_out = idx[keep], q_out[keep]
    H = fit_homography(p_mm[idx], q_out)
    if H is None:
        return None, False
    # A grid grown one square off would put the finders a square away from where they are
    # (along the shorter, more foreshortened, grid step at least).
    step_i, step_j = square_steps(H, p_mm[idx], layout.square_mm)
    square_px = float(
        np.median(np.minimum(np.linalg.norm(step_i, axis=1), np.linalg.norm(step_j, axis=1)))
    )
    finder_err = np.linalg.norm(apply_homography(H, finder_mm) - finder_px, axis=1)
    if finder_err.max() > 0.3 * square_px:
        return None, False
    face_id = early_id if clear else (None if need_clear_bar else read_bar(grey, H, layout))
    candidates: tuple[int, ...] = misread
    if face_id is None and not candidates:
        # The bar's end hidden: a grid without a name, for the stereo tracker to name.
        candidates = bar_candidates(grey, H, layout)
        if not candidates:
            return None, False
    face = flag.face(face_id or candidates[0])
    known = face.corner_index(grid_ij[idx]) >= 0
    idx, q_out = idx[known], q_out[known]
    even = drop_uneven(
        p_mm[idx], q_out, grid_ij[idx], layout.square_mm, limits,
        max(0, idx.size // 5 - int(np.count_nonzero(~keep))),
    )  # fmt: skip
    idx, q_out = idx[even], q_out[even]
    quality, accepted, reason, h_rms = _grid_quality(
        q_out, grid_ij[idx], p_mm[idx], len(face.grid_ij), layout.square_mm, limits
    )
    if candidates:
        if not accepted:
            return None, bool(misread)
        reason = f"numbering bar not read (faces {', '.join(map(str, candidates))} fit it)"
        accepted = False
    detection = FaceDetection(
        face_id=face_id or 0,
        q_px=q_out,
        grid_ij=grid_ij[idx].astype(np.int64),
        quality=quality,
        accepted=accepted,
        reason=reason,
        homography_rms_px=h_rms,
        candidates=candidates,
        # All three finders: where the grid puts a hidden one.
        finder_px=(
            apply_homography(H, layout.finder_centres_mm())
            if len(finder_px) < 3
            else finder_px.copy()
        ),
    )
    return detection, bool(misread)


def drop_outliers(p_mm: np.ndarray, q: np.ndarray, square_mm: float) -> np.ndarray:
    """Corners (N,) bool to keep: a corner further than max(0.5 px, 0.04 squares) from
    where the homography of all the others puts it (a saddle made by an occluding edge
    next to a hidden corner, say) is dropped, worst first, at most a fifth of them; a
    grid bad all over is left for the quality check to reject."""
    keep = np.ones(q.shape[0], bool)
    for _ in range(q.shape[0] // 5):
        if keep.sum() < 8:
            break
        H = fit_homography(p_mm[keep], q[keep])
        if H is None:
            break
        res = np.linalg.norm(apply_homography(H, p_mm) - q, axis=1)
        worst = int(np.argmax(np.where(keep, res, -1.0)))
        others = keep.copy()
        others[worst] = False
        H_others = fit_homography(p_mm[others], q[others])
        if H_others is None:
            break
        at_worst = apply_homography(H_others, p_mm[worst : worst + 1])[0]
        loo = float(np.linalg.norm(at_worst - q[worst]))
        step = np.linalg.norm(
            apply_homography(H_others, p_mm[worst : worst + 1] + [square_mm, 0.0])[0] - at_worst
        )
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
        H = fit_homography(src, dst)
        if H is None:
            return None
        wave = np.flatnonzero((wave_of == k) & ~tried)
        tried[wave] = True
        pred, e_x, e_y = predict_with_steps(H, p_mm[wave], square_mm)
        # The nearest other corner: along a grid step or, where the face is foreshortened
        # along a diagonal (its squares acute rhombi), along a diagonal of the squares.
        step = np.min([np.linalg.norm(e, axis=1) for e in (e_x, e_y, e_x + e_y, e_x - e_y)], axis=0)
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
            & (contrast >= MIN_SADDLE_CONTRAST)
            & ((polarity < 0) == dark_main[wave])
        )
        if k == 0 and not ok.all():
            return None
        q[wave[ok]] = got[ok]
    return q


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


def _step_errors(
    q: np.ndarray, grid_ij: np.ndarray, H: np.ndarray, square_mm: float, limits: QualityLimits
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Equidistance: the grid rectified by its homography ``H`` (face mm -> px), each
    step between neighbouring corners against the square. Returns, per step (S,), its
    error over its limit (1: at the limit), its two corners (S, 2) (rows of ``q``), its
    relative error and its limit (the looser of ``spacing_rel`` and ``spacing_px`` over
    the step's length in the image)."""
    rect = apply_homography(np.linalg.inv(H), q)
    lookup = {(int(i), int(j)): n for n, (i, j) in enumerate(grid_ij)}
    ends = np.array(
        [
            (n, m)
            for (i, j), n in lookup.items()
            for m in (lookup.get((i + 1, j)), lookup.get((i, j + 1)))
            if m is not None
        ],
        dtype=np.int64,
    ).reshape(-1, 2)
    rel = np.abs(np.linalg.norm(rect[ends[:, 1]] - rect[ends[:, 0]], axis=1) / square_mm - 1.0)
    step_px = np.linalg.norm(q[ends[:, 1]] - q[ends[:, 0]], axis=1)
    allowed = np.maximum(limits.spacing_rel, limits.spacing_px / np.maximum(step_px, 1e-9))
    return rel / allowed, ends, rel, allowed


def drop_uneven(
    p_mm: np.ndarray,
    q: np.ndarray,
    grid_ij: np.ndarray,
    square_mm: float,
    limits: QualityLimits,
    max_drop: int,
) -> np.ndarray:
    """Corners (N,) bool to keep: while a step fails the equidistance limit, the corner
    whose steps are worst (summed over its steps, error over limit) among the failing
    steps' ends is dropped, at most ``max_drop``. One corner a few tenths of a pixel off
    (a specular glint, the edge of the thumb) costs that corner, not the face; a grid
    uneven all over still fails the quality check."""
    keep = np.ones(q.shape[0], bool)
    for _ in range(max_drop):
        rows = np.flatnonzero(keep)
        if rows.size < 8:
            break
        H = fit_homography(p_mm[rows], q[rows])
        if H is None:
            break
        ratio, ends, _, _ = _step_errors(q[rows], grid_ij[rows], H, square_mm, limits)
        failing = ratio > 1.0
        if not failing.any():
            break
        load = np.bincount(ends.ravel(), np.repeat(ratio, 2), minlength=rows.size)
        suspects = np.unique(ends[failing])
        keep[rows[suspects[np.argmax(load[suspects])]]] = False
    return keep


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
    H = fit_homography(p_mm, q) if n >= 4 else None
    if H is None:
        return 0.0, False, f"only {n} corners", float("nan")
    h_rms = float(np.sqrt(np.mean(np.sum((apply_homography(H, p_mm) - q) ** 2, axis=1))))
    line = max(_line_rms(q, grid_ij[:, 0]), _line_rms(q, grid_ij[:, 1]))
    ratio, _, rel, allowed = _step_errors(q, grid_ij, H, square_mm, limits)
    spacing, spacing_limit = 0.0, limits.spacing_rel
    if ratio.size:
        worst = int(np.argmax(ratio))
        spacing, spacing_limit = float(rel[worst]), float(allowed[worst])
    terms = {
        "homography RMS": (h_rms, limits.homography_rms_px, "px"),
        "row/column straightness RMS": (line, limits.line_rms_px, "px"),
        "spacing error": (spacing, spacing_limit, ""),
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


def same_place(a: FaceDetection, b: FaceDetection) -> bool:
    return bool(np.max(np.linalg.norm(a.finder_px - b.finder_px, axis=1)) < 0.1 * np.ptp(a.q_px))
