"""A structured-light scan through the devices: show the sequence, capture, reconstruct.

:func:`scan` shows every pattern of a sequence with the projector, paces the cameras
(:func:`~probescan.app.acquire.capture_sequence`), keeps the images (``DIR/left``,
``DIR/right``, ``DIR/sequence.json``), reconstructs them as ``probescan reconstruct``
does (:func:`~probescan.app.reconstruct.reconstruct_files`) and writes ``DIR/cloud.ply``.
On the virtual rig the cloud can be compared with the part's true surface.

:func:`scan_sim` is the same scan of one test object on a virtual world made for it
(the true rig, written as ``DIR/rig.json``). The folder either writes can be
reconstructed again with ``probescan reconstruct --rig rig.json --sequence
DIR/sequence.json --left 'DIR/left/*.png' --right 'DIR/right/*.png' -o cloud.ply``.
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

from probescan.app.acquire import capture_sequence
from probescan.app.reconstruct import load_any_rig, reconstruct_files
from probescan.camera.model import StereoRig
from probescan.devices import open as devices
from probescan.devices.spec import parse_cameras, parse_projector
from probescan.devices.world import PARTS, World
from probescan.errors import EstimationError, InputError
from probescan.inspection.mesh_alignment import align_mesh
from probescan.inspection.mesh_distance import MeshIndex
from probescan.io.rig import save_rig
from probescan.io.sequence import read_sequence, write_sequence
from probescan.structured_light.decode import decode
from probescan.structured_light.patterns import render_patterns
from probescan.structured_light.presets import phase_shift_graycode
from probescan.structured_light.reconstruct import Reconstruction, reconstruct
from probescan.structured_light.sequence import PatternSequence

Progress = Callable[[str, int, int], None]

SCAN_OBJECTS = tuple(p for p in PARTS if p != "case-study")
"""Names ``scan_sim`` takes (``block`` is :func:`~probescan.sim.objects.bore_block`)."""

SCAN_FORMAT = "probescan.scan"
SIM_SCAN_FORMAT = "probescan.sim_scan"
SCAN_VERSION = 1

DEFAULT_LATENCY_S = 0.1
"""The projector's latency when neither the devices nor the user give it: DLP projectors
buffer one to three frames (17-50 ms at 60 Hz) after the display's refresh; with margin."""
DEFAULT_EXPOSURE_S = 0.05
ALIGNED_COMPARE_POINTS = 5000
"""Points compared with the truth after the rigid fit (an evenly spaced sample)."""


