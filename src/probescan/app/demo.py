"""The main job on the virtual paper rig: the paper's case study, end to end on rendered images.

Step 1, the stereo calibration checked against the truth: ``run_demo`` renders hand-held
views of a calibration board with the virtual rig (:mod:`probescan.sim`), writes them
as image files, calibrates them with exactly the workflow a user runs on real images
(:func:`probescan.app.calibrate.calibrate_cameras`), and compares the result with the
rig the images were rendered with:

- intrinsics and distortion recovered against the true ones;
- the baseline and the relative rotation against the true ``T_right_left``;
- the 3-D error of triangulating the board corners of held-out views (views the
  calibration never saw) against their true positions.

The 3-D error is measured after one rigid alignment of *all* held-out corners together
onto the truth. A calibration defines its own world frame (the calibrated left camera's),
which differs from the true left camera frame by a small rotation and shift that no
measurement in that frame can see; what a user measures, distances and shapes, is
invariant to it. One alignment for all views removes that frame and nothing else: every
per-view error (scale, shape, depth) stays in the figure. The absolute error without
alignment is reported beside it.

Steps 2 to 5, with the rig as calibrated: the propeller blade scanned, the tip calibrated
for every face by three planes, 27 points probed where the scanner sees the blade and 32
where it cannot, and the comparison (:mod:`probescan.app.case_study`).
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from probescan.app.calibrate import calibrate_cameras
from probescan.app.case_study import (
    QUICK_CASE,
    CaseStudyConfig,
    CaseStudyResult,
    run_case_study,
)
from probescan.app.case_study import TARGETS as CASE_TARGETS
from probescan.camera.boards import ChessboardSpec
from probescan.camera.detection import detect_board
from probescan.camera.model import Camera, StereoRig
from probescan.camera.stereo import triangulate_pixels
from probescan.devices.boards import PAPER_BOARD, BoardBench
from probescan.errors import EstimationError, InputError
from probescan.geometry.registration import register_rigid
from probescan.io.rig import save_rig

Progress = Callable[[str, int, int], None]

TARGETS = {
    "focal_error_pct": 0.05,
    "baseline_error_mm": 0.05,
    "holdout_rms_mm": 0.03,
}
"""Acceptance targets of the demo with the default realistic noise."""


@dataclass(frozen=True)
class DemoConfig:
    """What the demo renders.

    Parameters
    ----------
    n_calibration_views : int
        Stereo views of the board used for calibration (at least 15 for the real job).
    n_holdout_views : int
        Further views never shown to the calibration, for the 3-D check.
    seed : int
        Seeds the board poses and the sensor noise.
    noise_scale : float
        Scales every noise source of the simulator (1: realistic, 0: noiseless).
    binning : float
        Shrinks both cameras' pixel counts (1: the paper's 1600x1200 rig).
    board : ChessboardSpec
        The calibration board.
    case_study : CaseStudyConfig or None
        The scan, tip calibration, probing and inspection after the calibration (its seed
        and noise scale are this config's); None stops after the calibration. Needs the
        full-size rig (``binning`` 1).
    board_samples_per_side, board_refine_samples_per_side : int
        Sub-pixel rays per pixel side of the board views, first pass and on edges (see
        :func:`~probescan.sim.render.render_view`).
    """

    n_calibration_views: int = 18
    n_holdout_views: int = 6
    seed: int = 0
    noise_scale: float = 1.0
    binning: float = 1.0
    board: ChessboardSpec = PAPER_BOARD
    case_study: CaseStudyConfig | None = CaseStudyConfig()
    board_samples_per_side: int = 2
    board_refine_samples_per_side: int = 6

    def __post_init__(self) -> None:
        if self.n_calibration_views < 3:
            raise InputError("views", "the demo needs at least 3 calibration views")
        if self.n_holdout_views < 1:
            raise InputError("holdout", "the demo needs at least 1 held-out view")
        if self.noise_scale < 0:
            raise InputError("noise-scale", "must be zero or positive")
        if self.case_study is not None and self.binning != 1.0:
            raise InputError("binning", "the case study runs on the full-size rig (binning 1)")


QUICK = DemoConfig(
    n_calibration_views=15,
    n_holdout_views=3,
    case_study=QUICK_CASE,
    board_samples_per_side=1,
    board_refine_samples_per_side=3,
)
"""A lighter pass: the fewest views the job allows, on the full-size rig, rendered with
one ray a pixel and 3x3 on edges (the default: 2x2 and 6x6), and the quick case study
(:data:`~probescan.app.case_study.QUICK_CASE`)."""


@dataclass(frozen=True)
class DemoResult:
    """Recovered against true rig, and the held-out 3-D error.

    Parameters
    ----------
    metrics : dict
        Flat figures (see :meth:`to_dict`), units in the key names.
    intrinsics : list of dict
        Per camera and parameter: ``camera``, ``name``, ``true``, ``estimated``, ``error``,
        ``std`` (the calibration's own standard deviation).
    out_dir : Path
        Where the images, ``rig.json`` and ``demo.json`` were written.
    timings_s : dict
        Seconds spent rendering, calibrating and checking.
    case_study : CaseStudyResult or None
        The case study's figures (merged into ``to_dict``), points and faces.
    """

    metrics: dict[str, Any]
    intrinsics: list[dict[str, Any]]
    out_dir: Path
    timings_s: dict[str, float] = field(default_factory=dict)
    case_study: CaseStudyResult | None = None

    def to_dict(self) -> dict[str, Any]:
        out = {
            **self.metrics,
            "targets": {**TARGETS, **(CASE_TARGETS if self.case_study else {})},
            "passed": self.passed,
            "intrinsics": self.intrinsics,
            "timings_s": self.timings_s,
            "out_dir": str(self.out_dir),
        }
        if self.case_study is not None:
            out.update(self.case_study.metrics)
            out["points"] = self.case_study.points
            out["faces"] = self.case_study.faces
            out["timings_s"] = {**self.timings_s, **self.case_study.timings_s}
        return _json_safe(out)

    @property
    def passed(self) -> dict[str, bool]:
        """Each target met or not."""
        m = self.metrics
        out = {
            "focal_error_pct": max(m["focal_error_pct_left"], m["focal_error_pct_right"])
            <= TARGETS["focal_error_pct"],
            "baseline_error_mm": abs(m["baseline_error_mm"]) <= TARGETS["baseline_error_mm"],
            "holdout_rms_mm": m["holdout_rms_mm"] <= TARGETS["holdout_rms_mm"],
        }
        if self.case_study is not None:
            c = self.case_study.metrics
            # NaN (no point measured) compares False: a target without figures is missed
            out["mean_abs_distance_mm"] = bool(
                abs(c["mean_distance_mm"]) <= CASE_TARGETS["mean_abs_distance_mm"]
            )
            out["std_distance_mm"] = bool(c["std_distance_mm"] <= CASE_TARGETS["std_distance_mm"])
            out["hidden_error_rms_mm"] = bool(
                c["hidden_error_rms_mm"] <= CASE_TARGETS["hidden_error_rms_mm"]
                and c["n_hidden"] == c["n_hidden_planned"]
            )
        return out


def run_demo(
    out_dir: str | os.PathLike,
    config: DemoConfig = DemoConfig(),
    *,
    progress: Progress | None = None,
) -> DemoResult:
    """Calibrate the virtual paper rig from rendered board views and check it.

    Parameters
    ----------
    out_dir : path
        Created if needed; receives ``calibration/left_NN.png``, ``right_NN.png``,
        ``holdout/...``, ``rig.json`` (the calibration, as ``calibrate-cameras`` writes
        it), ``true_rig.json`` and ``demo.json`` (the figures).
    config : DemoConfig
    progress : callable, optional
        ``progress(step, done, total)``.

    Returns
    -------
    DemoResult

    Raises
    ------
    InputError
        When ``out_dir`` cannot be written.
    EstimationError
        When the calibration or the held-out check fails (the message says why).
    """
    out = Path(out_dir)
    cal_dir, hold_dir = out / "calibration", out / "holdout"
    for d in (cal_dir, hold_dir):
        try:
            d.mkdir(parents=True, exist_ok=True)
            # Renders of an earlier run with more views would join this run's globs.
            for stale in [*d.glob("left_*.png"), *d.glob("right_*.png")]:
                stale.unlink()
        except OSError as exc:
            raise InputError(str(d), f"cannot write the output folder ({exc.strerror})") from None
    bench = BoardBench(config.binning)
    spec = config.board
    n_cal, n_hold = config.n_calibration_views, config.n_holdout_views
    poses = bench.poses(spec, n_cal + n_hold, config.seed)
    # The held-out views are drawn from the same hand-held distribution, interleaved,
    # so they are neither easier nor harder than the calibration views.
    hold_idx = set(np.linspace(0, n_cal + n_hold - 1, n_hold).round().astype(int).tolist())
    timings: dict[str, float] = {}

    t0 = time.perf_counter()
    # The cameras and the room stand still: the room is rendered once, each view renders
    # again only the pixels its board changes (where it is seen and where it shadows the
    # room; sim.boards.BoardRoom).
    _tick(progress, "rendering board views", 0, len(poses))
    bench.light_room(
        samples_per_side=config.board_samples_per_side,
        refine_samples_per_side=config.board_refine_samples_per_side,
    )

    def render(k: int):
        return bench.view(spec, poses[k], seed=config.seed * 1000 + k,
                          noise_scale=config.noise_scale)  # fmt: skip

    holdout = []
    # Embree and numpy release the GIL: a thread per core renders that many views at once.
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        for k, view in enumerate(pool.map(render, range(len(poses)))):
            folder = hold_dir if k in hold_idx else cal_dir
            _write_image(folder / f"left_{k:02d}.png", view.left)
            _write_image(folder / f"right_{k:02d}.png", view.right)
            if k in hold_idx:
                holdout.append((k, view))
            _tick(progress, "rendering board views", k + 1, len(poses))
    timings["render"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    calibration = calibrate_cameras(
        str(cal_dir / "left_*.png"), str(cal_dir / "right_*.png"), spec, progress=progress
    )
    timings["calibrate"] = time.perf_counter() - t0
    save_rig(out / "rig.json", calibration.rig, calibration.to_dict())
    true_rig = bench.true_rig
    save_rig(out / "true_rig.json", true_rig, metadata={"source": "virtual paper rig"})

    t0 = time.perf_counter()
    holdout_metrics = _holdout_error(calibration.rig, spec, holdout, progress)
    timings["holdout_check"] = time.perf_counter() - t0

    metrics: dict[str, Any] = {
        "n_calibration_views": n_cal,
        "n_pairs_used": calibration.n_pairs_used,
        "rejected_pairs": [{"name": n, "reason": r} for n, r in calibration.rejected],
        "rms_left_px": calibration.left.rms_px,
        "rms_right_px": calibration.right.rms_px,
        "rms_stereo_px": calibration.rms_stereo_px,
        **_rig_errors(calibration.rig, true_rig),
        **holdout_metrics,
        "seed": config.seed,
        "noise_scale": config.noise_scale,
        "image_size": list(true_rig.left.image_size),
    }
    intrinsics = _intrinsics_table(calibration, true_rig)
    case = None
    if config.case_study is not None:
        case_config = dataclasses.replace(
            config.case_study, seed=config.seed, noise_scale=config.noise_scale
        )
        case = run_case_study(out, calibration.rig, case_config, progress=progress)
    result = DemoResult(metrics, intrinsics, out, timings, case)
    (out / "demo.json").write_text(
        json.dumps(result.to_dict(), indent=2, default=_plain) + "\n", encoding="utf-8"
    )
    return result


def _json_safe(value: Any) -> Any:
    """NaN and infinite figures (nothing measured) as None, for strict JSON."""
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def _tick(progress: Progress | None, step: str, done: int, total: int) -> None:
    if progress is not None:
        progress(step, done, total)


def _write_image(path: Path, image: np.ndarray) -> None:
    if not cv2.imwrite(str(path), image):
        raise InputError(str(path), "cannot write the image")


def _plain(value: Any) -> Any:
    return value.tolist() if hasattr(value, "tolist") else str(value)


def _rig_errors(estimated: StereoRig, true: StereoRig) -> dict[str, float]:
    """Focal, principal point, baseline and rotation errors of a calibration."""
    out: dict[str, float] = {}
    for side in ("left", "right"):
        est: Camera = getattr(estimated, side)
        tru: Camera = getattr(true, side)
        focal_err = [abs(est.fx / tru.fx - 1), abs(est.fy / tru.fy - 1)]
        out[f"focal_error_pct_{side}"] = 100.0 * max(focal_err)
        out[f"principal_point_error_px_{side}"] = float(np.hypot(est.cx - tru.cx, est.cy - tru.cy))
    out["baseline_true_mm"] = true.baseline_mm
    out["baseline_mm"] = estimated.baseline_mm
    out["baseline_error_mm"] = estimated.baseline_mm - true.baseline_mm
    angle_rad, _ = estimated.T_right_left.distance_to(true.T_right_left)
    out["rotation_error_deg"] = float(np.degrees(angle_rad))
    return out


def _intrinsics_table(calibration, true: StereoRig) -> list[dict[str, Any]]:
    rows = []
    for side in ("left", "right"):
        est: Camera = getattr(calibration.rig, side)
        tru: Camera = getattr(true, side)
        std = getattr(calibration, side).intrinsics_std
        values_est = {"fx": est.fx, "fy": est.fy, "cx": est.cx, "cy": est.cy}
        values_true = {"fx": tru.fx, "fy": tru.fy, "cx": tru.cx, "cy": tru.cy}
        for i, name in enumerate(("k1", "k2", "p1", "p2", "k3")):
            values_est[name] = float(est.dist[i]) if i < est.dist.size else 0.0
            values_true[name] = float(tru.dist[i]) if i < tru.dist.size else 0.0
        for name, value in values_est.items():
            rows.append(
                {
                    "camera": side,
                    "name": name,
                    "true": values_true[name],
                    "estimated": value,
                    "error": value - values_true[name],
                    "std": std.get(name),
                }
            )
    return rows


def _holdout_error(
    rig: StereoRig,
    spec: ChessboardSpec,
    holdout: list,
    progress: Progress | None,
) -> dict[str, Any]:
    """Triangulate held-out board corners with the calibrated rig; compare with the truth."""
    p_est, p_true, view_rms = [], [], []
    reproj = []
    for i, (_k, view) in enumerate(holdout):
        left = detect_board(view.left, spec)
        right = detect_board(view.right, spec)
        _tick(progress, "checking held-out views", i + 1, len(holdout))
        if left is None or right is None:
            continue
        ids, i_l, i_r = np.intersect1d(left.corner_ids, right.corner_ids, return_indices=True)
        q_l, q_r = left.q_px[i_l], right.q_px[i_r]
        tri = triangulate_pixels(rig, q_l, q_r)
        # The true corners, with the real board's deviation from flat (the spec is nominal).
        truth = view.p_world_true[ids]
        ok = tri.valid
        p_est.append(tri.p[ok])
        p_true.append(truth[ok])
        reproj.append(tri.reprojection_px[ok])
        # Each view alone against the nominal flat board: holds the real board's bow too.
        shape = register_rigid(spec.object_points()[ids][ok], tri.p[ok], src="board", dst="world")
        view_rms.append(shape.rms_mm)
    if not p_est:
        raise EstimationError("the board was found in no held-out view: nothing to check")
    p_est_all, p_true_all = np.concatenate(p_est), np.concatenate(p_true)
    absolute = np.linalg.norm(p_est_all - p_true_all, axis=1)
    aligned = register_rigid(p_est_all, p_true_all, src="world", dst="world_true")
    return {
        "n_holdout_views": len(holdout),
        "n_holdout_views_found": len(p_est),
        "n_holdout_corners": int(len(p_true_all)),
        "holdout_rms_mm": aligned.rms_mm,
        "holdout_max_mm": float(aligned.residuals_mm.max()),
        "holdout_absolute_rms_mm": float(np.sqrt(np.mean(absolute**2))),
        "holdout_board_shape_rms_mm": float(np.sqrt(np.mean(np.square(view_rms)))),
        "holdout_reprojection_rms_px": float(np.sqrt(np.mean(np.concatenate(reproj) ** 2))),
    }
