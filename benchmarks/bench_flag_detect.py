"""Flag detection speed in one image: probescan's ``detect_faces`` against OpenCV's
``findChessboardCornersSB`` on the same 1600 x 1200 images.

Images (a fixed set, made once and kept with ``--cache DIR``):

- the virtual rig's renders (``probescan.sim.flag``, REALISTIC: the flag on the probe in a
  hand, cluttered rooms with decoy faces and boards, glossy laminate, motion blur, defocus,
  sensor noise), left and right images of the ``--poses`` (indices) of ``--drawn`` hand-held
  poses drawn as the tracking campaign draws them (``probe_poses(rig, flag, drawn, seed)``,
  room ``1000 seed + i % 10``, sensor seed ``7919 seed + i``; /work/notes'
  detector_failures.md's recipe);
- ``--scenes`` synthetic scenes of the detector's tests (``tests/flag/flag_scenes.py``:
  three faces of the prism at -50, 5 and 50 degrees among 12 distractors), as 8-bit.

Both detectors run in this process on images already in memory. Ours: ``detect_faces``
on each image, the least CPU time (``time.process_time``, all threads) and the least wall
time of ``--repeat`` runs (the machine is shared: the least is the cost without the other
jobs' interference). The peer: ``findChessboardCornersSB`` for the 5 x 6 inner corners of
one face, with its default flags and with ``EXHAUSTIVE | ACCURACY`` (as the tracking
benchmark times it), least of ``--sb-repeat`` runs. OpenCV finds one board per call and
reads no face id: the comparison is of what each costs per image, not of equal work.

Stereo pairs (the renders' left and right images): detection of both images and the
tracking, one image after the other and in two processes (``StereoDetector``: the
right image in a worker while this process detects the left one, as the live probing
loop runs), least wall time of ``--repeat`` runs (and CPU time one after the other: the
worker's is not counted here); the tracking alone.

Accuracy on the same images, against the renders' truth: faces accepted, wrong answers
(a face given an id it does not have in the image, or a corner more than 0.5 px from its
true place) and the RMS of the accepted corners.

    python benchmarks/bench_flag_detect.py [--poses 0,1,2,100] [--drawn 150] [--seed 0] [--scenes 2]
        [--repeat 5] [--sb-repeat 1] [--cache DIR] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from probescan.errors import EstimationError
from probescan.flag.detect import detect_faces
from probescan.flag.model import FlagModel, nominal_flag
from probescan.flag.stereo import StereoDetector
from probescan.flag.tracking import track_flag_details

TESTS_FLAG = Path(__file__).resolve().parents[1] / "tests" / "flag"
SB_FLAGS = {"sb_default": 0, "sb_exhaustive": cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY}


def render_images(
    flag: FlagModel, poses: list[int], drawn_n: int, seed: int
) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(name, 8-bit image, true corners (7, M, 2) with NaN where hidden) per render."""
    from probescan.sim import flag as sim_flag
    from probescan.sim import flag_probe, flag_room
    from probescan.sim.rig import paper_rig

    rig = paper_rig()
    drawn = flag_probe.probe_poses(rig, flag, drawn_n, seed=seed)
    rooms: dict[int, object] = {}
    out = []
    for i in poses:
        room_seed = 1000 * seed + i % 10
        if room_seed not in rooms:
            rooms[room_seed] = flag_room.flag_room(rig, flag, room_seed)
        view = sim_flag.render_flag_view(
            rig, flag, drawn[i], rooms[room_seed], seed=7919 * seed + i
        )
        for c, image in enumerate((view.left, view.right)):
            q = np.where(view.visible[c][..., None], view.q_px[c], np.nan)
            out.append((f"pose{i:03d}_{'LR'[c]}", np.asarray(image), q))
    return out


def scene_images(flag: FlagModel, scenes: int) -> list[tuple[str, np.ndarray, np.ndarray]]:
    sys.path.insert(0, str(TESTS_FLAG))
    from flag_scenes import face_homography, scene

    faces = [
        (2, face_homography((560, 600), rot_deg=5, tilt_deg=50, tilt_axis_deg=90)),
        (3, face_homography((760, 600), rot_deg=5, tilt_deg=5, tilt_axis_deg=90)),
        (4, face_homography((960, 600), rot_deg=5, tilt_deg=-50, tilt_axis_deg=90)),
    ]
    out = []
    for s in range(scenes):
        sc = scene(faces, seed=11 + s, n_clutter=12)
        image = np.clip(sc.image * 255.0 + 0.5, 0, 255).astype(np.uint8)
        q = np.full((len(flag.faces), flag.layout.n_corners, 2), np.nan)
        for face_id, truth in sc.truth.items():
            q[face_id - 1] = truth
        out.append((f"scene{11 + s}", image, q))
    return out