@dataclass(frozen=True, eq=False)
class ScanResult:
    """What :func:`scan` made and, on the virtual rig, how the cloud compares with the truth.

    Attributes
    ----------
    out_dir : Path
    reconstruction : Reconstruction
    distance : dict of str to float or None
        Signed distances of the cloud's points to the part's true surface (positive
        outside): ``n_points`` (compared), ``mean_mm``, ``std_mm``, ``rms_mm``,
        ``p99_abs_mm`` (99th percentile of the absolute distance), ``max_abs_mm``; NaN
        without points. Over every point, or an evenly spaced sample of
        ``max_compare_points``. None: not compared.
    distance_aligned : dict of str to float or None
        The same after a rigid fit of the true part to the cloud (point-to-plane ICP): a
        calibrated rig's world differs from the true one by a small rigid motion that no
        measurement in it can see; ``alignment_rms_mm`` is the fit's RMS. Over an evenly
        spaced sample of :data:`ALIGNED_COMPARE_POINTS`; None where the part does not fix
        a rigid fit (a plane or a sphere slides on itself).
    image_size : tuple of int
        (width, height) of each camera's images.
    n_frames : int
        Frames of the sequence (images per camera).
    part : str or None
        The virtual world's part (None for real devices).
    world : dict or None
        ``seed``, ``noise_scale``, ``binning``, ``scan_binning`` of the virtual world.
    seconds : dict of str to float
        ``capture``, ``write_images``, ``reconstruct`` (load, decode, match, write),
        ``compare``.
    """

    out_dir: Path
    reconstruction: Reconstruction
    distance: dict[str, float] | None
    image_size: tuple[int, int]
    n_frames: int
    part: str | None = None
    world: dict[str, Any] | None = None
    seconds: dict[str, float] = field(default_factory=dict)
    format: str = SCAN_FORMAT
    distance_aligned: dict[str, float] | None = None
    binning: float = 1.0

    @property
    def object_name(self) -> str | None:
        return self.part

    @property
    def warnings(self) -> tuple[str, ...]:
        return tuple(w.message for w in self.reconstruction.warnings)

    def to_dict(self) -> dict[str, Any]:
        """The JSON summary (``scan.json``); NaN figures as null."""
        r = self.reconstruction
        out: dict[str, Any] = {"format": self.format, "version": SCAN_VERSION}
        if self.format == SIM_SCAN_FORMAT:
            out["object"] = self.part
        elif self.part is not None:
            out["part"] = self.part
        out["output"] = str(self.out_dir)
        out.update(self.world or {})
        out.update(
            {
                "image_size": list(self.image_size),
                "camera_binning": self.binning,
                "n_frames": self.n_frames,
                "n_points": len(r.cloud),
                "n_matches": r.n_matches,
                "removed": dict(r.removed),
                "median_epipolar_px": _finite(r.median_epipolar_px),
                "mode": r.mode,
            }
        )
        if self.distance is not None:
            out["distance_to_truth"] = {k: _finite(v) for k, v in self.distance.items()}
        if self.distance_aligned is not None:
            out["distance_to_truth_aligned"] = {
                k: _finite(v) for k, v in self.distance_aligned.items()
            }
        out["seconds"] = dict(self.seconds)
        out["warnings"] = list(self.warnings)
        files = {"left": "left/image_*.png", "right": "right/image_*.png",
                 "sequence": "sequence.json", "cloud": "cloud.ply"}  # fmt: skip
        if self.format == SIM_SCAN_FORMAT or self.binning != 1.0:
            files["rig"] = "rig.json"
        out["files"] = files
        return out


def _finite(value: float) -> float | None:
    return value if np.isfinite(value) else None


SCAN_STEPS = 16
"""Phase steps per direction of the scanner's sequence: phase noise falls as
``1 / sqrt(steps)``; 16 against 8 takes the plate's point noise from 0.030 to 0.022 mm
(docs/reconstruction.md, "Where the noise comes from")."""
MIN_PERIOD_CAMERA_PX = 14.0
"""Shortest fringe period, in camera pixels, of the scanner's sequence."""
UNKNOWN_RATIO_PERIOD_PX = 16.0
"""The fringe period, projector pixels, when the camera pixels per projector pixel are
not known (real devices without ``--sequence``)."""


def scanner_sequence(
    projector_size: tuple[int, int], camera_px_per_projector_px: float | None
) -> PatternSequence:
    """The scanner's sequence for a projector: :data:`SCAN_STEPS` phase steps,
    complementary Gray code, both directions, white and black.

    The period is the shortest power of two of projector pixels (at least 8) that spans
    :data:`MIN_PERIOD_CAMERA_PX` camera pixels at the working distance: phase noise in
    projector pixels is proportional to the period, and the projector's blur (0.5 px in
    focus, defocus at the volume's ends) leaves 80 % of the modulation at 8 px. On the
    full-size paper rig (1.78 camera pixels per projector pixel) that is 8 px, 50 frames;
    binned cameras get longer periods (16 px at binning 2), so that a pixel never
    averages over much of a fringe. An unknown ratio gives
    :data:`UNKNOWN_RATIO_PERIOD_PX`.
    """
    w, h = projector_size
    if camera_px_per_projector_px is None:
        period = UNKNOWN_RATIO_PERIOD_PX
    else:
        period = 8.0
        while period * camera_px_per_projector_px < MIN_PERIOD_CAMERA_PX:
            period *= 2.0
    return phase_shift_graycode(w, h, steps=SCAN_STEPS, period_px=period)


