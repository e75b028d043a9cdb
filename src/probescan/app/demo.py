"""The main job on the virtual paper rig, as the commands a user runs.

``probescan demo`` is a fixed list of ``probescan`` command lines (:func:`demo_commands`)
run one after the other on one virtual world, in its output folder, through the command
line's own entry point; docs/tutorial.md lists the same lines, so a user who types them
in a shell gets the same files and figures (the world holds every pose and seed):

1. ``world new``: the world (the case study's blade on its fixture, the board's poses,
   the probing plan with each point's retake poses) and its true rig;
2. ``calibrate-cameras`` with held-out presses, then ``world compare --rig --holdout``:
   the calibration against the true rig, the held-out corners against their truth;
3. ``scan --compare-truth``: the blade scanned, against its true surface;
4. ``calibrate-probe planes --compare-truth``: every face's tip by three planes;
5. ``probe``: the plan's points, a refused press taken again at the point's next
   alternate pose;
6. ``inspect --scan``, then ``world compare --session --scan --inspection``: the points
   against the scan, and against the true surface and contact points;
7. ``world inspection-plan``, then ``inspect --plan --compare-truth``: the fixture's
   datums, bore and slot (probed after the blade) fitted, the part aligned, each
   characteristic against its tolerance and its true value.

The figures are gathered from the commands' ``--json`` outputs (:func:`gather`) and
checked against :data:`TARGETS`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from probescan.errors import InputError

TARGETS = {
    "focal_error_pct": 0.05,
    "baseline_error_mm": 0.05,
    "holdout_rms_mm": 0.03,
    "mean_abs_distance_mm": 0.05,
    "std_distance_mm": 0.03,
    "hidden_error_rms_mm": 0.05,
}
"""Acceptance targets of the demo with the default realistic noise (the last three of
the case study)."""

CALIBRATION_TARGETS = ("focal_error_pct", "baseline_error_mm", "holdout_rms_mm")

PAPER = {
    "mean_distance_mm": 0.2,
    "std_distance_mm": 0.114,
    "faces_found_pct": 100.0,
    "n_visible": 27,
    "n_hidden": 32,
}
"""The paper's figures (§3.1 and §4)."""

BOARD = ("--cols", "11", "--rows", "8", "--square-mm", "15")
"""The virtual world's calibration board (the paper's chessboard)."""

WORLD = "world.json"
SIM = f"sim:{WORLD}"


@dataclass(frozen=True)
class DemoConfig:
    """What the demo runs.

    Parameters
    ----------
    quick : bool
        The lighter pass: 15 calibration views (and 3 held out) rendered with one ray a
        pixel and 3x3 on edges, the blade and the tip calibration's plates scanned at
        800x600 (the cameras binned by 2), 27 + 16 points, no tremor blur and no clutter.
        Default: 18 views (and 6 held out), 2x2 rays and 6x6 on edges, full-size scans,
        27 + 32 points, tremor blur, a cluttered room.
    seed, noise_scale : int, float
        The world's.
    views : int, optional
        Calibration views (default 18, quick 15).
    points : (int, int), optional
        Points on the seen blade and on the undercut (default 27, 32; quick 27, 16).
    retakes : int
        Retake poses per point (the operator aims for two faces of the flag in view).
    features : bool
        Probe the fixture's datums, bore and slot too (the world's ``--features``: quick's
        or full's presses) and inspect them by the fixture's plan against the truth.
    calibration_only : bool
        Stop after the camera calibration and its check.
    """

    quick: bool = False
    seed: int = 0
    noise_scale: float = 1.0
    views: int | None = None
    points: tuple[int, int] | None = None
    retakes: int = 3
    features: bool = True
    calibration_only: bool = False

    def __post_init__(self) -> None:
        if self.views is not None and self.views < 3:
            raise InputError("--views", "the demo needs at least 3 calibration views")
        if self.noise_scale < 0:
            raise InputError("--noise-scale", "must be zero or positive")

    @property
    def n_views(self) -> int:
        return self.views if self.views is not None else (15 if self.quick else 18)

    @property
    def n_held_out(self) -> int:
        return 3 if self.quick else 6

    @property
    def n_points(self) -> tuple[int, int]:
        return self.points if self.points is not None else ((27, 16) if self.quick else (27, 32))


QUICK = DemoConfig(quick=True)


