"""Points against a nominal mesh (:func:`deviations_from_mesh`): the exact closest point
on the triangles (:class:`MeshIndex`), signed positive outside for a consistently wound
mesh. When the mesh is not in the world frame,
:func:`~probescan.inspection.mesh_alignment.align_mesh` finds ``T_world_mesh``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from probescan.errors import InputError
from probescan.geometry.transform import RigidTransform
from probescan.inspection._points import checked_points, frozen


def _closest_on_triangles(p, a, b, c) -> np.ndarray:
    """Closest points (..., 3) on triangles (a, b, c) to points p (Ericson's regions)."""

    def dot(x, y):
        return np.einsum("...i,...i->...", x, y)

    ab, ac = b - a, c - a
    ap, bp, cp = p - a, p - b, p - c
    d1, d2 = dot(ab, ap), dot(ac, ap)
    d3, d4 = dot(ab, bp), dot(ac, bp)
    d5, d6 = dot(ab, cp), dot(ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        out = a + ab * (vb / denom)[..., None] + ac * (vc / denom)[..., None]
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        t_ac = d2 / (d2 - d6)
        t_ab = d1 / (d1 - d3)
    # Later assignments take precedence, in the reverse of Ericson's order of tests.
    regions = [
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), b + (c - b) * t_bc[..., None]),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + ac * t_ac[..., None]),
        ((d6 >= 0) & (d5 <= d6), c),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + ab * t_ab[..., None]),
        ((d3 >= 0) & (d4 <= d3), b),
        ((d1 <= 0) & (d2 <= 0), a),
    ]
    for mask, value in regions:
        out = np.where(mask[..., None], value, out)
    return out


_CANDIDATES_PER_PASS = 1 << 16
"""Point-triangle pairs tested at once by :meth:`MeshIndex.closest` (their temporaries:
a few tens of MB)."""


