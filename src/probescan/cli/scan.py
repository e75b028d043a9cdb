"""``probescan scan``: a structured-light scan through the devices (``--rig --cameras
--projector``), or of a test object on a virtual world made for it (``--sim OBJECT``)."""

from __future__ import annotations

import argparse
import math
from typing import Any

from rich.table import Table

from probescan.app.probe_session import CAMERAS_HELP
from probescan.app.scan import SCAN_OBJECTS, open_scanner, scan, scan_sim
from probescan.cli.common import (
    BINNING,
    UsageError,
    add_debug_option,
    add_world_options,
    float_range,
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
        help="scan with the projector and cameras (or a test object on the virtual rig)",
        description=(
            "Show the scanner's sequence (default: 16-step phase shift with complementary "
            "Gray code, both directions, white, black) with the projector, capture each "
            "pattern with both cameras, keep the images (DIR/left, DIR/right, "
            "DIR/sequence.json), reconstruct them as 'probescan reconstruct' does and write "
            "DIR/cloud.ply. --cameras sim:WORLD --projector sim:WORLD scan the virtual "
            "world's part; --compare-truth compares the cloud with its true surface. "
            "--sim OBJECT scans a test object on a virtual world made for it, with the true "
            "rig (written as DIR/rig.json), and compares the cloud with the truth."
        ),
    )
    p.add_argument("--rig", metavar="rig.json", help="the calibrated rig")
    p.add_argument("--cameras", metavar="SPEC",
                   help=CAMERAS_HELP)  # fmt: skip
    p.add_argument("--projector", metavar="SPEC", help="sim[:WORLD] | sdl:DISPLAY")
    p.add_argument(
        "--sequence", metavar="seq.json", help="the sequence (default: the scanner's)"
    )
    p.add_argument(
        "--latency-ms", type=float_range(0.0, 10_000.0), metavar="MS",
        help="the projector's latency (default: what the device knows, else 100)",
    )  # fmt: skip
    p.add_argument(
        "--exposure-ms", type=float_range(0.0, 10_000.0), metavar="MS",
        help="the cameras' exposure (default: what the device knows, else 50)",
    )  # fmt: skip
    p.add_argument("--compare-truth", action="store_true",
                   help="compare the cloud with the virtual part's true surface")  # fmt: skip
    p.add_argument(
        "--sim",
        choices=SCAN_OBJECTS,
        metavar="OBJECT",
        help=f"scan a test object on its own virtual world: {', '.join(SCAN_OBJECTS)}",
    )
    p.add_argument(
        "-o", "--output", required=True, type=output_folder, metavar="DIR", help="output folder"
    )
    add_world_options(p, seed_help="--sim: seeds the sensor noise")
    p.add_argument(
        "--binning",
        type=BINNING,
        default=1.0,
        metavar="B",
        help="camera binning (--sim: 1 1600x1200, 4 400x300 for a quick look; with "
        "--rig: the cameras read out binned, the rig is binned to match and written as "
        "DIR/rig.json; a world made with --scan-binning B)",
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
    devices = (args.rig, args.cameras, args.projector)
    if args.sim is not None:
        if any(v is not None for v in devices) or args.sequence is not None:
            raise UsageError("scan: --sim makes its own world and rig: no --rig, --cameras, "
                             "--projector or --sequence with it "
                             "(see 'probescan scan --help')")  # fmt: skip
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
    else:
        if any(v is None for v in devices):
            raise UsageError("scan: needs --rig, --cameras and --projector (or --sim OBJECT) "
                             "(see 'probescan scan --help')")  # fmt: skip
        scanner = open_scanner(args.cameras, args.projector)
        with progress_on_stderr() as progress:
            result = scan(
                args.rig,
                scanner,
                args.output,
                sequence=args.sequence,
                latency_s=None if args.latency_ms is None else args.latency_ms / 1e3,
                exposure_s=None if args.exposure_ms is None else args.exposure_ms / 1e3,
                compare_truth=args.compare_truth,
                max_compare_points=args.compare_points or None,
                binning=args.binning,
                progress=progress,
            )
    print_warnings(result.warnings)
    summary = result.to_dict()
    if args.json:
        print_json(summary)
        return 0
    what = f"the {result.part}" if result.part else "the part"
    table = Table(title=f"scan of {what} ({summary['mode']})", title_justify="left")
    table.add_column("")
    table.add_column("value", justify="right")
    w, h = summary["image_size"]
    table.add_row("images", f"{summary['n_frames']} x 2 of {w}x{h}")
    table.add_row("points", str(summary["n_points"]))
    table.add_row("median epipolar px", _fmt(summary["median_epipolar_px"], 4))
    d = summary.get("distance_to_truth")
    if d is not None:
        table.add_row("points compared with the truth", str(d["n_points"]))
        for key, name in (("mean_mm", "mean distance, mm"), ("std_mm", "std, mm"),
                          ("rms_mm", "RMS, mm"), ("p99_abs_mm", "99th percentile |d|, mm"),
                          ("max_abs_mm", "max |d|, mm")):  # fmt: skip
            table.add_row(name, _fmt(d[key], 4))
    a = summary.get("distance_to_truth_aligned")
    if a is not None:
        table.add_row("after a rigid fit of the true part: mean / std, mm",
                      f"{_fmt(a['mean_mm'], 4)} / {_fmt(a['std_mm'], 4)}")  # fmt: skip
        table.add_row("  RMS / max |d|, mm", f"{_fmt(a['rms_mm'], 4)} / {_fmt(a['max_abs_mm'], 4)}")
    s = summary["seconds"]
    table.add_row("capture / reconstruct s", f"{s['capture']:.1f} / {s['reconstruct']:.2f}")
    console = stdout_console()
    console.print(table)
    files = ", ".join(summary["files"][k] for k in ("sequence", "rig", "cloud")
                      if k in summary["files"])
    console.print(f"wrote {summary['output']}/ (left/, right/, {files}, scan.json)")
    return 0


def _fmt(value: Any, digits: int) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.{digits}f}"
