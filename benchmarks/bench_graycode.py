"""Binary Gray code, decode + match + triangulate: probescan against OpenCV as the peer.

opencv-statue-front (2 cameras x 44 JPEG, 1920x1280, OpenCV's Gray code for 1280x800),
the images already in memory (reading is not timed), the rig imported from the data
set's ``calibrationParameters.yml`` (which does not fit the images well: both pipelines
inherit its 7.5-8 px of epipolar error; the comparison is of the same work on the same
numbers). Three pipelines:

- **OpenCV**, as its structured-light module offers it per pixel: the shadow mask
  ``white - black > 40`` (``GrayCodePattern``'s ``blackThreshold``), then
  ``GrayCodePattern.getProjPixel`` for every pixel inside it in both cameras (its
  ``whiteThreshold`` 5), each code's pixels averaged to a centroid (numpy), the codes seen
  by both cameras matched, ``cv2.undistortPoints`` and ``cv2.triangulatePoints``.
- **probescan codes**: ``decode(..., stripe_edges=False)`` of both cameras, then
  ``reconstruct`` (code centroids, the optimal triangulation, the filters).
- **probescan stripe edges**: ``decode(..., stripe_edges=True)`` (sub-pixel stripe edges)
  then ``reconstruct`` (two-direction matching of the sub-pixel maps).

One run each (OpenCV's per-pixel loop takes about a minute); the seconds, the points and
the ratios to OpenCV's time are printed side by side, with the local-plane noise of each
cloud (``local_noise(k=24, degree=1)``, median over 50,000 points).

    python benchmarks/bench_graycode.py [--data DIR] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
import warnings
from pathlib import Path

import cv2
import numpy as np

from probescan.io.opencv_yaml import import_opencv
from probescan.structured_light.cloud import local_noise
from probescan.structured_light.decode import decode
from probescan.structured_light.presets import opencv_graycode
from probescan.structured_light.reconstruct import reconstruct

DEFAULT_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real"
WIDTH, HEIGHT = 1280, 800
SEQUENCE = opencv_graycode(WIDTH, HEIGHT)
BLACK_THRESHOLD = 40  # GrayCodePattern's defaults
WHITE_THRESHOLD = 5


def _read(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise SystemExit(f"cannot read {path}")
    return image


def opencv_pipeline(cams: list[list[np.ndarray]], rig) -> tuple[np.ndarray, dict[str, float]]:
    """OpenCV's per-pixel decoding, centroids, undistortion and triangulatePoints."""
    seconds = {}
    start = time.perf_counter()
    graycode = cv2.structured_light.GrayCodePattern.create(WIDTH, HEIGHT)
    graycode.setBlackThreshold(BLACK_THRESHOLD)
    graycode.setWhiteThreshold(WHITE_THRESHOLD)
    centroids = []
    for images in cams:
        patterns, white, black = images[:42], images[42], images[43]
        shadow = cv2.subtract(white, black) > BLACK_THRESHOLD
        rows, cols = np.nonzero(shadow)
        codes = np.full(rows.size, -1, np.int64)
        for i, (row, col) in enumerate(zip(rows.tolist(), cols.tolist(), strict=True)):
            error, (x, y) = graycode.getProjPixel(patterns, col, row)
            if not error and x < WIDTH and y < HEIGHT:
                codes[i] = y * WIDTH + x
        ok = codes >= 0
        code, x, y = codes[ok], cols[ok].astype(float), rows[ok].astype(float)
        count = np.bincount(code, minlength=WIDTH * HEIGHT)
        with np.errstate(invalid="ignore", divide="ignore"):
            cx = np.bincount(code, x, WIDTH * HEIGHT) / count
            cy = np.bincount(code, y, WIDTH * HEIGHT) / count
        centroids.append((count, cx, cy))
    seconds["decode"] = time.perf_counter() - start
    start = time.perf_counter()
    (nl, xl, yl), (nr, xr, yr) = centroids
    both = np.flatnonzero((nl > 0) & (nr > 0))
    q = []
    for cam, x, y in ((rig.left, xl, yl), (rig.right, xr, yr)):
        points = np.stack([x[both], y[both]], axis=1).reshape(-1, 1, 2)
        q.append(cv2.undistortPoints(points, cam.K, cam.dist, P=cam.K).reshape(-1, 2).T)
    seconds["match"] = time.perf_counter() - start
    start = time.perf_counter()
    T = rig.T_right_left
    P1 = rig.left.K @ np.hstack([np.eye(3), np.zeros((3, 1))])
    P2 = rig.right.K @ np.hstack([T.R, T.t.reshape(3, 1)])
    h = cv2.triangulatePoints(P1, P2, q[0], q[1])
    p = (h[:3] / h[3]).T
    seconds["triangulate"] = time.perf_counter() - start
    return p, seconds


