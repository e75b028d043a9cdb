"""``probescan track``: the flag's pose from one stereo pair."""

from __future__ import annotations

import argparse
import sys

from rich.table import Table

from probescan.app.track import track_files
from probescan.cli.common import add_debug_option, output_folder, print_json, stdout_console


def register(subcommands: argparse._SubParsersAction) -> None:
    p = subcommands.add_parser(
        "track",
        help="find the flag's faces in a stereo pair and fit the flag's pose",
        description=(
            "Detect the flag's faces in the left and right images, pair the faces accepted "
            "in both by id and their corners by grid index, triangulate them and register "
            "the flag model to them: T_world_flag (world = the rig's left camera), with the "
            "fit's RMS. Exit status 1 when no face is accepted in both images."
        ),
    )
    p.add_argument("--rig", required=True, metavar="RIG", help="rig.json (probescan.stereo_rig)")
    p.add_argument("--flag", required=True, metavar="FLAG", help="flag.json (probescan.flag)")
    p.add_argument("--left", required=True, metavar="IMG", help="left camera's image")
    p.add_argument("--right", required=True, metavar="IMG", help="right camera's image")
    p.add_argument(
        "--overlay",
        type=output_folder,
        metavar="DIR",
        help="write overlay images of the faces found",
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    add_debug_option(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    result = track_files(args.rig, args.flag, args.left, args.right, overlay_dir=args.overlay)
    summary = result.to_dict()
    if args.json:
        print_json(summary)
    else:
        table = Table(title="faces found", title_justify="left")
        for col in ("image", "face", "corners", "quality", "accepted"):
            table.add_column(col, justify="right")
        for name, key in (("left", "faces_left"), ("right", "faces_right")):
            for f in summary[key]:
                table.add_row(
                    name,
                    str(f["id"]),
                    str(f["n_corners"]),
                    f"{f['quality']:.3f}",
                    "yes" if f["accepted"] else f"no: {f['reason']}",
                )
        console = stdout_console()
        console.print(table)
        if summary["T_world_flag"] is not None:
            t = summary["T_world_flag"]["t"]
            console.print(
                f"T_world_flag t = [{t[0]:.3f}, {t[1]:.3f}, {t[2]:.3f}] mm from faces "
                f"{summary['used_faces']}, fit RMS {summary['fit_rms_mm']:.4f} mm, "
                f"reprojection RMS {summary['reprojection_rms_px']:.3f} px"
            )
            for r in summary["rejected_faces"]:
                console.print(f"face {r['id']} not used: {r['reason']}")
        for path in summary["overlays"]:
            console.print(f"wrote {path}")
    if result.tracking is None:
        print(f"probescan: error: {' '.join(result.error.split())}", file=sys.stderr)
        return 1
    return 0
