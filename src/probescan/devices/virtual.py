"""The virtual rig's devices over one world: cameras that render what stands in front of
them, a projector that tells them what it shows, a trigger pressed by the virtual operator.

What the cameras see is what the command asks the operator to put in front of them (the
``scene`` a workflow names when it opens the cameras; real cameras ignore it):

- ``part``: the world's part on its fixture, lit by whatever the projector shows (a scan).
  The projector is told the sequence beforehand (:meth:`WorldProjector.preload`) and the
  cameras' views of every pattern are rendered in one pass
  (:func:`~probescan.sim.scan.render_pattern_images`); each frame blends the views of the
  patterns on the wall during its exposure. On the world's virtual clock: nothing waits.
- ``board``: the calibration board at the world's board pose of each press.
- ``probe``: the probe in the operator's hand at the plan's pose of each press, over the
  part (the case study) or in a dark room.
- ``pivot``: the probe pivoting about its tip seated in the fixture's divot, at the
  world's pivot pose of each press.

The operator holds pose ``k`` from ``k`` to ``k + 1`` press intervals after the cameras
open and presses the button half way (:class:`WorldTrigger`). Each pose's stereo pair is
rendered once, when the cameras open.
"""

from __future__ import annotations

import dataclasses
import functools
import threading
import time
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import trimesh

from probescan.camera.model import StereoRig
from probescan.devices.world import PlannedPress, World, read_world
from probescan.errors import HardwareError, InputError
from probescan.flag.model import FlagModel, nominal_flag
from probescan.geometry.transform import RigidTransform
from probescan.hardware.camera import Frame, StereoCapture
from probescan.hardware.camera_virtual import VirtualCamera, genlock
from probescan.hardware.projector import VirtualProjector
from probescan.hardware.trigger import TriggerEvent
from probescan.hardware.virtual_clock import VirtualClock
from probescan.sim import flag as sim_flag
from probescan.sim.boards import PAPER_BOARD, board_room, render_board_view
from probescan.sim.case_study import (
    calibration_probe,
    calibration_setups,
    case_study_part,
    case_study_room,
    windowed_rig,
)
from probescan.sim.objects import default_object
from probescan.sim.probe_geometry import P_TIP_FLAG, Grip
from probescan.sim.rig import SimRig, paper_rig
from probescan.sim.scan import render_pattern_images, render_scan
from probescan.structured_light.decode import decode
from probescan.structured_light.reconstruct import reconstruct

SCENES = ("part", "board", "probe", "pivot", "tip", "plate")

_OBJECT_NAMES = {"block": "bore-block"}


