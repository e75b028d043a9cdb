"""``probescan patterns``: write our default sequence's projector images and sequence.json."""

from __future__ import annotations

import argparse

from probescan.app.images import describe_files
from probescan.app.patterns import BIT_DEPTHS, write_patterns
from probescan.app.sequences import build_sequence
from probescan.cli.common import (
    PHASE_STEPS,
    PROJECTOR_PX,
    UsageError,
    add_debug_option,
    float_range,
    output_folder,
    print_json,
    print_warnings,
    stdout_console,
)
from probescan.cli.sequence import sequence_table
from probescan.errors import InputError

DIRECTIONS = ("vertical", "horizontal")


def register(subcommands: argparse._SubParsersAction) -> None:
    p = subcommands.add_parser(
        "patterns",
        help="write the projector images of our default sequence (PNG) and DIR/sequence.json",
        description=(
            "Render probescan's default sequence for a projector of --width x --height pixels: "
            "per direction, --steps phase-shift frames of --period-px pixels and the "
            "complementary Gray code of the half periods, then a white and a black frame. "
            "Writes DIR/pattern_00.png... (their natural order is the sequence's) and "
            "DIR/sequence.json, which 'probescan decode' and 'probescan reconstruct' read."
        ),
    )
    p.add_argument("--width", required=True, type=PROJECTOR_PX, help="projector width, pixels")
    p.add_argument("--height", required=True, type=PROJECTOR_PX, help="projector height, pixels")
    p.add_argument("--steps", type=PHASE_STEPS, default=8, help="phase-shift steps (default 8)")
    p.add_argument(
        "--period-px",
        type=float_range(2.0, 16384.0),
        default=16.0,
        metavar="P",
        help="fringe period in projector pixels (default 16)",
    )
    p.add_argument(
        "--directions",
        type=directions,
        default=DIRECTIONS,
        metavar="LIST",
        help="fringe directions, comma-separated: vertical (codes columns), horizontal (rows); "
        "default vertical,horizontal",
    )
    p.add_argument(
        "--bit-depth", type=int, choices=BIT_DEPTHS, default=8, help="PNG bit depth (default 8)"
    )
    p.add_argument(
        "-o", "--output", required=True, type=output_folder, metavar="DIR", help="folder to write"
    )
    p.add_argument("--json", action="store_true", help="print a summary as one JSON object")
    add_debug_option(p)
    p.set_defaults(run=run)


def directions(text: str) -> tuple[str, ...]:
    """``"vertical,horizontal"`` -> ("vertical", "horizontal"); argparse reports the error."""
    parts = tuple(part.strip() for part in text.split(","))
    if not parts or any(part not in DIRECTIONS for part in parts) or len(set(parts)) < len(parts):
        raise argparse.ArgumentTypeError(
            f"expected vertical, horizontal or vertical,horizontal, got {text!r}"
        )
    return parts


def run(args: argparse.Namespace) -> int:
    try:
        sequence = build_sequence(
            "phase-shift-graycode",
            width=args.width,
            height=args.height,
            steps=args.steps,
            period_px=args.period_px,
            directions=args.directions,
        )
    except InputError as exc:
        raise UsageError(f"patterns: {exc.problem}") from None
    written = write_patterns(args.output, sequence, bit_depth=args.bit_depth)
    print_warnings(written.warnings)
    summary = written.to_dict()
    if args.json:
        print_json(summary)
        return 0
    table = sequence_table(summary, f"projector patterns ({summary['name']})")
    table.add_row("bit depth", str(summary["bit_depth"]))
    console = stdout_console()
    console.print(table)
    console.print(f"wrote {describe_files(written.paths)} and {written.sequence_path}")
    return 0
