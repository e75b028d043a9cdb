"""``probescan trigger monitor``: watch the wireless trigger's receiver on a serial port."""

from __future__ import annotations

import argparse
import json
import sys

from probescan.app.trigger import event_to_dict, monitor_serial
from probescan.cli.common import PRESSES, SECONDS, add_debug_option, int_range


def register(subcommands: argparse._SubParsersAction) -> None:
    trigger = subcommands.add_parser("trigger", help="the wireless trigger button: monitor")
    add_debug_option(trigger)
    actions = trigger.add_subparsers(
        title="trigger commands", dest="trigger_command", metavar="ACTION", required=True
    )
    mon = actions.add_parser(
        "monitor",
        help="print one line per button press received on a serial port",
        description=(
            "Read the trigger receiver (firmware/receiver, an Arduino Uno) on a serial port and "
            "print one line per button press: the press counter and the time it arrived "
            "(time.monotonic() seconds) and the handle's id. Duplicates are dropped per "
            "handle; lost presses, restarted handles and the receiver's firmware are "
            "reported on stderr. A missing or unplugged port is "
            "reported once and retried until it comes back (or --timeout). The protocol is "
            "in docs/protocol.md."
        ),
    )
    mon.add_argument(
        "--port", required=True, metavar="PATH", help="serial device, e.g. /dev/ttyACM0"
    )
    mon.add_argument(
        "--baud",
        type=int_range(50, 4_000_000),
        default=115200,
        metavar="B",
        help="line speed (115200)",
    )
    mon.add_argument(
        "--count", type=PRESSES, metavar="N", help="exit after N presses (default: never)"
    )
    mon.add_argument(
        "--timeout",
        type=SECONDS,
        metavar="S",
        help="stop after S seconds; an error (exit 1) if --count presses have not come by then",
    )
    mon.add_argument(
        "--json",
        action="store_true",
        help="one JSON object per line: seq, handle, time, latency (s from the press to "
        "time), wall_time, source",
    )
    add_debug_option(mon)
    mon.set_defaults(run=run_monitor)


def run_monitor(args: argparse.Namespace) -> int:
    previous: list[float] = []

    def on_event(event) -> None:
        if args.json:
            line = json.dumps(event_to_dict(event), allow_nan=False)
        else:
            since = f"  +{event.time_s - previous[0]:.3f} s" if previous else ""
            line = (
                f"seq {event.seq:5d}  handle {event.handle}  time {event.time_s:.6f}{since}  "
                f"{event.wall_time}"
            )
        previous[:] = [event.time_s]
        sys.stdout.write(line + "\n")
        sys.stdout.flush()

    def on_status(message: str) -> None:
        print(f"probescan: trigger: {message}", file=sys.stderr, flush=True)

    result = monitor_serial(
        args.port,
        baud=args.baud,
        count=args.count,
        timeout_s=args.timeout,
        on_event=on_event,
        on_status=on_status,
    )
    stats = result.stats
    print(
        f"probescan: trigger: {len(result.events)} press(es) in {result.seconds:.1f} s; "
        f"dropped {stats.duplicates} duplicate(s), {stats.lost} lost, "
        f"{stats.restarts} handle restart(s), "
        f"{stats.bad_lines} bad line(s); {stats.late_copies} heard from a repeat copy only",
        file=sys.stderr,
    )
    return 0