class VirtualWorld:
    """The world's rig, part and renders, shared by its devices (one per world file and
    process: :func:`world_runtime`).

    Parameters
    ----------
    world : World
    """

    def __init__(self, world: World):
        self.world = world
        self.sim_rig: SimRig = paper_rig(binning=world.binning)
        self.flag: FlagModel = nominal_flag()
        self.clock = VirtualClock()
        self._lock = threading.RLock()
        self._scan_scenes: dict[tuple, ScanScene] = {}
        self._press_views: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
        self.t0_s: float | None = None

    # ----------------------------------------------------------------- the truth
    @property
    def true_rig(self) -> StereoRig:
        """The rig the images are rendered with."""
        return self.sim_rig.stereo

    @property
    def T_world_left(self) -> RigidTransform:
        """The true left camera in the world (``dst="world"``, ``src="cam_left"``)."""
        return self.sim_rig.left.T_world_cam.relabel("world", "cam_left")

    @functools.cached_property
    def case_study(self):
        """The case study's part (the blade on its fixture; None for a test object)."""
        return case_study_part(self.sim_rig) if self.world.part == "case-study" else None

    @functools.cached_property
    def test_object(self):
        """The test object at its default placement (None for the case study)."""
        if self.world.part == "case-study":
            return None
        name = self.world.part
        return default_object(_OBJECT_NAMES.get(name, name), self.sim_rig)

    @property
    def part_objects(self) -> tuple:
        """The part's scene objects."""
        if self.case_study is not None:
            return self.case_study.scene_objects
        return tuple(self.test_object.scene_objects)

    @property
    def p_tip_flag(self) -> np.ndarray:
        """The virtual probe's true tip in the flag frame, mm."""
        return P_TIP_FLAG.copy()

    @functools.cached_property
    def part_mesh(self) -> trimesh.Trimesh:
        """The part's true surface as one mesh in the world frame, mm."""
        meshes = []
        for s in self.part_objects:
            m = s.mesh.copy()
            m.apply_transform(s.T_world_obj.as_matrix())
            meshes.append(m)
        return trimesh.util.concatenate(meshes)

    def distance_mm(self, p_world: np.ndarray) -> np.ndarray:
        """Signed distance of points (N, 3) in the world frame to the part's true surface
        (positive outside), (N,) mm."""
        if self.case_study is not None:
            return self.case_study.distance_mm(p_world)
        return self.test_object.truth.distance_mm(p_world)

    # ----------------------------------------------------------------- renders
    @functools.cached_property
    def scan_sim_rig(self) -> SimRig:
        """The rig of the scans: the cameras further binned by the world's
        ``scan_binning`` (the same poses and projector)."""
        b = self.world.scan_binning
        return self.sim_rig if b == 1.0 else paper_rig(binning=self.world.binning * b)

    def scan_scene(self, scene: str, windows=None) -> ScanScene:
        """What a scan of ``scene`` sees: ``part`` (the world's part) or ``plate:F:I``
        (the tip calibration's plate ``I`` (1 to 3) against the tip of the probe clamped
        for face ``F``), through the cameras' ``windows`` (x0, y0, x1, y1, pixels of the
        scan's binned cameras) or whole."""
        key = (scene, None if windows is None else tuple(map(tuple, windows)))
        with self._lock:
            if key not in self._scan_scenes:
                scan_rig = self.scan_sim_rig
                sim = scan_rig if windows is None else windowed_rig(scan_rig, windows)
                if scene == "part":
                    objects, seed = self.part_objects, self.world.seed
                else:
                    k, i = self._plate(scene)
                    setup = self.tip_setups[k]
                    probe = calibration_probe(self.flag, setup, self.static_realism)
                    objects = (*setup.planes[i].scene_objects, *probe)
                    seed = self.world.seed * 7919 + 1000 + 10 * k + i
                self._scan_scenes[key] = ScanScene(sim, objects, seed, self.world.noise_scale)
            return self._scan_scenes[key]

    def _plate(self, scene: str) -> tuple[int, int]:
        """(setup index, plate index) of ``plate:F:I``."""
        try:
            _, face, plate = scene.split(":")
            k = self.tip_faces.index(int(face))
            i = int(plate) - 1
        except ValueError:
            raise ValueError(f"not a plate scene: {scene!r} (plate:FACE:1..3)") from None
        if not 0 <= i < 3:
            raise ValueError(f"plate {i + 1}: the tip calibration has plates 1 to 3")
        return k, i

    @functools.cached_property
    def tip_setups(self):
        """The probe clamped for each face's tip calibration and its three plates."""
        return calibration_setups(self.sim_rig, self.flag, seed=self.world.seed)

    @property
    def tip_faces(self) -> list[int]:
        return [s.face_id for s in self.tip_setups]

    @property
    def static_realism(self) -> sim_flag.FlagRealism:
        """The clamped probe's renders: no hand, no tremor; quick's sampling when quick."""
        r = sim_flag.FlagRealism(tremor_mm_s=0.0, tremor_deg_s=0.0, motion_poses=1, hand=False,
                                 noise_scale=self.world.noise_scale)  # fmt: skip
        if self.world.realism == "quick":
            q = sim_flag.QUICK
            r = dataclasses.replace(r, samples_per_side=q.samples_per_side,
                                    refine_samples_per_side=q.refine_samples_per_side)  # fmt: skip
        return r

    @functools.cached_property
    def _static_room(self) -> sim_flag.FlagRoom:
        static = sim_flag.FlagRealism(tremor_mm_s=0.0, tremor_deg_s=0.0, motion_poses=1,
                                      hand=False)  # fmt: skip
        return sim_flag.flag_room(self.sim_rig, self.flag, self.world.seed + 17, clutter=False,
                                  decoys=False, realism=static)  # fmt: skip

    def clamped_pair(self, face: int) -> tuple[np.ndarray, np.ndarray]:
        """The stereo pair of the probe clamped for ``face``'s tip calibration."""
        k = self.tip_faces.index(face)
        setup = self.tip_setups[k]
        pose = sim_flag.ProbePose(setup.T_world_flag, Grip(), 0.45, np.zeros(3), np.zeros(3))
        return sim_flag.render_probe_images(
            self.sim_rig, self.flag, pose, self._static_room,
            seed=self.world.seed * 7919 + 100 + k, realism=self.static_realism, hand=False,
            threads=False,
        )  # fmt: skip

    def press_views(self, scene: str) -> list[tuple[np.ndarray, np.ndarray]]:
        """The stereo pair of each press of ``scene`` (``board`` or ``probe``), rendered
        once.

        Raises
        ------
        InputError
            The world has no pose for this scene (the message says how to add them).
        """
        with self._lock:
            if scene not in self._press_views:
                if scene == "board":
                    views = self._board_views()
                elif scene.startswith("tip:"):
                    try:
                        face = int(scene.split(":")[1])
                        views = [self.clamped_pair(face)]
                    except ValueError:
                        raise InputError("world", f"no tip calibration setup for {scene!r} "
                                         f"(faces {self.tip_faces})") from None  # fmt: skip
                else:
                    views = self._probe_views(scene)
                for pair in views:
                    for image in pair:
                        image.flags.writeable = False
                self._press_views[scene] = views
            return self._press_views[scene]

    def _board_views(self) -> list[tuple[np.ndarray, np.ndarray]]:
        w = self.world
        if not w.board_poses:
            raise InputError("world", "no board poses: make the world with --board-views N")
        quick = w.realism == "quick"
        room = board_room(
            self.sim_rig,
            samples_per_side=1 if quick else 2,
            refine_samples_per_side=3 if quick else 6,
        )
        views = []
        for k, T in enumerate(w.board_poses):
            view = render_board_view(
                self.sim_rig, PAPER_BOARD, T, seed=w.seed * 1000 + k,
                noise_scale=w.noise_scale, room=room,
            )  # fmt: skip
            views.append((view.left, view.right))
        return views

    @property
    def realism(self) -> sim_flag.FlagRealism:
        base = sim_flag.QUICK if self.world.realism == "quick" else sim_flag.REALISTIC
        return dataclasses.replace(base, noise_scale=self.world.noise_scale)

    def probe_pose(self, press: PlannedPress) -> sim_flag.ProbePose:
        return sim_flag.ProbePose(
            press.T_world_flag, Grip(*press.grip), press.skin_albedo,
            press.tremor_direction, press.tremor_axis,
        )  # fmt: skip

    @functools.cached_property
    def probe_room(self) -> sim_flag.FlagRoom:
        """The room the hand-held probe is rendered in: the case study's part in it, or
        an empty dark room."""
        w = self.world
        if self.case_study is not None:
            return case_study_room(
                self.sim_rig, self.flag, self.part_objects, w.seed + 29,
                realism=self.realism, clutter=w.clutter,
            )  # fmt: skip
        return sim_flag.flag_room(
            self.sim_rig, self.flag, w.seed, clutter=w.clutter, decoys=False,
            realism=self.realism,
        )  # fmt: skip

    def probe_images(self, k: int, scene: str = "probe") -> tuple[np.ndarray, np.ndarray]:
        """Both cameras' images of press ``k`` of the plan (``probe``) or of the pivot
        (``pivot``)."""
        w = self.world
        near = self.part_objects if self.case_study is not None else ()
        presses, offset = (w.plan, 5000) if scene == "probe" else (w.pivot, 9000)
        return sim_flag.render_probe_images(
            self.sim_rig, self.flag, self.probe_pose(presses[k]), self.probe_room,
            seed=w.seed * 7919 + offset + k, realism=self.realism, near=near,
        )  # fmt: skip

    def _probe_views(self, scene: str) -> list[tuple[np.ndarray, np.ndarray]]:
        presses = self.world.plan if scene == "probe" else self.world.pivot
        if not presses:
            how = "--points or --poses" if scene == "probe" else "--pivot N"
            raise InputError("world", f"no {'probing plan' if scene == 'probe' else 'pivot'} "
                             f"presses: make the world with {how}")  # fmt: skip
        return [self.probe_images(k, scene) for k in range(len(presses))]

    # ----------------------------------------------------------------- the operator
    def start(self) -> float:
        """The operator's start on the host's clock: the cameras' first frame after they
        open (no press comes before: the first pose is held while they stream)."""
        with self._lock:
            if self.t0_s is None:
                self.t0_s = time.monotonic()
            return self.t0_s

    def stop(self) -> None:
        """The cameras opened again: the operator starts over at their first frame (a later
        command in the same process)."""
        with self._lock:
            self.t0_s = None

    def pose_at(self, time_s: float, n: int) -> int:
        """The pose the operator holds at ``time_s`` (host clock), 0 to n - 1."""
        t0 = self.start()
        k = int(np.floor((time_s - t0) / self.world.timing.press_interval_s))
        return min(max(k, 0), n - 1)


