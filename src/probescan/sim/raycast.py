"""Ray casting against the scene's triangle meshes with Embree (embreex, the engine behind
trimesh's ray module): all objects in one Embree scene, each hit re-intersected with its
triangle's plane in float64 (so look-ups happen at exact hit points), shadow rays, and the
scenes kept for the next renders of the same objects."""

from __future__ import annotations

import collections
import dataclasses
import threading
from collections.abc import Sequence

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from probescan.sim.materials import SceneObject


class RayScene:
    """All objects in one Embree scene, in coordinates shifted to ``origin_world``
    (float32 keeps ~1e-4 mm there; hits are re-solved in float64 anyway)."""

    def __init__(self, objects: Sequence[SceneObject], origin_world: np.ndarray):
        if not objects:
            raise ValueError("the scene has no objects")
        self.objects = list(objects)
        self.origin = np.asarray(origin_world, dtype=np.float64)
        verts, faces, offsets = [], [], [0]
        n_vert = 0
        for obj in self.objects:
            verts.append(obj.T_world_obj.apply(obj.mesh.vertices) - self.origin)
            faces.append(np.asarray(obj.mesh.faces, dtype=np.int64) + n_vert)
            n_vert += len(obj.mesh.vertices)
            offsets.append(offsets[-1] + len(obj.mesh.faces))
        self.vertices = np.concatenate(verts)
        self.faces = np.concatenate(faces)
        self.face_offsets = np.array(offsets)
        tri = self.vertices[self.faces]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        self.normals = n / np.linalg.norm(n, axis=1, keepdims=True)
        self.plane_offset = np.einsum("ij,ij->i", self.normals, tri[:, 0])
        self.embree = rtcore_scene.EmbreeScene()
        TriangleMesh(
            scene=self.embree,
            vertices=self.vertices.astype(np.float32),
            indices=self.faces.astype(np.int32),
        )

    def first_hit(self, o_rel: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Triangle index (-1: none) and exact ray parameter t (inf: none) of each ray.

        ``o_rel`` (N, 3) or (3,) origins relative to ``self.origin``, ``d`` (N, 3)
        directions (any length: the hit is ``o + t d``).
        """
        o_rel = np.asarray(o_rel, dtype=np.float64)
        shared = o_rel.ndim == 1
        o32 = np.broadcast_to(o_rel.astype(np.float32), d.shape)
        tri = self.embree.run(np.ascontiguousarray(o32), d.astype(np.float32)).astype(np.int64)
        t = np.full(len(d), np.inf)
        hit = np.flatnonzero(tri >= 0)
        th = tri[hit]
        n = self.normals[th]
        dh = d[hit]
        den = n[:, 0] * dh[:, 0] + n[:, 1] * dh[:, 1] + n[:, 2] * dh[:, 2]
        if shared:
            num = self.plane_offset[th] - (
                n[:, 0] * o_rel[0] + n[:, 1] * o_rel[1] + n[:, 2] * o_rel[2]
            )
        else:
            oh = o_rel[hit]
            num = self.plane_offset[th] - (
                n[:, 0] * oh[:, 0] + n[:, 1] * oh[:, 1] + n[:, 2] * oh[:, 2]
            )
        ok = np.abs(den) > 1e-12
        t[hit[ok]] = num[ok] / den[ok]
        tri[hit[~ok]] = -1
        return tri, t

    def blocked(self, o_rel: np.ndarray, d: np.ndarray, t_max: float = 1.0 - 1e-6) -> np.ndarray:
        """Whether anything lies on each segment ``o + t d``, 0 < t < ``t_max`` (shadow
        rays: Embree's any-hit query, which stops at the first blocker found; ``t_max``
        infinite: whether the ray hits anything at all)."""
        o32 = np.ascontiguousarray(o_rel, dtype=np.float32)
        d32 = np.ascontiguousarray(d, dtype=np.float32)
        tfar = np.full(len(d), t_max, dtype=np.float32)
        return self.embree.run(o32, d32, dists=tfar, query="OCCLUDED") >= 0

    def object_of(self, tri: np.ndarray) -> np.ndarray:
        """Index in ``self.objects`` of the object each triangle ``tri`` (N,) belongs to."""
        return np.searchsorted(self.face_offsets, tri, side="right") - 1


_SCENE_CACHE_SIZE = 8
_SCENES: collections.OrderedDict = collections.OrderedDict()
_SCENES_LOCK = threading.Lock()


def cached_scene(objects: Sequence[SceneObject], origin: np.ndarray) -> RayScene:
    """The Embree scene of ``objects``, built once for the same objects (the same
    instances: objects are immutable) and origin, and kept for the next renders of them
    (a scan's patterns, a room's views, the part a probe touches); the least recently
    used of :data:`_SCENE_CACHE_SIZE` scenes is dropped."""
    origin = np.asarray(origin, dtype=np.float64)
    key = (tuple(objects), origin.tobytes())
    with _SCENES_LOCK:
        if key in _SCENES:
            _SCENES.move_to_end(key)
            return _SCENES[key]
    scene = RayScene(objects, origin)
    with _SCENES_LOCK:
        _SCENES[key] = scene
        while len(_SCENES) > _SCENE_CACHE_SIZE:
            _SCENES.popitem(last=False)
    return scene


def motion_scenes(objects: Sequence[SceneObject], origin: np.ndarray) -> list[RayScene]:
    """One scene per instant of the exposure (a single scene when nothing moves)."""
    counts = {len(o.motion) for o in objects if o.motion}
    if not counts:
        return [cached_scene(objects, origin)]
    if len(counts) > 1:
        raise ValueError(f"moving objects must share one number of poses, got {sorted(counts)}")
    n_poses = counts.pop()
    return [
        RayScene(
            [
                dataclasses.replace(o, T_world_obj=o.motion[k], motion=()) if o.motion else o
                for o in objects
            ],
            origin,
        )
        for k in range(n_poses)
    ]
