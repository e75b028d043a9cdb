"""``probescan demo``: the main job on the virtual paper rig, as the commands a user runs."""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import shlex
import shutil
import sys
import time
from pathlib import Path

from rich.table import Table

from probescan.app.demo import PAPER, TARGETS, DemoConfig, demo_commands, gather
from probescan.cli.common import (
    add_debug_option,
    add_world_options,
    int_range,
    output_folder,
    print_json,
    stdout_console,
)
from probescan.errors import InputError

DEFAULT_OUT = "probescan-demo"

PRODUCTS = ("world.json", "true_rig.json", "rig.json", "rig-views", "scan", "probe.json",
            "session", "report", "plan.yaml", "plan-report", "demo.json")  # fmt: skip
"""What the demo writes into its folder (removed before a run again)."""


def register(subcommands: argparse._SubParsersAction) -> None:
    p = subcommands.add_parser(
        "demo",
        help="the paper's case study end to end on the virtual paper rig, command by command",
        description=(
            "Run the commands of the whole job on one virtual world (the paper rig: two "
            "1600x1200 cameras, a DLP projector, the probe in the hand, realistic noise) in "
            "the output folder, printing each command line as it runs (docs/tutorial.md "
            "lists the same lines): world new; calibrate-cameras with held-out presses; "
            "scan the propeller blade on its fixture; calibrate-probe planes for all 7 "
            "faces; probe 27 points on the scanned blade and 32 on an undercut the scanner "
            "cannot see, a refused press taken again; inspect; world compare against the "
            "truth. Prints the paper's figures beside ours and the targets."
        ),
    )
    p.add_argument("-o", "--output", default=DEFAULT_OUT, type=output_folder, metavar="DIR",
                   help="output folder (a demo's own, or empty)")  # fmt: skip
    add_world_options(p, seed_help="seeds the poses and the noise")
    p.add_argument("--views", type=int_range(3, 500), default=None, metavar="N",
                   help="calibration views (default 18, --quick 15)")  # fmt: skip
    p.add_argument("--quick", action="store_true",
                   help="a lighter pass: 15 views (3 held out) at 1 ray a pixel, the blade and "
                   "the plates scanned at 800x600, 27 + 16 points, no tremor blur, no room "
                   "clutter")  # fmt: skip
    p.add_argument("--points", type=_points, default=None, metavar="V,H",
                   help="points probed on the scanned blade and on the undercut (default "
                   "27,32; --quick 27,16)")  # fmt: skip
    p.add_argument("--no-features", action="store_true",
                   help="leave out the fixture's datums, bore and slot and their inspection "
                   "plan")  # fmt: skip
    p.add_argument("--calibration-only", action="store_true",
                   help="stop after the camera calibration and its check")  # fmt: skip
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


