"""Measure the realism figures of docs/simulator.md and write its image crops.

Run from the repository root: ``python tests/sim/realism_report.py``. It measures the
edge rise and flat-square noise of all 50 real 640x512 images and of renders (the
comparison rig framed like them, and the paper rig at full resolution), prints a
Markdown table, and writes small PNG crops into docs/images/.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import cv2
import numpy as np

from probescan.sim.boards import PAPER_BOARD, board_object, board_poses_handheld
from probescan.sim.rays import camera_ray_maps
from probescan.sim.realism import (
    REAL_640X512_BOARD,
    REAL_640X512_INK,
    edge_stats,
    flat_stats,
    real_640x512_rig,
)
from probescan.sim.render import render_stereo
from probescan.sim.rig import paper_rig

ROOT = Path(__file__).resolve().parents[2]
REAL = ROOT.parent / "shared" / "data" / "real" / "stereo-chessboard-640x512"
CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-3)


def measure(images, pattern):
    rows = []
    for im in images:
        ok, c = cv2.findChessboardCorners(im, pattern)
        if not ok:
            continue
        c = cv2.cornerSubPix(im, c, (11, 11), (-1, -1), CRITERIA).reshape(-1, 2)
        e, f = edge_stats(im, c, pattern), flat_stats(im, c, pattern)
        rows.append(
            (
                e.median_px,
                f.median_std(True),
                f.median_std(False),
                f.median_level(True),
                f.median_level(False),
            )
        )
    return len(rows), np.median(np.array(rows), axis=0)


def crop_around(im, q, half=(80, 60)):
    x, y = int(round(q[0])), int(round(q[1]))
    return im[y - half[1] : y + half[1], x - half[0] : x + half[0]]


def main() -> int:
    if not REAL.is_dir():
        print(f"{REAL} is absent", file=sys.stderr)
        return 1
    real = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in sorted(REAL.glob("*.jpg"))]
    table = [("real 640x512 (50 JPEG, quality ~96)", *measure(real, (9, 6)))]

    rig = real_640x512_rig()
    spec = REAL_640X512_BOARD
    poses = board_poses_handheld(rig, spec, 12, seed=3, distance_mm=(900.0, 1150.0))
    sims = []
    for k, T in enumerate(poses):
        obj = board_object(spec, T, ink=REAL_640X512_INK)
        left, right = render_stereo(rig, [obj], seed=k)
        sims += [left.image, right.image]
    table.append(("sim, comparison rig 640x512 (24 renders)", *measure(sims, (9, 6))))

    prig = paper_rig()
    ppose = board_poses_handheld(prig, PAPER_BOARD, 4, seed=1)
    paper = []
    for cam in prig.cameras:
        camera_ray_maps(cam.camera)  # the one-off ray maps, outside the timing
    t0 = time.perf_counter()
    for k, T in enumerate(ppose):
        left, right = render_stereo(prig, [board_object(PAPER_BOARD, T)], seed=k)
        paper += [left.image, right.image]
    dt = (time.perf_counter() - t0) / len(ppose)
    table.append(("sim, paper rig 1600x1200 (8 renders)", *measure(paper, (11, 8))))

    print(
        "| images | found | edge 10-90 % rise (px) | noise std bright (DN) | "
        "noise std dark (DN) | bright level (DN) | dark level (DN) |"
    )
    print("|---|---|---|---|---|---|---|")
    for name, n, stats in table:
        print(f"| {name} | {n} | " + " | ".join(f"{v:.2f}" for v in stats) + " |")
    print(f"\npaper rig stereo pair render (warm cache): {dt:.2f} s per pair")

    out = ROOT / "docs" / "images"
    out.mkdir(parents=True, exist_ok=True)
    ok, c = cv2.findChessboardCorners(real[0], (9, 6))
    cv2.imwrite(str(out / "real_640x512_crop.png"), crop_around(real[0], c.reshape(-1, 2)[22]))
    ok, c = cv2.findChessboardCorners(sims[0], (9, 6))
    cv2.imwrite(str(out / "sim_640x512_crop.png"), crop_around(sims[0], c.reshape(-1, 2)[22]))
    ok, c = cv2.findChessboardCorners(paper[0], (11, 8))
    cv2.imwrite(
        str(out / "sim_paper_crop.png"), crop_around(paper[0], c.reshape(-1, 2)[0], (100, 75))
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
