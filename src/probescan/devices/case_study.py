"""The paper's case study (§4) on the virtual rig: the bench the demo's operator works at.

What the case study's workflow (:mod:`probescan.app.case_study`) needs from the virtual
world, as images and opaque handles, never the simulator's objects: the blade on its
fixture scanned (both cameras' images of a sequence, at a camera binning), the probe
clamped for each face's tip calibration (its stereo pair) and the reference plate in
three orientations against its tip (scanned through regions of interest), the probing
plan (a point, its normal, on the undercut or not) and each acquisition's stereo pair,
another hand-held pose for an acquisition taken again, and the truth (the part's mesh and
signed distance, the true tip on the flag). The seeds are those of the case study.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import trimesh

from probescan.camera.model import StereoRig
from probescan.flag.model import FlagModel
from probescan.geometry.transform import RigidTransform
from probescan.sim import flag as sim_flag
from probescan.sim.case_study import (
    ProbingTarget,
    calibration_probe,
    calibration_setups,
    case_study_part,
    case_study_room,
    place_probe,
    probing_plan,
    windowed_rig,
)
from probescan.sim.probe_geometry import P_TIP_FLAG, Grip
from probescan.sim.rig import paper_rig
from probescan.sim.scan import render_pattern_images

REALISMS = {
    "realistic": sim_flag.REALISTIC,
    "quick": sim_flag.QUICK,
    "static": sim_flag.FlagRealism(tremor_mm_s=0.0, tremor_deg_s=0.0, motion_poses=1, hand=False),
}
"""The flag renders by name: hand-held (``realistic``, ``quick``) and the clamped probe of
the tip calibration (``static``: no hand, no tremor; ``static-quick``: with quick's
sub-pixel sampling)."""
REALISMS["static-quick"] = dataclasses.replace(
    REALISMS["static"],
    samples_per_side=sim_flag.QUICK.samples_per_side,
    refine_samples_per_side=sim_flag.QUICK.refine_samples_per_side,
)


@dataclass(frozen=True, eq=False)
class Target:
    """One point of the probing plan (the hand-held pose inside is the bench's).

    Attributes
    ----------
    index : int
    p_world : ndarray of shape (3,), mm
        The true contact point (the true world's frame).
    normal_world : ndarray of shape (3,)
    hidden : bool
        On the undercut.
    """

    index: int
    p_world: np.ndarray
    normal_world: np.ndarray
    hidden: bool
    _target: ProbingTarget


class CaseStudyBench:
    """The virtual bench of the case study.

    Parameters
    ----------
    flag : FlagModel
    seed : int
    noise_scale : float
    realism, static_realism : str
        Names in :data:`REALISMS` of the hand-held acquisitions' and the clamped probe's
        renders.
    clutter : bool
        A cluttered room for the probing.
    """

    def __init__(self, flag: FlagModel, *, seed: int, noise_scale: float, realism: str,
                 static_realism: str, clutter: bool):  # fmt: skip
        self.flag = flag
        self.seed, self.noise_scale, self.clutter = seed, noise_scale, clutter
        self.realism = dataclasses.replace(REALISMS[realism], noise_scale=noise_scale)
        self.static = dataclasses.replace(REALISMS[static_realism], noise_scale=noise_scale)
        self._static_room_realism = REALISMS["static"]
        self.sim_rig = paper_rig()
        self.part = case_study_part(self.sim_rig)
        self._rooms: dict[str, sim_flag.FlagRoom] = {}

    # ------------------------------------------------------------------ the truth
    @property
    def true_rig(self) -> StereoRig:
        return self.sim_rig.stereo

    @property
    def p_tip_flag(self) -> np.ndarray:
        """The true tip in the flag frame (the probe's drawing), mm."""
        return P_TIP_FLAG.copy()

    @functools.cached_property
    def part_mesh(self) -> trimesh.Trimesh:
        """The part (blade, hub, fixture) as one mesh in the true world, mm."""
        meshes = []
        for s in self.part.scene_objects:
            m = s.mesh.copy()
            m.apply_transform(s.T_world_obj.as_matrix())
            meshes.append(m)
        return trimesh.util.concatenate(meshes)

    def distance_mm(self, p_world: np.ndarray) -> np.ndarray:
        """Signed distance to the part's true surface (positive outside), (N,) mm."""
        return self.part.distance_mm(p_world)

    # ------------------------------------------------------------------ the scan
    def sequence_geometry(self, binning: float) -> tuple[tuple[int, int], float]:
        """The projector's size and the camera pixels a projector pixel spans, at a
        camera binning."""
        sim = paper_rig(binning=binning) if binning != 1.0 else self.sim_rig
        c = sim.projector.config
        ratio = float(sim.left.camera.K[0, 0] / sim.projector.camera.K[0, 0])
        return (c.width_px, c.height_px), ratio

    def scan_images(self, patterns: Sequence[np.ndarray], *, binning: float, seed: int):
        """Both cameras' images of the part on its fixture under each pattern, cameras
        binned by ``binning`` (left list, right list)."""
        sim = paper_rig(binning=binning) if binning != 1.0 else self.sim_rig
        objects = case_study_part(sim).scene_objects
        return render_pattern_images(sim, objects, patterns, seed=seed,
                                     noise_scale=self.noise_scale)  # fmt: skip

    # ------------------------------------------------------------------ tip calibration
    @functools.cached_property
    def _setups(self):
        return calibration_setups(self.sim_rig, self.flag, seed=self.seed)

    @property
    def tip_faces(self) -> list[int]:
        """The faces the tip calibration clamps the probe for, in order."""
        return [s.face_id for s in self._setups]

    @functools.cached_property
    def _static_room(self) -> sim_flag.FlagRoom:
        return sim_flag.flag_room(self.sim_rig, self.flag, self.seed + 17, clutter=False,
                                  decoys=False, realism=self._static_room_realism)  # fmt: skip

    def clamped_pair(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """The stereo pair of the probe clamped for setup ``k`` (before the plate)."""
        setup = self._setups[k]
        pose = sim_flag.ProbePose(setup.T_world_flag, Grip(), 0.45, np.zeros(3), np.zeros(3))
        return sim_flag.render_probe_images(
            self.sim_rig, self.flag, pose, self._static_room,
            seed=self.seed * 7919 + 100 + k, realism=self.static, hand=False, threads=False,
        )  # fmt: skip

    def plate_images(self, k: int, i: int, patterns, windows, *, binning: float):
        """Both cameras' images of plate ``i`` of setup ``k`` against the clamped tip,
        read out in ``windows`` (x0, y0, x1, y1) of the cameras binned by ``binning``."""
        sim = paper_rig(binning=binning) if binning != 1.0 else self.sim_rig
        setup = self._setups[k]
        probe = calibration_probe(self.flag, setup, self.static)
        return render_pattern_images(
            windowed_rig(sim, windows), [*setup.planes[i].scene_objects, *probe], patterns,
            seed=self.seed * 7919 + 1000 + 10 * k + i, noise_scale=self.noise_scale,
        )  # fmt: skip

    # ------------------------------------------------------------------ probing
    def plan_later(self, n_visible: int, n_hidden: int) -> Future:
        """The probing plan (list of :class:`Target`) and its room, made in a background
        thread (they depend on the true scene alone)."""
        pool = ThreadPoolExecutor(max_workers=1)
        future = pool.submit(self._plan, n_visible, n_hidden)
        pool.shutdown(wait=False)
        return future

    def _plan(self, n_visible: int, n_hidden: int) -> list[Target]:
        plan = probing_plan(self.sim_rig, self.flag, self.part, n_visible=n_visible,
                            n_hidden=n_hidden, seed=self.seed)  # fmt: skip
        self._rooms["probing"] = case_study_room(
            self.sim_rig, self.flag, self.part.scene_objects, self.seed + 29,
            realism=self.realism, clutter=self.clutter,
        )  # fmt: skip
        return [_target(t) for t in plan]

    def acquisition(self, target: Target) -> tuple[np.ndarray, np.ndarray]:
        """The stereo pair of the probe held on ``target`` (the plan's room)."""
        return sim_flag.render_probe_images(
            self.sim_rig, self.flag, target._target.pose, self._rooms["probing"],
            seed=self.seed * 7919 + 5000 + target.index, realism=self.realism,
            near=self.part.scene_objects, threads=False,
        )  # fmt: skip

    def hold_again(self, target: Target, rng: np.random.Generator, index: int) -> Target:
        """The same point with the probe held another way (a retake), renumbered."""
        t = target._target
        pose = place_probe(self.sim_rig, self.flag, self.part, t.p_world, t.normal_world, rng)
        return _target(dataclasses.replace(t, pose=pose, index=index))

    def renumbered(self, target: Target, index: int) -> Target:
        return _target(dataclasses.replace(target._target, index=index))

    @property
    def T_world_left(self) -> RigidTransform:
        return self.sim_rig.left.T_world_cam


def _target(t: ProbingTarget) -> Target:
    return Target(t.index, t.p_world, t.normal_world, t.hidden, t)
