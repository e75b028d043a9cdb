"""Two cameras' decoded maps and their rig in, a filtered point cloud out.

:func:`reconstruct` matches (:mod:`.matching`), measures the epipolar error of the
matches (a calibration that does not fit the images shows there first), triangulates
every match with the reprojection-optimal correction, grades each point and removes
outliers (:mod:`.cloud`). docs/reconstruction.md describes the method and the figures.
"""

from __future__ import annotations

import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import cv2
import numpy as np

from probescan._workers import resolve_workers
from probescan.camera.model import StereoRig
from probescan.camera.rays import ideal_coordinates, pixel_ideal_coordinates
from probescan.errors import EstimationError, InputError
from probescan.geometry.triangulation import Triangulation, triangulate
from probescan.structured_light.cloud import PointCloud, grid_outliers, spacing_outliers
from probescan.structured_light.codes import match_codes
from probescan.structured_light.decode import DecodedMaps
from probescan.structured_light.matches import Matches, _nearest, affine
from probescan.structured_light.one_direction import match_one_direction
from probescan.structured_light.smoothing import smooth_maps
from probescan.structured_light.two_direction import match_two_direction

EPIPOLAR_SAMPLE = 20_000
"""Matches drawn (evenly spaced) for the median epipolar error: its standard error is then
about 1 % of the median, and the check costs a few hundredths of a second."""
SMOOTHING_WINDOW_PX = 7
"""Default window of the two-direction mode's map smoothing (docs/reconstruction.md,
"Smoothing"): 7 x 7 pixels, noise divided by 3, a border of 3 pixels dropped around
every surface."""
OUTLIER_FILTERS = ("auto", "grid", "spacing", "off")
"""Choices of :func:`reconstruct`'s ``outlier_filter``."""
FILTER_STEPS = ("triangulation", "reprojection", "isolated", "small_clusters")
"""The removal steps, in order (the keys of :attr:`Reconstruction.removed`)."""
LARGE_REMOVAL_FRACTION = 0.2
"""A step that removes more than this fraction of the matches is a ``filter_removed``
warning."""
SWAP_TEXTURE_MARGIN = 0.2
"""One-direction mode: the cameras are taken to be swapped when the matches made the
other way round agree in texture by this much more (correlation) than those as given."""
_BLAME = {
    "triangulation": " (the rays meet behind a camera: are left and right swapped?)",
    "isolated": " (the {} outlier filter: another one, or none, may keep them)",
    "small_clusters": " (the {} outlier filter: another one, or none, may keep them)",
}
_TEXTURE_WINDOW_PX = 15  # the local mean removed from the intensity before correlating


class CalibrationWarning(UserWarning):
    """The rig's calibration does not fit the images (large epipolar error)."""


@dataclass(frozen=True)
class ReconstructionWarning:
    """A problem that still leaves a result.

    Attributes
    ----------
    code : str
        ``"calibration_mismatch"`` (median epipolar error above the limit),
        ``"few_matches"`` (most decoded left pixels found no match),
        ``"filter_removed"`` (one removal step took more than a fifth of the matches) or
        ``"empty"`` (no match, or the filters left no point: the message names the step
        that removed the last ones; a cloud so made must not be written).
    message : str
        One line for the user, with the figures.
    """

    code: str
    message: str


@dataclass(frozen=True, eq=False)
class Reconstruction:
    """The cloud of one scan and how it was made.

    Attributes
    ----------
    cloud : PointCloud
        The points kept, in the left camera's frame (mm).
    median_epipolar_px : float, pixels
        Median distance of the matches' right pixels to the epipolar lines of their left
        pixels (undistorted right pixels), before any filtering; NaN without matches. In
        one-direction mode the matches lie on epipolar lines by construction, so this
        only checks the mapping back from the rectified images (about 1e-4 px).
    mode : str
        The matcher used: ``"two-direction"``, ``"codes"`` or ``"one-direction"``.
    n_matches : int
        Matches before filtering.
    removed : dict of str to int
        Points removed by each step, in the order of :data:`FILTER_STEPS`:
        ``triangulation`` (behind a camera), ``reprojection``, ``isolated``,
        ``small_clusters``.
    outlier_filter : str
        The neighbour filter used: ``"grid"``, ``"spacing"`` or ``"off"``.
    warnings : tuple of ReconstructionWarning
    timings_s : dict of str to float
        Seconds spent ``smoothing`` (two-direction mode), ``matching``, ``epipolar``
        (the epipolar check and the swapped-camera test), ``triangulating`` and
        ``filtering``.
    """

    cloud: PointCloud
    median_epipolar_px: float
    mode: str
    n_matches: int
    removed: dict[str, int]
    warnings: tuple[ReconstructionWarning, ...]
    outlier_filter: str = "grid"
    timings_s: dict[str, float] = field(default_factory=dict)


