"""``probescan demo``: the main job on the virtual paper rig."""

from __future__ import annotations

import argparse
import dataclasses

from rich.table import Table

from probescan.app.case_study import PAPER
from probescan.app.case_study import TARGETS as CASE_TARGETS
from probescan.app.demo import QUICK, TARGETS, DemoConfig, DemoResult, run_demo
from probescan.cli.common import (
    add_debug_option,
    add_world_options,
    int_range,
    output_folder,
    print_json,
    progress_on_stderr,
    stdout_console,
)

DEFAULT_OUT = "probescan-demo"


def register(subcommands: argparse._SubParsersAction) -> None:
    p = subcommands.add_parser(
        "demo",
        help="the paper's case study end to end on the virtual paper rig",
        description=(
            "On the virtual paper rig (two 1600x1200 cameras, 16 mm lenses, 300 mm baseline, "
            "a DLP projector, realistic noise), everything on rendered images through the "
            "code a user runs on real ones: calibrate the rig from hand-held board views "
            "(checked against the true rig); scan the propeller blade on its fixture; "
            "calibrate the probe's tip for all 7 faces by three planes; probe 27 points on "
            "the scanned blade and 32 on an undercut the scanner cannot see; compare them "
            "with the scan and the true surface; print the paper's figures beside ours. "
            "Writes rig.json, cloud.ply, probe.json, probe_points.csv and report.html."
        ),
    )
    p.add_argument(
        "-o",
        "--output",
        default=DEFAULT_OUT,
        type=output_folder,
        metavar="DIR",
        help="output folder",
    )
    add_world_options(p, seed_help="seeds the poses and the noise")
    p.add_argument(
        "--views",
        type=int_range(3, 500),
        default=None,
        metavar="N",
        help="calibration views (default 18)",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="a lighter pass in about 2 minutes: 15 views (3 held out), the blade scanned at "
        "800x600, 27 + 16 points, cheaper sub-pixel sampling and no tremor blur in the "
        "acquisitions, no room clutter",
    )
    p.add_argument(
        "--points",
        type=_points,
        default=None,
        metavar="V,H",
        help="points probed on the scanned blade and on the undercut (default 27,32; "
        "--quick 27,16)",
    )
    p.add_argument(
        "--calibration-only",
        action="store_true",
        help="stop after the stereo calibration (no scan, probe or inspection)",
    )
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    add_debug_option(p)
    p.set_defaults(run=run)


