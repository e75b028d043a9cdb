"""Reconstruction speed: decoding, matching and triangulating, on real and simulated scans.

slmaster-binocular (2 x 19 PNG, 1280x1024, vertical fringes: one-direction matching),
rig from caliInfo.yml, sequence ``complementary_graycode(12, 7, vertical, 1280)``:
decoding both cameras, then :func:`reconstruct` with its own timings (matching, the
epipolar check, triangulating, filtering), the point count and the noise.

The paper's rig at full size (two 1600x1200 cameras, 1024x768 projector): a tilted plane
at 700 mm whose (u, v) maps are computed from the projector's model (noise 0.02
projector px), reconstructed from those maps (smoothing, matching in two directions,
triangulating, filtering: no decoding); and the same scan as images (the scanner's
sequence for the rig, ``app.scan.default_sequence``: 16 steps, 8 px period, 50 frames per
camera, 8-bit with 1 grey level of noise) decoded then reconstructed. A "full
two-direction reconstruct of a 1600x1200 scan" is the second, images in, cloud
out (what ``probescan reconstruct`` does, less reading the files and writing the PLY);
the first is its reconstruction part alone.

Peer, in the same run: OpenCV's triangulation of the same 1.9 million pixel pairs
(``cv2.undistortPoints`` of both cameras, ``cv2.triangulatePoints`` with the two
projection matrices, division by w) against ``triangulate_pixels(method="optimal")`` (which also
corrects each pair onto its epipolar constraint), with the ratio of their times.

Images and maps are in memory; reading files and writing the PLY are not timed. The
first reconstruction with a rig builds and caches each camera's per-pixel ray grid
(``cold``); a scanner keeps its rig, so the repeated runs (``warm``, best of
``--repeat``) are the steady state. Peak memory: tracemalloc's peak over a warm run
(numpy's allocations) and the growth of the process's maximum resident set.

SLMaster's ``bound``: why rectified left samples find no match (docs/reconstruction.md,
"Figures on the real captures"). ``--incidence-bias`` runs only the sphere's radial bias
against incidence, from exact maps to images (``--rendered``: also rendered scans; docs/
reconstruction.md, "The incidence bias").

    python benchmarks/bench_reconstruct.py [--data DIR] [--repeat N] [--workers 1 2] [--json]
    python benchmarks/bench_reconstruct.py --incidence-bias [--rendered] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import time
import tracemalloc
from pathlib import Path

import cv2
import numpy as np

from probescan.app.scan import default_sequence
from probescan.camera.stereo import triangulate_pixels
from probescan.io.opencv_yaml import import_opencv
from probescan.sim.rig import paper_rig
from probescan.structured_light.cloud import local_noise
from probescan.structured_light.decode import DecodedMaps, decode
from probescan.structured_light.one_direction import _Runs
from probescan.structured_light.patterns import frame_intensity
from probescan.structured_light.presets import complementary_graycode
from probescan.structured_light.reconstruct import reconstruct
from probescan.structured_light.rectification import _rectified, _resample

DEFAULT_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real"
SLMASTER = complementary_graycode(steps=12, gray_images=7, direction="vertical", width=1280)
NORMAL = np.array([0.1, -0.05, -1.0]) / np.linalg.norm([0.1, -0.05, -1.0])
POINT = np.array([0.0, 0.0, 700.0])


def _maxrss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def _load() -> float:
    return os.getloadavg()[0]


def _timed_reconstruct(
    left: DecodedMaps, right: DecodedMaps, rig, repeat: int, workers: int | None = None
) -> dict:
    """Cold run, then the best of ``repeat`` warm runs (by total), with the peak memory,
    on ``workers`` threads (the default where None)."""
    t0 = time.perf_counter()
    result = reconstruct(left, right, rig, workers=workers)
    cold = time.perf_counter() - t0
    rss0 = _maxrss_mib()
    tracemalloc.start()
    reconstruct(left, right, rig, workers=workers)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    runs = []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        result = reconstruct(left, right, rig, workers=workers)
        runs.append((time.perf_counter() - t0, dict(result.timings_s), time.process_time() - c0))
    total, steps, cpu = min(runs, key=lambda r: r[0])
    return {
        "cold_s": cold,
        "warm_s": total,
        "warm_cpu_s": cpu,
        "warm_steps_s": steps,
        "warm_runs_s": [r[0] for r in runs],
        "peak_traced_mib": peak / 2**20,
        "maxrss_growth_mib": _maxrss_mib() - rss0,
        "result": result,
    }


def bench_slmaster(folder: Path, repeat: int) -> dict:
    rig = import_opencv([folder / "caliInfo.yml"]).rig
    cams = {c: [cv2.imread(str(folder / c / f"{i:02d}.png"), 0) for i in range(19)] for c in "LR"}
    decode_runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        maps = [decode(cams[c], SLMASTER) for c in "LR"]
        decode_runs.append(time.perf_counter() - t0)
    timed = _timed_reconstruct(maps[0], maps[1], rig, repeat)
    result = timed.pop("result")
    z = result.cloud.p[:, 2]
    noise = local_noise(result.cloud.p, k=24, radius_mm=2.0, degree=2, sample=100_000)
    plane = local_noise(result.cloud.p, k=24, radius_mm=2.0, degree=1, sample=100_000)
    return {
        "decode_s": min(decode_runs),
        **timed,
        "mode": result.mode,
        "n_matches": result.n_matches,
        "n_points": len(result.cloud),
        "n_points_z_500_620": int(np.count_nonzero((z > 500) & (z < 620))),
        "z_range_mm": [float(z.min()), float(z.max())],
        "removed": result.removed,
        "median_epipolar_px": result.median_epipolar_px,
        "noise_quadric_median_mm": noise.median_mm,
        "noise_quadric_rms_mm": noise.rms_mm,
        "noise_plane_median_mm": plane.median_mm,
        "noise_row_second_difference_mm": _row_noise_mm(result.cloud),
        "bound": slmaster_bound(maps[0], maps[1], rig),
    }


def slmaster_bound(left: DecodedMaps, right: DecodedMaps, rig) -> dict:
    """Why rectified left samples find no match (docs/reconstruction.md, the 400,000 bound).

    On the matcher's own rectified maps and runs: each left sample's value is looked up
    among the right runs of its row; ``held`` counts the runs whose range holds it
    (``held_slack``: allowing one more sample step beyond each end).
    """
    rect, sampler_left, sampler_right = _rectified(rig)
    L = _resample(left.u.astype(np.float64), left.valid, sampler_left, 4.0)
    R = _resample(right.u.astype(np.float64), right.valid, sampler_right, 4.0)
    index = np.flatnonzero(np.isfinite(L.ravel()))
    row, col = np.divmod(index, L.shape[1])
    value = L.ravel()[index]
    runs = _Runs(R, 4.0, 3)
    x_right = runs.crossing(row, value)
    x_self = _Runs(L, 4.0, 3).crossing(row, value)
    matched = np.isfinite(x_right) & (np.abs(x_self - col) <= 1.0)
    order = np.argsort(runs.row, kind="stable")
    run_row, lo, hi = runs.row[order], runs.lo[order], runs.hi[order]
    step_lo = runs.vals[np.minimum(runs.first + 1, runs.end - 1)][order] - lo
    step_hi = hi - runs.vals[np.maximum(runs.end - 2, runs.first)][order]
    first = np.searchsorted(run_row, row, "left")
    stop = np.searchsorted(run_row, row, "right")
    held = np.zeros(index.size, np.int64)
    held_slack = np.zeros(index.size, np.int64)
    for k in range(int((stop - first).max(initial=0))):
        j = np.minimum(first + k, max(run_row.size - 1, 0))
        live = first + k < stop
        held += live & (lo[j] <= value) & (value <= hi[j])
        held_slack += live & (lo[j] - step_lo[j] <= value) & (value <= hi[j] + step_hi[j])
    unmatched = ~matched
    strong = 5.0  # grey levels
    return {
        "rectified_left_samples": int(index.size),
        "matched": int(np.count_nonzero(matched)),
        "unmatched_held_by_no_right_run": int(np.count_nonzero(unmatched & (held == 0))),
        "unmatched_held_by_no_right_run_with_slack": int(
            np.count_nonzero(unmatched & (held_slack == 0))
        ),
        "unmatched_held_by_one_right_run": int(np.count_nonzero(unmatched & (held == 1))),
        "unmatched_held_by_several_right_runs": int(np.count_nonzero(unmatched & (held >= 2))),
        "undecoded_left_pixels_modulation_above_5": int(
            np.count_nonzero(~left.valid & (left.modulation > strong))
        ),
        "undecoded_right_pixels_modulation_above_5": int(
            np.count_nonzero(~right.valid & (right.modulation > strong))
        ),
    }


def _row_noise_mm(cloud) -> float:
    """The SLMaster README's measure: robust second differences of Z along grid rows."""
    rows, cols = cloud.grid_shape
    z = np.full(rows * cols, np.nan)
    z[cloud.grid_index] = cloud.p[:, 2]
    z = z.reshape(rows, cols)
    second = (z[:, 2:] - 2 * z[:, 1:-1] + z[:, :-2]).ravel()
    second = second[np.isfinite(second) & (np.abs(second) < 1.0)]
    return float(1.4826 * np.median(np.abs(second - np.median(second))) / np.sqrt(6.0))