def default_sequence(sim_rig) -> PatternSequence:
    """:func:`scanner_sequence` for a virtual rig (``sim_rig``: a
    :class:`~probescan.sim.rig.SimRig`, read for its projector's size and the cameras'
    and projector's focal lengths)."""
    c = sim_rig.projector.config
    ratio = float(sim_rig.left.camera.K[0, 0] / sim_rig.projector.camera.K[0, 0])
    return scanner_sequence((c.width_px, c.height_px), ratio)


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


def open_scanner(cameras: str, projector: str) -> devices.Scanner:
    """The projector and cameras named by ``--cameras`` and ``--projector`` (not opened).

    Raises
    ------
    InputError
        A spec that is none of the accepted forms, virtual cameras with a real projector
        (or the reverse), a world file missing or malformed.
    """
    return devices.open_scanner(parse_cameras(cameras), parse_projector(projector))


def _prepare_folders(out: Path) -> dict[str, Path]:
    folders = {name: out / name for name in ("left", "right")}
    for folder in folders.values():
        try:
            folder.mkdir(parents=True, exist_ok=True)
            for stale in folder.glob("image_*.png"):  # an earlier scan would join the glob
                stale.unlink()
        except OSError as exc:
            raise InputError(str(folder), f"cannot write the folder ({exc.strerror})") from None
    return folders


