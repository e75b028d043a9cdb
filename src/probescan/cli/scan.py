"""``probescan scan --sim OBJECT``: a structured-light scan on the virtual paper rig."""

from __future__ import annotations

import argparse
import math
from typing import Any

from rich.table import Table

from probescan.app.scan import SCAN_OBJECTS, scan_sim
from probescan.cli.common import (
    BINNING,
    add_debug_option,
    add_world_options,
    int_range,
    output_folder,
    print_json,
    print_warnings,
    progress_on_stderr,
    stdout_console,
)


def register(subcommands: argparse._SubParsersAction) -> None:
    p = subcommands.add_parser(
        "scan",
        help="scan a test object on the virtual paper rig and compare the cloud with its truth",
        description=(
            "Render both cameras' images of the scanner's sequence (16-step phase shift, 8 px "
            "period on the full-size rig, with "
            "complementary Gray code, both directions, white, black) with one test object on "
            "the virtual paper rig, write them (DIR/left, DIR/right, sequence.json, rig.json), "
            "decode and reconstruct them as 'probescan reconstruct' does, write DIR/cloud.ply "
            "and compare every point with the object's exact surface (DIR/scan.json)."
        ),
    )
    p.add_argument(
        "--sim",
        required=True,
        choices=SCAN_OBJECTS,
        metavar="OBJECT",
        help=f"the object: {', '.join(SCAN_OBJECTS)}",
    )
    p.add_argument(
        "-o", "--output", required=True, type=output_folder, metavar="DIR", help="output folder"
    )
    add_world_options(p, seed_help="seeds the sensor noise")
    p.add_argument(
        "--binning",
        type=BINNING,
        default=1.0,
        metavar="B",
        help="camera binning (1: 1600x1200, 4: 400x300 for a quick look)",
    )
    p.add_argument(
        "--compare-points",
        type=int_range(0),
        default=50_000,
        metavar="N",
        help="compare an evenly spaced sample of N points with the truth (0: all)",
    )
    p.add_argument("--json", action="store_true", help="print scan.json's figures on stdout")
    add_debug_option(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    with progress_on_stderr() as progress:
        result = scan_sim(
            args.sim,
            args.output,
            seed=args.seed,
            noise_scale=args.noise_scale,
            binning=args.binning,
            max_compare_points=args.compare_points or None,
            progress=progress,
        )
    print_warnings(result.warnings)
    summary = result.to_dict()
    if args.json:
        print_json(summary)
        return 0
    d = summary["distance_to_truth"]
    table = Table(title=f"scan of the {args.sim} ({summary['mode']})", title_justify="left")
    table.add_column("")
    table.add_column("value", justify="right")
    w, h = summary["image_size"]
    table.add_row("images", f"{summary['n_frames']} x 2 of {w}x{h}")
    table.add_row("points", str(summary["n_points"]))
    table.add_row("median epipolar px", _fmt(summary["median_epipolar_px"], 4))
    table.add_row("points compared with the truth", str(d["n_points"]))
    for key, name in (("mean_mm", "mean distance, mm"), ("std_mm", "std, mm"),
                      ("rms_mm", "RMS, mm"), ("p99_abs_mm", "99th percentile |d|, mm"),
                      ("max_abs_mm", "max |d|, mm")):  # fmt: skip
        table.add_row(name, _fmt(d[key], 4))
    s = summary["seconds"]
    table.add_row("render / decode / reconstruct s",
                  f"{s['render']:.1f} / {s['decode']:.2f} / {s['reconstruct']:.2f}")  # fmt: skip
    console = stdout_console()
    console.print(table)
    console.print(f"wrote {summary['output']}/ (left/, right/, sequence.json, rig.json, cloud.ply, "
                  "scan.json)")  # fmt: skip
    return 0


def _fmt(value: Any, digits: int) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.{digits}f}"
