"""``probescan probe``: the probing loop over a session, one line per press."""

from __future__ import annotations

import argparse
import json
import sys

from probescan.app.probe_session import (
    NOT_MEASURED,
    ProbeAcquisition,
    open_cameras,
    open_trigger,
    parse_cameras,
    parse_trigger,
    probe_session,
)
from probescan.cli.common import add_debug_option


def register(subcommands: argparse._SubParsersAction) -> None:
    p = subcommands.add_parser(
        "probe",
        help="probing loop: on each trigger keep the stereo pair and store it in a session",
        description=(
            "Wait for the probe's button (or another trigger), keep the stereo pair taken at "
            "the press, store both frames and the acquisition in the session folder (created, "
            "or reopened and recovered after a crash), print one line per press. Until the "
            "probe calibration exists the tip is not measured: frames only."
        ),
    )
    p.add_argument("--session", required=True, metavar="DIR", help="the session folder")
    p.add_argument("--cameras", required=True, metavar="SPEC",
                   help="sim | opencv:IDX,IDX | genicam:CTI_FILE")  # fmt: skip
    p.add_argument("--trigger", required=True, metavar="SPEC", help="sim | keyboard | serial:PATH")
    p.add_argument("--count", type=_positive_int, metavar="N", help="stop after N presses")
    p.add_argument("--timeout", type=float, metavar="S",
                   help="stop after S seconds without a press")  # fmt: skip
    p.add_argument("--json", action="store_true", help="one JSON object per line instead of text")
    add_debug_option(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    cameras = parse_cameras(args.cameras)
    trigger_spec = parse_trigger(args.trigger)
    stereo = open_cameras(cameras)
    trigger = open_trigger(trigger_spec, count=args.count)

    def on_open(recovery) -> None:
        if not recovery.clean:
            print(f"probescan: recovered {args.session}: {len(recovery.removed_temporaries)} "
                  f"interrupted write(s) removed, {len(recovery.orphan_frames)} uncommitted "
                  "frame(s) moved to orphans/", file=sys.stderr)  # fmt: skip
        if not args.json:
            print(f"probescan: {NOT_MEASURED}", file=sys.stderr)

    def on_acquisition(a: ProbeAcquisition) -> None:
        if args.json:
            print(json.dumps(_line(a)), flush=True)
            return
        r = a.record
        print(f"acquisition {r.id}: trigger {a.event.seq} ({a.event.source}), pair "
              f"{a.delay_s * 1e3:+.0f} ms from the press, skew {a.pair.skew_s * 1e3:.1f} ms, "
              f"frames {' '.join(f.path for f in r.frames)}; not measured", flush=True)  # fmt: skip

    result = probe_session(args.session, stereo, trigger, count=args.count,
                           idle_timeout_s=args.timeout, on_open=on_open,
                           on_acquisition=on_acquisition)  # fmt: skip
    print(f"probescan: {len(result.acquisitions)} acquisition(s) stored in {args.session}",
          file=sys.stderr)  # fmt: skip
    return 0


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive whole number")
    return n


def _line(a: ProbeAcquisition) -> dict:
    r = a.record
    return {
        "acquisition": r.id,
        "trigger_seq": a.event.seq,
        "time": a.event.time_s,
        "source": a.event.source,
        "delay_s": a.delay_s,
        "skew_s": a.pair.skew_s,
        "frames": [f.path for f in r.frames],
        "measured": a.measured,
        "note": NOT_MEASURED,
    }