def load_or_make(args, flag: FlagModel) -> list[tuple[str, np.ndarray, np.ndarray]]:
    cache = Path(args.cache) if args.cache else None
    if cache is not None and sorted(cache.glob("*.npz")):
        out = []
        for path in sorted(cache.glob("*.npz")):
            with np.load(path) as f:
                out.append((path.stem, f["image"], f["q_true"]))
        return out
    poses = [int(i) for i in args.poses.split(",") if i]
    images = render_images(flag, poses, args.drawn, args.seed) + scene_images(flag, args.scenes)
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
        for name, image, q in images:
            np.savez_compressed(cache / f"{name}.npz", image=image, q_true=q)
    return images


def _least_time(fn, repeat: int) -> tuple[float, float, object]:
    """(least CPU ms, least wall ms, last result) over ``repeat`` runs."""
    cpu = wall = np.inf
    result = None
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        result = fn()
        wall = min(wall, 1000.0 * (time.perf_counter() - t))
        cpu = min(cpu, 1000.0 * (time.process_time() - c))
    return cpu, wall, result


def score(detections, q_true: np.ndarray, flag: FlagModel) -> tuple[int, int, list[np.ndarray]]:
    """(accepted faces, wrong answers, errors of accepted corners (K, 2) per face)."""
    accepted, wrong, errors = 0, 0, []
    for det in detections:
        truth = q_true[det.face_id - 1]
        rows = flag.face(det.face_id).corner_index(det.grid_ij)
        t = truth[rows]
        known = np.all(np.isfinite(t), axis=1)
        if not known.any() and np.all(np.isnan(truth)):
            wrong += 1  # a face that is not in the image
            continue
        err = det.q_px[known] - t[known]
        wrong += int(np.any(np.linalg.norm(err, axis=1) > 0.5))
        if det.accepted:
            accepted += 1
            errors.append(err)
    return accepted, wrong, errors


def stereo_pairs(images, flag: FlagModel, repeat: int) -> list[dict]:
    """The renders' left/right pairs detected and tracked: both images one after the
    other and in two processes (:class:`StereoDetector`), least CPU and wall time of
    ``repeat`` runs each, with the tracking (paper rig)."""
    from probescan.sim.rig import paper_rig

    stereo = paper_rig().stereo
    by_name = {name: image for name, image, _ in images}
    names = [n for n in sorted(by_name) if n.endswith("_L") and n[:-2] + "_R" in by_name]
    out = [{"pair": name[:-2]} for name in names]
    for mode, parallel in (("sequential", False), ("processes", True)):
        with StereoDetector(flag, parallel=parallel) as detector:
            if parallel and not detector.parallel:
                raise SystemExit("the stereo detector's worker process did not start")
            for row, name in zip(out, names, strict=True):
                left, right = by_name[name], by_name[name[:-2] + "_R"]
                cpu, wall, _ = _least_time(
                    lambda a=left, b=right: pair_track(detector.detect(a, b), stereo, flag),
                    repeat,
                )
                row[f"pair_ms_wall_{mode}"] = wall
                if not parallel:  # the worker's CPU time is not this process's
                    row["pair_ms_cpu_sequential"] = cpu
    with StereoDetector(flag, parallel=False) as detector:
        for row, name in zip(out, names, strict=True):
            dets = detector.detect(by_name[name], by_name[name[:-2] + "_R"])
            row["tracking_ms_cpu"], _, _ = _least_time(
                lambda d=dets: pair_track(d, stereo, flag), repeat
            )
    return out


