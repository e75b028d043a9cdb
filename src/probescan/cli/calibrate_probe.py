"""``probescan calibrate-probe``: the probe's tip calibration over the devices."""

from __future__ import annotations

import argparse
import sys

from rich.table import Table

from probescan.app.calibrate_probe import (
    ROI_RADIUS_MM,
    PressReport,
    calibrate_flag,
    calibrate_pivot,
    calibrate_planes,
)
from probescan.app.probe_session import CAMERAS_HELP
from probescan.cli.common import (
    BINNING,
    PRESSES,
    SECONDS,
    add_debug_option,
    int_range,
    output_file,
    positive_float,
    print_json,
    stdout_console,
)


def register(subcommands: argparse._SubParsersAction) -> None:
    p = subcommands.add_parser(
        "calibrate-probe",
        help="calibrate the probe's tip over the cameras and the trigger",
        description="Calibrate where the probe's tip lies in each face of its flag.",
    )
    sub = p.add_subparsers(dest="method", metavar="METHOD", required=True)
    pl = sub.add_parser(
        "planes",
        help="the three-plane method, face by face (clamp, track, scan three plates)",
        description=(
            "For each face: clamp the probe with the face towards the cameras and press (a "
            "stereo pair gives the face's pose); put the reference plate against the tip in "
            "three orientations, pressing after each (each is scanned through a region of "
            "interest around the tip); the planes meet in the tip. Prints per face the "
            "planes' fit RMS, the tip's std and the smallest angle; writes probe.json."
        ),
    )
    pl.add_argument("--rig", required=True, metavar="rig.json", help="the calibrated rig")
    pl.add_argument("--cameras", required=True, metavar="SPEC",
                    help=CAMERAS_HELP)  # fmt: skip
    pl.add_argument("--projector", required=True, metavar="SPEC", help="sim[:WORLD] | sdl:DISPLAY")
    pl.add_argument("--trigger", required=True, metavar="SPEC",
                    help="sim[:WORLD] | keyboard | serial:PATH (after each step)")  # fmt: skip
    pl.add_argument("--faces", type=_faces, metavar="F,F,..",
                    help="the faces to calibrate (default all)")  # fmt: skip
    pl.add_argument("--roi-mm", type=positive_float(1000.0), default=ROI_RADIUS_MM, metavar="MM",
                    help="half-size of the regions of interest around the tip")  # fmt: skip
    pl.add_argument("--whole-frames", action="store_true",
                    help="scan the plates in whole frames (no regions of interest)")  # fmt: skip
    pl.add_argument("--flag", metavar="flag.json", help="the flag model (default: nominal)")
    pl.add_argument("--binning", type=BINNING, default=1.0, metavar="B",
                    help="the cameras read out binned by B in the plate scans (a world "
                    "made with --scan-binning B); the flag's views are full-size")  # fmt: skip
    pl.add_argument("--compare-truth", action="store_true",
                    help="each tip against the virtual probe's true tip")  # fmt: skip
    pl.add_argument("--timeout", type=SECONDS, metavar="S",
                    help="give up a step after S seconds without a press")  # fmt: skip
    pl.add_argument("-o", "--output", required=True, type=output_file, metavar="probe.json")
    pl.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    add_debug_option(pl)
    pl.set_defaults(run=run_planes)
    piv = sub.add_parser(
        "pivot",
        help="the tip seated in a divot, the probe turned about it, a press per pose",
        description=(
            "Seat the tip in a divot (a cone, or a hole smaller than the tip's ball) and turn "
            "the probe about it, pressing the button at each pose, keeping one face of the "
            "flag towards the cameras. At each press the faces seen in both cameras are "
            "detected and each face's pose fitted; each face seen in enough presses is "
            "calibrated (the poses' common fixed point). Prints per face the pivot RMS, the "
            "tip's std and the rotation span; writes probe.json."
        ),
    )
    piv.add_argument("--rig", required=True, metavar="rig.json", help="the calibrated rig")
    piv.add_argument("--cameras", required=True, metavar="SPEC",
                     help=CAMERAS_HELP)  # fmt: skip
    piv.add_argument("--trigger", required=True, metavar="SPEC",
                     help="sim[:WORLD] | keyboard | serial:PATH")  # fmt: skip
    piv.add_argument("--presses", required=True, type=PRESSES, metavar="N",
                     help="presses to take (poses of the probe)")  # fmt: skip
    piv.add_argument("--min-poses", type=int_range(4, 10_000), default=10, metavar="N",
                     help="presses a face must be seen in (default 10)")  # fmt: skip
    piv.add_argument("--flag", metavar="flag.json", help="the flag model (default: nominal)")
    piv.add_argument("--compare-truth", action="store_true",
                     help="each tip against the virtual probe's true tip")  # fmt: skip
    piv.add_argument("--timeout", type=SECONDS, metavar="S",
                     help="stop after S seconds without a press")  # fmt: skip
    piv.add_argument("-o", "--output", required=True, type=output_file, metavar="probe.json")
    piv.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    add_debug_option(piv)
    piv.set_defaults(run=run_pivot)
    fl = sub.add_parser(
        "flag",
        help="the flag's measured model by bundle adjustment of free-hand views",
        description=(
            "Hold the probe free-hand in front of the cameras, turning it so that each face "
            "is seen beside another, and press at each pose. The faces seen in both cameras "
            "enter one bundle adjustment of the flag's faces; prints the reprojection RMS, the "
            "corner noise and each face's pose uncertainty; writes the measured flag.json."
        ),
    )
    fl.add_argument("--rig", required=True, metavar="rig.json", help="the calibrated rig")
    fl.add_argument("--cameras", required=True, metavar="SPEC",
                    help=CAMERAS_HELP)  # fmt: skip
    fl.add_argument("--trigger", required=True, metavar="SPEC",
                    help="sim[:WORLD] | keyboard | serial:PATH")  # fmt: skip
    fl.add_argument("--presses", required=True, type=PRESSES, metavar="N", help="views to take")
    fl.add_argument("--flag", metavar="flag.json", help="the design to start from (nominal)")
    fl.add_argument("--timeout", type=SECONDS, metavar="S",
                    help="stop after S seconds without a press")  # fmt: skip
    fl.add_argument("-o", "--output", required=True, type=output_file, metavar="flag.json")
    fl.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    add_debug_option(fl)
    fl.set_defaults(run=run_flag)


