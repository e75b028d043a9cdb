"""The probe's flag rendered by both cameras in the virtual rig, with the truth of every
chessboard corner: the probe and hand of :mod:`probescan.sim.flag_probe`, in a pose of
:func:`~probescan.sim.flag_probe.probe_poses`, in a room of :mod:`probescan.sim.flag_room`.

Rendering a pose costs only the pixels around the probe: the room (clutter and light) of a
:class:`~probescan.sim.flag_room.FlagRoom` is rendered once without noise; each pose renders
the probe and hand alone in the window around them
(:func:`~probescan.sim.render.render_signal`), a sample that misses them seeing the room's
radiance and depth at its pixel (the backplate), and the sensor is read out over the whole
frame. What the probe does to the room (its shadow, light it reflects) is left out: the room
lies 0.4 m and more behind the probe, where the lamp's shadow of it falls well away from it.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from probescan.flag.model import FlagModel
from probescan.flag.records import FaceDetection
from probescan.geometry.transform import RigidTransform
from probescan.sim.flag_probe import REALISTIC, FlagRealism, ProbePose, probe_objects
from probescan.sim.flag_room import FlagRoom
from probescan.sim.materials import SceneObject
from probescan.sim.render import render_signal, visible_points
from probescan.sim.rig import SimRig
from probescan.sim.sensor import sensor_readout


@dataclass(frozen=True, eq=False)
class FlagView:
    """A stereo capture of the probe, with its truth.

    Parameters
    ----------
    left, right : ndarray of shape (H, W), uint8
        The images.
    pose : ProbePose
    face_ids : tuple of int
        The faces, in the order of the arrays below (1 to 7).
    grid_ij : ndarray of shape (M, 2), int
        Grid index of each corner (the flag model's order).
    p_world : ndarray of shape (7, M, 3), mm
        True corners (mid-exposure pose).
    q_px : ndarray of shape (2, 7, M, 2), pixels
        Their true image points in the left (0) and right (1) camera, through the exact
        lens model.
    visible : ndarray of shape (2, 7, M), bool
        Inside the image and not hidden (by the prism itself, the probe or the hand), by
        a ray cast to each corner.
    windows : tuple of (int, int, int, int)
        The re-rendered window around the probe in each camera.
    """

    left: np.ndarray
    right: np.ndarray
    pose: ProbePose
    face_ids: tuple[int, ...]
    grid_ij: np.ndarray
    p_world: np.ndarray
    q_px: np.ndarray
    visible: np.ndarray
    windows: tuple[tuple[int, int, int, int], ...] = field(default=())

    @property
    def T_world_flag(self) -> RigidTransform:
        return self.pose.T_world_flag

    def image(self, which: int) -> np.ndarray:
        return self.left if which == 0 else self.right


def _window(sim_rig: SimRig, which: int, p_world: np.ndarray, pad_px: int = 8):
    cam = sim_rig.cameras[which]
    p_cam = cam.T_world_cam.inverse().apply(p_world)
    p_cam = p_cam[p_cam[:, 2] > 1.0]
    q = cam.camera.project(p_cam)
    q = q[np.all(np.isfinite(q), axis=1)]
    w, h = cam.camera.image_size
    lo = np.clip(np.floor(q.min(axis=0)) - pad_px, 0, [w - 1, h - 1]).astype(int)
    hi = np.clip(np.ceil(q.max(axis=0)) + pad_px + 1, 1, [w, h]).astype(int)
    return int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1])


def flag_truth(
    sim_rig: SimRig,
    flag: FlagModel,
    T_world_flag: RigidTransform,
    occluders: Sequence[SceneObject],
    fixed_occluders: Sequence[SceneObject] = (),
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """True corners of every face: world points (7, M, 3), pixels (2, 7, M, 2) and
    visibility (2, 7, M) by ray casting against ``occluders`` (which should hold the flag
    itself) and ``fixed_occluders``, objects that stand still from call to call (a part
    probed again and again): a corner is seen when neither hides it, and the fixed ones'
    ray-casting scene is built once (:func:`~probescan.sim.render.visible_points` keeps it)."""
    p_world = np.stack([T_world_flag.apply(f.p_flag) for f in flag.faces])
    flat = p_world.reshape(-1, 3)
    q, vis = [], []
    for cam in sim_rig.cameras:
        q.append(cam.camera.project(cam.T_world_cam.inverse().apply(flat)).reshape(7, -1, 2))
        seen = visible_points(sim_rig, cam.name, occluders, flat)
        if fixed_occluders:
            seen &= visible_points(sim_rig, cam.name, fixed_occluders, flat)
        vis.append(seen.reshape(7, -1))
    return p_world, np.stack(q), np.stack(vis)


def _posed_probe(
    flag: FlagModel, pose: ProbePose, realism: FlagRealism, hand: bool
) -> list[SceneObject]:
    grip = pose.grip if (hand and realism.hand) else None
    return probe_objects(
        flag,
        pose.T_world_flag,
        grip=grip,
        skin_albedo=pose.skin_albedo,
        realism=realism,
        motion=pose.motion(realism, flag),
    )


def _render_over_room(
    sim_rig: SimRig,
    probe: Sequence[SceneObject],
    near: Sequence[SceneObject],
    room: FlagRoom,
    *,
    seed: int,
    realism: FlagRealism,
    threads: bool,
) -> tuple[list[np.ndarray], list[tuple[int, int, int, int]]]:
    """Both cameras' images: the window around ``probe`` rendered again with ``probe`` and
    ``near`` over the room's noise-free render, the sensor read out over the whole frame."""
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2)]
    p_all = np.concatenate(
        [T.apply(o.mesh.vertices) for o in probe for T in (o.motion or (o.T_world_obj,))]
    )

    def one(which: int) -> tuple[np.ndarray, tuple[int, int, int, int]]:
        cam = sim_rig.cameras[which]
        sig = render_signal(
            sim_rig,
            cam.name,
            [*probe, *near],
            room.lighting,
            window=_window(sim_rig, which, p_all),
            samples_per_side=realism.samples_per_side,
            refine_samples_per_side=realism.refine_samples_per_side,
            backplate=room.plates[which],
        )
        signal = room.plates[which].signal_e.copy()
        x0, y0, x1, y1 = sig.window
        signal[y0:y1, x0:x1] = sig.signal_e
        image = sensor_readout(
            cam.config.sensor, signal, rng=rngs[which], noise_scale=realism.noise_scale
        )
        return image, sig.window

    if threads:
        with ThreadPoolExecutor(max_workers=2) as pool:
            results = list(pool.map(one, (0, 1)))
    else:
        results = [one(0), one(1)]
    return [r[0] for r in results], [r[1] for r in results]


