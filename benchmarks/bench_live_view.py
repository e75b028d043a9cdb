"""The operator page's live view on the virtual devices: frames per second at the page.

Serves the operator's app (``probescan serve``'s, in process) over the virtual rig's
cameras (``--cameras sim``: the hand-held probe, 1600x1200 at 15 Hz), reads the live
WebSocket as the page does for ``--seconds`` and prints the frames received per second
(both cameras' images shrunk to ``--display-width``, grey JPEG and base64 in JSON, with
the faces found for the page to draw), with the time to shrink and encode each frame, the
detections per second (faces at full resolution in both images and the tip's pose, in a
process of their own: each frame carries the newest) and the cameras' own rate for
comparison. ``--busy N`` runs N busy loops (processes spinning on the CPU) meanwhile: the
rate under load. The load average is printed before and after.

    python benchmarks/bench_live_view.py [--seconds 10] [--display-width 800] [--busy 2]
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from fastapi.testclient import TestClient

from probescan.app.operator import Operator, OperatorConfig
from probescan.app.probe_session import SIM_PERIOD_S, CameraSpec, TriggerSpec, sim_probe_views
from probescan.web.app import create_app

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "web"))
from conftest import write_virtual_probe_files  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--display-width", type=int, default=800)
    parser.add_argument("--busy", type=int, default=0, metavar="N",
                        help="busy loops running meanwhile (load on the CPU)")  # fmt: skip
    args = parser.parse_args()

    sim_probe_views()  # rendered once per process, before the clock starts
    load_before = os.getloadavg()[0]
    busy = [multiprocessing.Process(target=_spin, daemon=True) for _ in range(args.busy)]
    for p in busy:
        p.start()
    with tempfile.TemporaryDirectory() as tmp:
        rig_json, probe_json = write_virtual_probe_files(Path(tmp))
        config = OperatorConfig(Path(tmp) / "session", rig_json, probe_json,
                                CameraSpec("sim"), TriggerSpec("sim"),
                                display_width_px=args.display_width)  # fmt: skip
        operator = Operator(config)
        operator.start()
        try:
            with TestClient(create_app(operator)) as client:
                with client.websocket_connect("/ws/live") as ws:
                    first = _next_live(ws)
                    while first["pose"]["status"] == "waiting":  # the detection started
                        first = _next_live(ws)
                    t0, n, compute, sizes, detect = time.monotonic(), 0, [], [], set()
                    while time.monotonic() - t0 < args.seconds:
                        msg = _next_live(ws)
                        n += 1
                        compute.append(msg["compute_s"])
                        detect.add((msg["pose"].get("pair_seq"), msg["pose"].get("detect_s")))
                        sizes.append(len(msg["left"]) + len(msg["right"]))
                    elapsed = time.monotonic() - t0
        finally:
            operator.close()
            for p in busy:
                p.terminate()
    print(f"load average {load_before:.1f} before, {os.getloadavg()[0]:.1f} after; "
          f"{args.busy} busy loop(s) meanwhile; {os.cpu_count()} CPUs")
    print(f"live view over the WebSocket: {n / elapsed:.1f} frames/s over {elapsed:.1f} s "
          f"({n} frames after frame {first['seq']}), cameras at {1 / SIM_PERIOD_S:.0f} Hz")
    print(f"display {args.display_width} px wide; live thread per frame: "
          f"{np.mean(compute) * 1e3:.0f} ms mean, {np.percentile(compute, 95) * 1e3:.0f} ms "
          f"95th percentile; {np.mean(sizes) / 1e3:.0f} kB of base64 JPEG per frame")
    detect_s = [d for _, d in detect if d is not None]
    print(f"faces and pose (full resolution, own process): {len(detect) / elapsed:.1f} "
          f"detections/s, {np.mean(detect_s) * 1e3:.0f} ms each")


def _spin() -> None:
    while True:
        pass


def _next_live(ws) -> dict:
    while True:
        msg = ws.receive_json()
        if msg["type"] == "live":
            return msg


if __name__ == "__main__":
    main()