def scan(
    rig_path: str | os.PathLike,
    scanner: devices.Scanner,
    out_dir: str | os.PathLike,
    *,
    sequence: PatternSequence | str | os.PathLike | None = None,
    latency_s: float | None = None,
    exposure_s: float | None = None,
    compare_truth: bool = False,
    max_compare_points: int | None = 50_000,
    binning: float = 1.0,
    progress: Progress | None = None,
    _format: str = SCAN_FORMAT,
) -> ScanResult:
    """Scan with a projector and two cameras, reconstruct, write the cloud.

    Parameters
    ----------
    rig_path : path
        The calibrated rig (``probescan.stereo_rig`` JSON or OpenCV YAML); its cameras'
        image size must be the cameras'.
    scanner : Scanner
        From :func:`probescan.devices.open.open_scanner` (not opened; opened and closed
        here).
    out_dir : path
        Created if needed; receives ``left/image_NN.png``, ``right/image_NN.png`` (one per
        frame, in the sequence's order), ``sequence.json``, ``cloud.ply`` and
        ``scan.json`` (:meth:`ScanResult.to_dict`).
    sequence : PatternSequence or path, optional
        Default :func:`scanner_sequence` for the projector.
    latency_s, exposure_s : float, optional
        The projector's latency and the cameras' exposure, s; default what the devices
        know, else :data:`DEFAULT_LATENCY_S`, :data:`DEFAULT_EXPOSURE_S`.
    compare_truth : bool
        Compare the cloud with the true surface (virtual devices only). The cloud is in
        the rig's world (its left camera); the truth is placed by the true left camera.
    max_compare_points : int, optional
        Compare an evenly spaced sample of this many points (None: all).
    binning : float
        The cameras read out binned by this factor (set on the cameras; on the virtual
        world its ``scan_binning``): the rig, calibrated at full size, is binned to match
        (:meth:`~probescan.camera.model.StereoRig.binned`) and written as DIR/rig.json,
        the rig the scan is reconstructed with.
    progress : callable, optional
        ``progress(step, done, total)``.

    Raises
    ------
    InputError
        A bad rig or sequence, a sequence for another projector size, frames of another
        size than the rig's cameras, ``compare_truth`` on real devices, a folder or file
        that cannot be written.
    HardwareError
        A device failed (no camera, a camera timed out after its retries).
    EstimationError
        Nothing to match (no pixel decoded in both cameras).
    """
    if compare_truth and scanner.truth is None:
        raise InputError("--compare-truth", "the truth is known on the virtual devices only")
    rig = load_any_rig(rig_path)
    if binning != 1.0:
        rig = rig.binned(binning)
    if sequence is None:
        sequence = scanner_sequence(scanner.projector.size, scanner.camera_px_per_projector_px)
    elif not isinstance(sequence, PatternSequence):
        sequence = read_sequence(sequence)
    if tuple(sequence.projector_size) != tuple(scanner.projector.size):
        (sw, sh), (pw, ph) = sequence.projector_size, scanner.projector.size
        raise InputError("--sequence", f"the sequence is for a {sw}x{sh} projector, the "
                         f"projector is {pw}x{ph}")  # fmt: skip
    latency = _first(latency_s, scanner.latency_s, DEFAULT_LATENCY_S)
    exposure = _first(exposure_s, scanner.exposure_s, DEFAULT_EXPOSURE_S)
    out = Path(out_dir)
    folders = _prepare_folders(out)
    rig_used = rig_path
    if binning != 1.0:
        rig_used = out / "rig.json"
        save_rig(rig_used, rig, metadata={"source": f"{rig_path} binned {binning:g}x"})
    seconds: dict[str, float] = {}

    t0 = time.perf_counter()
    patterns = render_patterns(sequence)
    _tick(progress, "capturing", 0, len(patterns))
    try:
        scanner.stereo.open()
        pairs = capture_sequence(scanner.projector, scanner.stereo, patterns, latency, exposure,
                                 clock=scanner.clock, sleep=scanner.sleep,
                                 progress=progress)  # fmt: skip
    finally:
        scanner.close()
    seconds["capture"] = time.perf_counter() - t0
    _check_sizes(pairs[0], rig, str(rig_path))

    t0 = time.perf_counter()
    n = len(pairs)
    digits = max(2, len(str(n - 1)))
    for k, pair in enumerate(pairs):
        _write_png(folders["left"] / f"image_{k:0{digits}d}.png", pair.left.image)
        _write_png(folders["right"] / f"image_{k:0{digits}d}.png", pair.right.image)
        _tick(progress, "writing images", k + 1, n)
    write_sequence(out / "sequence.json", sequence)
    seconds["write_images"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    rec = reconstruct_files(rig_used, sequence, str(folders["left"] / "image_*.png"),
                            str(folders["right"] / "image_*.png"), out / "cloud.ply",
                            progress=progress).reconstruction  # fmt: skip
    seconds["reconstruct"] = time.perf_counter() - t0

    distance = aligned = None
    world = None
    part = None
    if scanner.truth is not None:
        w = scanner.truth.world
        part = w.part
        world = {"seed": w.seed, "noise_scale": w.noise_scale, "binning": w.binning,
                 "scan_binning": w.scan_binning}
    if compare_truth:
        t0 = time.perf_counter()
        _tick(progress, "comparing with the truth", 0, 1)
        p_world = scanner.truth.T_world_left.apply(rec.cloud.p)
        if max_compare_points is not None and len(p_world) > max_compare_points:
            p_world = p_world[np.linspace(0, len(p_world) - 1, max_compare_points).astype(int)]
        distance = distance_stats(scanner.truth.distance_mm(p_world))
        aligned = _aligned_to_truth(rec.cloud.p, scanner.truth, max_compare_points)
        seconds["compare"] = time.perf_counter() - t0
    h, w = pairs[0].left.image.shape[:2]
    result = ScanResult(out, rec, distance, (w, h), n, part, world, seconds, _format, aligned,
                        binning)
    text = json.dumps(result.to_dict(), indent=2, allow_nan=False)
    _write(out / "scan.json", (text + "\n").encode("utf-8"))
    return result


def capture_cloud(
    rig: StereoRig,
    scanner: devices.Scanner,
    sequence: PatternSequence,
    *,
    latency_s: float | None = None,
    exposure_s: float | None = None,
    source: str = "rig",
) -> Reconstruction:
    """Show ``sequence``, capture it and reconstruct it with ``rig`` in memory (nothing
    written): the scans of a tip calibration's plates.

    Raises
    ------
    InputError
        Frames of another size than the rig's cameras (``source`` names the rig).
    HardwareError, EstimationError
        As :func:`scan`.
    """
    latency = _first(latency_s, scanner.latency_s, DEFAULT_LATENCY_S)
    exposure = _first(exposure_s, scanner.exposure_s, DEFAULT_EXPOSURE_S)
    try:
        scanner.stereo.open()
        pairs = capture_sequence(scanner.projector, scanner.stereo, render_patterns(sequence),
                                 latency, exposure, clock=scanner.clock,
                                 sleep=scanner.sleep)  # fmt: skip
    finally:
        scanner.close()
    _check_sizes(pairs[0], rig, source)
    maps = [decode([getattr(p, side).image for p in pairs], sequence) for side in ("left", "right")]
    with warnings.catch_warnings():  # they come back in the result
        warnings.simplefilter("ignore")
        return reconstruct(maps[0], maps[1], rig)


def _check_sizes(pair, rig: StereoRig, source: str) -> None:
    for side, cam in (("left", rig.left), ("right", rig.right)):
        h, w = getattr(pair, side).image.shape[:2]
        if (w, h) != tuple(cam.image_size):
            cw, ch = cam.image_size
            raise InputError(source, f"the {side} camera gives {w}x{h} frames, the rig's "
                             f"{side} camera is {cw}x{ch}: not this rig's cameras (or "
                             "another binning)")  # fmt: skip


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
    """Scan one test object on a virtual world made for it, with the true rig, and compare
    the cloud with its truth (:func:`scan`; also writes the true rig as ``rig.json``).

    Parameters
    ----------
    object_name : str
        One of :data:`SCAN_OBJECTS`.
    seed : int
        Seeds the sensor noise.
    noise_scale : float
        Scales every noise source (1 realistic, 0 noiseless).
    binning : float
        Camera binning of the paper rig (1: 1600x1200; 4: 400x300, for quick runs).

    Raises
    ------
    InputError
        An unknown object, or a folder or file that cannot be written.
    EstimationError
        Nothing to match.
    """
    if object_name not in SCAN_OBJECTS:
        raise InputError(
            "object", f"unknown object {object_name!r}; known: {', '.join(SCAN_OBJECTS)}"
        )
    world = World(part=object_name, binning=binning, seed=seed, noise_scale=noise_scale)
    scanner = devices.virtual_scanner(world)
    out = Path(out_dir)
    _prepare_folders(out)
    save_rig(out / "rig.json", scanner.truth.true_rig,
             metadata={"source": "virtual paper rig (true)"})  # fmt: skip
    return scan(out / "rig.json", scanner, out, compare_truth=True,
                max_compare_points=max_compare_points, progress=progress,
                _format=SIM_SCAN_FORMAT)  # fmt: skip


def _aligned_to_truth(p_rig: np.ndarray, truth, max_points: int | None) -> dict | None:
    """Distances of the cloud to the true surface after a rigid fit of the true part's mesh
    to it (started from the true left camera's pose), with the fit's RMS; None where the
    part does not fix a rigid fit (a plane or a sphere slides on itself)."""
    T_init = truth.T_world_left.inverse().relabel("world", "mesh")
    try:
        fit = align_mesh(MeshIndex(truth.part_mesh), p_rig, T_init=T_init, max_points=5000,
                         max_iterations=30)  # fmt: skip
    except EstimationError:
        return None
    p = p_rig
    n = min(ALIGNED_COMPARE_POINTS, max_points or len(p))
    if len(p) > n:
        p = p[np.linspace(0, len(p) - 1, n).astype(int)]
    d = distance_stats(truth.distance_mm(fit.T_world_mesh.inverse().apply(p)))
    return {**d, "alignment_rms_mm": fit.rms_mm}


def _first(*values):
    return next(v for v in values if v is not None)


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
