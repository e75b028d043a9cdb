"""``probescan probe``: the probing loop over a session, one line per press."""

from __future__ import annotations

import argparse
import json
import sys

from probescan.app.probe_session import (
    CAMERAS_HELP,
    NOT_MEASURED,
    MeasureLimits,
    ProbeAcquisition,
    load_measurer,
    open_cameras,
    open_trigger,
    parse_cameras,
    parse_trigger,
    probe_session,
)
from probescan.cli.common import PRESSES, SECONDS, add_debug_option, positive_float
from probescan.errors import InputError


def register(subcommands: argparse._SubParsersAction) -> None:
    p = subcommands.add_parser(
        "probe",
        help="probing loop: on each trigger keep the stereo pair, measure the tip, store both",
        description=(
            "Wait for the probe's button (or another trigger), keep the stereo pair taken at "
            "the press, store both frames and the acquisition in the session folder (created, "
            "or reopened and recovered after a crash), print one line per press. With --probe "
            "(probe.json) and --rig (rig.json) each pair is measured: the tip in the rig's "
            "world with its uncertainty, or why the acquisition was rejected (take it again); "
            "the tip is journalled with the acquisition (session export --csv lists it). "
            "Without them: frames only."
        ),
    )
    p.add_argument("--session", required=True, metavar="DIR", help="the session folder")
    p.add_argument("--cameras", required=True, metavar="SPEC",
                   help=CAMERAS_HELP)  # fmt: skip
    p.add_argument("--trigger", required=True, metavar="SPEC",
                   help="sim[:WORLD] | keyboard | serial:PATH")  # fmt: skip
    p.add_argument("--count", type=PRESSES, metavar="N", help="stop after N presses")
    p.add_argument("--timeout", type=SECONDS, metavar="S",
                   help="stop after S seconds without a press")  # fmt: skip
    p.add_argument("--probe", metavar="probe.json",
                   help="the tip calibration: measure each acquisition (needs --rig)")  # fmt: skip
    p.add_argument("--rig", metavar="rig.json", help="the calibrated rig (with --probe)")
    p.add_argument("--flag", metavar="flag.json",
                   help="the flag model of the calibration (default: nominal)")  # fmt: skip
    p.add_argument("--max-tip-std-mm", type=positive_float(1e3), metavar="MM",
                   default=MeasureLimits().max_tip_std_mm,
                   help="refuse a press whose own predicted tip std (3-D, the rig calibration's "
                   "shared part left out) exceeds this (default %(default)s mm); the refusal "
                   "names the faces and angles")  # fmt: skip
    p.add_argument("--json", action="store_true", help="one JSON object per line instead of text")
    add_debug_option(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    cameras = parse_cameras(args.cameras)
    trigger_spec = parse_trigger(args.trigger)
    if (args.probe is None) != (args.rig is None):
        raise InputError(
            "--probe", "measuring needs both --probe (probe.json) and --rig (rig.json)"
        )
    if args.flag is not None and args.probe is None:
        raise InputError("--flag", "a flag model is used only with --probe and --rig")
    measurer = None
    if args.probe is not None:
        limits = MeasureLimits(max_tip_std_mm=args.max_tip_std_mm)
        measurer = load_measurer(args.probe, args.rig, args.flag, limits=limits)
        if measurer.rig_uncertainty is None:
            print(f"probescan: {args.rig} holds no calibration covariance: the tips' "
                  "uncertainty leaves the rig calibration's out (calibrate-cameras "
                  "writes it)", file=sys.stderr)  # fmt: skip
    stereo = open_cameras(cameras, probe=measurer is not None)
    # the virtual operator takes a refused press again, at the point's next alternate pose
    trigger = open_trigger(trigger_spec, count=args.count, retakes=measurer is not None)

    def on_open(recovery) -> None:
        if not recovery.clean:
            print(f"probescan: recovered {args.session}: {recovery.describe()}",
                  file=sys.stderr)  # fmt: skip
        if not args.json and measurer is None:
            print(f"probescan: {NOT_MEASURED}", file=sys.stderr)

    def on_acquisition(a: ProbeAcquisition) -> None:
        if args.json:
            print(json.dumps(_line(a)), flush=True)
            return
        r = a.record
        print(f"acquisition {r.id}: trigger {a.event.seq} ({a.event.source}), {_timing(a)}, "
              f"frames {' '.join(f.path for f in r.frames)}; {_feedback(a)}",
              flush=True)  # fmt: skip

    result = probe_session(args.session, stereo, trigger, count=args.count,
                           idle_timeout_s=args.timeout, on_open=on_open,
                           on_acquisition=on_acquisition, measurer=measurer)  # fmt: skip
    n = len(result.acquisitions)
    tail = ""
    if measurer is not None:
        ok = sum(a.measured for a in result.acquisitions)
        tail = f", {ok} tip(s) measured, {n - ok} to take again"
    print(f"probescan: {n} acquisition(s) stored in {args.session}{tail}",
          file=sys.stderr)  # fmt: skip
    return 0


def _timing(a: ProbeAcquisition) -> str:
    """When the pair was taken: a free-running pair's distance from the press and skew (on
    the host's clock); a triggered pair's frame number (its stamps are on two camera
    clocks: their difference means nothing)."""
    if not a.host_clock:
        return f"pair triggered by the press (frame {a.pair.left.seq})"
    return f"pair {a.delay_s * 1e3:+.0f} ms from the press, skew {a.pair.skew_s * 1e3:.1f} ms"


def _feedback(a: ProbeAcquisition) -> str:
    """The operator's line: the tip and its uncertainty, or why to take it again."""
    o = a.outcome
    if o is None:
        return "not measured"
    if o.measurement is None:
        return f"FAILED: {o.reason}; take it again"
    m = o.measurement
    x, y, z = m.p_world
    faces = ",".join(map(str, m.face_ids))
    rig = f", rig calibration +- {m.std_rig_mm:.3f} mm" if m.std_rig_mm > 0 else ""
    tip = f"tip ({x:.3f}, {y:.3f}, {z:.3f}) mm +- {m.std_press_mm:.3f} mm{rig} (faces {faces})"
    if o.status == "ok":
        return tip
    return f"REJECTED: {o.reason}; {tip}; take it again"


def _line(a: ProbeAcquisition) -> dict:
    r = a.record
    return {
        "acquisition": r.id,
        "trigger_seq": a.event.seq,
        "time": a.event.time_s,
        "source": a.event.source,
        "delay_s": a.delay_s if a.host_clock else None,
        "skew_s": a.pair.skew_s if a.host_clock else None,
        "frames": [f.path for f in r.frames],
        "measured": a.measured,
        **_measurement(a),
    }


def _measurement(a: ProbeAcquisition) -> dict:
    o = a.outcome
    if o is None:
        return {"note": NOT_MEASURED}
    out: dict = {"status": o.status, "reason": o.reason, "point_id": a.point_id}
    if o.measurement is not None:
        m = o.measurement
        out.update(
            p_world_mm=[float(v) for v in m.p_world],
            std_mm=m.std_mm,
            std_press_mm=m.std_press_mm,
            std_rig_mm=m.std_rig_mm,
            cov_mm2=[[float(v) for v in row] for row in m.cov],
            faces=list(m.face_ids),
        )
    return out
