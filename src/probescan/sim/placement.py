"""The hand-held probe placed on a point of the case study's part, as
:func:`~probescan.sim.case_study.place_probe` places it, in a fraction of its time.

:func:`~probescan.sim.case_study.place_probe` tries flag orientations one at a time until
one passes all its tests. :func:`place_among` gives the same pose and draws the same random
numbers: the orientations are drawn alike (:func:`random_orientations`,
:func:`upright_orientations`), the tests that draw no random number (the tip's contact
angle, the prism inside both images, faces towards both cameras, the probe's axis clear of
the part) are run on a few hundred at once, each with a little slack (:data:`SLACK`), and
:func:`~probescan.sim.case_study.place_probe` is handed the orientations left, in their
order, a few at a time: it tests each one exactly again and draws the hand's grip and the
tremor as it would have.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from probescan.flag.model import FlagModel
from probescan.sim.case_study import (
    _AXIS_PTS,
    _AXIS_R,
    _MAX_CONTACT_DEG,
    _MIN_FACE_COS,
    D_TIP_FLAG,
    CaseStudyPart,
    _Clearance,
    place_probe,
    upright_rotations,
)
from probescan.sim.flag_probe import ProbePose
from probescan.sim.probe_geometry import P_TIP_FLAG, prism_mesh
from probescan.sim.rig import SimRig

SLACK = 1e-6
"""How far (cosines, pixels, mm) past its limit a test run on many orientations at once
still lets one through: :func:`~probescan.sim.case_study.place_probe` tests it exactly."""

_BLOCK = 256
"""Orientations tested at once (the first pose is often among the first few hundred)."""

_CHUNK = 16
"""Orientations handed to :func:`~probescan.sim.case_study.place_probe` at a time, at
most (1, 2, 4, ... up to this)."""

_CHECKPOINT = 32
"""Upright orientations between two kept generator states (the others' replayed)."""

_WIDE_MM = 20.0
"""The probe's axis points with a clearance wider than this (the prism's) are searched for
apart: a tree query bounded by the smaller clearances of the others is far quicker."""


@dataclass(frozen=True, eq=False)
class Orientations:
    """Flag orientations to try, in order.

    Attributes
    ----------
    near : ndarray of shape (K, 3, 3)
        Each orientation to rounding, for the tests run on all at once.
    exact : callable
        ``exact(indices)``: those orientations (n, 3, 3) bit for bit as
        :func:`~probescan.sim.case_study.place_probe` would be given them.
    """

    near: np.ndarray
    exact: Callable[[np.ndarray], np.ndarray]


def random_orientations(rng: np.random.Generator, n: int = 4000) -> Orientations:
    """``n`` random orientations drawn as :func:`~probescan.sim.case_study.place_probe`
    draws its own (its default count)."""
    R = Rotation.random(n, random_state=rng).as_matrix()
    return Orientations(R, lambda idx: R[idx])


def upright_orientations(
    part: CaseStudyPart,
    rng: np.random.Generator,
    n: int,
    toward_world: np.ndarray | None,
    max_tilt_deg: float = 45.0,
) -> Orientations:
    """The orientations of :func:`~probescan.sim.case_study.upright_rotations` with the
    same arguments, drawn alike: computed at once to rounding, and exactly by
    :func:`~probescan.sim.case_study.upright_rotations` from the generator's state at
    each one's draws."""
    draw = _upright_draws(rng)
    states, u = [], np.empty((n, 5))
    for i in range(n):
        if i % _CHECKPOINT == 0:
            states.append(rng.bit_generator.state)
        u[i] = draw()
    heading = 2 * np.pi * u[:, 0] if toward_world is None else -25 + 50 * u[:, 0]
    axis, tilt = u[:, 1:4], u[:, 4]
    up = -part.T_world_rig.R[:, 1]
    if toward_world is None:
        h = part.T_world_rig.rotate(np.stack([np.cos(heading), 0 * heading, np.sin(heading)], 1))
    else:
        h = Rotation.from_rotvec(up * np.radians(heading)[:, None]).apply(toward_world)
    h = h - (h @ up)[:, None] * up
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    R0 = np.stack([h, np.cross(up, h), np.broadcast_to(up, h.shape)], axis=2)
    angle = np.radians(max_tilt_deg) * np.sqrt(tilt)
    rotvec = axis / np.linalg.norm(axis, axis=1, keepdims=True) * angle[:, None]
    near = Rotation.from_rotvec(rotvec).as_matrix() @ R0

    def exact(idx: np.ndarray) -> np.ndarray:
        out = np.empty((len(idx), 3, 3))
        for j, i in enumerate(idx):
            g = np.random.Generator(type(rng.bit_generator)())
            g.bit_generator.state = states[i // _CHECKPOINT]
            skip = _upright_draws(g)
            for _ in range(i % _CHECKPOINT):
                skip()
            out[j] = upright_rotations(part, g, 1, toward_world, max_tilt_deg)[0]
        return out

    return Orientations(near, exact)


def _upright_draws(rng: np.random.Generator) -> Callable[[], np.ndarray]:
    """One orientation's draws of :func:`~probescan.sim.case_study.upright_rotations`, as
    it draws them (the same bits: its uniforms are one double each, its normals standard
    ones), unscaled: (5,) the heading's uniform, the tilt axis' three normals, the tilt's
    uniform."""
    random, normal = rng.random, rng.standard_normal

    def draw() -> np.ndarray:
        return np.array([random(), *normal(3), random()])

    return draw


def place_among(
    sim_rig: SimRig,
    flag: FlagModel,
    part: CaseStudyPart,
    p_world: np.ndarray,
    normal_world: np.ndarray,
    rng: np.random.Generator,
    orientations: Orientations,
    *,
    clearance: _Clearance | None = None,
    min_faces: int = 1,
) -> ProbePose:
    """:func:`~probescan.sim.case_study.place_probe` over ``orientations.exact`` of all of
    them, in order: the same pose and the same random numbers drawn (module docstring).

    Raises
    ------
    ValueError
        No pose found among the orientations (place_probe's message).
    """
    clearance = clearance or _Clearance(part)
    near = orientations.near
    for block in range(0, len(near), _BLOCK):
        R = near[block : block + _BLOCK]
        keep = block + np.flatnonzero(_may_pass(sim_rig, flag, p_world, normal_world, R,
                                                min_faces))  # fmt: skip
        start, size = 0, 1
        while start < len(keep):  # the first pose is often among the first few left
            idx = keep[start : start + size]
            start, size = start + size, min(2 * size, _CHUNK)
            idx = idx[_axis_clear(clearance, near[idx], p_world)]
            if len(idx):
                try:
                    return place_probe(sim_rig, flag, part, p_world, normal_world, rng,
                                       clearance=clearance, rotations=orientations.exact(idx),
                                       min_faces=min_faces)  # fmt: skip
                except ValueError:
                    continue
    return place_probe(sim_rig, flag, part, p_world, normal_world, rng, clearance=clearance,
                       rotations=np.empty((0, 3, 3)), min_faces=min_faces)  # fmt: skip


@functools.lru_cache(maxsize=4)
def _prism_vertices(side_mm: float, height_mm: float) -> np.ndarray:
    return prism_mesh(side_mm, height_mm).vertices


def _may_pass(sim_rig, flag, p_world, normal_world, R, min_faces) -> np.ndarray:
    """(K,) bool: the orientations ``R`` (K, 3, 3) of the flag, the tip at ``p_world``,
    that may pass place_probe's contact angle, faces and prism-in-view tests (each test
    on those that passed the one before)."""
    cos_contact = np.cos(np.radians(_MAX_CONTACT_DEG))
    ok = -(R @ D_TIP_FLAG) @ np.asarray(normal_world, float) >= cos_contact - SLACK
    k = np.flatnonzero(ok)
    Rk = R[k]
    t = p_world - Rk @ P_TIP_FLAG  # (k, 3)
    faces = np.zeros(len(k), int)
    for f in flag.faces:
        n = Rk @ f.normal_flag
        c = Rk @ f.p_flag.mean(axis=0) + t
        seen = np.ones(len(k), bool)
        for cam in sim_rig.cameras:
            v = cam.T_world_cam.t - c
            cos = np.einsum("ki,ki->k", n, v) / np.linalg.norm(v, axis=1)
            seen &= cos > _MIN_FACE_COS - SLACK
        faces += seen
    keep = faces >= min_faces
    k, Rk, t = k[keep], Rk[keep], t[keep]
    p = np.einsum("kij,mj->kmi", Rk, _prism_vertices(flag.side_mm, flag.height_mm)) + t[:, None]
    inside = np.ones(len(k), bool)
    margin = 20.0 - SLACK
    for cam in sim_rig.cameras:
        p_cam = cam.T_world_cam.inverse().apply(p.reshape(-1, 3)).reshape(p.shape)
        with np.errstate(invalid="ignore"):
            q = cam.camera.project(p_cam.reshape(-1, 3)).reshape(*p.shape[:2], 2)
            w, h = cam.camera.image_size
            x, y = q[..., 0], q[..., 1]
            in_image = (x >= margin) & (y >= margin) & (x <= w - 1 - margin) & (y <= h - 1 - margin)
        inside &= np.all((p_cam[..., 2] > 400.0 - SLACK) & in_image, axis=1)
    out = np.zeros(len(R), bool)
    out[k[inside]] = True
    return out


def _axis_clear(clearance: _Clearance, R: np.ndarray, p_world: np.ndarray) -> np.ndarray:
    """(K,) bool: the orientations ``R`` (K, 3, 3) whose probe axis may be clear of the
    part (place_probe's test: each point farther than its radius and 1 mm)."""
    t = p_world - R @ P_TIP_FLAG
    p = np.einsum("kij,mj->kmi", R, _AXIS_PTS) + t[:, None]  # (K, M, 3)
    margin = _AXIS_R + 1.0
    d = clearance.part.fixture_distance_mm(p.reshape(-1, 3)).reshape(len(R), -1)
    for group in (margin > _WIDE_MM, margin <= _WIDE_MM):
        q = p[:, group].reshape(-1, 3)
        d_part, _ = clearance.tree.query(q, distance_upper_bound=float(margin[group].max()))
        d[:, group] = np.minimum(d[:, group], d_part.reshape(len(R), -1))
    return np.all(d >= margin - SLACK, axis=1)
