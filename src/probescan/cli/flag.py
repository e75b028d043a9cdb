"""``probescan flag``: the printable artwork, the flag model file, faces in an image."""

from __future__ import annotations

import argparse

from probescan.app.flag import detect_in_file, detection_to_dict, nominal_flag_model, write_overlay
from probescan.cli.common import add_debug_option, output_file, print_json, stdout_console
from probescan.io.flag import load_flag_model, save_flag_model
from probescan.io.flag_pdf import write_artwork_pdf


def register(subcommands: argparse._SubParsersAction) -> None:
    flag = subcommands.add_parser("flag", help="the probe's flag: artwork, model file, detection")
    add_debug_option(flag)
    actions = flag.add_subparsers(
        title="flag commands", dest="flag_command", metavar="ACTION", required=True
    )

    art = actions.add_parser(
        "artwork",
        help="write the printable artwork (PDF, true scale on A4)",
        description=(
            "Write the 7 faces of the flag on one A4 page at true scale: the 6 lateral faces "
            "as one strip in gluing order, the top face in its hexagon, face labels and a "
            "50 mm check bar. Print at 100 % and measure the bar."
        ),
    )
    art.add_argument("-o", "--output", required=True, type=output_file, metavar="flag.pdf")
    art.add_argument("--flag", metavar="flag.json", help="flag model (default: the nominal one)")
    add_debug_option(art)
    art.set_defaults(run=run_artwork)

    model = actions.add_parser(
        "model",
        help="write the nominal flag model (JSON: every corner of every face in the flag frame)",
    )
    model.add_argument("-o", "--output", required=True, type=output_file, metavar="flag.json")
    model.add_argument("--name", default="probescan flag", help="label stored in the file")
    model.add_argument("--json", action="store_true", help="print a summary as JSON on stdout")
    add_debug_option(model)
    model.set_defaults(run=run_model)

    det = actions.add_parser("detect", help="find the flag's faces in one image")
    det.add_argument("image", metavar="IMAGE")
    det.add_argument("--flag", metavar="flag.json", help="flag model (default: the nominal one)")
    det.add_argument(
        "--overlay", type=output_file, metavar="out.png", help="write the overlay image here"
    )
    det.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    add_debug_option(det)
    det.set_defaults(run=run_detect)


def _flag(args: argparse.Namespace):
    return load_flag_model(args.flag) if args.flag else nominal_flag_model()


def run_artwork(args: argparse.Namespace) -> int:
    flag = _flag(args)
    write_artwork_pdf(args.output, flag)
    stdout_console().print(f"wrote {args.output}: 7 faces of {flag.name!r}, A4 at true scale")
    return 0


def run_model(args: argparse.Namespace) -> int:
    flag = nominal_flag_model(name=args.name)
    save_flag_model(args.output, flag)
    summary = {
        "output": args.output,
        "name": flag.name,
        "fingerprint": flag.fingerprint,
        "faces": len(flag.faces),
        "corners_per_face": flag.layout.n_corners,
    }
    if args.json:
        print_json(summary)
    else:
        stdout_console().print(
            f"wrote {args.output}: {summary['faces']} faces x {summary['corners_per_face']} "
            f"corners, fingerprint {summary['fingerprint']}"
        )
    return 0


def run_detect(args: argparse.Namespace) -> int:
    flag = _flag(args)
    image, detections = detect_in_file(args.image, flag)
    if args.overlay:
        write_overlay(args.overlay, image, detections)
    if args.json:
        print_json({"image": args.image, "faces": [detection_to_dict(d) for d in detections]})
        return 0
    console = stdout_console()
    if not detections:
        console.print(f"{args.image}: no flag face found")
    for d in detections:
        state = "accepted" if d.accepted else f"rejected ({d.reason})"
        console.print(
            f"face {d.face_id}: {len(d.q_px)} corners, quality {d.quality:.2f}, "
            f"homography RMS {d.homography_rms_px:.3f} px, {state}"
        )
    return 0
