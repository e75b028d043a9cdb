"""``probescan reconstruct``: both cameras' structured-light images and the rig to a PLY cloud."""

from __future__ import annotations

import argparse
import math
from typing import Any

from rich.table import Table

from probescan.app.reconstruct import OUTLIER_FILTER_CHOICES, reconstruct_files
from probescan.cli.common import (
    add_debug_option,
    output_file,
    print_json,
    print_warnings,
    progress_on_stderr,
    stdout_console,
)
from probescan.cli.decode import add_stripe_edges_option


def register(subcommands: argparse._SubParsersAction) -> None:
    p = subcommands.add_parser(
        "reconstruct",
        help="decode both cameras' structured-light images and triangulate a point cloud (PLY)",
        description=(
            "Decode each camera's images of the pattern sequence, match equal projector "
            "coordinates between the cameras (both directions coded: directly; one direction: "
            "along the rig's epipolar lines), triangulate, remove outliers and write a binary "
            "PLY (x y z in mm in the left camera's frame, intensity, quality). The images are "
            "checked as by 'probescan decode' and against the rig's image sizes. A median "
            "epipolar error above 2 px is a warning: the calibration does not fit the images. "
            "Refused, nothing written: a cloud left empty (the message names the step), the "
            "cameras swapped, one camera's images given twice, an output that is an input."
        ),
    )
    p.add_argument(
        "--rig", required=True, metavar="rig.json", help="the stereo rig (or OpenCV YAML)"
    )
    p.add_argument(
        "--sequence", required=True, metavar="seq.json", help="the pattern sequence file"
    )
    p.add_argument("--left", required=True, nargs="+", metavar="GLOB", help="left images")
    p.add_argument("--right", required=True, nargs="+", metavar="GLOB", help="right images")
    p.add_argument(
        "-o",
        "--output",
        required=True,
        type=output_file,
        metavar="cloud.ply",
        help="PLY file to write",
    )
    p.add_argument(
        "--outlier-filter",
        choices=OUTLIER_FILTER_CHOICES,
        default="auto",
        help="neighbour filter: grid (neighbours on the left pixel grid), spacing (3-D "
        "neighbours scaled to the local point spacing, any sampling), off; auto: spacing "
        "for integer Gray codes, grid otherwise (default auto)",
    )
    add_stripe_edges_option(p)
    p.add_argument(
        "--json",
        action="store_true",
        help="print a summary as one JSON object (with each removal step's count)",
    )
    add_debug_option(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    with progress_on_stderr() as progress:
        result = reconstruct_files(
            args.rig,
            args.sequence,
            args.left,
            args.right,
            args.output,
            progress=progress,
            outlier_filter=args.outlier_filter,
            stripe_edges=args.stripe_edges,
        )
    print_warnings(result.warnings)
    summary = {key: _finite(value) for key, value in result.to_dict().items()}
    if args.json:
        print_json(summary)
        return 0
    table = Table(title=f"reconstruction ({summary['mode']})", title_justify="left")
    table.add_column("")
    table.add_column("value", justify="right")
    table.add_row("points", str(summary["n_points"]))
    epipolar = summary["median_epipolar_px"]
    table.add_row("median epipolar px", "-" if epipolar is None else f"{epipolar:.3f}")
    for step, count in summary["removed"].items():
        table.add_row(f"removed: {step}", str(count))
    for key in ("decode_s", "match_s", "triangulate_s"):
        table.add_row(key.replace("_s", " s"), f"{summary[key]:.2f}")
    console = stdout_console()
    console.print(table)
    console.print(f"wrote {summary['output']}")
    return 0


def _finite(value: Any) -> Any:
    """NaN (no matches to measure) as JSON null."""
    return None if isinstance(value, float) and not math.isfinite(value) else value
