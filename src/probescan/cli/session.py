"""``probescan session show DIR`` and ``probescan session export DIR --csv OUT``."""

from __future__ import annotations

import argparse
import sys

from rich.table import Table

from probescan.app.session_report import export_session_csv, session_summary, verify_problem
from probescan.cli.common import add_debug_option, output_file, print_json, stdout_console


def register(subcommands: argparse._SubParsersAction) -> None:
    p = subcommands.add_parser(
        "session",
        help="show or export a measurement session",
        description="Read a measurement session folder (never changes it).",
    )
    actions = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    show = actions.add_parser(
        "show",
        help="summary: acquisitions, frames, points, calibrations",
        description="Summarise a session: acquisitions by kind, frames, probed points, scans, "
        "calibrations used, and leftover temporaries of an interrupted write.",
    )
    show.add_argument("dir", metavar="DIR", help="the session folder")
    show.add_argument("--verify", action="store_true", help="hash every file against the journal")
    show.add_argument("--json", action="store_true", help="one JSON object on stdout")
    add_debug_option(show)
    show.set_defaults(run=run_show)
    export = actions.add_parser(
        "export",
        help="CSV: one row per probed point or acquisition",
        description="Write one CSV row per probed point, and one per acquisition without a "
        "point (frame files, trigger number and time, point in mm).",
    )
    export.add_argument("dir", metavar="DIR", help="the session folder")
    export.add_argument(
        "--csv", required=True, type=output_file, metavar="OUT", help="the CSV file to write"
    )
    add_debug_option(export)
    export.set_defaults(run=run_export)


def run_show(args: argparse.Namespace) -> int:
    s = session_summary(args.dir, verify=args.verify)
    problem = verify_problem(s)
    if args.json:
        print_json(s)
        return _verified(problem)
    table = Table(title=f"session {s['path']}", title_justify="left")
    table.add_column("")
    table.add_column("value")
    table.add_row("created (UTC)", s["created_utc"])
    kinds = ", ".join(f"{n} {k}" for k, n in s["acquisitions"].items()) or "none"
    table.add_row("acquisitions", f"{s['n_acquisitions']} ({kinds})")
    table.add_row("first / last (UTC)", f"{s['first_utc'] or '-'} / {s['last_utc'] or '-'}")
    table.add_row("frames", str(s["n_frames"]))
    table.add_row("probed points", str(s["n_points"]))
    table.add_row("scans", str(s["n_scans"]))
    for c in s["calibrations"]:
        table.add_row(
            f"calibration {c['id']} ({c['kind']})", f"{c['path']} sha256 {c['sha256'][:12]}"
        )
    if not s["calibrations"]:
        table.add_row("calibrations", "none")
    if s["temporaries"]:
        table.add_row("interrupted writes", f"{len(s['temporaries'])} temporary file(s), removed "
                      "when the session is next opened for writing")  # fmt: skip
    ok = True
    if "verify" in s:
        v = s["verify"]
        ok = v["ok"]
        text = (
            f"{v['n_files']} files match their hashes"
            if ok
            else (
                f"{len(v['missing'])} missing, {len(v['mismatched'])} altered of {v['n_files']}: "
                + ", ".join(v["missing"] + v["mismatched"])
            )
        )
        table.add_row("verify", text)
    stdout_console().print(table)
    return _verified(problem)


def _verified(problem: str | None) -> int:
    """Exit status 0, or 1 with the ``probescan: error:`` line of files that do not match."""
    if problem is None:
        return 0
    print(f"probescan: error: {' '.join(problem.split())}", file=sys.stderr)
    return 1


def run_export(args: argparse.Namespace) -> int:
    n = export_session_csv(args.dir, args.csv)
    print(f"wrote {args.csv}: {n} row(s)")
    return 0
