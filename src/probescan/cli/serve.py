"""``probescan serve``: the operator's page (live view, presses, points) on a local web server."""

from __future__ import annotations

import argparse
import ipaddress
import os
import secrets
import socket
import sys
from pathlib import Path

from probescan.app.operator import DISPLAY_WIDTH_PX, MAX_TIP_STD_MM, Operator, OperatorConfig
from probescan.app.probe_session import CAMERAS_HELP, parse_cameras, parse_trigger
from probescan.app.scan import parse_projector
from probescan.cli.common import BINNING, add_debug_option, int_range, positive_float
from probescan.errors import HardwareError, InputError

TOKEN_ENV = "PROBESCAN_TOKEN"

PORT = int_range(0, 65535)


def register(subcommands: argparse._SubParsersAction) -> None:
    p = subcommands.add_parser(
        "serve",
        help="the operator's page: live view, presses, the session's points, in a browser",
        description=(
            "Serve the operator's page on a local web server: both cameras' live images with "
            "the flag's faces drawn, each press accepted (the point and its uncertainty) or "
            "rejected and why, the session's points (delete, restore, undo, journalled; CSV "
            "and PLY export), the calibration in use, a 3-D view; with --projector, scans "
            "started from the page (kept in the session's scan_runs/), their cloud in the "
            "3-D view and the points' deviations from it. A REST API (described at "
            "/openapi.json) and a WebSocket (/ws/live). Bound to 127.0.0.1 by default; any "
            f"other address needs a token (--token or ${TOKEN_ENV}; made up and printed when "
            "neither is given). With --trigger sim the page's button is the only one."
        ),
    )
    p.add_argument("--session", required=True, metavar="DIR", help="the session folder")
    p.add_argument("--rig", required=True, metavar="rig.json", help="the calibrated rig")
    p.add_argument("--probe", required=True, metavar="probe.json", help="the tip calibration")
    p.add_argument("--cameras", required=True, metavar="SPEC",
                   help=CAMERAS_HELP)  # fmt: skip
    p.add_argument("--trigger", required=True, metavar="SPEC",
                   help="sim (the page's button only) | keyboard | serial:PATH")  # fmt: skip
    p.add_argument("--flag", metavar="flag.json", help="the flag model (default: nominal)")
    p.add_argument("--plan", metavar="plan.yaml",
                   help="an inspection plan: its features probed in order, each with its "
                        "live fit and form error")  # fmt: skip
    p.add_argument("--projector", metavar="SPEC",
                   help="sim[:WORLD] | sdl:DISPLAY: the page's scans (as 'probescan scan' "
                        "does them; none without it)")  # fmt: skip
    p.add_argument("--scan-binning", type=BINNING, metavar="B",
                   help="the cameras' binning in scans (the rig is binned to match; default "
                        "the virtual world's scan binning, else 1)")  # fmt: skip
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=PORT, default=8000,
                   help="port (default 8000; 0: a free one, printed)")  # fmt: skip
    p.add_argument("--token", help=f"the token every request needs (default ${TOKEN_ENV})")
    p.add_argument("--max-tip-std-mm", type=positive_float(1e3), metavar="MM",
                   default=MAX_TIP_STD_MM,
                   help="reject a press whose tip's own predicted std (3-D, the rig "
                        "calibration's shared part left out) is larger (default "
                        f"{MAX_TIP_STD_MM:g})")  # fmt: skip
    p.add_argument("--display-width", type=int_range(64, 8192), default=DISPLAY_WIDTH_PX,
                   metavar="PX",
                   help=f"live images' width (default {DISPLAY_WIDTH_PX})")  # fmt: skip
    add_debug_option(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import uvicorn

    from probescan.web.app import create_app

    token = args.token or os.environ.get(TOKEN_ENV) or None
    if not _loopback(args.host) and token is None:
        token = secrets.token_urlsafe(24)
    config = OperatorConfig(
        session_dir=Path(args.session),
        rig_json=Path(args.rig),
        probe_json=Path(args.probe),
        cameras=parse_cameras(args.cameras),
        trigger=parse_trigger(args.trigger),
        flag_json=None if args.flag is None else Path(args.flag),
        max_tip_std_mm=args.max_tip_std_mm,
        display_width_px=args.display_width,
        plan_yaml=None if args.plan is None else Path(args.plan),
        projector=None if args.projector is None else parse_projector(args.projector),
        scan_binning=args.scan_binning,
    )
    sock = _bind(args.host, args.port)
    try:
        operator = Operator(config)
        try:
            operator.start()
            host, port = sock.getsockname()[:2]
            shown = f"[{host}]" if ":" in host else host
            query = f"?token={token}" if token is not None else ""
            print(f"probescan: serving http://{shown}:{port}/{query} (Ctrl-C stops)",
                  file=sys.stderr, flush=True)  # fmt: skip
            hosts = None if token is not None else [host, "localhost", "127.0.0.1", "::1"]
            app = create_app(operator, token=token, hosts=hosts)
            config = uvicorn.Config(app, log_level="warning", ws="websockets-sansio")
            try:
                uvicorn.Server(config).run(sockets=[sock])
            except KeyboardInterrupt:  # Ctrl-C: the server has shut down, as asked
                pass
        finally:
            operator.close()
    finally:
        sock.close()
    print(f"probescan: stopped; the session is in {args.session}", file=sys.stderr)
    return 0


def _loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _bind(host: str, port: int) -> socket.socket:
    """A listening socket on ``host:port`` (port 0: a free one), or one error line."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise InputError("--host", f"{host!r} is not an address here ({exc.strerror})") from None
    family, kind, proto, _, address = infos[0]
    sock = socket.socket(family, kind, proto)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind(address)
        sock.listen(64)
    except OSError as exc:
        sock.close()
        raise HardwareError(f"--port: cannot listen on {host}:{port} ({exc.strerror})") from None
    return sock
