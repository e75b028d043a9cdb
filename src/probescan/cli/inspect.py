"""``probescan inspect --session DIR [--scan] [--nominal [--nominal-tol-mm]] [--plan] [--align]
-o DIR``."""

from __future__ import annotations

import argparse

from rich.table import Table

from probescan.app.inspect import inspect_session
from probescan.cli.common import (
    SEED,
    add_debug_option,
    int_range,
    output_folder,
    positive_float,
    print_json,
    print_warnings,
    stdout_console,
)
from probescan.io.step import CHORD_TOL_MM


def register(subcommands: argparse._SubParsersAction) -> None:
    p = subcommands.add_parser(
        "inspect",
        help="inspect a session's probed points: against a scan or a nominal, or by a plan",
        description=(
            "Without --plan: every accepted probed point of the session against the scanned "
            "surface and/or the nominal mesh (--align best-fits the mesh onto the points "
            "first). With --plan (YAML or JSON): fit its features, align the part (3-2-1), "
            "measure each characteristic with its uncertainty (Monte-Carlo from the tip "
            "covariances) and decide it against its tolerance; a nominal mesh is then in "
            "the part's frame. Writes report.html, inspection.json and characteristics.csv "
            "and report.pdf (with a plan) or probe_points.csv (without) into the output folder."
        ),
    )
    p.add_argument("--session", required=True, metavar="DIR", help="the measurement session")
    p.add_argument("--scan", metavar="CLOUD.ply", help="a scanned cloud (mm, world frame)")
    p.add_argument(
        "--nominal", metavar="PART.stl",
        help="the nominal: a mesh (STL, PLY, OBJ; mm) or a STEP file (.step, .stp: its own "
        "length unit, tessellated within --nominal-tol-mm)",
    )  # fmt: skip
    p.add_argument(
        "--nominal-tol-mm", type=positive_float(1.0), default=CHORD_TOL_MM, metavar="TOL",
        help=f"a STEP nominal's chordal deviation bound, mm (default {CHORD_TOL_MM:g}; "
        "coarser for large curved parts: a doubly curved face's triangles grow as 1/TOL)",
    )  # fmt: skip
    p.add_argument("--plan", metavar="PLAN.yaml", help="the inspection plan (YAML or JSON)")
    p.add_argument(
        "--align", action="store_true", help="best-fit the nominal mesh onto the points (ICP)"
    )
    p.add_argument(
        "--draws", type=int_range(0, 100_000), default=100, metavar="N",
        help="Monte-Carlo draws for the uncertainties (default 100; 0 for none)",
    )  # fmt: skip
    p.add_argument("--seed", type=SEED, default=0, help="seed of the Monte-Carlo draws")
    p.add_argument("--compare-truth", metavar="WORLD",
                   help="with --plan on the virtual rig: each characteristic's true value "
                   "(the world's part) and error beside it")  # fmt: skip
    p.add_argument(
        "-o", "--out", required=True, type=output_folder, metavar="DIR", help="the report's folder"
    )
    p.add_argument("--json", action="store_true", help="print inspection.json on stdout")
    add_debug_option(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    doc = inspect_session(
        args.session, args.out, scan=args.scan, nominal=args.nominal, plan=args.plan,
        align=args.align, n_draws=max(args.draws, 0), seed=args.seed,
        compare_truth=args.compare_truth, nominal_tol_mm=args.nominal_tol_mm,
    )  # fmt: skip
    print_warnings(doc.get("warnings", []))
    if args.json:
        print_json(doc)
        return 0
    console = stdout_console()
    if "characteristics" in doc:
        table = Table(title=f"inspection of {args.session}", title_justify="left")
        truth = args.compare_truth is not None
        for col in ("characteristic", "nominal", "limits", "measured", "u (k=1)",
                    *(("truth", "error") if truth else ()), "status"):  # fmt: skip
            table.add_column(col)
        for c in doc["characteristics"]:
            nominal = c["nominal"] if not isinstance(c["nominal"], list) else None
            limits = f"<= {c['upper']:.4f}"
            if c["type"] in ("size", "distance", "angle"):
                limits = f"{c['lower']:.4f} .. {c['upper']:.4f}"
            measured = "-" if c["measured"] is None else f"{c['measured']:.4f} {c['unit']}"
            u = "-" if c["uncertainty"] is None else f"{c['uncertainty']:.4f}"
            status = c["status"] + (" (near a limit)" if c["uncertain"] else "")
            known = (("-", "-") if c.get("truth") is None or c["measured"] is None
                     else (f"{c['truth']:.4f}", f"{c['error']:+.4f}"))  # fmt: skip
            table.add_row(c["name"], "-" if nominal is None else f"{nominal:.4f}", limits,
                          measured, u, *(known if truth else ()), status)  # fmt: skip
        console.print(table)
        console.print(f"{doc['n_pass']} pass, {doc['n_fail']} fail; report in {args.out}")
    else:
        for what in ("scan", "mesh"):
            s = doc.get(what)
            if s:
                console.print(
                    f"to the {what}: {s['count']} points, mean {s['mean_mm']:.4f} mm, "
                    f"std {s['std_mm']:.4f} mm, max |d| {s['max_abs_mm']:.4f} mm"
                )
        console.print(f"report in {args.out}")
    return 0