def reconstruct(
    decoded_left: DecodedMaps,
    decoded_right: DecodedMaps,
    rig: StereoRig,
    *,
    mode: str = "auto",
    max_epipolar_px: float = 2.0,
    max_reprojection_px: float = 1.0,
    outlier_filter: str = "auto",
    min_cluster_points: int = 100,
    full_scale: float | None = None,
    smoothing_window_px: int = SMOOTHING_WINDOW_PX,
    workers: int | None = None,
) -> Reconstruction:
    """Match, triangulate, grade and filter one scan.

    Parameters
    ----------
    decoded_left, decoded_right : DecodedMaps
        The two cameras' maps (:func:`~probescan.structured_light.decode.decode`), of the
        sizes of ``rig.left`` and ``rig.right``.
    rig : StereoRig
    mode : {"auto", "two-direction", "codes", "one-direction"}
        ``"auto"``: ``"two-direction"`` when both maps code u and v with sub-pixel values,
        ``"codes"`` when both are integer (pure Gray codes), ``"one-direction"`` when
        only one direction is coded.
    max_epipolar_px : float, pixels
        Above this median epipolar error the result carries a ``calibration_mismatch``
        warning (also issued with :func:`warnings.warn` as a :class:`CalibrationWarning`).
    max_reprojection_px : float, pixels
        Points whose larger reprojection residual exceeds ``max(max_reprojection_px,
        5 x the median residual)`` are removed: a fixed limit for gross mismatches, which
        a poor calibration's larger residuals raise rather than empty the cloud.
    outlier_filter : {"auto", "grid", "spacing", "off"}
        Outlier removal by neighbours: on the matches' grid (:func:`~.cloud.grid_outliers`,
        fast; for grids of camera pixels, whose cells are mostly filled), in 3-D scaled to
        the local point spacing (:func:`~.cloud.spacing_outliers`; any sampling), or off.
        ``"auto"``: ``"spacing"`` in codes mode (a projector grid is sparse where the
        cameras barely resolve its pixels), ``"grid"`` otherwise.
    min_cluster_points : int
        Smallest cluster of points kept.
    full_scale : float, optional
        Full-scale grey level of the images, for the quality grade; by default 255, or
        65535 where the intensity map exceeds 255 (16-bit images).
    smoothing_window_px : int
        Two-direction mode: both cameras' maps are smoothed by local quadratic fits over
        windows of this side first (:func:`~.smoothing.smooth_maps`; pixels whose window
        crosses an edge or a hole are dropped); 1 matches the raw maps. The default,
        :data:`SMOOTHING_WINDOW_PX`, divides the point noise by about 3.
    workers : int, optional
        Threads for the smoothing, matching, undistortion and triangulation
        (:func:`probescan._workers.resolve_workers`: two where the CPU has them by default).

    Returns
    -------
    Reconstruction

    Raises
    ------
    InputError
        The maps' sizes differ from the rig's cameras.
    EstimationError
        Nothing is decoded, ``mode`` does not fit the maps, or the cameras are swapped or
        one camera's maps are given twice. No match, or no point left after the filters,
        gives an empty cloud with an ``"empty"`` warning.
    """
    if outlier_filter not in OUTLIER_FILTERS:
        raise ValueError(f"outlier_filter must be one of {OUTLIER_FILTERS}, not {outlier_filter!r}")
    for name, maps, cam in (("left", decoded_left, rig.left), ("right", decoded_right, rig.right)):
        h, w = maps.u.shape
        if (w, h) != cam.image_size:
            cw, ch = cam.image_size
            raise InputError(
                f"{name} maps", f"are {w}x{h} but the rig's {name} camera is {cw}x{ch}"
            )
    chosen = _choose_mode(decoded_left, decoded_right) if mode == "auto" else mode
    timings: dict[str, float] = {}

    start = time.perf_counter()
    if chosen == "two-direction":
        decoded_left, decoded_right = _smooth_both(
            decoded_left, decoded_right, smoothing_window_px, workers
        )
        timings["smoothing"] = time.perf_counter() - start
        start = time.perf_counter()
        matches = match_two_direction(decoded_left, decoded_right, workers=workers)
    elif chosen == "codes":
        matches = match_codes(decoded_left, decoded_right)
    elif chosen == "one-direction":
        matches = match_one_direction(decoded_left, decoded_right, rig)
    else:
        raise ValueError(f"unknown mode {mode!r}")
    timings["matching"] = time.perf_counter() - start

    start = time.perf_counter()
    if chosen == "two-direction":  # whole left pixels: their rays without interpolation
        x_left = pixel_ideal_coordinates(rig.left, matches.grid_index)
    else:
        x_left = ideal_coordinates(rig.left, matches.q_left_px, workers=workers)
    x_right = ideal_coordinates(rig.right, matches.q_right_px, workers=workers)
    undistorting = time.perf_counter() - start

    start = time.perf_counter()
    median_epipolar = _median_epipolar(rig, x_left, x_right)
    _refuse_swapped(decoded_left, decoded_right, rig, matches, median_epipolar, max_epipolar_px)
    timings["epipolar"] = time.perf_counter() - start

    start = time.perf_counter()
    T = rig.T_right_left
    tri = triangulate(
        x_left, x_right, T.R, T.t, K_left=rig.left.K, K_right=rig.right.K, method="optimal",
        workers=workers,
    )  # fmt: skip
    timings["triangulating"] = undistorting + time.perf_counter() - start

    start = time.perf_counter()
    residual = np.maximum(tri.reprojection_px[:, 0], tri.reprojection_px[:, 1])
    if outlier_filter == "auto":
        outlier_filter = "spacing" if chosen == "codes" else "grid"
    keep, removed = _filter(
        tri, residual, matches, max_reprojection_px, outlier_filter, min_cluster_points
    )
    quality = _quality(
        matches.modulation_left[keep],
        matches.modulation_right[keep],
        residual[keep],
        _full_scale(full_scale, decoded_left),
    )
    cloud = PointCloud(
        _rows(tri.p, keep),
        matches.intensity[keep],
        quality,
        matches.grid_index[keep],
        matches.grid_shape,
    )
    timings["filtering"] = time.perf_counter() - start

    found = _warnings(matches, median_epipolar, max_epipolar_px, removed, outlier_filter, chosen)
    return Reconstruction(
        cloud, median_epipolar, chosen, len(matches), removed, found, outlier_filter, timings
    )


