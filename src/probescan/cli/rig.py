"""``probescan rig``: import a rig from OpenCV files, show a rig file."""

from __future__ import annotations

import argparse
from typing import Any

from rich.table import Table

from probescan.app.rig import rig_summary
from probescan.cli.common import add_debug_option, output_file, print_json, stdout_console
from probescan.io.opencv_yaml import import_opencv
from probescan.io.rig import read_rig, save_rig


def register(subcommands: argparse._SubParsersAction) -> None:
    rig = subcommands.add_parser("rig", help="stereo rig files: import, show")
    add_debug_option(rig)
    actions = rig.add_subparsers(
        title="rig commands", dest="rig_command", metavar="ACTION", required=True
    )

    imp = actions.add_parser(
        "import-opencv",
        help="convert OpenCV FileStorage YAML calibration file(s) to a probescan rig",
        description=(
            "Read an OpenCV stereo calibration (several files are merged, e.g. the stereo_calib "
            "sample's intrinsics.yml and extrinsics.yml) and write a probescan rig JSON file. "
            "Key sets accepted: M1 D1 M2 D2 R T; M1 D1 M2 D2 Rlr Tlr; cam1_intrinsics "
            "cam1_distorsion cam2_... R T (docs/formats.md). Lengths are taken to be mm."
        ),
    )
    imp.add_argument("files", nargs="+", metavar="FILE.yml", help="OpenCV FileStorage YAML file(s)")
    imp.add_argument(
        "-o",
        "--output",
        required=True,
        type=output_file,
        metavar="rig.json",
        help="rig file to write",
    )
    imp.add_argument(
        "--image-size",
        type=image_size,
        metavar="WxH",
        help="image size in pixels, for files that do not hold it (e.g. 1280x1024)",
    )
    imp.add_argument(
        "--rt",
        choices=("left-to-right", "right-to-left"),
        help="override the key set's convention for R, T: left-to-right is OpenCV's "
        "(p_right = R p_left + T)",
    )
    imp.add_argument("--json", action="store_true", help="print the rig as JSON on stdout")
    add_debug_option(imp)
    imp.set_defaults(run=run_import)

    show = actions.add_parser(
        "show", help="print a rig file's cameras, pose and calibration report"
    )
    show.add_argument("rig", metavar="rig.json")
    show.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    add_debug_option(show)
    show.set_defaults(run=run_show)


def image_size(text: str) -> tuple[int, int]:
    """``"1280x1024"`` -> (1280, 1024); argparse reports the error."""
    parts = text.lower().split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() and int(p) > 0 for p in parts):
        raise argparse.ArgumentTypeError(
            f"expected WIDTHxHEIGHT in pixels, e.g. 1280x1024, got {text!r}"
        )
    return int(parts[0]), int(parts[1])


def run_import(args: argparse.Namespace) -> int:
    rt = None if args.rt is None else args.rt == "right-to-left"
    imported = import_opencv(args.files, image_size=args.image_size, rt_maps_right_to_left=rt)
    save_rig(args.output, imported.rig, metadata=imported.metadata())
    summary = {"output": args.output, **rig_summary(imported.rig, imported.metadata())}
    if args.json:
        print_json(summary)
        return 0
    console = stdout_console()
    read = " + ".join(str(p) for p in imported.files)
    console.print(f"wrote {args.output} from {read} (keys {' '.join(imported.key_set.required)})")
    print_rig(summary)
    return 0


def run_show(args: argparse.Namespace) -> int:
    rig_file = read_rig(args.rig)
    summary = {"file": args.rig, **rig_summary(rig_file.rig, rig_file.metadata)}
    if args.json:
        print_json(summary)
    else:
        print_rig(summary)
    return 0


def print_rig(summary: dict[str, Any]) -> None:
    """Tables of a :func:`~probescan.app.rig.rig_summary`."""
    console = stdout_console()
    cams = Table(title="cameras", title_justify="left")
    cams.add_column("")
    cams.add_column("left", justify="right")
    cams.add_column("right", justify="right")
    left, right = summary["left"], summary["right"]
    cams.add_row(
        "image size", *(f"{c['image_size'][0]}x{c['image_size'][1]}" for c in (left, right))
    )
    for key in ("fx_px", "fy_px", "cx_px", "cy_px", "skew_px"):
        cams.add_row(key, *(f"{c[key]:.3f}" for c in (left, right)))
    n = max(len(left["dist"]), len(right["dist"]))
    names = ["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4"]
    for i in range(n):
        cams.add_row(
            names[i], *(f"{c['dist'][i]:.6g}" if i < len(c["dist"]) else "-" for c in (left, right))
        )
    console.print(cams)

    T = summary["T_right_left"]
    pose = Table(title="T_right_left (cam_left -> cam_right)", title_justify="left")
    pose.add_column("")
    pose.add_column("value", justify="right")
    pose.add_row("baseline_mm", f"{summary['baseline_mm']:.4f}")
    pose.add_row("rotation_deg", f"{summary['rotation_deg']:.4f}")
    pose.add_row("t_mm", "  ".join(f"{v:.4f}" for v in T["t_mm"]))
    pose.add_row("rotvec_rad", "  ".join(f"{v:.6f}" for v in T["rotvec_rad"]))
    console.print(pose)

    report = summary.get("calibration")
    if report:
        cal = Table(title="calibration", title_justify="left")
        cal.add_column("")
        cal.add_column("value", justify="right")
        for key, value in report.items():
            if isinstance(value, int | float | str) and not isinstance(value, bool):
                cal.add_row(key, f"{value:.4f}" if isinstance(value, float) else str(value))
        rejected = report.get("rejected_pairs") or []
        cal.add_row(
            "rejected_pairs", ", ".join(f"{r['name']} ({r['reason']})" for r in rejected) or "none"
        )
        console.print(cal)
    imported = summary.get("imported_from")
    if imported:
        console.print(f"imported from {' + '.join(imported['files'])} ({imported['key_set']})")