def plane_maps(sim, noise_px: float, seed: int = 0) -> tuple[list[DecodedMaps], list]:
    """(u, v) maps of both cameras seeing the plane, and the projector coordinates."""
    rng = np.random.default_rng(seed)
    maps, coords = [], []
    for cam in (sim.left, sim.right):
        w, h = cam.camera.image_size
        ys, xs = np.mgrid[0:h, 0:w].astype(float)
        rays = cam.camera.unproject(np.stack([xs.ravel(), ys.ravel()], 1)) @ cam.T_world_cam.R.T
        o = cam.T_world_cam.t
        p = o + (((POINT - o) @ NORMAL) / (rays @ NORMAL))[:, None] * rays
        uv = sim.projector.camera.project(sim.T_world_proj.inverse().apply(p))
        pw, ph = sim.projector.camera.image_size
        valid = (uv[:, 0] > -0.5) & (uv[:, 0] < pw - 0.5) & (uv[:, 1] > -0.5)
        valid = (valid & (uv[:, 1] < ph - 0.5)).reshape(h, w)
        coords.append((uv[:, 0].reshape(h, w), uv[:, 1].reshape(h, w), valid))
        noisy = uv + noise_px * rng.standard_normal(uv.shape)
        u = np.where(valid, noisy[:, 0].reshape(h, w), np.nan).astype(np.float32)
        v = np.where(valid, noisy[:, 1].reshape(h, w), np.nan).astype(np.float32)
        level = np.full((h, w), 100.0, np.float32)
        maps.append(DecodedMaps(u, v, valid, level, level, level, level, np.zeros((h, w), bool)))
    return maps, coords


