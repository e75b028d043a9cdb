"""A scan on the virtual paper rig, compared with the scanned object's true surface.

:func:`scan_sim` renders both cameras' images of our default sequence
(:func:`~probescan.structured_light.presets.phase_shift_graycode` for the rig's projector)
with one object of :mod:`probescan.sim.objects` at its default placement, writes them
as the scanner would have captured them, decodes and reconstructs them as
``probescan reconstruct`` does, and measures the cloud against the object's exact
signed distance. The folder it writes can be reconstructed again with
``probescan reconstruct --rig DIR/rig.json --sequence DIR/sequence.json
--left 'DIR/left/*.png' --right 'DIR/right/*.png' -o cloud.ply``.
"""

from __future__ import annotations

import json
import os
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from probescan.app.cloud_io import write_ply
from probescan.app.rig import save_rig
from probescan.app.sequence_io import write_sequence
from probescan.errors import InputError
from probescan.sim.objects import SimObject, default_object
from probescan.sim.rig import SimRig, paper_rig
from probescan.sim.scan import render_scan
from probescan.structured_light.decode import decode
from probescan.structured_light.presets import phase_shift_graycode
from probescan.structured_light.reconstruct import Reconstruction, reconstruct
from probescan.structured_light.sequence import PatternSequence

Progress = Callable[[str, int, int], None]

SCAN_OBJECTS = ("plane", "sphere", "dumbbell", "blade", "block")
"""Names ``scan_sim`` takes (``block`` is :func:`~probescan.sim.objects.bore_block`)."""
_SIM_NAMES = {"block": "bore-block", "bore-block": "bore-block"}

SCAN_FORMAT = "probescan.sim_scan"
SCAN_VERSION = 1


@dataclass(frozen=True, eq=False)
class ScanResult:
    """What :func:`scan_sim` made and how the cloud compares with the truth.

    Attributes
    ----------
    object_name : str
    out_dir : Path
    reconstruction : Reconstruction
    distance : dict of str to float
        Signed distances of the cloud's points to the object's true surface (positive
        outside): ``n_points`` (compared), ``mean_mm``, ``std_mm``, ``rms_mm``,
        ``p99_abs_mm`` (99th percentile of the absolute distance), ``max_abs_mm``. NaN
        without points. Over every point, or an evenly spaced sample of
        ``max_compare_points``.
    image_size : tuple of int
        (width, height) of each camera's images.
    n_frames : int
        Frames of the sequence (images per camera).
    seed : int
    noise_scale : float
    binning : float
    seconds : dict of str to float
        ``render``, ``write_images``, ``decode``, ``reconstruct``, ``compare``,
        ``write_cloud``.
    """

    object_name: str
    out_dir: Path
    reconstruction: Reconstruction
    distance: dict[str, float]
    image_size: tuple[int, int]
    n_frames: int
    seed: int
    noise_scale: float
    binning: float
    seconds: dict[str, float] = field(default_factory=dict)

    @property
    def warnings(self) -> tuple[str, ...]:
        return tuple(w.message for w in self.reconstruction.warnings)

    def to_dict(self) -> dict[str, Any]:
        """The JSON summary (``scan.json``); NaN figures as null."""
        r = self.reconstruction
        return {
            "format": SCAN_FORMAT,
            "version": SCAN_VERSION,
            "object": self.object_name,
            "output": str(self.out_dir),
            "seed": self.seed,
            "noise_scale": self.noise_scale,
            "binning": self.binning,
            "image_size": list(self.image_size),
            "n_frames": self.n_frames,
            "n_points": len(r.cloud),
            "n_matches": r.n_matches,
            "removed": dict(r.removed),
            "median_epipolar_px": _finite(r.median_epipolar_px),
            "mode": r.mode,
            "distance_to_truth": {k: _finite(v) for k, v in self.distance.items()},
            "seconds": dict(self.seconds),
            "warnings": list(self.warnings),
            "files": {
                "left": "left/image_*.png",
                "right": "right/image_*.png",
                "sequence": "sequence.json",
                "rig": "rig.json",
                "cloud": "cloud.ply",
            },
        }


def _finite(value: float) -> float | None:
    return value if np.isfinite(value) else None


