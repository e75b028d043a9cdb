"""``probescan calibrate-cameras``: stereo calibration from images of a board."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rich.table import Table

from probescan.app.calibrate import BOARDS, board_spec, calibrate_cameras
from probescan.app.capture import CapturedPair, capture_board_pairs, open_board_devices
from probescan.app.held_out import held_out_check, held_out_presses, hold_out
from probescan.app.probe_session import CAMERAS_HELP
from probescan.cli.common import (
    UsageError,
    add_debug_option,
    int_range,
    output_file,
    output_folder,
    positive_float,
    print_json,
    progress_on_stderr,
    stdout_console,
)
from probescan.errors import InputError
from probescan.io.rig import save_rig
from probescan.io.rig_covariance import KEY as COVARIANCE_KEY
from probescan.io.rig_covariance import covariance_to_dict


def register(subcommands: argparse._SubParsersAction) -> None:
    p = subcommands.add_parser(
        "calibrate-cameras",
        help="calibrate the stereo cameras from images of a chessboard or ChArUco board",
        description=(
            "Find the board in every left/right image pair, calibrate both cameras and their "
            "relative pose, and write the rig with its calibration report. Chessboard "
            "--cols/--rows count inner corners; ChArUco --cols/--rows count squares. Quote the "
            "globs ('left*.png') or let the shell expand them. Or capture the pairs: with "
            "--cameras, --trigger and --views N a pair is kept at each press (written to "
            "--save DIR), the board looked for and the image coverage so far printed, then "
            "the pairs are calibrated."
        ),
    )
    p.add_argument("--left", nargs="+", metavar="GLOB", help="left images")
    p.add_argument("--right", nargs="+", metavar="GLOB", help="right images")
    p.add_argument("--cameras", metavar="SPEC",
                   help="capture: " + CAMERAS_HELP)  # fmt: skip
    p.add_argument("--trigger", metavar="SPEC",
                   help="capture: sim[:WORLD] | keyboard | serial:PATH")  # fmt: skip
    p.add_argument("--views", type=int_range(3, 500), metavar="N",
                   help="capture: pairs to keep (one per press)")  # fmt: skip
    p.add_argument("--held-out", type=int_range(0, 100), default=0, metavar="K",
                   help="capture: K more presses, spread through the capture, kept out of "
                   "the calibration (DIR/holdout/) and triangulated with the calibrated rig: "
                   "their reprojection RMS and the board's fit RMS")  # fmt: skip
    p.add_argument("--save", type=output_folder, metavar="DIR",
                   help="capture: the folder the pairs are written to (default: beside the "
                   "rig file, <rig>-views/)")  # fmt: skip
    p.add_argument("--timeout", type=positive_float(1e6), metavar="S",
                   help="capture: stop after S seconds without a press")  # fmt: skip
    p.add_argument("--board", choices=BOARDS, default="chessboard", help="board kind")
    p.add_argument(
        "--cols",
        required=True,
        type=int_range(2, 200),
        help="chessboard: inner corners per row; ChArUco: squares",
    )
    p.add_argument(
        "--rows",
        required=True,
        type=int_range(2, 200),
        help="chessboard: inner corners per column; ChArUco: squares",
    )
    p.add_argument(
        "--square-mm",
        required=True,
        type=positive_float(1000.0),
        metavar="MM",
        help="square side, mm",
    )
    p.add_argument(
        "--marker-mm", type=positive_float(1000.0), metavar="MM", help="ChArUco: marker side, mm"
    )
    p.add_argument(
        "--dictionary", metavar="DICT", help="ChArUco: OpenCV dictionary (default DICT_5X5_1000)"
    )
    p.add_argument(
        "--legacy-pattern", action="store_true", help="ChArUco: OpenCV's layout before 4.6"
    )
    p.add_argument(
        "--max-view-rms-px",
        type=positive_float(1000.0),
        metavar="PX",
        help="reject pairs whose reprojection RMS exceeds this and recalibrate",
    )
    p.add_argument(
        "--distortion-model",
        choices=("standard", "rational"),
        default="standard",
        help="standard: 5 distortion terms (k1 k2 p1 p2 k3); rational: 8, for wide-angle lenses",
    )
    p.add_argument(
        "-o",
        "--output",
        required=True,
        type=output_file,
        metavar="rig.json",
        help="rig file to write",
    )
    p.add_argument(
        "--json", action="store_true", help="print the report as one JSON object on stdout"
    )
    add_debug_option(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.board == "chessboard" and args.dictionary is not None:
        raise UsageError("calibrate-cameras: --dictionary is for --board charuco only")
    try:
        spec = board_spec(
            args.board,
            cols=args.cols,
            rows=args.rows,
            square_mm=args.square_mm,
            marker_mm=args.marker_mm,
            dictionary=args.dictionary or "DICT_5X5_1000",
            legacy_pattern=args.legacy_pattern,
        )
    except InputError as exc:
        option = {"board": "--board", "marker_mm": "--marker-mm", "dictionary": "--dictionary"}
        raise UsageError(
            f"calibrate-cameras: {option.get(exc.source, exc.source)}: {exc.problem}"
        ) from None
    left, right = args.left, args.right
    capture = (args.cameras, args.trigger, args.views)
    held_out = None
    if any(v is not None for v in capture):
        if left is not None or right is not None or any(v is None for v in capture):
            raise UsageError("calibrate-cameras: either --left and --right, or --cameras, "
                             "--trigger and --views (capture) (see 'probescan "
                             "calibrate-cameras --help')")  # fmt: skip
        left, right, held_out = _capture(args, spec)
    elif args.held_out:
        raise UsageError("calibrate-cameras: --held-out is for a capture (--cameras, --trigger "
                         "and --views)")  # fmt: skip
    elif left is None or right is None:
        raise UsageError("calibrate-cameras: needs --left and --right (or --cameras, --trigger "
                         "and --views to capture the pairs) (see 'probescan calibrate-cameras "
                         "--help')")  # fmt: skip
    with progress_on_stderr() as progress:
        result = calibrate_cameras(
            left,
            right,
            spec,
            max_view_rms_px=args.max_view_rms_px,
            distortion_model=args.distortion_model,
            progress=progress,
        )
    report = result.to_dict()
    if held_out is not None:
        report["held_out"] = held_out_check(result.rig, held_out, spec)
    cov = result.rig_covariance
    extra = None if cov is None else {COVARIANCE_KEY: covariance_to_dict(cov)}
    save_rig(args.output, result.rig, report, metadata=extra)
    if args.json:
        print_json(report)
    else:
        print_report(result, report, args.output)
    return 0


def _capture(args: argparse.Namespace, spec) -> tuple[str, str, Path | None]:
    """Keep a pair per press, print each with the coverage so far; the calibration pairs'
    globs and the held-out pairs' folder (None without)."""
    out = Path(args.save) if args.save else Path(args.output).with_suffix("")
    if not args.save:
        out = out.with_name(out.name + "-views")
    n = args.views + args.held_out
    stereo, trigger = open_board_devices(args.cameras, args.trigger, count=n)

    def on_pair(c: CapturedPair) -> None:
        found = {(True, True): "board in both", (True, False): "board in the left only",
                 (False, True): "board in the right only"}.get(  # fmt: skip
            (c.found_left, c.found_right), "NO BOARD: take it again"
        )
        line = (f"pair {c.index + 1} of {n}: {found}; coverage left "
                f"{c.coverage_left:.0%}, right {c.coverage_right:.0%}")  # fmt: skip
        print(line, file=sys.stderr if args.json else sys.stdout, flush=True)

    pairs = capture_board_pairs(stereo, trigger, spec, n, out,
                                idle_timeout_s=args.timeout, on_pair=on_pair)  # fmt: skip
    print(f"probescan: {len(pairs)} pair(s) kept in {out}", file=sys.stderr)
    held_out = None
    if args.held_out:
        held_out = hold_out(out, held_out_presses(len(pairs), args.held_out))
        print(f"probescan: {args.held_out} of them held out in {held_out}", file=sys.stderr)
    return str(out / "left_*.png"), str(out / "right_*.png"), held_out