def _truth_cell(face: dict) -> str:
    return f"{face['tip_error_mm']:.4f}" if "tip_error_mm" in face else "-"


def _faces(text: str) -> tuple[int, ...]:
    try:
        faces = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected face numbers F,F,.., got {text!r}") from None
    if not faces or len(set(faces)) != len(faces):
        raise argparse.ArgumentTypeError(f"expected distinct face numbers, got {text!r}")
    return faces


def run_planes(args: argparse.Namespace) -> int:
    def on_step(text: str) -> None:
        print(text, file=sys.stderr if args.json else sys.stdout, flush=True)

    result = calibrate_planes(args.rig, args.cameras, args.projector, args.trigger, args.output,
                              faces=args.faces, flag_path=args.flag,
                              roi_radius_mm=None if args.whole_frames else args.roi_mm,
                              on_step=on_step, timeout_s=args.timeout,
                              compare_truth=args.compare_truth,
                              binning=args.binning)  # fmt: skip
    if args.json:
        print_json(result.to_dict())
        return 0
    table = Table(title="tip calibration, three planes per face", title_justify="left")
    for column in ("face", "plane points", "plane fit RMS, mm", "tip std, mm",
                   "smallest angle, deg", "tip error (truth), mm", ""):  # fmt: skip
        table.add_column(column, justify="left" if column in ("face", "") else "right")
    for f in result.faces:
        if "error" in f:
            table.add_row(str(f["face"]), "", "", "", "", "", f["error"])
            continue
        table.add_row(str(f["face"]), " / ".join(map(str, f["plane_points"])),
                      " / ".join(f"{r:.4f}" for r in f["plane_rms_mm"]), f"{f['std_mm']:.4f}",
                      f"{f['angle_deg']:.1f}", _truth_cell(f), "")  # fmt: skip
    console = stdout_console()
    console.print(table)
    console.print(f"wrote {args.output}")
    return 0