def render_probe_images(
    sim_rig: SimRig,
    flag: FlagModel,
    pose: ProbePose,
    room: FlagRoom,
    *,
    seed: int,
    realism: FlagRealism = REALISTIC,
    near: Sequence[SceneObject] = (),
    hand: bool = True,
    threads: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Both cameras' images of the probe held in ``pose`` in ``room``, without the truth.

    Parameters
    ----------
    sim_rig, flag, pose, room, seed, realism, threads
        As :func:`render_flag_view`.
    near : sequence of SceneObject
        Objects of the room that may hide or shade the probe (the part it touches), traced
        with the probe in its window.
    hand : bool
        Hold the probe in the hand (False: clamped, as in a tip calibration).

    Returns
    -------
    (ndarray, ndarray)
        Left and right images (H, W), the sensor's dtype.
    """
    probe = _posed_probe(flag, pose, realism, hand)
    images, _ = _render_over_room(
        sim_rig, probe, near, room, seed=seed, realism=realism, threads=threads
    )
    return images[0], images[1]


def render_flag_view(
    sim_rig: SimRig,
    flag: FlagModel,
    pose: ProbePose,
    room: FlagRoom,
    *,
    seed: int,
    realism: FlagRealism = REALISTIC,
    threads: bool = True,
) -> FlagView:
    """Render the probe held in ``pose`` in ``room`` by both cameras, with the truth.

    Parameters
    ----------
    sim_rig : SimRig
    flag : FlagModel
    pose : ProbePose
    room : FlagRoom
        Its noise-free image is the background; the window around the probe and hand is
        rendered again with them.
    seed : int
        Sensor noise.
    realism : FlagRealism
    threads : bool
        Render the two cameras in two threads (the result does not depend on it).

    Returns
    -------
    FlagView
    """
    probe = _posed_probe(flag, pose, realism, hand=True)
    images, windows = _render_over_room(
        sim_rig, probe, (), room, seed=seed, realism=realism, threads=threads
    )
    occluders = [SceneObject(o.mesh, o.T_world_obj, o.material, o.name) for o in probe]
    p_world, q_px, visible = flag_truth(sim_rig, flag, pose.T_world_flag, occluders)
    return FlagView(
        images[0],
        images[1],
        pose,
        tuple(f.face_id for f in flag.faces),
        flag.faces[0].grid_ij,
        p_world,
        q_px,
        visible,
        tuple(windows),
    )


def render_room_view(
    sim_rig: SimRig, room: FlagRoom, *, seed: int, noise_scale: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """The room without the probe (left, right images): frames where no flag may be
    found."""
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2)]
    left, right = (
        sensor_readout(
            cam.config.sensor, room.plates[k].signal_e, rng=rngs[k], noise_scale=noise_scale
        )
        for k, cam in enumerate(sim_rig.cameras)
    )
    return left, right


def truth_detections(
    view: FlagView,
    which: int,
    *,
    noise_px: float = 0.0,
    rng: np.random.Generator | None = None,
    min_corners: int = 6,
    faces: Sequence[int] | None = None,
) -> list[FaceDetection]:
    """Detections made from the truth: each face's visible corners (plus Gaussian noise of
    ``noise_px`` per coordinate), accepted when at least ``min_corners`` are visible.

    A stand-in for the detector when testing the tracker, and the reference of a perfect
    detector in the benchmark.

    Parameters
    ----------
    view : FlagView
    which : int
        0 left, 1 right.
    noise_px : float
    rng : numpy.random.Generator, optional
        Needed when ``noise_px`` > 0.
    min_corners : int
    faces : sequence of int, optional
        Only these face ids.

    Returns
    -------
    list of FaceDetection
    """
    out = []
    for k, face_id in enumerate(view.face_ids):
        if faces is not None and face_id not in faces:
            continue
        vis = view.visible[which, k]
        if np.count_nonzero(vis) < min_corners:
            continue
        q = view.q_px[which, k, vis].copy()
        if noise_px > 0:
            q += rng.normal(0.0, noise_px, q.shape)
        out.append(
            FaceDetection(
                face_id=face_id,
                q_px=q,
                grid_ij=view.grid_ij[vis].copy(),
                quality=1.0,
                accepted=True,
                reason="",
                homography_rms_px=float(noise_px),
                finder_px=np.full((3, 2), np.nan),
            )
        )
    return out