def demo_commands(config: DemoConfig = DemoConfig()) -> list[tuple[str, list[str]]]:
    """The demo's command lines, in order: ``(key, argv)``, argv without the leading
    ``probescan`` and without ``--json`` (the demo adds it to read the figures); the
    paths are relative to the output folder."""
    c = config
    world = ["world", "new", "--board-views", str(c.n_views + c.n_held_out)]
    if not c.calibration_only:
        world += ["--points", "{},{}".format(*c.n_points), "--retakes", str(c.retakes)]
        if c.features:
            world += ["--features", "quick" if c.quick else "full"]
    if c.quick:
        world += ["--scan-binning", "2"]
    else:
        world += ["--realism", "realistic", "--clutter"]
    if c.seed:
        world += ["--seed", str(c.seed)]
    if c.noise_scale != 1.0:
        world += ["--noise-scale", f"{c.noise_scale:g}"]
    world += ["--true-rig", "true_rig.json", "-o", WORLD]
    binning = ["--binning", "2"] if c.quick else []
    commands = [
        ("world", world),
        ("calibrate", ["calibrate-cameras", "--cameras", SIM, "--trigger", SIM, "--views",
                       str(c.n_views), "--held-out", str(c.n_held_out), *BOARD, "-o",
                       "rig.json"]),
        ("rig_truth", ["world", "compare", WORLD, "--rig", "rig.json", "--holdout",
                       "rig-views/holdout"]),
    ]  # fmt: skip
    if c.calibration_only:
        return commands
    commands += [
        ("scan", ["scan", "--rig", "rig.json", "--cameras", SIM, "--projector", SIM, *binning,
                  "--compare-truth", "-o", "scan"]),
        ("tip", ["calibrate-probe", "planes", "--rig", "rig.json", "--cameras", SIM,
                 "--projector", SIM, "--trigger", SIM, *binning, "--compare-truth", "-o",
                 "probe.json"]),
        ("probe", ["probe", "--session", "session", "--cameras", SIM, "--trigger", SIM,
                   "--probe", "probe.json", "--rig", "rig.json"]),
        ("inspect", ["inspect", "--session", "session", "--scan", "scan/cloud.ply", "-o",
                     "report"]),
        ("points_truth", ["world", "compare", WORLD, "--session", "session", "--scan",
                          "scan/cloud.ply", "--inspection", "report/inspection.json"]),
    ]  # fmt: skip
    if c.features:
        commands += [
            ("plan", ["world", "inspection-plan", WORLD, "--session", "session", "-o",
                      "plan.yaml"]),
            ("features", ["inspect", "--session", "session", "--plan", "plan.yaml",
                          "--compare-truth", WORLD, "-o", "plan-report"]),
        ]  # fmt: skip
    return commands


def gather(outputs: dict[str, Any], config: DemoConfig) -> dict[str, Any]:
    """The demo's figures from the commands' JSON outputs (``outputs[key]``; ``probe``'s
    a list of its lines), with ``targets`` and ``passed``."""
    cal, rig, hold = outputs["calibrate"], outputs["rig_truth"]["rig"], outputs["rig_truth"]
    hold = hold["holdout"]
    world = outputs["world"]
    m: dict[str, Any] = {
        "seed": config.seed,
        "noise_scale": config.noise_scale,
        "image_size": world["image_size"],
        "n_calibration_views": config.n_views,
        "n_pairs_used": cal["n_pairs_used"],
        "rms_left_px": cal["rms_left_px"],
        "rms_right_px": cal["rms_right_px"],
        "rms_stereo_px": cal["rms_stereo_px"],
        **{k: v for k, v in rig.items() if k != "intrinsics"},
        "n_holdout_views": hold["n_views"],
        "n_holdout_views_found": hold["n_views_found"],
        "n_holdout_corners": hold["n_corners"],
        "holdout_rms_mm": hold["rms_mm"],
        "holdout_max_mm": hold["max_mm"],
        "holdout_absolute_rms_mm": hold["absolute_rms_mm"],
        "holdout_board_shape_rms_mm": hold["board_shape_rms_mm"],
        "holdout_reprojection_rms_px": hold["reprojection_rms_px"],
        "intrinsics": rig["intrinsics"],
    }
    if "points_truth" in outputs:
        m.update(_case_study(outputs, world))
    if "features" in outputs:
        f = outputs["features"]
        m["characteristics"] = [
            {k: c.get(k) for k in ("name", "type", "measured", "truth", "error",
                                   "uncertainty", "status")}
            for c in f["characteristics"]
        ]  # fmt: skip
        m["n_characteristics_pass"], m["n_characteristics_fail"] = f["n_pass"], f["n_fail"]
    passed = {
        "focal_error_pct": _le(max(m["focal_error_pct_left"], m["focal_error_pct_right"]),
                               TARGETS["focal_error_pct"]),
        "baseline_error_mm": _le(abs(m["baseline_error_mm"]), TARGETS["baseline_error_mm"]),
        "holdout_rms_mm": _le(m["holdout_rms_mm"], TARGETS["holdout_rms_mm"]),
    }  # fmt: skip
    if "points_truth" in outputs:
        mean = m["mean_distance_mm"]
        passed["mean_abs_distance_mm"] = _le(None if mean is None else abs(mean),
                                             TARGETS["mean_abs_distance_mm"])  # fmt: skip
        passed["std_distance_mm"] = _le(m["std_distance_mm"], TARGETS["std_distance_mm"])
        passed["hidden_error_rms_mm"] = (
            _le(m["hidden_error_rms_mm"], TARGETS["hidden_error_rms_mm"])
            and m["n_hidden"] == m["n_hidden_planned"]
        )
    m["targets"] = {k: TARGETS[k] for k in passed}
    m["passed"] = passed
    return m


