"""``probescan fit KIND POINTS.csv``: one feature fitted to probed points."""

from __future__ import annotations

import argparse

import numpy as np
from rich.table import Table

from probescan.app.features import FIT_KINDS, FIT_METHODS, MATERIAL_SIDES, fit_points_file
from probescan.cli.common import (
    UsageError,
    add_debug_option,
    float_range,
    print_json,
    print_warnings,
    stdout_console,
)


def register(subcommands: argparse._SubParsersAction) -> None:
    p = subcommands.add_parser(
        "fit",
        help="fit a plane, line, circle, sphere, cylinder or cone to probed points",
        description=(
            "Fit one feature to the points of a CSV file with a header naming x,y,z (mm; or "
            "x_mm,y_mm,z_mm with cov_mm2 as 'probescan session export' writes them, whose "
            "covariances then give the fit's uncertainty). Least squares by orthogonal "
            "distances, or a Chebyshev criterion; a ball tip is compensated along the fitted "
            "surface's normal towards the material. Partial features (a short arc, a short "
            "cylinder) are fitted with a warning on stderr and in the JSON."
        ),
    )
    p.add_argument("kind", choices=FIT_KINDS, metavar="KIND", help=" | ".join(FIT_KINDS))
    p.add_argument("points", metavar="POINTS.csv", help="the points (mm)")
    p.add_argument(
        "--method",
        choices=FIT_METHODS,
        default="lsq",
        help="lsq (default), minimum-zone (form), max-inscribed or min-circumscribed "
        "(circle, sphere, cylinder: mating sizes)",
    )
    p.add_argument(
        "--tip-radius",
        type=float_range(0.0, 100.0),
        default=0.0,
        metavar="R",
        help="the ball tip's radius in mm (the points are its centres)",
    )
    p.add_argument(
        "--material",
        choices=MATERIAL_SIDES,
        default=None,
        help="where the material is: inside (a shaft, a plug; a face beyond the plane seen "
        "from the frame's origin) or outside (a bore, a cup; a face on the origin's side)",
    )
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    add_debug_option(p)
    p.set_defaults(run=run)


def _vec(v) -> str:
    return "(" + ", ".join(f"{x:.6f}" for x in v) + ")"


def run(args: argparse.Namespace) -> int:
    if args.tip_radius > 0 and args.material is None:
        raise UsageError("fit: --tip-radius needs --material inside|outside (see --help)")
    feature = fit_points_file(
        args.kind, args.points, method=args.method, tip_radius_mm=args.tip_radius,
        material=args.material,
    )  # fmt: skip
    d = feature.to_dict()
    print_warnings(feature.warnings)
    if args.json:
        print_json(d)
        return 0
    table = Table(title=f"{args.kind} ({args.method}) of {args.points}", title_justify="left")
    table.add_column("")
    table.add_column("value")
    table.add_column("std")
    std = d["std"]
    for key in ("centre", "point", "apex"):
        if key in d:
            table.add_row(f"{key}, mm", _vec(d[key]), _vec(std.get(key, [np.nan] * 3)))
    for key in ("normal", "axis"):
        if key in d:
            table.add_row(key, _vec(d[key]), _vec(std.get(key, [np.nan] * 3)))
    if "radius_mm" in d:
        table.add_row("radius, mm", f"{d['radius_mm']:.6f}", f"{std['radius_mm']:.6f}")
        table.add_row("diameter, mm", f"{2 * d['radius_mm']:.6f}", f"{2 * std['radius_mm']:.6f}")
    if "half_angle_deg" in d:
        table.add_row(
            "half angle, deg", f"{d['half_angle_deg']:.6f}", f"{std['half_angle_deg']:.6f}"
        )
    table.add_row("points", str(d["n_points"]), "")
    table.add_row("rms, mm", f"{d['rms_mm']:.6f}", "")
    table.add_row("form (peak to valley), mm", f"{d['form_mm']:.6f}", "")
    table.add_row("worst point", f"point {d['worst_point'] + 1} (file order)", "")
    table.add_row("uncertainty from", d["cov_source"], "")
    stdout_console().print(table)
    return 0