class ScanScene:
    """Both cameras' views of a scene under each pattern, rendered once per pattern
    (:func:`~probescan.sim.scan.render_pattern_images`, all the patterns asked for at
    once in one pass)."""

    def __init__(self, sim_rig: SimRig, objects, seed: int, noise_scale: float):
        self.sim_rig, self.objects = sim_rig, objects
        self.seed, self.noise_scale = seed, noise_scale
        self._views: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
        self._lock = threading.Lock()

    def render(self, patterns: Sequence[np.ndarray]) -> None:
        """Render the views of each pattern not yet rendered."""
        with self._lock:
            todo, keys = [], set()
            for p in patterns:
                key = np.ascontiguousarray(p).tobytes()
                if key not in self._views and key not in keys:
                    todo.append(np.asarray(p))
                    keys.add(key)
            if not todo:
                return
            try:
                left, right = render_pattern_images(
                    self.sim_rig, self.objects, todo, seed=self.seed, noise_scale=self.noise_scale
                )
            except ValueError as exc:
                raise HardwareError(f"virtual projector: {exc}") from None
            for p, a, b in zip(todo, left, right, strict=True):
                a.flags.writeable = False
                b.flags.writeable = False
                self._views[np.ascontiguousarray(p).tobytes()] = (a, b)

    def view(self, pattern: np.ndarray, side: int) -> np.ndarray:
        key = np.ascontiguousarray(pattern).tobytes()
        if key not in self._views:
            self.render([pattern])
        return self._views[key][side]

    def dark(self, side: int) -> np.ndarray:
        """The scene under the room's light only (the projector dark)."""
        c = self.sim_rig.projector.config
        return self.view(np.zeros((c.height_px, c.width_px), np.uint8), side)