def _refuse_swapped(
    left: DecodedMaps,
    right: DecodedMaps,
    rig: StereoRig,
    matches: Matches,
    median_epipolar: float,
    max_epipolar_px: float,
) -> None:
    """Raise EstimationError where the two cameras' maps are swapped or one camera's twice.

    - identical maps: one camera's images given for both;
    - two directions (or codes): the matches miss their epipolar lines as given but meet
      them with the cameras swapped;
    - one direction (the matches lie on epipolar lines by construction): the matches
      made the other way round agree better in texture, the high-passed intensity of
      the two pixels of each match (the same surface point shows the same texture in
      both cameras; a match along a wrong epipolar line pairs two different points).
    """
    if np.array_equal(left.u, right.u, equal_nan=True) and np.array_equal(
        left.v, right.v, equal_nan=True
    ):
        raise EstimationError(
            "the left and right maps are identical: one camera's images given for both"
        )
    if matches.mode != "one-direction":
        if not median_epipolar > max_epipolar_px:
            return
        swapped = _median_epipolar(
            rig,
            ideal_coordinates(rig.left, matches.q_right_px),
            ideal_coordinates(rig.right, matches.q_left_px),
        )
        if swapped <= max_epipolar_px and swapped < 0.25 * median_epipolar:
            raise EstimationError(
                f"left and right are swapped: the matches lie a median {median_epipolar:.2f} "
                f"px from their epipolar lines as given, {swapped:.2f} px with the cameras "
                "swapped; give the left camera's images as the left ones"
            )
        return
    given = _texture_agreement(left, right, matches)
    other = _texture_agreement(right, left, match_one_direction(right, left, rig))
    if other > 0.3 and other > given + SWAP_TEXTURE_MARGIN:
        raise EstimationError(
            f"left and right look swapped: the matches' texture agrees with correlation "
            f"{given:.2f} as given and {other:.2f} with the cameras swapped (the two pixels "
            "of a right match see one surface point); give the left camera's images as the "
            "left ones"
        )


def _texture_agreement(left: DecodedMaps, right: DecodedMaps, matches: Matches) -> float:
    """Correlation over the matches of the two pixels' intensity less its local mean
    (:data:`_TEXTURE_WINDOW_PX` square); 0 for fewer than 1000 matches or no texture."""
    if len(matches) < 1000:
        return 0.0
    pick = np.linspace(0, len(matches) - 1, min(len(matches), 100_000)).astype(np.int64)
    values = []
    for maps, q in ((left, matches.q_left_px), (right, matches.q_right_px)):
        image = np.nan_to_num(maps.intensity.astype(np.float32))
        size = (_TEXTURE_WINDOW_PX, _TEXTURE_WINDOW_PX)
        texture = image - cv2.blur(image, size)
        values.append(texture.ravel().take(_nearest(maps.u.shape, q[pick])).astype(np.float64))
    a, b = values
    a, b = a - a.mean(), b - b.mean()
    denominator = np.sqrt((a * a).sum() * (b * b).sum())
    return float((a * b).sum() / denominator) if denominator > 0 else 0.0


