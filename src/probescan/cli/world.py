"""``probescan world``: the virtual world that the virtual devices share (world.json)."""

from __future__ import annotations

import argparse

from probescan.app.case_features import write_inspection_plan
from probescan.app.world import PARTS, REALISMS, compare_world, make_world, show_world
from probescan.cli.common import (
    BINNING,
    add_debug_option,
    add_world_options,
    int_range,
    output_file,
    positive_float,
    print_json,
    progress_on_stderr,
    stdout_console,
)


def register(subcommands: argparse._SubParsersAction) -> None:
    p = subcommands.add_parser(
        "world",
        help="make or show a virtual world (world.json) for the virtual devices",
        description=(
            "A virtual world is what the virtual cameras, projector and trigger share: the "
            "virtual paper rig (its truth), the room, the part on its fixture, the board's "
            "pose at each press of a camera calibration, the operator's hand and probe at "
            "each press of the probing plan, the devices' timing and the seeds. Name it "
            "with --cameras sim:WORLD, --projector sim:WORLD, --trigger sim:WORLD."
        ),
    )
    sub = p.add_subparsers(dest="world_command", metavar="COMMAND", required=True)
    new = sub.add_parser("new", help="make a world and write it", description=(
        "Draw the board's poses and the probing plan once and write them with the rest "
        "of the world, so that every later command sees the same ones."))  # fmt: skip
    new.add_argument("--part", choices=PARTS, default="case-study",
                     help="what stands in front of the rig (default: the case study's "
                     "propeller blade on its fixture)")  # fmt: skip
    new.add_argument("--binning", type=BINNING, default=1.0, metavar="B",
                     help="camera binning of the paper rig (1: 1600x1200)")  # fmt: skip
    new.add_argument("--scan-binning", type=BINNING, default=1.0, metavar="B",
                     help="the cameras' further binning in scans of the part and of the tip "
                     "calibration's plates (2: 800x600 on the full-size rig); scan and "
                     "calibrate-probe planes then take --binning B")  # fmt: skip
    add_world_options(new, seed_help="seeds the poses, the plan and the noise")
    new.add_argument("--realism", choices=REALISMS, default="quick",
                     help="the probe's and board's renders (quick: 1 ray a pixel, 3x3 on "
                     "edges, no tremor blur)")  # fmt: skip
    new.add_argument("--clutter", action="store_true", help="a cluttered room (posters, tools)")
    new.add_argument("--board-views", type=int_range(0, 500), default=0, metavar="N",
                     help="board poses for a camera calibration's presses")  # fmt: skip
    new.add_argument("--points", type=_points, default=(0, 0), metavar="V,H",
                     help="the case study's probing plan: points on the seen blade and on "
                     "the undercut")  # fmt: skip
    new.add_argument("--features", choices=("none", "quick", "full"), default="none",
                     help="probe the fixture's datums A and B, bore and slot after the plan's "
                     "points (quick: 41 presses, full: 74); `world inspection-plan` writes "
                     "their inspection plan")  # fmt: skip
    new.add_argument("--poses", type=int_range(0, 1000), default=0, metavar="N",
                     help="probe poses in free space, after the plan's points")  # fmt: skip
    new.add_argument("--pivot", type=int_range(0, 1000), default=0, metavar="N",
                     help="presses of the probe pivoting about its tip in a divot")  # fmt: skip
    new.add_argument("--retakes", type=int_range(0, 20), default=0, metavar="N",
                     help="alternate poses per plan point: a press that probe refuses is taken "
                     "again at the next, the operator aiming for two faces of the flag in view "
                     "(at most N retakes)")  # fmt: skip
    new.add_argument("--press-interval", type=positive_float(60.0), metavar="S",
                     help="the virtual operator's seconds per press (default 1)")  # fmt: skip
    new.add_argument("--true-rig", type=output_file, metavar="rig.json",
                     help="also write the rig the world renders with (its truth)")  # fmt: skip
    new.add_argument("-o", "--output", required=True, type=output_file, metavar="world.json")
    new.add_argument("--json", action="store_true", help="print the world's summary as JSON")
    add_debug_option(new)
    new.set_defaults(run=run_new)
    cmp = sub.add_parser("compare", help="what the commands gave against the world's truth",
                         description=(
        "Compare what the commands wrote with the virtual world's truth: a calibrated rig "
        "(--rig) with the true one; the held-out pairs of calibrate-cameras --held-out "
        "(--holdout DIR) triangulated with it against the board's true corners; a "
        "probing session (--session, with the --scan that places the true part) against "
        "the true surface and the planned contact points, with --inspection (inspect's "
        "inspection.json) the seen points' distances to the scan."))  # fmt: skip
    cmp.add_argument("world", metavar="world.json")
    cmp.add_argument("--rig", metavar="rig.json", help="the calibrated rig")
    cmp.add_argument("--holdout", metavar="DIR", help="calibrate-cameras' held-out pairs")
    cmp.add_argument("--session", metavar="DIR", help="a probing session")
    cmp.add_argument("--scan", metavar="cloud.ply", help="the part's scan (with --session)")
    cmp.add_argument("--inspection", metavar="inspection.json",
                     help="inspect's report of the session against the scan")  # fmt: skip
    cmp.add_argument("--json", action="store_true", help="one JSON object")
    add_debug_option(cmp)
    cmp.set_defaults(run=run_compare)
    show = sub.add_parser("show", help="the world's settings and counts")
    show.add_argument("world", metavar="world.json")
    show.add_argument("--json", action="store_true", help="one JSON object")
    add_debug_option(show)
    show.set_defaults(run=run_show)
    ip = sub.add_parser(
        "inspection-plan",
        help="the case study fixture's inspection plan for a session probed on the world",
        description=(
            "Match each accepted point of the session with the plan press it was probed at "
            "and write the fixture's inspection plan (datums A and B, the bore, the slot; "
            "3-2-1 alignment; sizes, form, perpendicularity and position with the design's "
            "nominals) with those points' ids, for inspect --plan (--compare-truth WORLD "
            "adds each characteristic's true value). The world needs --features."
        ),
    )  # fmt: skip
    ip.add_argument("world", metavar="world.json")
    ip.add_argument("--session", required=True, metavar="DIR", help="the probed session")
    ip.add_argument("-o", "--output", required=True, type=output_file, metavar="plan.yaml")
    ip.add_argument("--json", action="store_true", help="print what was written as JSON")
    add_debug_option(ip)
    ip.set_defaults(run=run_inspection_plan)