def run_pivot(args: argparse.Namespace) -> int:
    def on_press(r: PressReport) -> None:
        what = f"faces {', '.join(map(str, r.faces))}" if r.faces else f"FAILED: {r.reason}"
        print(f"press {r.index + 1} of {args.presses}: {what}",
              file=sys.stderr if args.json else sys.stdout, flush=True)  # fmt: skip

    result = calibrate_pivot(args.rig, args.cameras, args.trigger, args.presses, args.output,
                             flag_path=args.flag, min_poses=args.min_poses,
                             idle_timeout_s=args.timeout, on_press=on_press,
                             compare_truth=args.compare_truth)  # fmt: skip
    if args.json:
        print_json(result.to_dict())
        return 0
    table = Table(title="tip calibration by pivoting", title_justify="left")
    for column in ("face", "poses", "pivot RMS, mm", "tip std, mm", "rotation span, deg",
                   "tip error (truth), mm", ""):  # fmt: skip
        table.add_column(column, justify="left" if column in ("face", "") else "right")
    for f in result.faces:
        if "error" in f:
            table.add_row(str(f["face"]), str(f["n_poses"]), "", "", "", "", f["error"])
            continue
        table.add_row(str(f["face"]), str(f["n_poses"]), f"{f['pivot_rms_mm']:.4f}",
                      f"{f['tip_std_mm']:.4f}", f"{f['rotation_span_deg']:.1f}", _truth_cell(f),
                      "")  # fmt: skip
    console = stdout_console()
    console.print(table)
    console.print(f"wrote {args.output}")
    return 0


def run_flag(args: argparse.Namespace) -> int:
    def on_press(r: PressReport) -> None:
        what = f"faces {', '.join(map(str, r.faces))}" if r.faces else ""
        if r.reason:
            what = f"{what}{'; ' if what else ''}left out: {r.reason}"
        print(f"press {r.index + 1} of {args.presses}: {what}",
              file=sys.stderr if args.json else sys.stdout, flush=True)  # fmt: skip

    bundle, reports = calibrate_flag(args.rig, args.cameras, args.trigger, args.presses,
                                     args.output, flag_path=args.flag,
                                     idle_timeout_s=args.timeout, on_press=on_press)  # fmt: skip
    faces = [{"face": f.face_id, "n_views": f.n_views, "corner_std_mm": f.corner_std_mm,
              "rotation_std_deg": f.rotation_std_deg.tolist(),
              "translation_std_mm": f.translation_std_mm.tolist()}
             for f in bundle.faces]  # fmt: skip
    summary = {"reprojection_rms_px": bundle.reprojection_rms_px, "sigma_px": bundle.sigma_px,
               "n_views": bundle.n_views, "n_corners": bundle.n_corners,
               "reference_face": bundle.reference_face, "faces": faces,
               "output": args.output}  # fmt: skip
    if args.json:
        print_json(summary)
        return 0
    console = stdout_console()
    console.print(f"flag bundle: {bundle.n_views} views, {bundle.n_corners} corners, "
                  f"reprojection RMS {bundle.reprojection_rms_px:.3f} px, corner noise "
                  f"{bundle.sigma_px:.3f} px (face {bundle.reference_face}: the reference)")
    table = Table(title="faces", title_justify="left")
    for column in ("face", "views", "corner std, mm", "rotation std, deg (x y z)",
                   "translation std, mm (x y z)"):  # fmt: skip
        table.add_column(column, justify="left" if column == "face" else "right")
    for f in faces:
        table.add_row(str(f["face"]), str(f["n_views"]), f"{f['corner_std_mm']:.4f}",
                      " ".join(f"{v:.4f}" for v in f["rotation_std_deg"]),
                      " ".join(f"{v:.4f}" for v in f["translation_std_mm"]))  # fmt: skip
    console.print(table)
    console.print(f"wrote {args.output}")
    return 0