def probescan_pipeline(cams, rig, stripe_edges: bool):
    """probescan's decode of both cameras then reconstruct; the cloud and the seconds."""
    start = time.perf_counter()
    maps = [decode(images, SEQUENCE, stripe_edges=stripe_edges) for images in cams]
    decode_s = time.perf_counter() - start
    with warnings.catch_warnings():  # the calibration's warning: known for this data set
        warnings.simplefilter("ignore")
        result = reconstruct(*maps, rig)
    t = result.timings_s
    seconds = {
        "decode": decode_s,
        "match": t.get("smoothing", 0.0) + t["matching"] + t["epipolar"],
        "triangulate": t["triangulating"],
        "filter": t["filtering"],
    }
    return result, seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="the real-data folder")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    folder = args.data / "opencv-statue-front"
    cams = [[_read(folder / f"pattern_cam{c}_im{i}.jpg") for i in range(1, 45)] for c in (1, 2)]
    rig = import_opencv([folder / "calibrationParameters.yml"]).rig

    rows = {}
    p, seconds = opencv_pipeline(cams, rig)
    finite = p[np.all(np.isfinite(p), axis=1) & (p[:, 2] > 0)]
    rows["opencv"] = {"points": int(finite.shape[0]), "seconds": seconds, "cloud": finite}
    for name, edges in (("probescan_codes", False), ("probescan_stripe_edges", True)):
        result, seconds = probescan_pipeline(cams, rig, edges)
        rows[name] = {
            "points": len(result.cloud),
            "seconds": seconds,
            "cloud": result.cloud.p,
            "median_epipolar_px": result.median_epipolar_px,
            "mode": result.mode,
        }
    total_opencv = sum(rows["opencv"]["seconds"].values())
    for row in rows.values():
        row["total_s"] = sum(row["seconds"].values())
        row["ratio_to_opencv"] = row["total_s"] / total_opencv
        noise = local_noise(row.pop("cloud"), k=24, degree=1, sample=50_000)
        row["local_plane_noise_mm"] = noise.median_mm
    summary = {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "opencv": cv2.__version__,
        "numpy": np.__version__,
        "image_size": list(cams[0][0].shape[::-1]),
        "pipelines": rows,
    }
    if args.json:
        print(json.dumps(summary, indent=2))
        return
    print(f"opencv-statue-front, 2 x 44 images {summary['image_size']}, {summary['machine']}")
    print(f"{'':24}{'decode s':>10}{'match s':>10}{'triang. s':>10}{'total s':>10}"
          f"{'x OpenCV':>10}{'points':>10}{'noise mm':>10}")  # fmt: skip
    for name, row in rows.items():
        s = row["seconds"]
        print(f"{name:24}{s['decode']:10.2f}{s['match']:10.2f}{s['triangulate']:10.2f}"
              f"{row['total_s']:10.2f}{row['ratio_to_opencv']:10.3f}{row['points']:10d}"
              f"{row['local_plane_noise_mm']:10.4f}")  # fmt: skip


if __name__ == "__main__":
    main()