@functools.lru_cache(maxsize=4)
def _runtime(path: str, mtime_ns: int) -> VirtualWorld:
    return VirtualWorld(read_world(path))


def world_runtime(path: str | None) -> VirtualWorld:
    """The process's runtime of a world file: the same object for the same unchanged
    file, so that cameras, projector and trigger opened apart share it. None: the default
    world (:class:`~probescan.devices.world.World`'s defaults: the case study's part on
    the full-size paper rig, no board poses and no plan).

    Raises
    ------
    InputError
        The file is missing or malformed.
    """
    if path is None:
        return _default_runtime()
    p = Path(path)
    try:
        mtime = p.stat().st_mtime_ns
    except FileNotFoundError:
        raise InputError(str(path), "no such file (make one with 'probescan world new')") from None
    return _runtime(str(p.resolve()), mtime)


@functools.lru_cache(maxsize=1)
def _default_runtime() -> VirtualWorld:
    return VirtualWorld(World())


class WorldCamera(VirtualCamera):
    """A virtual camera of a world: renders what ``scene`` puts in front of it (a scan
    scene, ``part`` or ``plate:F:I``, lit by ``projector`` on the world's clock; else the
    press views of ``board``, ``probe``, ``pivot`` or ``tip:F`` on the host's clock)."""

    def __init__(self, runtime: VirtualWorld, side: int, scene: str, projector=None,
                 windows=None):  # fmt: skip
        self.runtime, self.side, self.scene = runtime, side, scene
        t = runtime.world.timing
        name = ("left", "right")[side]
        self.scan = None
        if scene == "part" or scene.startswith("plate:"):
            try:
                self.scan = runtime.scan_scene(scene, windows)
            except (ValueError, IndexError) as exc:
                raise InputError("world", str(exc)) from None
            super().__init__(
                self._scan_frame, name=name, period_s=t.camera_period_s,
                clock=runtime.clock.now, sleep=runtime.clock.sleep,
            )  # fmt: skip
        else:
            super().__init__(self._press_frame, name=name, period_s=t.camera_period_s)
        self.projector = projector

    def open(self) -> None:
        if self.scan is None:
            self.runtime.press_views(self.scene)  # rendered before the operator starts
            if self.side == 0:  # the left camera opens first
                self.runtime.stop()
        super().open()

    def grab(self, timeout_s: float) -> Frame:
        if self.scan is None:
            self.runtime.start()
        return super().grab(timeout_s)

    def _press_frame(self, seq: int, time_s: float) -> np.ndarray:
        views = self.runtime.press_views(self.scene)
        return views[self.runtime.pose_at(time_s, len(views))][self.side]

    def _scan_frame(self, seq: int, time_s: float) -> np.ndarray:
        exposure = self.runtime.world.timing.exposure_s
        parts = [] if self.projector is None else self.projector.on_during(
            time_s - exposure, time_s
        )  # fmt: skip
        covered = sum(w for _, w in parts)
        if len(parts) == 1 and covered == 1.0:
            return self.scan.view(parts[0][0], self.side)
        dark = self.scan.dark(self.side)
        total = dark.astype(np.float64) * (1.0 - covered)
        for pattern, weight in parts:
            total = total + weight * self.scan.view(pattern, self.side)
        return np.clip(np.rint(total), 0, np.iinfo(dark.dtype).max).astype(dark.dtype)


