"""``probescan bench tracking``: the flag-tracking campaign on the virtual rig."""

from __future__ import annotations

import argparse

from rich.table import Table

from probescan.app.bench_tracking import finite, run_tracking_bench
from probescan.cli.common import (
    BINNING,
    SEED,
    add_debug_option,
    int_range,
    output_file,
    output_folder,
    print_json,
    progress_on_stderr,
    stdout_console,
)

_ROWS = (
    ("usable_rate", "acquisitions with a face accepted in both images", 3),
    ("good_grid_rate", "accepted among detected faces", 3),
    ("wrong_id", "faces with a wrong id or corner index", 0),
    ("false_positive_faces", "faces accepted in clutter-only frames", 0),
    ("corner_rms_px", "corner RMS against the truth, px", 4),
    ("opencv_cornersubpix_rms_px", "OpenCV cornerSubPix RMS (same corners), px", 4),
    ("opencv_sb_rms_px", "OpenCV findChessboardCornersSB RMS (face crops), px", 4),
    ("pose_rms_mm", "flag position RMS, mm", 4),
    ("pose_rms_deg", "flag rotation RMS, deg", 4),
    ("tip_rms_mm", "tip position RMS, mm", 4),
    ("ms_per_stereo_pair", "detection (two processes) + tracking per stereo pair, ms", 1),
    ("opencv_sb_ms_per_image", "OpenCV SB per whole image, ms", 1),
    ("render_s_per_pair", "rendering per stereo pair, s", 2),
)


def register(subcommands: argparse._SubParsersAction) -> None:
    p = subcommands.add_parser(
        "bench",
        help="benchmarks on the virtual rig (tracking: the flag-tracking campaign)",
        description="Benchmarks on the virtual rig.",
    )
    which = p.add_subparsers(title="benchmarks", dest="bench", metavar="BENCH", required=True)
    t = which.add_parser(
        "tracking",
        help="render random hand-held probe poses, detect and track the flag, score it",
        description=(
            "Render N random acquisitions of the hand-held probe in cluttered rooms with "
            "decoys (virtual paper rig), detect the flag's faces in both images, track the "
            "flag, and score everything against the truth; OpenCV's cornerSubPix and "
            "findChessboardCornersSB run on the same renders as peers; N clutter-only frames "
            "count false positives."
        ),
    )
    t.add_argument(
        "--poses", type=int_range(1, 1_000_000), required=True, metavar="N", help="acquisitions"
    )
    t.add_argument("--seed", type=SEED, default=0, help="poses, rooms and noise follow from it")
    t.add_argument(
        "--binning", type=BINNING, default=1.0, metavar="B", help="camera binning (1: 1600x1200)"
    )
    t.add_argument(
        "--quick", action="store_true", help="cheaper rendering (no motion blur, fewer rays)"
    )
    t.add_argument(
        "--workers", type=int_range(1, 256), default=1, metavar="W", help="rendering processes"
    )
    t.add_argument(
        "--failures",
        type=output_folder,
        metavar="DIR",
        help="save the images of acquisitions that went wrong",
    )
    t.add_argument(
        "--checkpoint",
        type=output_file,
        metavar="FILE",
        help="write the figures so far (JSON) there after each room (for long campaigns)",
    )
    t.add_argument(
        "--renders",
        type=output_folder,
        metavar="DIR",
        help="keep the renders there and reuse those already there (score a changed "
        "detector on the same images without rendering)",
    )
    t.add_argument("--json", action="store_true", help="print the figures as JSON")
    add_debug_option(t)
    t.set_defaults(run=run_tracking)


def run_tracking(args: argparse.Namespace) -> int:
    with progress_on_stderr() as progress:
        result = run_tracking_bench(
            args.poses,
            seed=args.seed,
            binning=args.binning,
            quick=args.quick,
            workers=args.workers,
            failure_dir=args.failures,
            checkpoint=args.checkpoint,
            renders=args.renders,
            progress=None if progress is None else (lambda d, n: progress("poses", d, n)),
        )
    result = finite(result)
    if args.json:
        print_json(result)
        return 0
    table = Table(
        title=f"flag tracking, {result['poses']} poses (seed {result['seed']}, "
        f"{result['realism']}, binning {result['binning']})",
        title_justify="left",
    )
    table.add_column("")
    table.add_column("value", justify="right")
    for key, name, digits in _ROWS:
        value = result[key]
        table.add_row(name, "-" if value is None else f"{value:.{digits}f}")
    console = stdout_console()
    console.print(table)
    for f in result["failures"]:
        console.print(f"pose {f['pose']}: {f['note'] or '; '.join(f['wrong'])}")
    return 0
