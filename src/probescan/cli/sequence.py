"""``probescan sequence``: write the sequence.json of someone else's pattern sequence."""

from __future__ import annotations

import argparse

from rich.table import Table

from probescan.app.sequences import build_sequence, sequence_summary
from probescan.cli.common import (
    PHASE_STEPS,
    PROJECTOR_PX,
    UsageError,
    add_debug_option,
    float_range,
    int_range,
    output_file,
    print_json,
    stdout_console,
)
from probescan.errors import InputError
from probescan.io.sequence import write_sequence


def register(subcommands: argparse._SubParsersAction) -> None:
    group = subcommands.add_parser(
        "sequence", help="write a sequence.json describing a known pattern sequence"
    )
    add_debug_option(group)
    kinds = group.add_subparsers(
        title="sequences", dest="sequence_kind", metavar="KIND", required=True
    )

    opencv = kinds.add_parser(
        "opencv-graycode",
        help="OpenCV's structured_light GrayCodePattern (pattern/inverse pairs, white, black)",
        description=(
            "OpenCV's cv::structured_light::GrayCodePattern for a --width x --height projector: "
            "ceil(log2 W) column bits then ceil(log2 H) row bits, most significant first, each "
            "as the pattern then its inverse, then a white and a black frame (1280x800: 44 "
            "frames)."
        ),
    )
    opencv.add_argument("--width", required=True, type=PROJECTOR_PX, help="projector width, pixels")
    opencv.add_argument(
        "--height", required=True, type=PROJECTOR_PX, help="projector height, pixels"
    )
    _output_options(opencv)
    opencv.set_defaults(run=run, preset="opencv-graycode")

    comp = kinds.add_parser(
        "complementary-graycode",
        help="phase shift + complementary Gray code of one direction (SLMaster)",
        description=(
            "SLMaster's sequence: --steps phase-shift frames (shift +2 pi n / steps, phase -pi "
            "at the centre of each period's first pixel), then --gray-images Gray frames of "
            "half-period stripes (gray-images - 1 bits number the periods, plus the "
            "complementary bit); no white or black frame. The period defaults to the coded "
            "extent divided by 2**(gray-images - 1), integer division."
        ),
    )
    comp.add_argument("--steps", required=True, type=PHASE_STEPS, help="phase-shift steps, e.g. 12")
    comp.add_argument(
        "--gray-images",
        required=True,
        type=int_range(2, 16),
        metavar="N",
        help="Gray images, e.g. 7",
    )
    comp.add_argument(
        "--direction",
        required=True,
        choices=("vertical", "horizontal"),
        help="vertical fringes code the projector columns, horizontal ones the rows",
    )
    comp.add_argument(
        "--width", type=PROJECTOR_PX, default=1280, help="projector width (default 1280)"
    )
    comp.add_argument(
        "--height", type=PROJECTOR_PX, default=720, help="projector height (default 720)"
    )
    comp.add_argument(
        "--period-px",
        type=float_range(2.0, 16384.0),
        metavar="P",
        help="fringe period, projector pixels",
    )
    _output_options(comp)
    comp.set_defaults(run=run, preset="complementary-graycode")


def _output_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "-o", "--output", required=True, type=output_file, metavar="seq.json", help="file to write"
    )
    p.add_argument("--json", action="store_true", help="print a summary as one JSON object")
    add_debug_option(p)


def run(args: argparse.Namespace) -> int:
    names = ("width", "height", "steps", "gray_images", "direction", "period_px")
    params = {name: getattr(args, name) for name in names if hasattr(args, name)}
    try:
        sequence = build_sequence(args.preset, **params)
    except InputError as exc:
        raise UsageError(f"sequence {args.preset}: {exc.problem}") from None
    write_sequence(args.output, sequence)
    summary = {"output": args.output, **sequence_summary(sequence)}
    if args.json:
        print_json(summary)
        return 0
    console = stdout_console()
    console.print(sequence_table(summary, f"pattern sequence ({summary['name']})"))
    console.print(f"wrote {args.output}")
    return 0


def sequence_table(summary: dict, title: str) -> Table:
    """A table of a :func:`~probescan.app.sequences.sequence_summary`."""
    table = Table(title=title, title_justify="left")
    table.add_column("")
    table.add_column("value", justify="right")
    table.add_row("projector size", "{}x{}".format(*summary["projector_size"]))
    table.add_row("frames", str(summary["n_frames"]))
    for direction, code in summary["directions"].items():
        parts = []
        if code["phase_steps"]:
            parts.append(f"{code['phase_steps']} steps of {code['period_px']:g} px")
        if code["gray_bits"]:
            inverse = ", with inverses" if code["inverse_frames"] else ""
            parts.append(f"{code['gray_bits']} Gray bits of {code['stripe_px']:g} px{inverse}")
        table.add_row(direction, "; ".join(parts))
    table.add_row("white / black", f"{_yes(summary['white'])} / {_yes(summary['black'])}")
    return table


def _yes(flag: bool) -> str:
    return "yes" if flag else "no"