@dataclass(frozen=True, eq=False)
class MeshIndex:
    """A mesh prepared for closest-point queries (built once, queried many times).

    :meth:`closest` is exact: a triangle can only be closer than the best distance d
    found so far when its centroid lies within d + its reach (largest centroid-to-vertex
    distance), so the k nearest centroids are a complete candidate set once the k-th lies
    beyond d + the largest reach. Triangles are grouped by reach (up to 1.15, 3 and more
    than 3 times the median), a k-d tree per group, so that the few large ones (caps,
    fans) do not widen every query. The sign is that of the angle-weighted pseudo-normal
    at the closest point (the triangle's normal inside it, the angle-weighted mean of the
    triangles that share an edge or vertex there), right on both sides of any closed,
    consistently wound mesh.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        In its own frame (``mesh``).
    """

    mesh: trimesh.Trimesh

    def __post_init__(self) -> None:
        m = self.mesh
        if len(m.faces) == 0:
            raise InputError("mesh", "has no triangles")
        tri = np.asarray(m.triangles, dtype=np.float64)
        centroid = tri.mean(axis=1)
        reach = np.linalg.norm(tri - centroid[:, None], axis=2).max(axis=1)
        group = np.searchsorted(np.median(reach) * np.array([1.15, 3.0]), reach)
        groups = []
        for g in range(3):
            faces = np.flatnonzero(group == g)
            if len(faces):
                groups.append((faces, cKDTree(centroid[faces]), float(reach[faces].max())))
        object.__setattr__(self, "_tri", tri)
        object.__setattr__(self, "_normals", np.asarray(m.face_normals, dtype=np.float64))
        object.__setattr__(self, "_angles", np.asarray(m.face_angles, dtype=np.float64))
        object.__setattr__(self, "_groups", groups)

    def closest(
        self, p_mesh: np.ndarray, *, chunk: int = 8192
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Closest points (N, 3), their triangles (N,) and signed distances (N,), mesh frame."""
        p = np.asarray(p_mesh, dtype=np.float64)
        foot, face, d = np.empty((len(p), 3)), np.empty(len(p), np.int64), np.empty(len(p))
        for s in range(0, len(p), chunk):
            foot[s : s + chunk], face[s : s + chunk], d[s : s + chunk] = self._closest(
                p[s : s + chunk]
            )
        return foot, face, d

    def signed_distance(self, p_mesh: np.ndarray) -> np.ndarray:
        """Signed distances (N,) to the mesh (:meth:`closest`), mm."""
        return self.closest(p_mesh)[2]

    def _candidates(self, p: np.ndarray, bound: np.ndarray, faces, tree, reach):
        """Faces of one group that may be the closest to each point, given an upper
        bound of the distance (from other groups), and of them those within 1e-9 mm of the
        group's closest (the rest cannot be the closest nor share its edge or vertex):
        (N, w) face indices, distances (inf where padded) and (N, w, 3) closest points, in
        the order of their centroids' distance. Points are tested in runs of at most
        :data:`_CANDIDATES_PER_PASS` candidates (a point far from a fine mesh has many)."""
        kmax = len(faces)
        pieces = []
        todo = np.arange(len(p))
        k = min(32, kmax)
        while len(todo):
            left = []
            for run in np.array_split(todo, -(-len(todo) * k // _CANDIDATES_PER_PASS)):
                dc, idx = tree.query(p[run], k=k)
                dc, idx = dc.reshape(len(run), k), faces[idx.reshape(len(run), k)]
                pk = np.repeat(p[run], k, axis=0)
                tri = self._tri[idx.ravel()]
                c = _closest_on_triangles(pk, tri[:, 0], tri[:, 1], tri[:, 2])
                d = np.linalg.norm(pk - c, axis=1).reshape(len(run), k)
                done = (k == kmax) | (dc[:, -1] - reach >= np.minimum(d.min(axis=1), bound[run]))
                d, idx, c = d[done], idx[done], c.reshape(len(run), k, 3)[done]
                tied = d <= d.min(axis=1, initial=np.inf)[:, None] + 1e-9
                w = int(tied.sum(axis=1).max(initial=0))
                cols = np.argsort(~tied, axis=1, kind="stable")[:, :w]  # tied first, in order
                d = np.where(np.take_along_axis(tied, cols, 1), np.take_along_axis(d, cols, 1),
                             np.inf)  # fmt: skip
                idx = np.take_along_axis(idx, cols, 1)
                c = np.take_along_axis(c, cols[..., None], 1)
                pieces.append((run[done], idx, d, c))
                left.append(run[~done])
            todo = np.concatenate(left)
            k = min(4 * k, kmax)
        width = max(piece[1].shape[1] for piece in pieces)
        idx_out = np.zeros((len(p), width), np.int64)
        d_out = np.full((len(p), width), np.inf)
        c_out = np.zeros((len(p), width, 3))
        for rows, idx, d, c in pieces:
            idx_out[rows, : idx.shape[1]] = idx
            d_out[rows, : d.shape[1]] = d
            c_out[rows, : c.shape[1]] = c
        return idx_out, d_out, c_out

    def _closest(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        bound = np.full(len(p), np.inf)
        found = []
        for g in self._groups:  # the largest group first: it sets the bound for the rest
            found.append(self._candidates(p, bound, *g))
            bound = np.minimum(bound, found[-1][1].min(axis=1))
        idx = np.concatenate([f[0] for f in found], axis=1)
        d = np.concatenate([f[1] for f in found], axis=1)
        c = np.concatenate([f[2] for f in found], axis=1)
        rows = np.arange(len(p))
        best = np.argmin(d, axis=1)
        d_min = d[rows, best]
        c_best = c[rows, best]
        face = idx[rows, best]
        pseudo = self._normals[face]
        tied = d <= d_min[:, None] + 1e-9
        shared = np.flatnonzero(tied.sum(axis=1) > 1)  # closest point on an edge or vertex
        if len(shared):
            i, t, cb = idx[shared], tied[shared], c_best[shared]
            at_vertex = np.linalg.norm(self._tri[i] - cb[:, None, None], axis=3) < 1e-9
            weight = np.where(
                at_vertex.any(axis=2), np.sum(self._angles[i] * at_vertex, axis=2), 1.0
            )
            pseudo[shared] = np.sum((t * weight)[..., None] * self._normals[i], axis=1)
        sign = np.einsum("ij,ij->i", p - c_best, pseudo)
        return c_best, face, np.where(sign < 0, -d_min, d_min)

    @functools.cached_property
    def _seeds(self) -> tuple[cKDTree, np.ndarray]:
        """Seeds on the surface for :meth:`nearest_face` (each triangle's centroid, a point
        near each corner, and area samples) and the triangle of each."""
        tri, m = self._tri, self.mesh
        centroid = tri.mean(axis=1)
        corners = tri + 0.05 * (centroid[:, None, :] - tri)
        n_area = int(min(max(4 * len(m.faces), 20000), 400000))
        area_pts, area_faces = trimesh.sample.sample_surface(m, n_area, seed=0)
        seeds = np.concatenate([centroid, corners.reshape(-1, 3), area_pts])
        seed_face = np.concatenate(
            [np.arange(len(tri)), np.repeat(np.arange(len(tri)), 3), area_faces]
        )
        return cKDTree(seeds), seed_face

    def nearest_face(self, p_mesh: np.ndarray) -> np.ndarray:
        """The triangle (N,) of the nearest seed on the surface to each point: cheap, near
        the closest one (what the alignment's iterations pair points with)."""
        tree, seed_face = self._seeds
        _, seed = tree.query(p_mesh, k=1)
        return seed_face[seed]

    def face_normals(self, face: np.ndarray) -> np.ndarray:
        return self._normals[face]

    def plane_distance(self, p_mesh: np.ndarray, face: np.ndarray) -> np.ndarray:
        """Signed distances (N,) of points to the planes of their triangles."""
        return np.einsum("ij,ij->i", p_mesh - self._tri[face, 0], self._normals[face])


@dataclass(frozen=True, eq=False)
class MeshDeviation:
    """Probed points against a mesh.

    Parameters
    ----------
    distance_mm : ndarray of shape (N,), float64, mm
        Signed distance to the closest point of the mesh (positive on the side the
        closest triangle's normal points to: outside).
    foot_world : ndarray of shape (N, 3), mm
        The closest points, world frame.
    normal_world : ndarray of shape (N, 3)
        The closest triangles' normals, world frame.
    triangle : ndarray of shape (N,), int
    """

    distance_mm: np.ndarray
    foot_world: np.ndarray
    normal_world: np.ndarray
    triangle: np.ndarray


def deviations_from_mesh(
    p_world: np.ndarray,
    mesh: trimesh.Trimesh | MeshIndex,
    *,
    T_world_mesh: RigidTransform | None = None,
) -> MeshDeviation:
    """Signed distances of points to a mesh (exact closest points on its triangles).

    Parameters
    ----------
    p_world : ndarray of shape (N, 3), mm
    mesh : trimesh.Trimesh or MeshIndex
        The nominal surface, in mm.
    T_world_mesh : RigidTransform, optional
        Where the mesh lies in the world (from :func:`align_mesh`); identity by default.

    Returns
    -------
    MeshDeviation
    """
    p = checked_points(p_world, "p_world")
    index = mesh if isinstance(mesh, MeshIndex) else MeshIndex(mesh)
    T = T_world_mesh or RigidTransform.identity("world", "mesh")
    if (T.dst, T.src) != ("world", "mesh"):
        raise InputError("T_world_mesh", f"expected T_world_mesh, got {T.name}")
    foot, face, d = index.closest(T.inverse().apply(p))
    return MeshDeviation(
        distance_mm=frozen(d),
        foot_world=frozen(T.apply(foot)),
        normal_world=frozen(T.rotate(index.face_normals(face))),
        triangle=frozen(face),
    )