def pair_track(dets, stereo, flag: FlagModel):
    """The tracking of one pair's detections (None without a common face)."""
    try:
        return track_flag_details(dets[0], dets[1], stereo, flag)
    except EstimationError:
        return None


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--poses", default="0,1,2,100", help="pose indices, comma-separated")
    parser.add_argument("--drawn", type=int, default=150, help="poses drawn (as the campaign)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--sb-repeat", type=int, default=1)
    parser.add_argument(
        "--cache", help="folder of the image set: read when it holds one, else written"
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    flag = nominal_flag()
    images = load_or_make(args, flag)
    nx, ny = flag.layout.grid_shape
    rows = []
    for name, image, q_true in images:
        cpu, wall, dets = _least_time(lambda im=image: detect_faces(im, flag), args.repeat)
        accepted, wrong, errors = score(dets, q_true, flag)
        row = {"image": name, "ms_cpu": cpu, "ms_wall": wall, "faces_accepted": accepted,
               "wrong": wrong, "errors": errors}  # fmt: skip
        for key, flags in SB_FLAGS.items():
            sb_cpu, sb_wall, (found, _) = _least_time(
                lambda im=image, f=flags: cv2.findChessboardCornersSB(im, (nx, ny), flags=f),
                args.sb_repeat,
            )
            row[f"{key}_ms_cpu"], row[f"{key}_ms_wall"] = sb_cpu, sb_wall
            row[f"{key}_found"] = bool(found)
        rows.append(row)
    pairs = stereo_pairs(images, flag, args.repeat)
    errs = [e for r in rows for e in r["errors"]]
    err = np.concatenate(errs) if errs else np.zeros((0, 2))

    def mean(key: str) -> float:
        return float(np.mean([r[key] for r in rows]))

    summary = {
        "images": len(rows),
        "image_size": [int(images[0][1].shape[1]), int(images[0][1].shape[0])],
        "ms_cpu_per_image": mean("ms_cpu"),
        "ms_wall_per_image": mean("ms_wall"),
        "sb_default_ms_cpu_per_image": mean("sb_default_ms_cpu"),
        "sb_exhaustive_ms_cpu_per_image": mean("sb_exhaustive_ms_cpu"),
        "ratio_cpu_vs_sb_default": mean("ms_cpu") / mean("sb_default_ms_cpu"),
        "ratio_cpu_vs_sb_exhaustive": mean("ms_cpu") / mean("sb_exhaustive_ms_cpu"),
        "faces_accepted": int(sum(r["faces_accepted"] for r in rows)),
        "wrong_answers": int(sum(r["wrong"] for r in rows)),
        "corner_rms_px": float(np.sqrt(np.mean(np.sum(err**2, axis=1)))) if err.size else None,
        "stereo_pairs": len(pairs),
        **{
            key: float(np.mean([p[key] for p in pairs])) if pairs else None
            for key in (
                "pair_ms_cpu_sequential",
                "pair_ms_wall_sequential",
                "pair_ms_wall_processes",
                "tracking_ms_cpu",
            )
        },
        "load_average": list(os.getloadavg()),
        "cpus": os.cpu_count(),
        "machine": platform.processor() or platform.machine(),
        "opencv": cv2.__version__,
    }
    if args.json:
        per_image = [{k: v for k, v in r.items() if k != "errors"} for r in rows]
        print(json.dumps({"summary": summary, "images": per_image}, indent=1))
        return summary
    print(f"{'image':14s} {'ours CPU':>9s} {'wall':>8s} {'SB CPU':>8s} {'SB exh.':>8s} faces wrong")
    for r in rows:
        print(
            f"{r['image']:14s} {r['ms_cpu']:7.1f}ms {r['ms_wall']:6.1f}ms"
            f" {r['sb_default_ms_cpu']:6.0f}ms {r['sb_exhaustive_ms_cpu']:6.0f}ms"
            f" {r['faces_accepted']:5d} {r['wrong']:5d}"
        )
    w, h = summary["image_size"]
    print(
        f"\nper image ({len(rows)} images, {w} x {h}): ours {mean('ms_cpu'):.1f} ms CPU"
        f" ({mean('ms_wall'):.1f} ms wall); findChessboardCornersSB"
        f" {mean('sb_default_ms_cpu'):.0f} ms CPU (default flags),"
        f" {mean('sb_exhaustive_ms_cpu'):.0f} ms (EXHAUSTIVE | ACCURACY); ratio ours / SB"
        f" {summary['ratio_cpu_vs_sb_default']:.3f} and {summary['ratio_cpu_vs_sb_exhaustive']:.3f}"
    )
    if pairs:
        print(
            f"stereo pair ({len(pairs)} pairs; detection of both images + tracking):"
            f" one after the other {summary['pair_ms_cpu_sequential']:.1f} ms CPU"
            f" ({summary['pair_ms_wall_sequential']:.1f} ms wall); in two processes"
            f" {summary['pair_ms_wall_processes']:.1f} ms wall; tracking alone"
            f" {summary['tracking_ms_cpu']:.1f} ms CPU"
        )
    rms = summary["corner_rms_px"]
    print(
        f"faces accepted {summary['faces_accepted']}, wrong answers {summary['wrong_answers']},"
        f" corner RMS {rms if rms is None else round(rms, 4)} px; load average"
        f" {summary['load_average'][0]:.1f} on {summary['cpus']} CPUs"
    )
    return summary


if __name__ == "__main__":
    main()
