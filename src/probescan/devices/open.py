"""Devices from their spec strings: a real back-end of :mod:`probescan.hardware` or the
virtual rig's (:mod:`probescan.devices.virtual`).

Camera set-ups:

- ``sim``: the virtual rig's two cameras, free-running at 15 Hz on the host's clock,
  looking at a calibration board that moves between a few poses (rendered once, cheap),
  or with ``scene="probe"`` at the hand-held probe (:func:`sim_probe_views`).
- ``sim:WORLD``: the cameras of the world described by the file ``WORLD``, seeing what
  the workflow's ``scene`` puts in front of them (:mod:`probescan.devices.virtual`).
- ``opencv:LEFT,RIGHT[,KEY=VALUE...]``: two UVC cameras, free-running, with the spec's
  size, frame rate, pixel format and exposure; pairs within half a frame interval (or the
  spec's tolerance), the pair nearest the press's arrival time taken from the ring buffer.
- ``genicam:CTI_FILE[,KEY=VALUE...]``: two cameras of a GenTL producer through one
  Harvester, chosen by serial number (``left=``, ``right=``; without them the producer's
  first two, in an order that is not stable: logged), fired by the host at each press
  (``trigger=software``) or by one pulse on their input line (``trigger=Line0``); paired
  by the device's frame number.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from probescan.camera.model import StereoRig
from probescan.devices.spec import (
    V4L2_EXPOSURE_STEP_US,
    CameraSpec,
    ProjectorSpec,
    TriggerSpec,
)
from probescan.devices.virtual import (
    SCENES,
    VirtualWorld,
    WorldProjector,
    WorldTrigger,
    world_cameras,
    world_runtime,
)
from probescan.devices.world import World
from probescan.errors import HardwareError, InputError
from probescan.flag.model import nominal_flag
from probescan.hardware.camera import Frame, StereoCapture
from probescan.hardware.camera_genicam import GenICamCamera
from probescan.hardware.camera_opencv import OpenCVCamera
from probescan.hardware.camera_virtual import VirtualCamera, genlock
from probescan.hardware.projector import Projector, SDLProjector
from probescan.hardware.trigger import (
    KeyboardTrigger,
    SerialTrigger,
    TriggerSource,
    VirtualTrigger,
)

SIM_PERIOD_S = 1 / 15
SIM_PRESS_INTERVAL_S = 0.4
SIM_VIEWS = 3


@functools.lru_cache(maxsize=2)
def sim_board_views(
    n: int = SIM_VIEWS, *, seed: int = 0
) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """``n`` stereo views of the paper rig's board at hand-held poses (200x150 images;
    rendered once per process, read only)."""
    from probescan.sim.boards import PAPER_BOARD, board_poses_handheld, render_board_view
    from probescan.sim.rig import paper_rig

    sim_rig = paper_rig(binning=8)
    poses = board_poses_handheld(sim_rig, PAPER_BOARD, n, seed)
    views = []
    for k, pose in enumerate(poses):
        view = render_board_view(
            sim_rig,
            PAPER_BOARD,
            pose,
            seed=seed + k,
            clutter=False,
            samples_per_side=1,
            refine_samples_per_side=1,
        )
        for image in (view.left, view.right):
            image.flags.writeable = False
        views.append((view.left, view.right))
    return tuple(views)


@functools.lru_cache(maxsize=2)
def sim_probe_views(
    n: int = SIM_VIEWS, *, seed: int = 0
) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]:
    """``n`` stereo views of the virtual probe held by hand on the paper rig (1600x1200,
    the simulator's quick realism: one ray a pixel, 3x3 on edges, no tremor blur; the
    hand, gloss and sensor noise kept; a dark room), each with its true tip in the rig's
    world (the left camera's frame), mm; rendered once per process, read only."""
    from probescan.sim import flag as sim_flag
    from probescan.sim import flag_probe, flag_room
    from probescan.sim.rig import paper_rig

    sim_rig = paper_rig()
    flag = nominal_flag()
    room = flag_room.flag_room(
        sim_rig, flag, seed, clutter=False, decoys=False, realism=flag_probe.QUICK
    )
    T_left_world = sim_rig.left.T_world_cam.inverse()
    views = []
    for k, pose in enumerate(flag_probe.probe_poses(sim_rig, flag, n, seed=seed)):
        left, right = sim_flag.render_probe_images(
            sim_rig, flag, pose, room, seed=seed * 1000 + k, realism=flag_probe.QUICK
        )
        tip = T_left_world.apply(pose.p_tip_world)
        for a in (left, right, tip):
            a.flags.writeable = False
        views.append((left, right, tip))
    return tuple(views)


def open_cameras(
    spec: CameraSpec, *, scene: str = "board", projector: Projector | None = None
) -> StereoCapture:
    """The stereo capture for ``spec`` (not opened).

    Parameters
    ----------
    spec : CameraSpec
    scene : str
        What the workflow asks the operator to put in front of the cameras (the virtual
        world's operator does it; real cameras see what is there): ``board``, ``probe``,
        ``pivot``, ``tip:F`` (the probe clamped for face F's tip calibration), or for a scan
        ``part`` or ``plate:F:I`` (plate I of face F's tip calibration).
    projector : Projector, optional
        The projector a scan shows its patterns with (virtual cameras see what a
        virtual projector of the same world shows).

    ``sim``: :func:`sim_board_views` (or, for ``probe``, :func:`sim_probe_views`) shown
    in turn, each for ``SIM_PRESS_INTERVAL_S`` (so consecutive presses see different
    poses), by virtual cameras on the host clock. ``sim:WORLD``: the world's cameras
    (:func:`~probescan.devices.virtual.world_cameras`).
    """
    if scene.split(":")[0] not in SCENES:
        raise ValueError(f"scene must be one of {SCENES}, got {scene!r}")
    if spec.kind == "sim" and (spec.world is not None or scene not in ("board", "probe")):
        runtime = world_runtime(spec.world)
        if isinstance(projector, WorldProjector) and projector.runtime is not runtime:
            raise InputError("--projector", "the virtual projector is of another world than "
                             "the cameras")  # fmt: skip
        return world_cameras(runtime, scene, projector)
    if spec.kind == "sim":
        views = sim_probe_views() if scene == "probe" else sim_board_views()
        hold = max(1, round(SIM_PRESS_INTERVAL_S / SIM_PERIOD_S))

        def cam(side: int, name: str) -> VirtualCamera:
            return VirtualCamera(
                lambda seq, t: views[(seq // hold) % len(views)][side],
                name=name,
                period_s=SIM_PERIOD_S,
            )

        return StereoCapture(*genlock(cam(0, "left"), cam(1, "right")), tolerance_s=0.002)
    if spec.kind == "opencv":
        return _opencv_cameras(spec)
    return _genicam_cameras(spec)


def _opencv_cameras(spec: CameraSpec) -> StereoCapture:
    width, height = spec.size if spec.size is not None else (None, None)
    exposure = None if spec.exposure_us is None else spec.exposure_us / V4L2_EXPOSURE_STEP_US
    cams = [OpenCVCamera(device, name=name, width=width, height=height, fps=spec.fps,
                         exposure=exposure, fourcc=spec.fourcc, timestamps=spec.timestamps)
            for device, name in zip(spec.devices, ("left", "right"), strict=True)]  # fmt: skip
    return StereoCapture(*cams, tolerance_s=spec.tolerance_s)


def _genicam_cameras(spec: CameraSpec) -> StereoCapture:
    software = spec.trigger == "software"
    kw = dict(trigger="software" if software else "hardware", exposure_us=spec.exposure_us,
              pixel_format=spec.pixel_format)  # fmt: skip
    if not software:
        kw["trigger_line"] = spec.trigger
    cams = []
    for k, name in enumerate(("left", "right")):
        # by index the producer's order decides, and the back-end warns of it
        which = {"serial": spec.serials[k]} if spec.serials else {"index": k}
        cams.append(GenICamCamera(spec.cti_file, name=name, **which, **kw))
    return StereoCapture(*cams, pair_by="sequence", timeout_s=5.0)


def open_trigger(spec: TriggerSpec, *, count: int | None = None,
                 retakes: bool = False) -> TriggerSource:  # fmt: skip
    """The trigger for ``spec``.

    ``sim`` presses itself ``count`` times (default 5), every ``SIM_PRESS_INTERVAL_S``,
    starting one interval from now. ``sim:WORLD``: the world's operator presses once per
    pose (``count``, default the plan's presses, else the board's), half way through
    each hold, on the world's virtual clock, once the world's cameras are open; with
    ``retakes`` the operator is told each outcome (``report_outcome``) and takes a refused
    point again at its next alternate pose, until the plan is through (or ``count``).
    """
    if spec.kind == "sim" and spec.world is not None:
        runtime = world_runtime(spec.world)
        w = runtime.world
        if retakes:
            return WorldTrigger(runtime, count, retakes=True)
        n = count if count is not None else (len(w.plan) or len(w.board_poses) or 5)
        return WorldTrigger(runtime, n)
    if spec.kind == "sim":
        n = 5 if count is None else count
        return VirtualTrigger([SIM_PRESS_INTERVAL_S * (k + 1) for k in range(n)], source="sim")
    if spec.kind == "keyboard":
        return KeyboardTrigger()
    return SerialTrigger(spec.port)


def open_projector(spec: ProjectorSpec) -> Projector:
    """The projector for ``spec``: ``sim[:WORLD]`` the world's virtual projector,
    ``sdl:DISPLAY`` a full-screen window on that display.

    Raises
    ------
    HardwareError
        The window cannot be opened (pysdl2 missing, no such display).
    """
    if spec.kind == "sim":
        return WorldProjector(world_runtime(spec.world))
    return SDLProjector(spec.display)


@dataclass(frozen=True, eq=False)
class Scanner:
    """A projector and the stereo cameras that see what it shows, with their clock.

    Attributes
    ----------
    projector : Projector
    stereo : StereoCapture
        Not opened.
    clock, sleep : callable
        The cameras' clock and a sleep on it (the virtual world's clock takes no wall
        time; the host's for real devices).
    latency_s : float or None
        The projector's latency, when the devices know it (the virtual one does).
    exposure_s : float or None
        The cameras' exposure, when known.
    camera_px_per_projector_px : float or None
        Camera pixels a projector pixel spans at the working distance, when known (the
        virtual rig's; it sets the default sequence's fringe period).
    truth : VirtualWorld or None
        The virtual world (its part's true surface), None for real devices.
    """

    projector: Projector
    stereo: StereoCapture
    clock: Callable[[], float] = time.monotonic
    sleep: Callable[[float], None] = time.sleep
    latency_s: float | None = None
    exposure_s: float | None = None
    camera_px_per_projector_px: float | None = None
    truth: VirtualWorld | None = None

    def close(self) -> None:
        try:
            self.stereo.close()
        finally:
            self.projector.close()


def open_scanner(
    cameras: CameraSpec,
    projector: ProjectorSpec,
    *,
    scene: str = "part",
    windows: tuple | None = None,
) -> Scanner:
    """The projector and cameras of a scan of ``scene`` (see :func:`open_cameras`).

    ``windows``: each camera reads out only its window (x0, y0, x1, y1), end exclusive,
    left then right (a region of interest; real frames are cropped as they arrive).

    Raises
    ------
    InputError
        Virtual cameras with a real projector, or the reverse (a virtual camera sees only
        a virtual projector of its world), or a world file missing or malformed.
    HardwareError
        A device cannot be opened.
    """
    virtual = (cameras.kind == "sim", projector.kind == "sim")
    if virtual[0] != virtual[1]:
        raise InputError(
            "--projector" if virtual[0] else "--cameras",
            "the virtual cameras see only the virtual projector (and real cameras a real "
            "one): use --cameras sim[:WORLD] with --projector sim[:WORLD]",
        )
    if virtual[0]:
        runtime = world_runtime(cameras.world)
        if world_runtime(projector.world) is not runtime:
            raise InputError("--projector", "the projector's world is not the cameras'")
        return _world_scanner(runtime, scene, windows)
    proj = open_projector(projector)
    try:
        stereo = open_cameras(cameras, scene=scene, projector=proj)
    except BaseException:
        proj.close()
        raise
    if windows is not None:
        sides = (stereo.left, stereo.right)
        cams = [CroppedCamera(c, w) for c, w in zip(sides, windows, strict=True)]
        stereo = StereoCapture(*cams, pair_by=stereo.pair_by, tolerance_s=cameras.tolerance_s,
                               timeout_s=stereo.timeout_s)  # fmt: skip
    return Scanner(proj, stereo)


class CroppedCamera:
    """A camera's frames cropped to a window (x0, y0, x1, y1), end exclusive: a region of
    interest for a back-end that reads out whole frames. Everything else is the source's
    (its frame interval ``period_s``, a software trigger's ``fire`` and ``drop_stale``)."""

    def __init__(self, source, window: tuple[int, int, int, int]):
        self.source, self.window = source, tuple(int(v) for v in window)
        self.name = source.name

    def __getattr__(self, name: str):
        if name == "source":  # not set yet (copying)
            raise AttributeError(name)
        return getattr(self.source, name)

    def open(self) -> None:
        self.source.open()

    def grab(self, timeout_s: float) -> Frame:
        f = self.source.grab(timeout_s)
        x0, y0, x1, y1 = self.window
        h, w = f.image.shape[:2]
        if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
            raise HardwareError(f"camera {self.name!r}: the window {self.window} is not inside "
                                f"its {w}x{h} frames")  # fmt: skip
        return Frame(f.image[y0:y1, x0:x1], f.timestamp_s, f.seq, f.camera)

    def close(self) -> None:
        self.source.close()


def virtual_scanner(world: World) -> Scanner:
    """The projector and cameras of a world held in memory (not read from a file)."""
    return _world_scanner(VirtualWorld(world), "part", None)


def _world_scanner(runtime: VirtualWorld, scene: str, windows) -> Scanner:
    proj = WorldProjector(runtime)
    stereo = world_cameras(runtime, scene, proj, windows)
    sim_rig = runtime.scan_sim_rig
    ratio = float(sim_rig.left.camera.K[0, 0] / sim_rig.projector.camera.K[0, 0])
    t = runtime.world.timing
    return Scanner(proj, stereo, runtime.clock.now, runtime.clock.sleep,
                   t.projector_latency_s, t.exposure_s, ratio, runtime)  # fmt: skip


def open_confirm(spec: TriggerSpec, *, timeout_s: float | None = None) -> Callable[[], None]:
    """``confirm()``: wait until the operator has done the step asked and pressed the
    trigger (keyboard: Enter; serial: the probe's button). The virtual world's operator is
    always ready: it returns at once.

    Raises
    ------
    HardwareError
        (from ``confirm``) No press within ``timeout_s``.
    """
    if spec.kind == "sim":
        return lambda: None
    trigger = open_trigger(spec)

    def confirm() -> None:
        start = time.monotonic()
        while trigger.wait(0.2) is None:
            if timeout_s is not None and time.monotonic() - start > timeout_s:
                raise HardwareError(f"no press within {timeout_s:g} s")

    return confirm


def virtual_truth(cameras: CameraSpec) -> VirtualWorld | None:
    """The virtual world behind ``cameras`` (its truth), None for real cameras."""
    return world_runtime(cameras.world) if cameras.kind == "sim" else None


def true_rig(world: str | None) -> StereoRig:
    """The rig a virtual world renders with (its truth)."""
    return world_runtime(world).true_rig