def print_report(result, report: dict, output: str) -> None:
    """Summary, intrinsics with their standard deviations, and one row per pair."""
    console = stdout_console()
    left, right = report["left"], report["right"]
    n_pairs = len(left["views"])
    summary = Table(title=f"stereo calibration ({result.stereo_mode})", title_justify="left")
    summary.add_column("")
    summary.add_column("value", justify="right")
    for key in ("rms_left_px", "rms_right_px", "rms_stereo_px", "baseline_mm"):
        summary.add_row(key, f"{report[key]:.4f}")
    summary.add_row("pairs used", f"{report['n_pairs_used']} of {n_pairs}")
    summary.add_row(
        "coverage left / right", f"{left['coverage_total']:.0%} / {right['coverage_total']:.0%}"
    )
    console.print(summary)

    cams = {"left": result.rig.left, "right": result.rig.right}
    intr = Table(title="intrinsics (std from each camera's own calibration)", title_justify="left")
    intr.add_column("")
    for side in cams:
        intr.add_column(side, justify="right")
    values = {
        side: {
            "fx": c.fx,
            "fy": c.fy,
            "cx": c.cx,
            "cy": c.cy,
            **dict(zip(DIST_NAMES, c.dist.tolist(), strict=False)),
        }
        for side, c in cams.items()
    }
    for name in values["left"]:
        cells = []
        for side in cams:
            value = values[side].get(name)
            std = report[side]["intrinsics_std"].get(name)
            digits = 3 if name in ("fx", "fy", "cx", "cy") else 6
            cells.append(
                "-"
                if value is None
                else f"{value:.{digits}f}" + ("" if std is None else f" ± {std:.{digits}f}")
            )
        intr.add_row(name, *cells)
    console.print(intr)

    views = Table(title="pairs", title_justify="left")
    for column in (
        "pair",
        "RMS left px",
        "RMS right px",
        "RMS stereo px",
        "coverage L/R",
        "status",
    ):
        views.add_column(column, justify="left" if column in ("pair", "status") else "right")
    stereo = report["per_pair_rms_px"]
    for vl, vr in zip(left["views"], right["views"], strict=True):
        name = vl["name"]
        views.add_row(
            name,
            _px(vl["rms_px"]),
            _px(vr["rms_px"]),
            _px(stereo.get(name)),
            f"{vl['coverage']:.0%} / {vr['coverage']:.0%}",
            "used" if name in stereo else (vl["reason"] or vr["reason"] or "rejected"),
        )
    console.print(views)
    h = report.get("held_out")
    if h is not None:
        console.print(f"held out: {h['n_views_found']} of {h['n_views']} pairs with the board, "
                      f"{h['n_corners']} corners, reprojection RMS "
                      f"{h['reprojection_rms_px']:.3f} px, board fit RMS "
                      f"{h['board_shape_rms_mm']:.4f} mm")  # fmt: skip
    cov = result.rig_covariance
    console.print(
        "rig covariance: none (the stereo fit leaves a parameter undetermined)" if cov is None
        else f"rig covariance: {len(cov.names)} parameters from the stereo fit (corner noise "
        f"{cov.sigma_px:.3f} px), written as calibration_covariance"
    )  # fmt: skip
    console.print(f"wrote {output}")


DIST_NAMES = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4")


def _px(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"