def sim_object(name: str, sim_rig: SimRig) -> SimObject:
    """One of :data:`SCAN_OBJECTS` at its default placement on ``sim_rig``.

    Raises
    ------
    InputError
        An unknown name (the message lists the known ones).
    """
    if name not in SCAN_OBJECTS and name not in _SIM_NAMES:
        raise InputError("object", f"unknown object {name!r}; known: {', '.join(SCAN_OBJECTS)}")
    return default_object(_SIM_NAMES.get(name, name), sim_rig)


SCAN_STEPS = 16
"""Phase steps per direction of the scanner's sequence: phase noise falls as
``1 / sqrt(steps)``; 16 against 8 takes the plate's point noise from 0.030 to 0.022 mm
(docs/reconstruction.md, "Where the noise comes from")."""
MIN_PERIOD_CAMERA_PX = 14.0
"""Shortest fringe period, in camera pixels, of the scanner's sequence."""


def default_sequence(sim_rig: SimRig) -> PatternSequence:
    """The scanner's sequence for the rig: :data:`SCAN_STEPS` phase steps, complementary
    Gray code, both directions, white and black.

    The period is the shortest power of two of projector pixels (at least 8) that spans
    :data:`MIN_PERIOD_CAMERA_PX` camera pixels at the working distance: phase noise in
    projector pixels is proportional to the period, and the projector's blur (0.5 px in
    focus, defocus at the volume's ends) leaves 80 % of the modulation at 8 px. On the
    full-size paper rig (1.78 camera pixels per projector pixel) that is 8 px, 50 frames;
    binned cameras get longer periods (16 px at binning 2), so that a pixel never
    averages over much of a fringe.
    """
    c = sim_rig.projector.config
    ratio = float(sim_rig.left.camera.K[0, 0] / sim_rig.projector.camera.K[0, 0])
    period = 8.0
    while period * ratio < MIN_PERIOD_CAMERA_PX:
        period *= 2.0
    return phase_shift_graycode(c.width_px, c.height_px, steps=SCAN_STEPS, period_px=period)


def distance_stats(d_mm: np.ndarray) -> dict[str, float]:
    """``n_points``, ``mean_mm``, ``std_mm``, ``rms_mm``, ``p99_abs_mm``, ``max_abs_mm`` of
    signed distances (N,) mm; NaN figures for N = 0."""
    d = np.asarray(d_mm, dtype=np.float64)
    if d.size == 0:
        nan = float("nan")
        return dict(n_points=0, mean_mm=nan, std_mm=nan, rms_mm=nan, p99_abs_mm=nan, max_abs_mm=nan)
    a = np.abs(d)
    return {
        "n_points": int(d.size),
        "mean_mm": float(d.mean()),
        "std_mm": float(d.std()),
        "rms_mm": float(np.sqrt(np.mean(d**2))),
        "p99_abs_mm": float(np.percentile(a, 99)),
        "max_abs_mm": float(a.max()),
    }