def _prepare(out: Path) -> None:
    """The folder made, or emptied of an earlier demo's products; a folder holding
    anything else is refused (nothing of the user's is removed)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        entries = {e.name for e in out.iterdir()}
        if entries and not (out / "demo.json").is_file():
            raise InputError(str(out), "not empty and not a demo's folder: give an empty "
                             "folder or a demo's (-o DIR)")  # fmt: skip
        for name in PRODUCTS:
            path = out / name
            if path.is_dir():
                shutil.rmtree(path)
            elif path.exists():
                path.unlink()
    except OSError as exc:
        raise InputError(str(out), f"cannot write the output folder ({exc.strerror})") from None


def run(args: argparse.Namespace) -> int:
    from probescan.cli.main import main

    config = DemoConfig(quick=args.quick, seed=args.seed, noise_scale=args.noise_scale,
                        views=args.views, points=args.points, features=not args.no_features,
                        calibration_only=args.calibration_only)  # fmt: skip
    out = Path(args.output)
    _prepare(out)
    echo = sys.stderr if args.json else sys.stdout
    outputs: dict = {}
    seconds: dict[str, float] = {}
    with contextlib.chdir(out):
        for key, argv in demo_commands(config):
            print(f"$ probescan {shlex.join(argv)}", file=echo, flush=True)
            captured = io.StringIO()
            t0 = time.perf_counter()
            with contextlib.redirect_stdout(captured):
                status = main([*argv, "--json"])
            seconds[key] = time.perf_counter() - t0
            if status != 0:
                return status
            text = captured.getvalue()
            if key == "probe":  # one JSON object a press
                outputs[key] = [json.loads(line) for line in text.splitlines() if line.strip()]
            else:
                outputs[key] = json.loads(text)
    figures = {**gather(outputs, config), "seconds": seconds, "out_dir": str(out)}
    (out / "demo.json").write_text(json.dumps(figures, indent=2) + "\n", encoding="utf-8")
    if args.json:
        print_json(figures)
    else:
        print_figures(figures)
    return 0


def _mm(x, digits: int = 4) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def print_figures(m: dict) -> None:
    """The calibration against the truth, the paper's case study beside ours, the targets."""
    console = stdout_console()
    passed = m["passed"]

    def mark(key):
        return "ok" if passed[key] else "MISSED"

    table = Table(title="the demo's figures (paper beside ours where it has one)",
                  title_justify="left")  # fmt: skip
    for column in ("figure", "paper", "ours", "target", ""):
        table.add_column(column, justify="left" if column in ("figure", "") else "right")
    rows = [
        ("calibration pairs used", "", f"{m['n_pairs_used']} of {m['n_calibration_views']}",
         "", ""),
        ("focal error left / right, %", "",
         f"{m['focal_error_pct_left']:.4f} / {m['focal_error_pct_right']:.4f}",
         f"<= {TARGETS['focal_error_pct']}", mark("focal_error_pct")),
        ("baseline error, mm", "", f"{m['baseline_error_mm']:+.4f}",
         f"|.| <= {TARGETS['baseline_error_mm']}", mark("baseline_error_mm")),
        (f"held-out corners ({m['n_holdout_corners']} in {m['n_holdout_views_found']} pairs): "
         "3-D RMS, mm", "", _mm(m["holdout_rms_mm"]), f"<= {TARGETS['holdout_rms_mm']}",
         mark("holdout_rms_mm")),
    ]  # fmt: skip
    if "n_visible" in m:
        rows += [
            ("points probed on the scanned blade", str(PAPER["n_visible"]),
             f"{m['n_visible']} of {m['n_visible_planned']}", "", ""),
            ("points probed on the undercut", str(PAPER["n_hidden"]),
             f"{m['n_hidden']} of {m['n_hidden_planned']}", "", ""),
            ("seen points to the scan: mean, mm", f"{PAPER['mean_distance_mm']:.3f}",
             "-" if m["mean_distance_mm"] is None else f"{m['mean_distance_mm']:+.4f}",
             f"|.| <= {TARGETS['mean_abs_distance_mm']}", mark("mean_abs_distance_mm")),
            ("seen points to the scan: std, mm", f"{PAPER['std_distance_mm']:.3f}",
             _mm(m["std_distance_mm"]), f"<= {TARGETS['std_distance_mm']}",
             mark("std_distance_mm")),
            ("undercut points to the true surface: RMS, mm", "", _mm(m["hidden_error_rms_mm"]),
             f"<= {TARGETS['hidden_error_rms_mm']}", mark("hidden_error_rms_mm")),
            ("seen points to the true surface: RMS, mm", "",
             _mm(m["visible_error_true_rms_mm"]), "", ""),
            ("tips to the true contact points (3-D): RMS, mm", "",
             _mm(m["tip_3d_error_rms_mm"]), "", ""),
            ("predicted tip std (mean): the press's own / the rig calibration's, mm", "",
             f"{_mm(m['predicted_std_press_mean_mm'])} / {_mm(m['predicted_std_rig_mean_mm'])}",
             "", ""),
            ("acquisitions with a tip (a face in both cameras), %",
             f"{PAPER['faces_found_pct']:.0f}",
             f"{m['acquisitions_with_tip_pct']:.0f} ({m['acquisitions']} acquisitions)", "", ""),
            ("points taken again after a refusal", "",
             f"{m['n_retaken']} ({m['n_retakes']} retakes; {m['n_failed']} still refused)",
             "", ""),
            ("tip calibration: worst plane fit RMS, mm", "", _mm(m["tip_calibration_rms_mm"]),
             "", ""),
            ("tip calibration: tips against the truth, RMS mm", "",
             _mm(m["tip_calibration_error_rms_mm"]), "", ""),
            ("scan against the true surface: std, mm", "0.05 (scanner)",
             _mm(m["scan_to_truth_std_mm"]), "", ""),
        ]  # fmt: skip
    for row in rows:
        table.add_row(*row)
    console.print(table)
    if "characteristics" in m:
        chars = Table(title="the fixture's characteristics (inspect --plan --compare-truth)",
                      title_justify="left")  # fmt: skip
        for column in ("characteristic", "measured", "truth", "error", "u (k=1)", "status"):
            chars.add_column(column, justify="left" if column == "characteristic" else "right")
        for c in m["characteristics"]:
            chars.add_row(c["name"], _mm(c["measured"]), _mm(c["truth"]), _mm(c["error"]),
                          _mm(c["uncertainty"]), c["status"])  # fmt: skip
        console.print(chars)
    console.print("seconds: " + ", ".join(f"{k} {v:.1f}" for k, v in m["seconds"].items()))
    console.print(f"wrote {m['out_dir']}/ (demo.json and every command's files)")