def _points(text: str) -> tuple[int, int]:
    try:
        n_visible, n_hidden = (int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two counts V,H, got {text!r}") from None
    if not (0 <= n_visible <= 500 and 0 <= n_hidden <= 500):
        raise argparse.ArgumentTypeError(f"both counts must be from 0 to 500, got {text!r}")
    return n_visible, n_hidden


def run_new(args: argparse.Namespace) -> int:
    with progress_on_stderr() as progress:
        make_world(args.output, part=args.part, binning=args.binning,
                   scan_binning=args.scan_binning, seed=args.seed,
                   noise_scale=args.noise_scale, realism=args.realism, clutter=args.clutter,
                   board_views=args.board_views, points=args.points, poses=args.poses,
                   pivot=args.pivot, features=args.features, retakes=args.retakes,
                   press_interval_s=args.press_interval, true_rig_out=args.true_rig,
                   progress=progress)  # fmt: skip
    return _print(show_world(args.output), args.json, f"wrote {args.output}")


def run_compare(args: argparse.Namespace) -> int:
    doc = compare_world(args.world, rig=args.rig, holdout=args.holdout, session=args.session,
                        scan=args.scan, inspection=args.inspection)  # fmt: skip
    if args.json:
        print_json(doc)
        return 0
    console = stdout_console()
    r = doc.get("rig")
    if r:
        console.print(f"rig: focal error left / right {_f(r['focal_error_pct_left'])} / "
                      f"{_f(r['focal_error_pct_right'])} %, baseline error "
                      f"{_f(r['baseline_error_mm'], '+.4f')} mm, rotation error "
                      f"{_f(r['rotation_error_deg'])} deg")  # fmt: skip
    h = doc.get("holdout")
    if h:
        console.print(f"held out: {h['n_corners']} corners of {h['n_views_found']} pairs, 3-D "
                      f"RMS {_f(h['rms_mm'])} mm after one rigid alignment (max "
                      f"{_f(h['max_mm'])}, absolute {_f(h['absolute_rms_mm'])} mm)")  # fmt: skip
    p = doc.get("points")
    if p:
        console.print(f"points: {p['n_accepted_visible']} of {p['n_planned_visible']} seen, "
                      f"{p['n_hidden']} of {p['n_planned_hidden']} on hidden surfaces; to the "
                      f"true surface RMS seen {_f(p['visible_error_true_rms_mm'])} mm, hidden "
                      f"{_f(p['hidden_error_rms_mm'])} mm; tips to the contact points (3-D) "
                      f"RMS {_f(p['tip_3d_error_rms_mm'])} mm")  # fmt: skip
        if "mean_distance_mm" in p:
            console.print(f"seen points to the scan: {p['n_visible']}, mean "
                          f"{_f(p['mean_distance_mm'], '+.4f')} mm, std "
                          f"{_f(p['std_distance_mm'])} mm")  # fmt: skip
    return 0


def _f(value, spec: str = ".4f") -> str:
    return "-" if value is None else format(value, spec)


def run_show(args: argparse.Namespace) -> int:
    return _print(show_world(args.world), args.json, "")


def run_inspection_plan(args: argparse.Namespace) -> int:
    doc = write_inspection_plan(args.world, args.session, args.output)
    if args.json:
        print_json(doc)
        return 0
    counts = ", ".join(f"{k} {v}" for k, v in doc["features"].items())
    stdout_console().print(f"wrote {args.output}: points per feature {counts}")
    return 0


def _print(summary: dict, as_json: bool, tail: str) -> int:
    if as_json:
        print_json(summary)
        return 0
    console = stdout_console()
    w, h = summary["image_size"]
    sw, sh = summary["scan_image_size"]
    scans = f", {sw}x{sh} in scans" if (sw, sh) != (w, h) else ""
    console.print(f"part {summary['part']} on the paper rig ({w}x{h} cameras{scans}), seed "
                  f"{summary['seed']}, noise x{summary['noise_scale']:g}, {summary['realism']} "
                  f"renders{', cluttered room' if summary['clutter'] else ''}")  # fmt: skip
    console.print(f"{summary['board_poses']} board pose(s); probing plan of "
                  f"{summary['presses']} press(es), {summary['presses_hidden']} on hidden "
                  f"surfaces, {summary['retake_poses']} retake pose(s); "
                  f"{summary['pivot_presses']} pivot press(es)")  # fmt: skip
    if tail:
        console.print(tail)
    return 0