def _points(text: str) -> tuple[int, int]:
    try:
        n_visible, n_hidden = (int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two counts V,H, got {text!r}") from None
    if n_visible < 1 or n_hidden < 1:
        raise argparse.ArgumentTypeError(f"both counts must be at least 1, got {text!r}")
    return n_visible, n_hidden


def run(args: argparse.Namespace) -> int:
    config = QUICK if args.quick else DemoConfig()
    changes = {"seed": args.seed, "noise_scale": args.noise_scale}
    if args.views is not None:
        changes["n_calibration_views"] = args.views
    if args.calibration_only:
        changes["case_study"] = None
    elif args.points is not None:
        n_visible, n_hidden = args.points
        changes["case_study"] = dataclasses.replace(
            config.case_study, n_visible=n_visible, n_hidden=n_hidden
        )
    config = dataclasses.replace(config, **changes)
    with progress_on_stderr() as progress:
        result = run_demo(args.output, config, progress=progress)
    if args.json:
        print_json(result.to_dict())
    else:
        print_result(result)
    return 0


def print_result(result: DemoResult) -> None:
    """Intrinsics true against recovered, the rig, the held-out 3-D error, the targets."""
    console = stdout_console()
    m = result.metrics
    intr = Table(title="intrinsics: true and recovered", title_justify="left")
    for column in ("camera", "parameter", "true", "recovered", "error", "calibration std"):
        intr.add_column(column, justify="left" if column in ("camera", "parameter") else "right")
    for row in result.intrinsics:
        digits = 3 if row["name"] in ("fx", "fy", "cx", "cy") else 5
        std = "-" if row["std"] is None else f"{row['std']:.{digits}f}"
        intr.add_row(
            row["camera"],
            row["name"],
            f"{row['true']:.{digits}f}",
            f"{row['estimated']:.{digits}f}",
            f"{row['error']:+.{digits}f}",
            std,
        )
    console.print(intr)

    summary = Table(title="stereo calibration against the truth", title_justify="left")
    summary.add_column("figure")
    summary.add_column("value", justify="right")
    summary.add_column("target", justify="right")
    summary.add_column("", justify="left")
    passed = result.passed
    rows = [
        ("pairs used", f"{m['n_pairs_used']} of {m['n_calibration_views']}", "", None),
        ("RMS left / right / stereo, px",
         f"{m['rms_left_px']:.3f} / {m['rms_right_px']:.3f} / {m['rms_stereo_px']:.3f}", "", None),
        ("focal error left / right, %",
         f"{m['focal_error_pct_left']:.4f} / {m['focal_error_pct_right']:.4f}",
         f"<= {TARGETS['focal_error_pct']}", passed["focal_error_pct"]),
        ("principal point error left / right, px",
         f"{m['principal_point_error_px_left']:.2f} / {m['principal_point_error_px_right']:.2f}",
         "", None),
        ("baseline true / recovered, mm", f"{m['baseline_true_mm']:.3f} / {m['baseline_mm']:.3f}",
         "", None),
        ("baseline error, mm", f"{m['baseline_error_mm']:+.4f}",
         f"<= {TARGETS['baseline_error_mm']}", passed["baseline_error_mm"]),
        ("rotation error, deg", f"{m['rotation_error_deg']:.4f}", "", None),
        (f"held-out corners ({m['n_holdout_corners']} in {m['n_holdout_views_found']} views): "
         "3-D RMS, mm", f"{m['holdout_rms_mm']:.4f}", f"<= {TARGETS['holdout_rms_mm']}",
         passed["holdout_rms_mm"]),
        ("held-out 3-D max, mm", f"{m['holdout_max_mm']:.4f}", "", None),
        ("held-out absolute RMS (no frame alignment), mm",
         f"{m['holdout_absolute_rms_mm']:.4f}", "", None),
        ("held-out board vs nominal flat board (each view alone), RMS mm",
         f"{m['holdout_board_shape_rms_mm']:.4f}", "", None),
    ]  # fmt: skip
    for name, value, target, ok in rows:
        summary.add_row(name, value, target, "" if ok is None else ("ok" if ok else "MISSED"))
    console.print(summary)
    if result.case_study is not None:
        print_case_study(console, result)
    t = result.to_dict()["timings_s"]
    console.print("seconds: " + ", ".join(f"{k.replace('_', ' ')} {v:.1f}" for k, v in t.items()))
    files = "rig.json, true_rig.json, demo.json, calibration/ and holdout/ images"
    if result.case_study is not None:
        files += ", cloud.ply, probe.json, probe_points.csv, report.html"
    console.print(f"wrote {result.out_dir}/ ({files})")


def _mm(x: float | None, digits: int = 4) -> str:
    return "-" if x is None or x != x else f"{x:.{digits}f}"


def print_case_study(console, result: DemoResult) -> None:
    """The tip calibration per face, the failed acquisitions, and the paper beside us."""
    case = result.case_study
    m = case.metrics
    faces = Table(title="tip calibration, three planes per face", title_justify="left")
    for column in ("face", "plane points", "smallest angle, deg", "plane fit RMS, mm",
                   "tip std, mm", "tip error (truth), mm", ""):  # fmt: skip
        faces.add_column(column, justify="left" if column in ("", "plane points") else "right")
    for f in case.faces:
        if "error" in f:
            faces.add_row(str(f["face"]), "", "", "", "", "", f["error"])
            continue
        faces.add_row(
            str(f["face"]),
            " / ".join(str(n) for n in f["plane_points"]),
            f"{f['angle_deg']:.1f}",
            _mm(f["rms_mm"]),
            _mm(f["std_mm"]),
            _mm(f["tip_error_mm"]),
            "",
        )
    console.print(faces)
    failed = [p for p in case.points if p["status"] != "ok"]
    if failed:
        bad = Table(title="acquisitions not measured", title_justify="left")
        bad.add_column("point", justify="right")
        bad.add_column("where")
        bad.add_column("why")
        for p in failed:
            bad.add_row(str(p["index"]), "undercut" if p["hidden"] else "blade", p["status"])
        console.print(bad)
    table = Table(title="the paper's case study beside ours", title_justify="left")
    table.add_column("figure")
    table.add_column("paper", justify="right")
    table.add_column("ours", justify="right")
    table.add_column("target", justify="right")
    table.add_column("", justify="left")
    passed = result.passed

    def mark(key):
        return "ok" if passed[key] else "MISSED"

    rows = [
        ("points probed on the scanned blade", str(PAPER["n_visible"]),
         f"{m['n_visible']} of {m['n_visible_planned']}", "", ""),
        ("points probed on the undercut", str(PAPER["n_hidden"]),
         f"{m['n_hidden']} of {m['n_hidden_planned']}", "", ""),
        ("seen points to the scan: mean, mm", f"{PAPER['mean_distance_mm']:.3f}",
         f"{m['mean_distance_mm']:+.4f}", f"|.| <= {CASE_TARGETS['mean_abs_distance_mm']}",
         mark("mean_abs_distance_mm")),
        ("seen points to the scan: std, mm", f"{PAPER['std_distance_mm']:.3f}",
         _mm(m["std_distance_mm"]), f"<= {CASE_TARGETS['std_distance_mm']}",
         mark("std_distance_mm")),
        ("undercut points to the true surface: RMS, mm", "-", _mm(m["hidden_error_rms_mm"]),
         f"<= {CASE_TARGETS['hidden_error_rms_mm']}", mark("hidden_error_rms_mm")),
        ("seen points to the true surface: RMS, mm", "-", _mm(m["visible_error_true_rms_mm"]),
         "", ""),
        ("tips to the true contact points (3-D): RMS, mm", "-", _mm(m["tip_3d_error_rms_mm"]),
         "", ""),
        ("predicted tip std (mean), mm", "-", _mm(m["predicted_std_mean_mm"]), "", ""),
        ("acquisitions with a face in both cameras, %", f"{PAPER['faces_found_pct']:.0f}",
         f"{m['acquisitions_with_face_pct']:.0f} ({m['acquisitions']} acquisitions)", "", ""),
        ("good-quality grids among those found, %", f"{PAPER['good_grids_pct']:.0f}",
         _mm(m["good_grids_pct"], 1), "", ""),
        ("points taken again after a rejection (live feedback)", "-",
         f"{m['n_retaken']} ({m['n_retakes']} retakes, at most {m['max_tries']} tries; "
         f"{m['n_failed']} still refused)", "", ""),
        ("tip calibration: worst plane fit RMS, mm", "-", _mm(m["tip_calibration_rms_mm"]),
         "", ""),
        ("tip calibration: tip error against the truth, RMS mm", "-",
         _mm(m["tip_calibration_error_rms_mm"]), "", ""),
        ("scan against the true surface: std, mm", "0.05 (scanner)",
         _mm(m["scan_to_truth_std_mm"]), "", ""),
    ]  # fmt: skip
    for row in rows:
        table.add_row(*row)
    console.print(table)
