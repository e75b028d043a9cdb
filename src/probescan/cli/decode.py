"""``probescan decode``: one camera's captures of a sequence to projector-coordinate maps."""

from __future__ import annotations

import argparse

from rich.table import Table

from probescan.app.decode import decode_files
from probescan.cli.common import (
    add_debug_option,
    output_file,
    print_json,
    print_warnings,
    progress_on_stderr,
    stdout_console,
)


def register(subcommands: argparse._SubParsersAction) -> None:
    p = subcommands.add_parser(
        "decode",
        help="decode one camera's structured-light images to projector coordinates (maps.npz)",
        description=(
            "Decode the images one camera took of a pattern sequence to the projector column u "
            "and row v every pixel sees, with a validity mask and quality maps, written as "
            "NumPy .npz arrays u, v (float32 projector pixels, NaN where unknown or not coded), "
            "valid, modulation, intensity, shadow_contrast, bit_contrast, saturated and info "
            "(JSON). Images are taken in natural order (im2 before im10) unless --list gives "
            "them. Dark frames are errors; saturated phase frames are warnings; a capture "
            "that is not the sequence's (codes that jump between neighbouring pixels, phase "
            "frames that do not fit the phase model: noise, frames out of order) is an error "
            "with the figures. An output that is one of the inputs is refused."
        ),
    )
    p.add_argument(
        "--sequence", required=True, metavar="seq.json", help="the pattern sequence file"
    )
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--images", nargs="+", metavar="GLOB", help="the images (quote globs)")
    source.add_argument(
        "--list",
        metavar="FILE",
        help="a text file with one image per line, in capture order (relative to its folder)",
    )
    p.add_argument(
        "-o", "--output", required=True, type=output_file, metavar="maps.npz", help="file to write"
    )
    add_stripe_edges_option(p)
    p.add_argument("--json", action="store_true", help="print a summary as one JSON object")
    add_debug_option(p)
    p.set_defaults(run=run)


def add_stripe_edges_option(parser: argparse.ArgumentParser) -> None:
    """``--stripe-edges`` / ``--no-stripe-edges`` for directions coded by Gray frames alone."""
    parser.add_argument(
        "--stripe-edges",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="directions coded by Gray frames alone (OpenCV's sequence): the sub-pixel "
        "coordinate of the stripe edges each pixel lies between, not the integer stripe "
        "(default on; --no-stripe-edges gives the integer codes, as OpenCV's getProjPixel)",
    )


def run(args: argparse.Namespace) -> int:
    with progress_on_stderr() as progress:
        result = decode_files(
            args.sequence,
            args.images,
            args.output,
            list_file=args.list,
            progress=progress,
            stripe_edges=args.stripe_edges,
        )
    print_warnings(result.warnings)
    summary = result.to_dict()
    if args.json:
        print_json(summary)
        return 0
    table = Table(
        title=f"decoded ({summary['sequence_name'] or summary['sequence']})", title_justify="left"
    )
    table.add_column("")
    table.add_column("value", justify="right")
    table.add_row("images", f"{summary['n_images']}: {summary['images']}")
    table.add_row(
        "image size", "{}x{}, {}-bit".format(*summary["image_size"], summary["bit_depth"])
    )
    table.add_row("valid pixels", f"{summary['n_valid']} ({summary['valid_fraction']:.1%})")
    table.add_row("seconds", f"{summary['seconds']:.2f}")
    console = stdout_console()
    console.print(table)
    console.print(f"wrote {summary['output']}")
    return 0