def scan_reconstruct(
    sim_rig: SimRig,
    obj: SimObject,
    sequence: PatternSequence,
    *,
    seed: int,
    noise_scale: float,
):
    """Render, decode and reconstruct one object (nothing written).

    Returns
    -------
    scan : ScanImages
    reconstruction : Reconstruction
        The cloud in the left camera's frame.
    p_world : ndarray of shape (N, 3), mm
        The cloud's points in the world frame of the truth.
    seconds : dict of str to float
        ``render``, ``decode``, ``reconstruct``.
    """
    seconds = {}
    t0 = time.perf_counter()
    scan = render_scan(sim_rig, [obj], sequence, seed=seed, noise_scale=noise_scale)
    seconds["render"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    maps = [decode(images, sequence) for images in (scan.left, scan.right)]
    seconds["decode"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    with warnings.catch_warnings():  # they come back in the result
        warnings.simplefilter("ignore")
        rec = reconstruct(maps[0], maps[1], sim_rig.stereo)
    seconds["reconstruct"] = time.perf_counter() - t0
    p_world = sim_rig.left.T_world_cam.apply(rec.cloud.p)
    return scan, rec, p_world, seconds


def scan_sim(
    object_name: str,
    out_dir: str | os.PathLike,
    *,
    seed: int = 0,
    noise_scale: float = 1.0,
    binning: float = 1.0,
    max_compare_points: int | None = 50_000,
    progress: Progress | None = None,
) -> ScanResult:
    """Scan one object on the virtual paper rig and compare the cloud with its truth.

    Parameters
    ----------
    object_name : str
        One of :data:`SCAN_OBJECTS`.
    out_dir : path
        Created if needed; receives ``left/image_NN.png`` and ``right/image_NN.png`` (one
        per frame, in the sequence's order), ``sequence.json``, ``rig.json`` (the true
        rig), ``cloud.ply`` and ``scan.json`` (:meth:`ScanResult.to_dict`).
    seed : int
        Seeds the sensor noise.
    noise_scale : float
        Scales every noise source (1 realistic, 0 noiseless).
    binning : float
        Camera binning of the paper rig (1: 1600x1200; 4: 400x300, for quick runs).
    max_compare_points : int, optional
        Compare an evenly spaced sample of this many points with the truth where the
        cloud has more (None: all). The blade's exact mesh distance costs about 1 ms a
        point; the analytic shapes' cost nothing.
    progress : callable, optional
        ``progress(step, done, total)``.

    Returns
    -------
    ScanResult

    Raises
    ------
    InputError
        An unknown object, or a folder or file that cannot be written.
    EstimationError
        Nothing to match (no pixel decoded in both cameras).
    """
    out = Path(out_dir)
    folders = {name: out / name for name in ("left", "right")}
    for folder in folders.values():
        try:
            folder.mkdir(parents=True, exist_ok=True)
            for stale in folder.glob("image_*.png"):  # an earlier scan would join the glob
                stale.unlink()
        except OSError as exc:
            raise InputError(str(folder), f"cannot write the folder ({exc.strerror})") from None
    sim_rig = paper_rig(binning=binning)
    obj = sim_object(object_name, sim_rig)
    sequence = default_sequence(sim_rig)

    _tick(progress, "rendering", 0, 1)
    scan, rec, p_world, seconds = scan_reconstruct(
        sim_rig, obj, sequence, seed=seed, noise_scale=noise_scale
    )
    _tick(progress, "rendering", 1, 1)

    t0 = time.perf_counter()
    n = len(sequence.frames)
    digits = max(2, len(str(n - 1)))
    for k, (left, right) in enumerate(zip(scan.left, scan.right, strict=True)):
        _write_png(folders["left"] / f"image_{k:0{digits}d}.png", left)
        _write_png(folders["right"] / f"image_{k:0{digits}d}.png", right)
        _tick(progress, "writing images", k + 1, n)
    write_sequence(out / "sequence.json", sequence)
    save_rig(out / "rig.json", sim_rig.stereo, metadata={"source": "virtual paper rig (true)"})
    seconds["write_images"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    _tick(progress, "comparing with the truth", 0, 1)
    if max_compare_points is not None and len(p_world) > max_compare_points:
        p_world = p_world[np.linspace(0, len(p_world) - 1, max_compare_points).astype(int)]
    distance = distance_stats(obj.truth.distance_mm(p_world))
    seconds["compare"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    comments = (f"virtual paper rig scan of {object_name}", f"sequence {sequence.name}")
    write_ply(out / "cloud.ply", rec.cloud, comments=comments)
    seconds["write_cloud"] = time.perf_counter() - t0

    h, w = scan.left[0].shape
    result = ScanResult(
        object_name,
        out,
        rec,
        distance,
        (w, h),
        n,
        seed,
        float(noise_scale),
        float(binning),
        seconds,
    )
    text = json.dumps(result.to_dict(), indent=2, allow_nan=False)
    _write(out / "scan.json", (text + "\n").encode("utf-8"))
    return result


def _tick(progress: Progress | None, step: str, done: int, total: int) -> None:
    if progress is not None:
        progress(step, done, total)


def _write_png(path: Path, image: np.ndarray) -> None:
    ok, data = cv2.imencode(".png", image)
    if not ok:
        raise InputError(str(path), "cannot encode the image as PNG")
    _write(path, data.tobytes())


def _write(path: Path, data: bytes) -> None:
    try:
        path.write_bytes(data)
    except OSError as exc:
        raise InputError(str(path), f"cannot write ({exc.strerror or exc})") from None