def _smooth_both(
    left: DecodedMaps, right: DecodedMaps, window_px: int, workers: int | None
) -> tuple[DecodedMaps, DecodedMaps]:
    """:func:`~.smoothing.smooth_maps` of both cameras, one thread each where ``workers``
    allows (numpy and OpenCV release the GIL)."""
    if resolve_workers(workers) < 2:
        return smooth_maps(left, window_px=window_px), smooth_maps(right, window_px=window_px)
    with ThreadPoolExecutor(2) as pool:
        done = pool.map(lambda m: smooth_maps(m, window_px=window_px), (left, right))
        smoothed_left, smoothed_right = done
    return smoothed_left, smoothed_right


def _choose_mode(left: DecodedMaps, right: DecodedMaps) -> str:
    def coded(maps: DecodedMaps, values: np.ndarray) -> np.ndarray:
        # every 4th pixel of every 4th row first: enough for any real scan, 16x faster
        for step in (4, 1):
            got = values[::step, ::step][maps.valid[::step, ::step]]
            got = got[np.isfinite(got)]
            if got.size or step == 1:
                return got
        raise AssertionError("unreachable")

    has_u = all(coded(m, m.u).size for m in (left, right))
    has_v = all(coded(m, m.v).size for m in (left, right))
    if has_u and has_v:
        integer = all(
            np.array_equal(c, np.rint(c))
            for m in (left, right)
            for c in (coded(m, m.u)[::7], coded(m, m.v)[::7])
        )
        return "codes" if integer else "two-direction"
    if has_u or has_v:
        return "one-direction"
    raise EstimationError(
        "no pixel is decoded in both cameras: nothing to match (check the images and the sequence)"
    )


def _median_epipolar(rig: StereoRig, x_left: np.ndarray, x_right: np.ndarray) -> float:
    """Median distance (undistorted right pixels) of the right points to the epipolar
    lines of the left ones, over an even sample, from the ideal normalised coordinates
    (N, 2) of both (as :func:`probescan.camera.stereo.epipolar_distance_px`)."""
    n = x_left.shape[0]
    if n == 0:
        return float("nan")
    pick = np.linspace(0, n - 1, min(n, EPIPOLAR_SAMPLE)).astype(np.int64)
    T = rig.T_right_left
    tx = np.array([[0.0, -T.t[2], T.t[1]], [T.t[2], 0.0, -T.t[0]], [-T.t[1], T.t[0], 0.0]])
    # the lines in right pixels, l_px = K^-T E x_left, and the right points in pixels
    lines = affine(x_left[pick], np.linalg.inv(rig.right.K).T @ (tx @ T.R))
    q_right = affine(x_right[pick], rig.right.K)
    d = np.abs(lines[:, 0] * q_right[:, 0] + lines[:, 1] * q_right[:, 1] + lines[:, 2])
    d = d / (np.hypot(lines[:, 0], lines[:, 1]) * q_right[:, 2])
    return float(np.nanmedian(d)) if np.isfinite(d).any() else float("nan")


def _full_scale(full_scale: float | None, left: DecodedMaps) -> float:
    if full_scale is not None:
        return float(full_scale)
    return 65535.0 if np.nanmax(left.intensity[::7, ::7], initial=0.0) > 255 else 255.0


def _quality(
    modulation_left: np.ndarray,
    modulation_right: np.ndarray,
    residual: np.ndarray,
    full_scale: float,
) -> np.ndarray:
    """Grade in [0, 1]: B / (B + B_half) / (1 + (e / e_half)^2) (docs/reconstruction.md)."""
    b_half = np.float32(10.0 * full_scale / 255.0)
    bl, br = modulation_left, modulation_right
    with np.errstate(divide="ignore", invalid="ignore"):
        # phase noise variances add, each as 1 / B^2
        b = 1.0 / np.sqrt(1.0 / (bl * bl) + 1.0 / (br * br))
        grade = b / (b + b_half) / (1.0 + (residual.astype(np.float32) / 0.5) ** 2)
    return np.nan_to_num(grade, nan=0.0).astype(np.float32, copy=False)