def _case_study(outputs: dict[str, Any], world: dict) -> dict[str, Any]:
    scan, tip, lines = outputs["scan"], outputs["tip"], outputs["probe"]
    pts = outputs["points_truth"]["points"]
    aligned = scan.get("distance_to_truth_aligned") or {}
    faces = [f for f in tip["faces"] if "error" not in f]
    tip_err = [f["tip_error_mm"] for f in faces if "tip_error_mm" in f]
    accepted = sum(1 for line in lines if line.get("status") == "ok")
    takes = [r["take"] for r in pts["points"]]
    return {
        "scan_points": scan["n_points"],
        "scan_image_size": scan["image_size"],
        "scan_to_truth_mean_mm": aligned.get("mean_mm"),
        "scan_to_truth_std_mm": aligned.get("std_mm"),
        "scan_alignment_rms_mm": aligned.get("alignment_rms_mm"),
        "faces_calibrated": tip["faces_calibrated"],
        "faces": tip["faces"],
        "tip_calibration_rms_mm": max((f["rms_mm"] for f in faces), default=None),
        "tip_calibration_std_mm": max((f["std_mm"] for f in faces), default=None),
        "tip_calibration_error_rms_mm": _rms(tip_err),
        "n_visible": pts["n_visible"],
        "n_hidden": pts["n_hidden"],
        "n_visible_planned": pts["n_planned_visible"],
        "n_hidden_planned": pts["n_planned_hidden"],
        "mean_distance_mm": pts["mean_distance_mm"],
        "std_distance_mm": pts["std_distance_mm"],
        "max_abs_distance_mm": pts["max_abs_distance_mm"],
        "visible_error_true_rms_mm": pts["visible_error_true_rms_mm"],
        "hidden_error_rms_mm": pts["hidden_error_rms_mm"],
        "hidden_error_mean_mm": pts["hidden_error_mean_mm"],
        "hidden_error_max_abs_mm": pts["hidden_error_max_abs_mm"],
        "tip_3d_error_rms_mm": pts["tip_3d_error_rms_mm"],
        "predicted_std_mean_mm": pts["predicted_std_mean_mm"],
        "predicted_std_press_mean_mm": pts["predicted_std_press_mean_mm"],
        "predicted_std_rig_mean_mm": pts["predicted_std_rig_mean_mm"],
        "acquisitions": len(lines),
        "acquisitions_with_tip_pct": 100.0 * sum("p_world_mm" in line for line in lines)
        / max(1, len(lines)),
        "n_failed": world["presses"] - accepted,
        "n_retakes": len(lines) - world["presses"],
        "n_retaken": sum(t > 1 for t in takes),
        "max_tries": max(takes, default=0),
        "points": pts["points"],
    }


def _le(value: float | None, limit: float) -> bool:
    """``value <= limit``; a figure that was not measured (None, NaN) misses its target."""
    return value is not None and not math.isnan(value) and value <= limit


def _rms(values: list[float]) -> float | None:
    return math.sqrt(sum(v * v for v in values) / len(values)) if values else None