class WorldProjector(VirtualProjector):
    """The world's projector: on the world's clock, with its latency; :meth:`preload`
    has the cameras' views of a sequence rendered in one pass."""

    def __init__(self, runtime: VirtualWorld):
        c = runtime.sim_rig.projector.config
        super().__init__(
            (c.width_px, c.height_px), clock=runtime.clock.now,
            latency_s=runtime.world.timing.projector_latency_s,
        )  # fmt: skip
        self.runtime = runtime
        self.cameras: list[WorldCamera] = []

    def preload(self, patterns: Sequence[np.ndarray]) -> None:
        """Take the images about to be shown (the virtual rig renders its views of them).

        Raises
        ------
        HardwareError
            An image of another size, or one the virtual rig cannot render.
        """
        for image in patterns:
            image = np.asarray(image)
            if image.shape[:2] != (self.size[1], self.size[0]):
                raise HardwareError(
                    f"projector virtual: shows {self.size[0]}x{self.size[1]} images, got "
                    f"{image.shape[1]}x{image.shape[0]}"
                )
        for scan in {id(c.scan): c.scan for c in self.cameras if c.scan is not None}.values():
            scan.render(patterns)


class WorldTrigger:
    """The virtual operator's button: press ``k`` half way through pose ``k``'s hold, on
    the host's clock, ``count`` presses; none before the cameras open."""

    def __init__(self, runtime: VirtualWorld, count: int, *, source: str = "sim"):
        self.runtime, self.count, self.source = runtime, int(count), source
        self._next = 0
        self._closed = threading.Event()

    def _due_s(self, k: int) -> float | None:
        t0 = self.runtime.t0_s
        if t0 is None:
            return None
        return t0 + (k + 0.5) * self.runtime.world.timing.press_interval_s

    def wait(self, timeout_s: float) -> TriggerEvent | None:
        deadline = time.monotonic() + max(0.0, timeout_s)
        while not self._closed.is_set() and self._next < self.count:
            due = self._due_s(self._next)
            now = time.monotonic()
            if due is not None and now >= due:
                self._next += 1
                return TriggerEvent(seq=self._next, time_s=due, source=self.source)
            if now >= deadline:
                return None
            until = deadline if due is None else min(deadline, due)
            self._closed.wait(max(0.0, min(until - now, 0.05)))
        if not self._closed.is_set():
            self._closed.wait(max(0.0, deadline - time.monotonic()))
        return None

    def close(self) -> None:
        self._closed.set()


def world_cameras(
    runtime: VirtualWorld, scene: str, projector=None, windows=None
) -> StereoCapture:
    """The world's stereo capture for ``scene`` (not opened); a scan scene's cameras read
    out ``windows`` (x0, y0, x1, y1), left then right, or whole."""
    base = scene.split(":")[0]
    if base not in SCENES:
        raise ValueError(f"scene must be one of {SCENES} (tip:F, plate:F:I), got {scene!r}")
    cams = [WorldCamera(runtime, side, scene, projector, windows) for side in (0, 1)]
    if isinstance(projector, WorldProjector):
        projector.cameras.extend(cams)
    return StereoCapture(*genlock(*cams), tolerance_s=0.002)


def scan_reconstruct(
    sim_rig: SimRig,
    obj,
    sequence,
    *,
    seed: int,
    noise_scale: float,
):
    """Render, decode and reconstruct one object with the true rig, nothing written and no
    device in between (the studies of the virtual scanner itself, e.g. its acceptance test).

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
