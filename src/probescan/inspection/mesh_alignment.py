"""A nominal mesh aligned to points: :func:`align_mesh` finds ``T_world_mesh`` by
point-to-plane ICP of points (the scanned cloud, the probed points or both) onto it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from probescan.errors import EstimationError
from probescan.geometry.transform import RigidTransform
from probescan.inspection._points import checked_points, frozen
from probescan.inspection.mesh_distance import MeshIndex


@dataclass(frozen=True, eq=False)
class MeshAlignment:
    """The best-fit pose of a mesh onto points.

    Parameters
    ----------
    T_world_mesh : RigidTransform
    residuals_mm : ndarray of shape (N,), mm
        Signed point-to-mesh distances of the points used, after alignment.
    inliers : ndarray of shape (N,), bool
        Points kept in the last iteration (within 3 robust sigmas).
    rms_mm : float
        RMS of the inliers' residuals.
    n_iterations : int
    cov_rt : ndarray of shape (6, 6)
        First-order covariance of the last step's small motion (rotation in rad about the
        points' centre, then translation in mm, mesh frame), from the residual variance.
    """

    T_world_mesh: RigidTransform
    residuals_mm: np.ndarray
    inliers: np.ndarray
    rms_mm: float
    n_iterations: int
    cov_rt: np.ndarray

    @property
    def translation_std_mm(self) -> float:
        """Standard deviation of the translation along its worst direction, mm: large when
        the points leave the mesh free to slide (faces that share a direction)."""
        return float(np.sqrt(np.linalg.eigvalsh(self.cov_rt[3:, 3:])[-1]))


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def align_mesh(
    mesh: trimesh.Trimesh | MeshIndex,
    p_world: np.ndarray,
    *,
    T_init: RigidTransform | None = None,
    max_iterations: int = 50,
    tolerance_mm: float = 1e-6,
    max_points: int = 5000,
    rng: int = 0,
) -> MeshAlignment:
    """``T_world_mesh`` that best fits the mesh to points, by point-to-plane ICP.

    Each iteration pairs every point with the plane of the triangle nearest to it (through
    a k-d tree of points seeded on the surface), leaves out points farther than 3 robust
    sigmas (1.4826 MAD) of the signed distances, and solves the linearised point-to-plane
    least squares for a small motion; it stops when the motion moves no point by more than
    ``tolerance_mm``. The residuals reported are exact point-to-mesh distances.

    Parameters
    ----------
    mesh : trimesh.Trimesh or MeshIndex
    p_world : ndarray of shape (N, 3), mm
        The points the mesh is fitted to (scan cloud and/or probed points), at least 6,
        spread over the part so that they fix all six degrees of freedom.
    T_init : RigidTransform, optional
        Starting ``T_world_mesh`` (a rough alignment); identity by default. ICP converges
        to the nearest minimum: the start must be within a fraction of the part's size.
    max_iterations : int
    tolerance_mm : float
    max_points : int
        A random subset of at most this many points is used.
    rng : int
        Seed of the subset.

    Returns
    -------
    MeshAlignment

    Raises
    ------
    EstimationError
        Too few points, or points that do not fix the pose (a plane slides on a plane).
    """
    p = checked_points(p_world, "p_world")
    if p.shape[0] < 6:
        raise EstimationError(f"a mesh alignment needs at least 6 points, got {p.shape[0]}")
    if p.shape[0] > max_points:
        p = p[np.random.default_rng(rng).choice(p.shape[0], max_points, replace=False)]
    index = mesh if isinstance(mesh, MeshIndex) else MeshIndex(mesh)
    T = T_init or RigidTransform.identity("world", "mesh")
    T_mesh_world = T.inverse()
    keep = np.ones(p.shape[0], dtype=bool)
    extent = float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))
    n_iterations = 0
    cov = np.full((6, 6), np.nan)
    for n_iterations in range(1, max_iterations + 1):  # noqa: B007 (reported)
        q = T_mesh_world.apply(p)
        face = index.nearest_face(q)
        d = index.plane_distance(q, face)
        sigma = 1.4826 * float(np.median(np.abs(d - np.median(d))))
        keep = np.abs(d - np.median(d)) <= max(3.0 * sigma, 1e-9)
        n = index.face_normals(face)[keep]
        centre = q[keep].mean(axis=0)  # turn about the points' centre: better conditioned
        qk = q[keep] - centre
        r = d[keep]
        A = np.hstack([np.cross(qk, n), n])
        s = np.linalg.svd(A, compute_uv=False)
        if s[-1] <= 1e-9 * s[0]:
            raise EstimationError(
                "the points do not fix the mesh's pose (they slide along it: condition "
                f"number {s[0] / max(s[-1], 1e-300):.2g}); use points on several faces"
            )
        x = np.linalg.lstsq(A, -r, rcond=None)[0]
        res = A @ x + r
        cov = float(res @ res) / max(len(r) - 6, 1) * np.linalg.inv(A.T @ A)
        turn = RigidTransform.from_rt(x, "mesh", "mesh")
        step = RigidTransform(turn.R, centre - turn.R @ centre + turn.t, "mesh", "mesh")
        T_mesh_world = step @ T_mesh_world
        if np.linalg.norm(x[:3]) * extent + np.linalg.norm(x[3:]) < tolerance_mm:
            break
    _, _, d = index.closest(T_mesh_world.apply(p))
    return MeshAlignment(
        T_world_mesh=T_mesh_world.inverse(),
        residuals_mm=frozen(d),
        inliers=frozen(keep),
        rms_mm=float(np.sqrt(np.mean(d[keep] ** 2))),
        n_iterations=n_iterations,
        cov_rt=frozen(cov),
    )