def scan_images(coords, sequence, seed: int = 1) -> list[list[np.ndarray]]:
    """8-bit images of the sequence on the plane: 20 + 200 I, 1 grey level of noise."""
    rng = np.random.default_rng(seed)
    cams = []
    for u, v, valid in coords:
        images = []
        for frame in sequence.frames:
            level = 20.0 + 200.0 * frame_intensity(frame, u, v) + rng.normal(0, 1.0, u.shape)
            level[~valid] = 3.0
            images.append(np.clip(np.rint(level), 0, 255).astype(np.uint8))
        cams.append(images)
    return cams


def bench_paper_rig(repeat: int, workers: list[int]) -> dict:
    sim = paper_rig()
    (left, right), coords = plane_maps(sim, noise_px=0.02)
    out: dict = {"maps": {}, "scan": {}}
    for k in workers:
        timed = _timed_reconstruct(left, right, sim.stereo, repeat, workers=k)
        result = timed.pop("result")
        error = (result.cloud.p - POINT) @ NORMAL
        out["maps"][k] = {
            **timed,
            "n_points": len(result.cloud),
            "median_epipolar_px": result.median_epipolar_px,
            "plane_rms_mm": float(np.sqrt(np.mean(error**2))),
        }
    out["triangulation_peer"] = bench_triangulation(sim, coords, repeat)
    sequence = default_sequence(sim)
    cams = scan_images(coords, sequence)
    for k in workers:
        runs = []
        for _ in range(repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            maps = [decode(images, sequence) for images in cams]
            t1 = time.perf_counter()
            result = reconstruct(maps[0], maps[1], sim.stereo, workers=k)
            t2 = time.perf_counter()
            runs.append((t2 - t0, t1 - t0, dict(result.timings_s), time.process_time() - c0))
        total, decode_s, steps, cpu = min(runs, key=lambda r: r[0])
        error = (result.cloud.p - POINT) @ NORMAL
        out["scan"][k] = {
            "frames_per_camera": len(sequence.frames),
            "total_s": total,
            "cpu_s": cpu,
            "decode_s": decode_s,
            "steps_s": steps,
            "runs_s": [r[0] for r in runs],
            "n_points": len(result.cloud),
            "plane_rms_mm": float(np.sqrt(np.mean(error**2))),
        }
    return out


def bench_triangulation(sim, coords, repeat: int) -> dict:
    """Ours against OpenCV's triangulation of every pixel pair of the plane."""
    rig = sim.stereo
    (ul, vl, okl), _ = coords
    h, w = ul.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    q_left = np.stack([xs[okl], ys[okl]], axis=1)
    rays = rig.left.unproject(q_left)  # on z = 1 of the left camera's frame
    depth = (POINT @ NORMAL) / (rays @ NORMAL)  # onto the plane
    p = rays * depth[:, None]
    q_right = rig.right.project(rig.T_right_left.apply(p))
    inside = (q_right[:, 0] >= 0) & (q_right[:, 0] <= w - 1) & (q_right[:, 1] >= 0)
    inside &= q_right[:, 1] <= h - 1
    q_left, q_right, p = q_left[inside], q_right[inside], p[inside]
    P1 = np.hstack([np.eye(3), np.zeros((3, 1))])
    P2 = np.hstack([rig.T_right_left.R, rig.T_right_left.t.reshape(3, 1)])

    def opencv() -> np.ndarray:
        xl = cv2.undistortPoints(q_left.reshape(-1, 1, 2), rig.left.K, rig.left.dist)
        xr = cv2.undistortPoints(q_right.reshape(-1, 1, 2), rig.right.K, rig.right.dist)
        X = cv2.triangulatePoints(P1, P2, xl.reshape(-1, 2).T, xr.reshape(-1, 2).T)
        return (X[:3] / X[3]).T

    def ours() -> np.ndarray:
        return triangulate_pixels(rig, q_left, q_right, method="optimal").p

    ours()  # the ray grids, built once per camera model
    times = {}
    errors = {}
    for name, fn in (("opencv", opencv), ("probescan", ours)):
        runs = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            got = fn()
            runs.append(time.perf_counter() - t0)
        times[name] = min(runs)
        errors[name] = float(np.nanmax(np.linalg.norm(got - p, axis=1)))
    return {
        "n_pairs": int(len(p)),
        "opencv_s": times["opencv"],
        "probescan_s": times["probescan"],
        "ratio": times["opencv"] / times["probescan"],
        "max_error_mm": errors,
    }


INCIDENCE_BANDS_DEG = (0, 30, 45, 60, 70, 75, 80, 90)


def _sphere_views(sim, centre: np.ndarray, radius: float) -> list[tuple]:
    """Per camera: exact (u, v) of every pixel seeing the lit sphere, the mask, and the
    cosine of the projector light's incidence there (Lambertian shading)."""
    o_p = sim.T_world_proj.t
    views = []
    for cam in (sim.left, sim.right):
        w, h = cam.camera.image_size
        ys, xs = np.mgrid[0:h, 0:w].astype(float)
        d = cam.camera.unproject(np.stack([xs.ravel(), ys.ravel()], 1)) @ cam.T_world_cam.R.T
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        oc = cam.T_world_cam.t - centre
        b = d @ oc
        disc = b * b - (oc @ oc - radius**2)
        p = cam.T_world_cam.t + (-b - np.sqrt(np.maximum(disc, 0.0)))[:, None] * d
        n = (p - centre) / radius
        light = o_p - p
        light /= np.linalg.norm(light, axis=1, keepdims=True)
        shade = np.einsum("ij,ij->i", n, light)
        uv = sim.projector.camera.project(sim.T_world_proj.inverse().apply(p))
        pw, ph = sim.projector.camera.image_size
        valid = (disc > 0) & (shade > 0) & (uv[:, 0] > -0.5) & (uv[:, 0] < pw - 0.5)
        valid &= (uv[:, 1] > -0.5) & (uv[:, 1] < ph - 0.5)
        views.append(
            (uv[:, 0].reshape(h, w), uv[:, 1].reshape(h, w), valid.reshape(h, w),
             np.clip(shade, 0.0, 1.0).reshape(h, w))
        )  # fmt: skip
    return views


def _sphere_images(views, sequence, blur_px: float, shaded: bool) -> list[list[np.ndarray]]:
    """Noiseless 8-bit images sampled at the pixel centres, optionally shaded and blurred."""
    cams = []
    for u, v, valid, shade in views:
        images = []
        for frame in sequence.frames:
            k = shade if shaded else 1.0
            level = 20.0 + 200.0 * k * frame_intensity(frame, np.where(valid, u, 0.0),
                                                       np.where(valid, v, 0.0))  # fmt: skip
            level[~valid] = 3.0
            if blur_px:
                level = cv2.GaussianBlur(level, (0, 0), blur_px)
            images.append(np.clip(np.rint(level), 0, 255).astype(np.uint8))
        cams.append(images)
    return cams


def _radial_bias_um(sim, result, centre: np.ndarray, radius: float) -> list[float | None]:
    """Mean signed radial error (um) of the cloud over bands of the left camera's incidence."""
    T = sim.left.T_world_cam
    p = T.apply(result.cloud.p)
    out = p - centre
    r = np.linalg.norm(out, axis=1)
    ray = p - T.t
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    incidence = np.degrees(np.arccos(np.clip(-np.einsum("ij,ij->i", out / r[:, None], ray), -1, 1)))
    band = np.digitize(incidence, INCIDENCE_BANDS_DEG) - 1
    return [
        float(np.mean(r[band == i] - radius) * 1000) if np.count_nonzero(band == i) > 50 else None
        for i in range(len(INCIDENCE_BANDS_DEG) - 1)
    ]


def bench_incidence_bias(rendered: bool) -> list[dict]:
    """The sphere's radial bias against incidence, from exact maps to rendered images
    (docs/reconstruction.md, "The incidence bias")."""
    from probescan.app.scan import sim_object
    from probescan.sim.scan import render_scan

    sim = paper_rig()
    truth = sim_object("sphere", sim).truth
    centre, radius = truth.centre_world, truth.radius_mm
    views = _sphere_views(sim, centre, radius)
    sequence = default_sequence(sim)
    # the renderer's camera blur: PSF, the pixel's box, the defocus at the sphere
    depth = float(np.linalg.norm(centre - sim.left.T_world_cam.t))
    blur = float(np.sqrt(sim.left.psf_sigma_px**2 + 1 / 12 + (sim.left.coc_px(depth) / 4) ** 2))
    cases: list[tuple[str, list]] = []
    exact = []
    for u, v, valid, _ in views:
        level = np.full(u.shape, 100.0, np.float32)
        exact.append(DecodedMaps(np.where(valid, u, np.nan).astype(np.float32),
                                 np.where(valid, v, np.nan).astype(np.float32), valid, level,
                                 level, level, level, np.zeros(u.shape, bool)))  # fmt: skip
    cases.append(("exact (u, v) maps", exact))
    for name, blur_px, shaded in (
        ("point-sampled 8-bit images", 0.0, False),
        (f"the same, Gaussian blur {blur:.2f} px", blur, False),
        (f"shaded by cos(projector incidence), blur {blur:.2f} px", blur, True),
    ):
        cams = _sphere_images(views, sequence, blur_px, shaded)
        cases.append((name, [decode(images, sequence) for images in cams]))
    if rendered:
        obj = sim_object("sphere", sim)
        for noise in (0.0, 1.0):
            scan = render_scan(sim, [obj], sequence, seed=0, noise_scale=noise)
            maps = [decode(images, sequence) for images in (scan.left, scan.right)]
            cases.append((f"rendered, noise {noise:g}", maps))
    rows = []
    for name, (left, right) in cases:
        for window in (1, 7):
            result = reconstruct(left, right, sim.stereo, smoothing_window_px=window)
            rows.append({"case": name, "window_px": window, "n_points": len(result.cloud),
                         "bias_um": _radial_bias_um(sim, result, centre, radius)})  # fmt: skip
    return rows


def _steps(steps: dict) -> str:
    return ", ".join(f"{k} {v:.3f}" for k, v in steps.items())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="the real-data folder")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--json", action="store_true")
    parser.add_argument(
        "--incidence-bias",
        action="store_true",
        help="only the sphere's radial bias against incidence (no timings)",
    )
    parser.add_argument(
        "--rendered", action="store_true", help="with --incidence-bias: also rendered scans"
    )
    args = parser.parse_args()
    if args.incidence_bias:
        rows = bench_incidence_bias(args.rendered)
        if args.json:
            print(json.dumps(rows, indent=2))
            return
        bands = INCIDENCE_BANDS_DEG
        names = " ".join(f"{a}-{b}" for a, b in zip(bands[:-1], bands[1:], strict=True))
        print(f"mean radial error (um) by incidence band (deg): {names}")
        for row in rows:
            cells = " ".join("-" if b is None else f"{b:+.1f}" for b in row["bias_um"])
            print(f"  {row['case']}, window {row['window_px']}: {cells}")
        return
    load_before = _load()
    slmaster = bench_slmaster(args.data / "slmaster-binocular", args.repeat)
    paper = bench_paper_rig(args.repeat, args.workers)
    result = {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "load_average_1min": [load_before, _load()],
        "opencv": cv2.__version__,
        "numpy": np.__version__,
        "slmaster_binocular": slmaster,
        "paper_rig_1600x1200": paper,
    }
    if args.json:
        print(json.dumps(result, indent=2, default=float))
        return
    s = slmaster
    print(f"machine {result['machine']}, 1-min load average {load_before:.1f} -> {_load():.1f}")
    print("slmaster-binocular (one-direction)")
    print(f"  decode both cameras {s['decode_s']:.3f} s")
    print(f"  reconstruct: cold {s['cold_s']:.3f} s, warm {s['warm_s']:.3f} s "
          f"(CPU {s['warm_cpu_s']:.3f} s; {_steps(s['warm_steps_s'])})")  # fmt: skip
    print(f"  peak traced {s['peak_traced_mib']:.0f} MiB, max RSS growth "
          f"{s['maxrss_growth_mib']:.0f} MiB")  # fmt: skip
    print(
        f"  {s['n_points']} points ({s['n_points_z_500_620']} with 500 < Z < 620 mm) of "
        f"{s['n_matches']} matches; Z {s['z_range_mm'][0]:.1f}..{s['z_range_mm'][1]:.1f} mm"
    )
    print(f"  noise: quadric k=24 median {s['noise_quadric_median_mm']:.4f} mm "
          f"(RMS {s['noise_quadric_rms_mm']:.4f}), plane k=24 median "
          f"{s['noise_plane_median_mm']:.4f} mm, row second differences "
          f"{s['noise_row_second_difference_mm']:.4f} mm")  # fmt: skip
    b = s["bound"]
    most = b["matched"] + b["unmatched_held_by_one_right_run"]
    most += b["unmatched_held_by_several_right_runs"]
    print(f"  bound: {b['rectified_left_samples']} rectified left samples, {b['matched']} "
          f"matched; unmatched held by no right run {b['unmatched_held_by_no_right_run']} "
          f"({b['unmatched_held_by_no_right_run_with_slack']} with one end step of slack), by "
          f"one {b['unmatched_held_by_one_right_run']}, by several "
          f"{b['unmatched_held_by_several_right_runs']}: at most {most} matches; undecoded "
          f"pixels with modulation > 5: left {b['undecoded_left_pixels_modulation_above_5']}, "
          f"right {b['undecoded_right_pixels_modulation_above_5']}")  # fmt: skip
    for k, m in paper["maps"].items():
        print(f"paper rig 1600x1200, from (u, v) maps (no decoding), two-direction, {k} thread(s)")
        print(f"  reconstruct: cold {m['cold_s']:.3f} s, warm {m['warm_s']:.3f} s "
              f"(CPU {m['warm_cpu_s']:.3f} s; {_steps(m['warm_steps_s'])})")  # fmt: skip
        print(f"  peak traced {m['peak_traced_mib']:.0f} MiB, max RSS growth "
              f"{m['maxrss_growth_mib']:.0f} MiB; {m['n_points']} points, plane RMS "
              f"{m['plane_rms_mm'] * 1000:.2f} um")  # fmt: skip
    t = paper["triangulation_peer"]
    print(f"triangulation of {t['n_pairs']} pixel pairs: probescan {t['probescan_s']:.3f} s, "
          f"OpenCV undistortPoints + triangulatePoints {t['opencv_s']:.3f} s: "
          f"{t['ratio']:.1f}x; max error {t['max_error_mm']['probescan'] * 1000:.2g} um vs "
          f"{t['max_error_mm']['opencv'] * 1000:.2g} um")  # fmt: skip
    for k, m in paper["scan"].items():
        print(f"paper rig 1600x1200, from images ({m['frames_per_camera']} frames per camera): "
              f"decode + reconstruct, {k} thread(s)")  # fmt: skip
        print(f"  decode both {m['decode_s']:.3f} s + reconstruct "
              f"({_steps(m['steps_s'])}) = {m['total_s']:.3f} s (CPU {m['cpu_s']:.3f} s); "
              f"{m['n_points']} points, "
              f"plane RMS {m['plane_rms_mm'] * 1000:.2f} um")  # fmt: skip


if __name__ == "__main__":
    main()
