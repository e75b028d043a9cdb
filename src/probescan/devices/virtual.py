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

The press scenes' cameras are triggered by the virtual operator's button, as cameras wired
to it are: each grab gives the view of the pose held at the latest press
(:class:`WorldTrigger`), on the world's virtual clock (press ``k`` half way through its
hold, ``k + 0.5`` press intervals after the cameras open), so that a replay takes no
wall time and gives the same images; a press of another trigger (the operator page's
button, a keyboard, a serial line) has the operator press at the next pose
(:class:`PressCapture`). Each pose's stereo pair is rendered once: the board's
all when the cameras open, the plan's in the background from then on, in a thread per
core; a retake's when it is taken. With retakes (``probescan probe``) the operator is
told each press's outcome and takes a refused point again at its next alternate pose
(:func:`~probescan.devices.world.next_press`).
"""

from __future__ import annotations

import dataclasses
import functools
import os
import threading
import time
import warnings
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import numpy as np
import trimesh

from probescan.camera.model import StereoRig
from probescan.devices.world import PlannedPress, World, next_press, read_world
from probescan.errors import HardwareError, InputError
from probescan.flag.model import FlagModel, nominal_flag
from probescan.geometry.transform import RigidTransform
from probescan.hardware.camera import CameraTimeoutError, Frame, StereoCapture, StereoFrame
from probescan.hardware.camera_virtual import VirtualCamera, genlock
from probescan.hardware.projector import VirtualProjector
from probescan.hardware.trigger import TriggerEvent
from probescan.hardware.virtual_clock import VirtualClock
from probescan.sim import flag as sim_flag
from probescan.sim import flag_probe, flag_room
from probescan.sim.boards import PAPER_BOARD, board_points_world, board_room, render_board_view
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
        self._press_views: dict[tuple, Future] = {}
        self._pool: ThreadPoolExecutor | None = None
        self._ahead: list[tuple] = []  # presses still to render ahead, the next last
        self._n_ahead = 0  # renders ahead submitted and not finished
        self._workers = os.cpu_count() or 1
        self.held: tuple[int, int] = (0, 0)
        self.press_seq = 0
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
    def static_realism(self) -> flag_probe.FlagRealism:
        """The clamped probe's renders: no hand, no tremor; quick's sampling when quick."""
        r = flag_probe.FlagRealism(tremor_mm_s=0.0, tremor_deg_s=0.0, motion_poses=1, hand=False,
                                 noise_scale=self.world.noise_scale)  # fmt: skip
        if self.world.realism == "quick":
            q = flag_probe.QUICK
            r = dataclasses.replace(r, samples_per_side=q.samples_per_side,
                                    refine_samples_per_side=q.refine_samples_per_side)  # fmt: skip
        return r

    @functools.cached_property
    def _static_room(self) -> flag_room.FlagRoom:
        static = flag_probe.FlagRealism(tremor_mm_s=0.0, tremor_deg_s=0.0, motion_poses=1,
                                      hand=False)  # fmt: skip
        return flag_room.flag_room(self.sim_rig, self.flag, self.world.seed + 17, clutter=False,
                                  decoys=False, realism=static)  # fmt: skip

    def clamped_pair(self, face: int) -> tuple[np.ndarray, np.ndarray]:
        """The stereo pair of the probe clamped for ``face``'s tip calibration."""
        k = self.tip_faces.index(face)
        setup = self.tip_setups[k]
        pose = flag_probe.ProbePose(setup.T_world_flag, Grip(), 0.45, np.zeros(3), np.zeros(3))
        return sim_flag.render_probe_images(
            self.sim_rig, self.flag, pose, self._static_room,
            seed=self.world.seed * 7919 + 100 + k, realism=self.static_realism, hand=False,
            threads=False,
        )  # fmt: skip

    @property
    def board_spec(self):
        """The calibration board the operator holds (the paper's chessboard)."""
        return PAPER_BOARD

    def board_corners(self, k: int) -> np.ndarray:
        """The true inner corners of the board at press ``k`` (the real board's bow held),
        (N, 3) mm in the world frame."""
        return board_points_world(PAPER_BOARD, self.world.board_poses[k])

    def presses(self, scene: str) -> tuple:
        """The poses of ``scene``'s presses (``board``: the board's; ``probe``: the plan's;
        ``pivot``: the pivot's; ``tip:F``: the one clamped pose).

        Raises
        ------
        InputError
            The world has no pose for this scene (the message says how to add them).
        """
        w = self.world
        if scene == "board":
            if not w.board_poses:
                raise InputError("world", "no board poses: make the world with --board-views N")
            return w.board_poses
        if scene.startswith("tip:"):
            try:
                face = int(scene.split(":")[1])
                self.tip_faces.index(face)
            except ValueError:
                raise InputError("world", f"no tip calibration setup for {scene!r} "
                                 f"(faces {self.tip_faces})") from None  # fmt: skip
            return (face,)
        presses = w.plan if scene == "probe" else w.pivot
        if not presses:
            how = "--points or --poses" if scene == "probe" else "--pivot N"
            raise InputError("world", f"no {'probing plan' if scene == 'probe' else 'pivot'} "
                             f"presses: make the world with {how}")  # fmt: skip
        return presses

    def prefetch(self, scene: str) -> None:
        """Render every first take of ``scene``'s presses ahead, in press order, at most
        one a core at a time: a view asked for now (a retake, a press out of order) waits
        for one render at most, never for the whole plan's."""
        keys = [(scene, k, 0) for k in range(len(self.presses(scene)))]
        with self._lock:
            self._ahead = keys[::-1]
        self._render_ahead()

    def press_view(self, scene: str, point: int, take: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """The stereo pair of take ``take`` of press ``point`` of ``scene`` (rendered once,
        read only); a point past the last is the last."""
        point = min(point, len(self.presses(scene)) - 1)
        return self._view_future(scene, point, take).result()

    def _executor(self) -> ThreadPoolExecutor:
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=self._workers,
                                            thread_name_prefix="world-render")  # fmt: skip
        return self._pool

    def _view_future(self, scene: str, point: int, take: int) -> Future:
        key = (scene, point, take)
        with self._lock:
            if key not in self._press_views:
                self._press_views[key] = self._executor().submit(self._render_press, *key)
            return self._press_views[key]

    def _render_ahead(self, _finished: Future | None = None) -> None:
        """Submit renders ahead until one a core is in hand (a finished one's callback)."""
        submitted = []
        with self._lock:
            if _finished is not None:
                self._n_ahead -= 1
            pool = self._executor()
            while self._ahead and self._n_ahead < self._workers:
                key = self._ahead.pop()
                if key in self._press_views:
                    continue
                try:
                    future = pool.submit(self._render_press, *key)
                except RuntimeError:  # the interpreter is shutting down
                    self._ahead.clear()
                    break
                self._press_views[key] = future
                self._n_ahead += 1
                submitted.append(future)
        for future in submitted:  # outside the lock: a finished one calls back at once
            future.add_done_callback(self._render_ahead)

    def _render_press(self, scene: str, point: int, take: int):
        w = self.world
        if scene == "board":
            view = render_board_view(
                self.sim_rig, PAPER_BOARD, w.board_poses[point], seed=w.seed * 1000 + point,
                noise_scale=w.noise_scale, room=self._board_room,
            )  # fmt: skip
            pair = (view.left, view.right)
        elif scene.startswith("tip:"):
            pair = self.clamped_pair(int(scene.split(":")[1]))
        else:
            pair = self.probe_images(point, scene, take)
        for image in pair:
            image.flags.writeable = False
        return pair

    @functools.cached_property
    def _board_room(self):
        quick = self.world.realism == "quick"
        return board_room(self.sim_rig, samples_per_side=1 if quick else 2,
                          refine_samples_per_side=3 if quick else 6)  # fmt: skip

    @property
    def realism(self) -> flag_probe.FlagRealism:
        base = flag_probe.QUICK if self.world.realism == "quick" else flag_probe.REALISTIC
        return dataclasses.replace(base, noise_scale=self.world.noise_scale)

    def probe_pose(self, press: PlannedPress) -> flag_probe.ProbePose:
        return flag_probe.ProbePose(
            press.T_world_flag, Grip(*press.grip), press.skin_albedo,
            press.tremor_direction, press.tremor_axis,
        )  # fmt: skip

    @functools.cached_property
    def probe_room(self) -> flag_room.FlagRoom:
        """The room the hand-held probe is rendered in: the case study's part in it, or
        an empty dark room."""
        w = self.world
        if self.case_study is not None:
            return case_study_room(
                self.sim_rig, self.flag, self.part_objects, w.seed + 29,
                realism=self.realism, clutter=w.clutter,
            )  # fmt: skip
        return flag_room.flag_room(
            self.sim_rig, self.flag, w.seed, clutter=w.clutter, decoys=False,
            realism=self.realism,
        )  # fmt: skip

    def probe_images(self, k: int, scene: str = "probe", take: int = 0):
        """Both cameras' images of take ``take`` of press ``k`` of the plan (``probe``) or
        of the pivot (``pivot``)."""
        w = self.world
        near = self.part_objects if self.case_study is not None else ()
        presses, offset = (w.plan, 5000) if scene == "probe" else (w.pivot, 9000)
        return sim_flag.render_probe_images(
            self.sim_rig, self.flag, self.probe_pose(presses[k].hold(take)), self.probe_room,
            seed=w.seed * 7919 + offset + k + 1000 * take, realism=self.realism, near=near,
            threads=False,
        )  # fmt: skip

    # ----------------------------------------------------------------- the operator
    def start_over(self) -> None:
        """The cameras opened: the operator starts over with the first pose, at the
        virtual clock's now."""
        with self._lock:
            self.held, self.press_seq = (0, 0), 0
            self.t0_s = self.clock.now()

    def press(self, point: int, take: int) -> float:
        """The operator holds take ``take`` of pose ``point`` and presses: the press's
        time on the virtual clock (half way through its hold, one hold per press)."""
        with self._lock:
            if self.t0_s is None:
                self.t0_s = self.clock.now()
            due = self.t0_s + (self.press_seq + 0.5) * self.world.timing.press_interval_s
            now = self.clock.now()
            if due > now:
                self.clock.sleep(due - now)
            self.held = (point, take)
            self.press_seq += 1
            return self.clock.now()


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
    view of the pose held at the latest press of ``board``, ``probe``, ``pivot`` or
    ``tip:F``)."""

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
        self.projector = projector
        self._grabbed = self._frames = -1
        self._opened_wall_s = 0.0
        self._open = False

    def open(self) -> None:
        if self.scan is None:
            self.runtime.presses(self.scene)  # a world without this scene's poses: refused
            if self.scene == "board":  # every view before the operator starts
                self.runtime.prefetch(self.scene)
                self.runtime.press_view(self.scene, len(self.runtime.presses("board")) - 1)
            elif self.scene in ("probe", "pivot"):
                self.runtime.prefetch(self.scene)
            if self.side == 0:  # the left camera opens first
                self.runtime.start_over()
            self._grabbed, self._frames = -1, 0
            self._opened_wall_s = time.monotonic()
            self._open = True
            return
        super().open()

    def grab(self, timeout_s: float) -> Frame:
        if self.scan is not None:
            return super().grab(timeout_s)
        if not self._open:
            raise HardwareError(f"camera {self.name!r}: grab before open")
        r = self.runtime
        self._frames += 1
        if self._frames - 1 in self.dropouts:  # a frame that never comes
            raise CameraTimeoutError(f"camera {self.name!r}: no frame within {timeout_s:g} s")
        with r._lock:
            seq, (point, take) = r.press_seq, r.held
        if seq == self._grabbed:  # no press since the last frame: the same pose, at its frame time
            # Frame n is due n periods after the open, so a pair grabbed one camera after the
            # other comes at the camera rate (each camera waits for its own frame's time).
            wait_s = self._opened_wall_s + self._frames * self.period_s - time.monotonic()
            if wait_s > 0.0:
                time.sleep(min(timeout_s, wait_s))
        self._grabbed = seq
        image = r.press_view(self.scene, point, take)[self.side]
        return Frame(image, r.clock.now(), seq, self.name)

    def close(self) -> None:
        self._open = False
        super().close()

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
    """The virtual operator's button, on the world's virtual clock: ``count`` presses
    (None: one per pose of the plan, retakes included), the first pose's once the
    cameras are open.

    With ``retakes`` the operator waits for each press's outcome (:meth:`report_outcome`,
    told by the probing loop) and takes a refused point again at its next alternate pose
    (:func:`~probescan.devices.world.next_press`); :attr:`done` once the plan is through.
    """

    def __init__(self, runtime: VirtualWorld, count: int | None, *, source: str = "sim",
                 retakes: bool = False):  # fmt: skip
        self.runtime, self.count, self.source = runtime, count, source
        self.retakes = retakes
        self._n = 0
        self._at = (0, 0)
        self._targets: dict[int, tuple[int, int]] = {}
        self._waiting = False
        self._cond = threading.Condition()
        self._closed = False

    @property
    def done(self) -> bool:
        """No press is left (the count, or the plan with its retakes, is through)."""
        if self.count is not None and self._n >= self.count:
            return True
        return self.retakes and self._at[0] >= len(self.runtime.world.plan)

    def wait(self, timeout_s: float) -> TriggerEvent | None:
        with self._cond:
            if not self._cond.wait_for(lambda: self._closed or not self._waiting,
                                       timeout=max(0.0, timeout_s)):  # fmt: skip
                return None
            if self._closed or self.done:
                return None
            point, take = self._at
            if self.retakes:
                self._waiting = True
            else:
                self._at = (point + 1, 0)
            self._n += 1
            self._targets[self._n] = (point, take)
        time_s = self.runtime.press(point, take)
        return TriggerEvent(seq=self._n, time_s=time_s, source=self.source)

    def press_target(self, seq: int) -> dict[str, int]:
        """Where press ``seq`` was taken: ``plan_point`` (the plan's index, from 0) and
        ``take`` (0 the point's first take, k its alternate k)."""
        point, take = self._targets[seq]
        return {"plan_point": point, "take": take}

    def report_outcome(self, accepted: bool) -> None:
        """The outcome of the latest press, as the operator sees it on the feedback."""
        with self._cond:
            if self.retakes and self._waiting:
                self._at = next_press(self.runtime.world.plan, *self._at, accepted)
                self._waiting = False
                self._cond.notify_all()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()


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
    if cams[0].scan is None:  # triggered by the operator's button: a pair per press
        return PressCapture(runtime, *cams)
    return StereoCapture(*genlock(*cams), tolerance_s=0.002)


class PressCapture(StereoCapture):
    """The world's press-triggered cameras: a pair per press of the virtual operator.

    A press the virtual operator did not make itself (the page's button, a keyboard or
    serial trigger: no :class:`WorldTrigger` press since the previous press's pair) has
    the operator press at the next pose first (the next point's first take, on the
    world's virtual clock), so that every press, whatever its trigger, sees the next
    pose of the scene (the plan's, the board's, the pivot's); a press past the last pose
    is the last. :meth:`pair_target` says which plan point the latest pair shows.
    """

    def __init__(self, runtime: VirtualWorld, left: WorldCamera, right: WorldCamera):
        super().__init__(left, right, pair_by="sequence")
        self.runtime = runtime
        self._paired_seq = 0
        self._held = (0, 0)

    def open(self) -> None:
        super().open()  # the operator starts over
        self._paired_seq = 0

    def pair_of_press(self, time_s: float) -> StereoFrame:
        r = self.runtime
        with r._lock:
            if r.press_seq == self._paired_seq:  # not the virtual operator's own press
                r.press(r.held[0] + 1 if r.press_seq else 0, 0)
            self._paired_seq = r.press_seq
            point, take = r.held
        self._held = (min(point, len(r.presses(self.left.scene)) - 1), take)
        return super().pair_of_press(time_s)

    def pair_target(self) -> dict[str, int]:
        """Where the pair of the latest :meth:`pair_of_press` was taken, as
        :meth:`WorldTrigger.press_target` says it: ``plan_point`` (from 0) and ``take``
        for the probing plan's presses (scene ``probe``), nothing for other scenes."""
        if self.left.scene != "probe":
            return {}
        return {"plan_point": self._held[0], "take": self._held[1]}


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