def _filter(
    tri: Triangulation,
    residual: np.ndarray,
    matches: Matches,
    max_reprojection_px: float,
    outlier_filter: str,
    min_cluster_points: int,
) -> tuple[np.ndarray, dict[str, int]]:
    """The points kept (index array) and how many each filter removed."""
    keep = np.flatnonzero(tri.valid)
    removed = {"triangulation": int(len(matches) - keep.size)}
    removed.update(reprojection=0, isolated=0, small_clusters=0)
    if keep.size == 0:
        return keep, removed
    # the median residual of an even sample (as the epipolar check's): 1 % standard error
    pick = keep[np.linspace(0, keep.size - 1, min(keep.size, EPIPOLAR_SAMPLE)).astype(np.int64)]
    limit = max(max_reprojection_px, 5.0 * float(np.median(residual[pick])))
    passed = residual[keep] <= limit
    removed["reprojection"] = int(keep.size - np.count_nonzero(passed))
    if removed["reprojection"]:
        keep = keep[passed]
    if outlier_filter == "off" or keep.size == 0:
        return keep, removed
    every = keep.size == len(matches)  # no copies of the arrays then
    p = tri.p if every else _rows(tri.p, keep)
    if outlier_filter == "grid":
        index = matches.grid_index if every else matches.grid_index[keep]
        isolated, small = grid_outliers(
            p, index, matches.grid_shape, min_cluster_points=min_cluster_points
        )
    else:
        isolated, small = spacing_outliers(p, min_cluster_points=min_cluster_points)
    removed["isolated"] = int(np.count_nonzero(isolated))
    removed["small_clusters"] = int(np.count_nonzero(small))
    return keep[~(isolated | small)], removed


def _rows(a: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``a[index]`` for a 2-D array and an index array: ``take`` along the rows, four times
    faster than fancy indexing for (N, 3) float64 (numpy 2.4)."""
    return np.take(a, index, axis=0)


def _warnings(
    matches: Matches,
    median_epipolar: float,
    max_epipolar_px: float,
    removed: dict[str, int],
    outlier_filter: str,
    mode: str,
) -> tuple[ReconstructionWarning, ...]:
    found = []
    n = len(matches)
    if n == 0:
        found.append(
            ReconstructionWarning(
                "empty",
                f"no match: none of the {matches.n_candidates} decoded left "
                f"{'codes' if mode == 'codes' else 'pixels'} has its projector coordinates in "
                "the right camera (do both cameras see the projection, are they the rig's?)",
            )
        )
    elif sum(removed.values()) == n:
        last = [step for step in FILTER_STEPS if removed[step]][-1]
        found.append(
            ReconstructionWarning(
                "empty",
                f"no point left: of {n} matches "
                + ", ".join(f"{removed[step]} removed by {step}" for step in FILTER_STEPS)
                + f"; the {last} step removed the last ones"
                + _BLAME.get(last, "").format(outlier_filter),
            )
        )
    for step in FILTER_STEPS:
        if removed[step] > LARGE_REMOVAL_FRACTION * n:
            how = {
                "triangulation": " (points behind a camera: are left and right swapped?)",
                "isolated": f" ({outlier_filter} filter)",
                "small_clusters": f" ({outlier_filter} filter)",
            }.get(step, "")
            found.append(
                ReconstructionWarning(
                    "filter_removed",
                    f"the {step} step{how} removed {removed[step]} of {n} matches "
                    f"({removed[step] / n:.0%}, more than {LARGE_REMOVAL_FRACTION:.0%})",
                )
            )
    if np.isfinite(median_epipolar) and median_epipolar > max_epipolar_px:
        found.append(
            ReconstructionWarning(
                "calibration_mismatch",
                f"the calibration does not fit the images: the matches lie a median "
                f"{median_epipolar:.2f} px from their epipolar lines (limit {max_epipolar_px:g} "
                "px), so the points are distorted; recalibrate, or check that the rig belongs "
                "to these cameras and that left and right are not swapped",
            )
        )
    if matches.n_candidates >= 1000 and len(matches) < 0.1 * matches.n_candidates:
        found.append(
            ReconstructionWarning(
                "few_matches",
                f"only {len(matches)} of {matches.n_candidates} decoded left "
                f"{'codes' if matches.mode == 'codes' else 'pixels'} found a match in the "
                "right camera: are left and right swapped, or do the cameras see different "
                "parts of the projection?",
            )
        )
    for w in found:
        if w.code == "calibration_mismatch":
            warnings.warn(w.message, CalibrationWarning, stacklevel=3)
        else:
            warnings.warn(w.message, UserWarning, stacklevel=3)
    return tuple(found)


# ----------------------------------------------------------------------------- triangulation
