"""``probescan acceptance --sim``: the VDI/VDE 2634-2 acceptance test on the virtual rig."""

from __future__ import annotations

import argparse

from rich.table import Table

from probescan.app.acceptance import TARGETS_MM, AcceptanceResult, acceptance_sim
from probescan.cli.common import (
    BINNING,
    UsageError,
    add_debug_option,
    add_world_options,
    int_range,
    print_json,
    progress_on_stderr,
    stdout_console,
)

QUICK = {"binning": 2.0, "positions": 3}
"""``--quick``: 800x600 cameras, 3 positions of each body."""


def register(subcommands: argparse._SubParsersAction) -> None:
    p = subcommands.add_parser(
        "acceptance",
        help="acceptance test after VDI/VDE 2634-2 (PF, PS, SD, F) on the virtual paper rig",
        description=(
            "Scan the test bodies of VDI/VDE 2634 part 2 across the paper rig's measuring "
            "volume with realistic noise: a 50 mm sphere at 9 positions (probing errors form PF "
            "and size PS), a dumbbell of two 40 mm spheres 150 mm apart in 7 orientations "
            "(sphere-spacing error SD) and a 300 x 200 mm plate at 6 poses (flatness error F), "
            "with the guideline's 0.3 %% outlier allowance; print the table and the worst "
            "values against the targets (PF <= 0.03, |PS| <= 0.02, |SD| <= 0.03, F <= 0.05 mm)."
        ),
    )
    p.add_argument(
        "--sim", action="store_true", help="on the virtual paper rig (the only test so far)"
    )
    add_world_options(p, seed_help="seeds the sensor noise")
    p.add_argument(
        "--positions",
        type=int_range(1),
        default=None,
        metavar="N",
        help="positions per body (default all)",
    )
    p.add_argument(
        "--binning", type=BINNING, default=None, metavar="B", help="camera binning (default 1)"
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="binning 2 and 3 positions per body (9 scans, 1-2 minutes)",
    )
    p.add_argument("--json", action="store_true", help="print the results as one JSON object")
    add_debug_option(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if not args.sim:
        raise UsageError("acceptance: only the virtual rig's test exists so far: give --sim")
    options = dict(QUICK) if args.quick else {"binning": 1.0, "positions": None}
    if args.binning is not None:
        options["binning"] = args.binning
    if args.positions is not None:
        options["positions"] = args.positions
    with progress_on_stderr() as progress:
        result = acceptance_sim(
            seed=args.seed, noise_scale=args.noise_scale, progress=progress, **options
        )
    if args.json:
        print_json(result.to_dict())
    else:
        print_result(result)
    return 0


_MEASURES = (
    ("PF_mm", "PF (sphere form)", "<="),
    ("PS_mm", "PS (sphere size)", "|.| <="),
    ("SD_mm", "SD (sphere spacing)", "|.| <="),
    ("F_mm", "F (flatness)", "<="),
)


def _mm(value: float | None) -> str:
    return "" if value is None else f"{value:+.4f}"


def print_result(result: AcceptanceResult) -> None:
    """The per-position table, then the worst values against the targets."""
    console = stdout_console()
    w, h = result.image_size
    table = Table(
        title=f"VDI/VDE 2634-2 on the virtual paper rig ({w}x{h} cameras, noise x"
        f"{result.noise_scale:g}, seed {result.seed})",
        title_justify="left",
    )
    for column in ("body", "pos", "centre in volume, mm", "points", "PF mm", "PS mm", "SD mm",
                   "F mm", "RMS to truth mm"):  # fmt: skip
        table.add_column(column, justify="left" if column == "body" else "right")
    for r in result.rows:
        c = ", ".join(f"{x:.0f}" for x in r.centre_volume_mm)
        pf = "" if r.PF_mm is None else f"{r.PF_mm:.4f}"
        f = "" if r.F_mm is None else f"{r.F_mm:.4f}"
        table.add_row(r.kind, str(r.position), c, str(r.n_points), pf, _mm(r.PS_mm),
                      _mm(r.SD_mm), f, f"{r.rms_to_truth_mm:.4f}")  # fmt: skip
    console.print(table)
    summary = Table(title="worst over the positions", title_justify="left")
    for column in ("measure", "worst, mm", "target, mm", ""):
        summary.add_column(column, justify="left" if column in ("measure", "") else "right")
    for key, name, bound in _MEASURES:
        value = result.worst.get(key)
        if value is None:
            continue
        ok = "ok" if result.passed[key] else "MISSED"
        shown = f"{value:+.4f}" if key in ("PS_mm", "SD_mm") else f"{value:.4f}"
        summary.add_row(name, shown, f"{bound} {TARGETS_MM[key]}", ok)
    console.print(summary)
    console.print(
        f"{len(result.rows)} scans in {result.seconds:.0f} s; outliers allowed "
        f"{100 * result.outlier_fraction:.1f} % of each body's points"
    )
